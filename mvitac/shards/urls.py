"""What a shard location is: a local path, or a remote URL (``http://…``, ``s3://…``,
``pipe:…``) that WebDataset opens itself and that cannot be listed, hashed or matched to a
manifest."""

from __future__ import annotations

import os
import re


def is_remote(url: str | os.PathLike) -> bool:
    """True for a URL with a scheme or a ``pipe:`` command, False for a local path."""
    url = str(url)
    return "://" in url or url.startswith("pipe:")


# curl's exit codes for a download that did not arrive whole (webdataset opens http(s) with curl)
CURL_EXITS = {6: "host not found", 7: "connection refused", 18: "the transfer was cut short",
              22: "HTTP error", 28: "timed out", 52: "the server sent nothing",
              55: "sending failed", 56: "the connection was cut"}


def download_error(url: str, reason: str) -> str:
    """One line for a remote shard that could not be read to its end: webdataset reports a
    ``curl`` that failed as its whole command line, the exit status inside ``reason``."""
    found = re.search(r"exit (\d+)", reason)
    if found is None:
        return f"cannot read shard {url}: {reason}"
    code = int(found[1])
    return f"cannot read shard {url}: {CURL_EXITS.get(code, 'download failed')} (curl exit {code})"
