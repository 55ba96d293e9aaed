"""Calandra "The Feeling of Success" (CoRL 2017) grasping files → mvitac shards."""
