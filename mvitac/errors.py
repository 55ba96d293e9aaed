"""Errors meant for a user: the ``MvitacError`` hierarchy (each message is the one line a
command prints), and turning operating-system errors into the path and the cause."""

from __future__ import annotations

import errno


class MvitacError(Exception):
    """A mistake the user can fix, or an input mvitac refuses; the message names it."""


# -- datasets and shards ---------------------------------------------------------------------
class ManifestError(MvitacError, ValueError):
    """A manifest.json that is missing, not json, or not the shape mvitac writes."""


class UnknownSplitError(MvitacError, ValueError):
    """A split set or split the dataset folder does not hold (the message lists those it does)."""


class UnsafeNameError(ManifestError):
    """A manifest names a split set, split or shard that is no plain name inside the folder."""


class ShardError(MvitacError, ValueError):
    """A shard that every reader refuses (named in the message, with the sample where there is one)."""


class ShardChangedError(ShardError):
    """A shard that is not what its manifest says (size, count, a key twice), or a tar that does
    not read."""


class BadSampleError(ShardError):
    """A sample whose json or image does not decode (named with its shard)."""


class UnsafeFieldError(ShardError):
    """A shard member whose type mvitac refuses to decode (pickle, torch, unknown)."""


class UnsafeShardError(ShardError):
    """A shard holding what no reader takes in: a member over the byte cap, an image over the pixel
    cap or of a format other than JPEG and PNG, a member that is no plain file, a compressed tar."""


# -- training --------------------------------------------------------------------------------
class DataError(MvitacError, ValueError):
    """A sample or shard the trainer cannot use (named in the message)."""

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

