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


def os_errors_in_one_line(fn):
    """A command whose OS errors (a folder that is not writable, a disk that is full, a path
    below a file) end in one click error line naming the path, not a traceback."""
    import functools

    import click

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except OSError as exc:
            if exc.filename is None and "\n" in str(exc):  # from a DataLoader worker
                message = [line for line in str(exc).splitlines() if line.strip()][-1]
                raise click.ClickException(message.strip()) from None
            raise click.ClickException(describe_os_error(exc)) from None

    return wrapper
