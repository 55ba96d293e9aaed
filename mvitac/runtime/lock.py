"""One writer per folder: an exclusive ``fcntl.flock`` on a hidden lock file, held for a whole run.

A conversion, ``merge`` and ``index`` hold their dataset folder, a training run its run folder;
a second writer is refused at once with one line naming the holder (pid, host, start time), which
the holder writes into the lock file once it has the lock. The kernel releases a flock when its
holder dies (SIGKILL included), so a lock left by a killed process is simply taken by the next
writer, atomically: there is no staleness to guess and no window in which two writers both think
they took over. The holder's record is left behind by a killed holder only; the next writer says
whom it took over from.

Job-array parts of one conversion run at the same time into one folder: each holds the folder's
lock *shared* and its own part's lock exclusively, so parts exclude a whole conversion, ``merge``,
``index`` and the same part run twice, but not each other.

The lock file is never deleted: removing it would let a writer lock a new file while another still
holds the old one. Not covered: file systems without working locks. NFS with ``nolock`` (or
without a lock manager) gives locks that only this host sees; where ``flock`` fails outright
(``ENOLCK``, ``EOPNOTSUPP``) the writer goes on without a lock and says so.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

from ..errors import FolderBusyError

LOCK = ".lock"
# A contender retries this long before refusing: a reader's momentary probe (``holder``) must not
# turn a writer away.
RETRY_S = 1.0
NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL}


def part_lock_name(part: int) -> str:
    return f"{LOCK}-part-{part:03d}"


@dataclass(frozen=True)
class Holder:
    """Who holds (or, left behind by a killed process, held) a lock."""

    what: str  # e.g. "a conversion by mvitac-convert tag"
    pid: int | None
    host: str
    started: str

    def describe(self) -> str:
        if self.pid is None:
            return f"{self.what} (not recorded yet)"
        return f"{self.what} (pid {self.pid} on {self.host}, started {self.started})"

    @classmethod
    def read(cls, path: Path) -> "Holder | None":
        try:
            data = json.loads(Path(path).read_text() or "null")
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict):
            return None
        return cls(str(data.get("what", "?")), data.get("pid"), str(data.get("host", "?")),
                   str(data.get("started", "?")))


def _try_lock(fd: int, mode: int) -> bool:
    """``True`` once locked; ``False`` while someone else holds it (after ``RETRY_S``)."""
    deadline = time.monotonic() + RETRY_S
    while True:
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


def _busy(folder: Path, record: Path, advice: str) -> FolderBusyError:
    holder = Holder.read(record)
    who = (holder or Holder("another writer", None, "?", "?")).describe()
    return FolderBusyError(f"{folder} is busy: {who} is in progress; {advice}")


def _busy_folder(folder: Path, advice: str) -> FolderBusyError:
    """The refusal for a folder held shared (job-array parts) or exclusively: names a part that
    holds its own lock, else the exclusive holder's record."""
    for record in sorted(folder.glob(f"{LOCK}-part-*")):
        if _probe(record) is not None:
            return _busy(folder, record, advice)
    return _busy(folder, folder / LOCK, advice)


def _probe(path: Path) -> Holder | None:
    """Who holds the lock file ``path`` exclusively now, taking it shared for an instant."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return Holder.read(path) or Holder("another writer", None, "?", "?")
    except OSError:
        return None
    finally:
        os.close(fd)  # closing releases the probe's lock
    return None


def holder(folder: Path) -> Holder | None:
    """Who is writing ``folder`` now (a whole run, or any job-array part); None when nobody is.
    For messages only: the answer may be stale by the time it is read."""
    folder = Path(folder)
    for path in [folder / LOCK, *sorted(folder.glob(f"{LOCK}-part-*"))]:
        found = _probe(path)
        if found is not None:
            return found
    return None


class _Held:
    """One flock'd file; ``record`` writes this process into it, ``release`` clears and unlocks."""

    def __init__(self, path: Path, fd: int | None):
        self.path, self.fd = path, fd

    def previous(self) -> Holder | None:
        """A record left by a holder that died holding the lock (a clean release clears it)."""
        return Holder.read(self.path) if self.fd is not None else None

    def record(self, what: str) -> None:
        if self.fd is None:
            return
        started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
        data = json.dumps({"what": what, "pid": os.getpid(), "host": socket.gethostname(),
                           "started": started}).encode()
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, data, 0)

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(OSError):
            os.ftruncate(self.fd, 0)  # only a killed holder leaves its record behind
        os.close(self.fd)  # closing releases the lock
        self.fd = None


def _acquire(path: Path, mode: int, folder: Path, advice: str, busy) -> _Held:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        if _try_lock(fd, mode):
            return _Held(path, fd)
    except OSError as exc:
        os.close(fd)
        if exc.errno in NO_LOCKS:
            print(f"warning: {folder}: this file system cannot lock files ({exc.strerror}); "
                  "nothing stops a second writer here: make sure there is none", file=sys.stderr)
            return _Held(path, None)
        raise
    os.close(fd)
    raise busy(folder, advice)


@contextlib.contextmanager
def hold(folder: Path, what: str, *, part: int | None = None,
         advice: str = "wait for it to finish, or choose another folder",
         echo=None) -> Iterator[None]:
    """Hold ``folder`` for ``what`` (``"a conversion by mvitac-convert tag"``) until the block ends; with
    ``part``, hold it shared with the other job-array parts and part ``part`` exclusively.
    Raises ``FolderBusyError`` naming the holder when another writer has it. ``echo`` (a
    callable) hears about a lock taken over from a killed holder."""
    folder = Path(folder)
    shared = part is not None
    main = _acquire(folder / LOCK, fcntl.LOCK_SH if shared else fcntl.LOCK_EX, folder, advice,
                    lambda f, a: _busy(f, f / LOCK, a) if shared else _busy_folder(f, a))
    held = [main]
    try:
        if shared:
            path = folder / part_lock_name(part)
            held.append(_acquire(path, fcntl.LOCK_EX, folder, advice,
                                 lambda f, a: _busy(f, path, a)))
        mine = held[-1]
        left = mine.previous()
        if left is not None and echo is not None:
            echo(f"{folder}: taking over from {left.describe()}, which ended without finishing")
        mine.record(what)
        yield
    finally:
        for h in reversed(held):
            h.release()
