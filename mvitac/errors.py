"""Turning operating-system errors into the one line a user needs: the path and the cause."""

from __future__ import annotations

import errno

_HINTS = {
    errno.ENOSPC: "free some space and rerun: finished shards and staged units are kept",
    errno.EDQUOT: "free some space and rerun: finished shards and staged units are kept",
    errno.EACCES: "check the folder's permissions",
    errno.EROFS: "choose a writable folder",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
}


def describe_os_error(exc: OSError) -> str:
    """``"<path>: <cause> (<what to do>)"``, e.g. ``"out/tag/.staging: No space left on device
    (free some space and rerun: ...)"``."""
    cause = exc.strerror or str(exc) or type(exc).__name__
    where = exc.filename if exc.filename is not None else "(no path given)"
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    hint = _HINTS.get(exc.errno)
    return f"{where}: {cause}" + (f" ({hint})" if hint else "")

