"""Torch files that survive a crash: written aside, fsynced, renamed, the folder fsynced; a save
that fails (disk full, I/O error) is one line naming the file, and the previous file is intact."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import torch

from ..errors import SaveError
from ..shards.tario import fsync_dir, temporary_path


def save_torch(payload, path: Path, what: str) -> Path:
    """``torch.save(payload)`` to ``path`` atomically and durably. ``what`` names the file in
    the error (``"checkpoint"``); raises ``SaveError`` with the previous file untouched."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:  # a file object: torch passes its OSError on as it is
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except (OSError, RuntimeError) as exc:
        cause = getattr(exc, "strerror", None) or str(exc).splitlines()[0]
        kept = (f"the previous {path.name} is intact" if path.exists()
                else f"no {path.name} was written")
        raise SaveError(f"{path}: {cause} while saving the {what}; {kept}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path
