"""What a shard location is: a local path, or a remote URL (``http://…``, ``s3://…``,
``pipe:…``) that WebDataset opens itself and that cannot be listed, hashed or matched to a
manifest."""

from __future__ import annotations

import os


def is_remote(url: str | os.PathLike) -> bool:
    """True for a URL with a scheme or a ``pipe:`` command, False for a local path."""
    url = str(url)
    return "://" in url or url.startswith("pipe:")
