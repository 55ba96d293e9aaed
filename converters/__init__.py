"""Converters from raw visuo-tactile datasets to mvitac shards (``mvitac-convert``)."""
