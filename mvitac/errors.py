"""Every error meant for a user, in one hierarchy. Each derives from ``MvitacError``: its message
is the one line a command prints (``mvitac.cli.errors.one_line_errors`` does that in one place),
and a Python caller catches ``MvitacError``. The second base (ValueError, RuntimeError) is the
kind of mistake, kept so that callers catching it go on working."""

from __future__ import annotations

import errno
import re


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
    """A shard that is not what its manifest says (size, count, a key twice), or no tar."""


class BadSampleError(ShardError):
    """A sample whose json or image does not decode (named with its shard)."""


class UnsafeFieldError(ShardError):
    """A shard member whose type mvitac refuses to decode (pickle, torch, unknown)."""


class UnsafeShardError(ShardError):
    """A shard holding what no reader takes in (docs/shards.md, "What readers take in")."""


class RemoteError(MvitacError, OSError):
    """A dataset folder or shard at a URL that cannot be reached or read (after the retries)."""


class RemoteNotFoundError(RemoteError, FileNotFoundError):
    """A URL the server answers for with "no such object" (404, NoSuchKey)."""


class MissingExtraError(MvitacError, ImportError):
    """A URL scheme whose fsspec backend is an optional extra that is not installed."""


class LicenceError(MvitacError, ValueError):
    """Publishing data whose licence limits redistribution, without saying it is allowed."""


class DownloadError(RemoteError):
    """A remote shard (http, s3, ...) that could not be read to its end; the message names the
    URL and why (the connection was cut, an HTTP error)."""


class DatasetReconvertedError(MvitacError, RuntimeError):
    """A dataset folder was converted again while a reader read it: the generation the reader
    started with is gone (it stops instead of mixing two generations)."""


class UnlistedShardError(MvitacError, ValueError):
    """A shard inside a dataset folder that its manifest does not list (a conversion in progress
    is writing it, or one was killed): not part of the dataset."""


# -- writers -------------------------------------------------------------------------------------
class FolderBusyError(MvitacError, RuntimeError):
    """Another writer (a conversion, merge, index or training run) holds the folder; the message
    names it (pid, host, start time)."""


class SaveError(MvitacError, OSError):
    """A checkpoint or encoders file could not be written (disk full, I/O error); the previous
    file is intact."""


# -- conversion --------------------------------------------------------------------------------
class ConverterError(MvitacError):
    """A conversion that cannot go on; the message says why and names the input."""


class InputLayoutError(ConverterError):
    """The raw folder or the split folder is not what the converter reads (a usage mistake)."""


class OptionError(ConverterError, ValueError):
    """An option value out of range (named by its command-line flag)."""


class BadInputError(ConverterError):
    """A bad input under ``--strict``: the run stops and names it."""


class ConversionError(ConverterError):
    """A conversion that cannot give a usable dataset (e.g. no sample at all); nothing is written."""


class UnsupportedCompression(ConversionError):
    """A dataset compressed with an HDF5 filter that this installation cannot decode: every grasp
    of the file would be lost, so the run stops instead of counting them as skips."""


class VideoWriteError(MvitacError, RuntimeError):
    """OpenCV could not open an mp4v writer (a codec missing from its build, an unwritable folder)."""


class AuditError(MvitacError, ValueError):
    """A path ``mvitac audit`` cannot audit: neither a converted dataset nor TAG split files."""


# -- training, probing, reporting ----------------------------------------------------------------
class ConfigError(MvitacError, ValueError):
    """A configuration that cannot run, or a value out of its option's range."""


class DataError(MvitacError, ValueError):
    """A sample or shard the trainer cannot use (named in the message)."""


class LaunchError(MvitacError, ValueError):
    """The launcher's environment variables do not describe a process of a run."""


class DeviceError(MvitacError, ValueError):
    """A --device that names no usable device."""


class InitError(MvitacError, RuntimeError):
    """Backbone weights that cannot be provided (e.g. ImageNet weights not in the torch cache)."""


class EncoderLoadError(MvitacError, ValueError):
    """An encoders file that does not hold exactly the expected backbones."""


class NonFiniteLossError(MvitacError, RuntimeError):
    """The loss became NaN or infinite; the run stopped before applying that step."""


class ProbeError(MvitacError, ValueError):
    """A probe that cannot run on what it was given."""


class ReportError(MvitacError, ValueError):
    """Results that cannot be put in one table (named in the message)."""


class DemoError(MvitacError, RuntimeError):
    """The demo cannot run (its output folder is someone else's) or its data failed a check."""


# -- turning errors into the one line a user needs -------------------------------------------------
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


# torch re-raises an exception from a DataLoader worker as the same type whose message is the
# worker's whole traceback, ending in ``package.module.X: <message>``: the user needs the message.
_TYPE_PREFIX = re.compile(r"^[\w.]+(Error|Exception): ")


def one_line_message(exc: BaseException) -> str:
    """The last non-empty line of ``exc``'s message without a leading ``module.SomeError: ``;
    the exception's type name when it has no message."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    return _TYPE_PREFIX.sub("", lines[-1])


def reraise_one_line(iterable, kind: type[Exception] | tuple[type[Exception], ...]):
    """Iterate ``iterable`` (a DataLoader); a ``kind`` error, from a worker or not, is raised
    again as its own type with its one-line message."""
    try:
        yield from iterable
    except kind as exc:
        raise type(exc)(one_line_message(exc)) from None
