"""What a process needs to know about how it was launched: ranks, devices, derived seeds."""
