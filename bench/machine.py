"""What the figures came from: CPU, cores, memory, library versions and the git revision."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

from . import REPO


def _proc_value(path: str, key: str) -> str | None:
    """The value of the first ``key: value`` line of a /proc file; None without /proc (not
    Linux) or without that line."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        return None
    return next((line.split(":", 1)[1].strip() for line in lines if line.startswith(key)), None)


def cpu_model() -> str:
    return _proc_value("/proc/cpuinfo", "model name") or platform.processor() or "unknown CPU"


def memory_total() -> str:
    kib = _proc_value("/proc/meminfo", "MemTotal:")  # "24576000 kB"
    return f"{int(kib.split()[0]) / (1 << 20):.1f} GiB" if kib else "unknown"


def git_revision() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                             capture_output=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev


def machine() -> dict[str, str]:
    """What the figures came from (CPU model, cores, memory, library versions)."""
    import cv2
    import h5py
    import numpy
    import torch
    import torchvision
    import webdataset

    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": cpu_model(), "cores": f"{usable} usable of {os.cpu_count()}",
        "memory": memory_total(), "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(), "torch": torch.__version__,
        "torch threads": str(torch.get_num_threads()), "torchvision": torchvision.__version__,
        "opencv": cv2.__version__, "webdataset": getattr(webdataset, "__version__", "?"),
        "h5py": h5py.__version__, "numpy": numpy.__version__,
        "gpu": (torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"),
        "git": git_revision(),
    }
