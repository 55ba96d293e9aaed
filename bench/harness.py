"""What every benchmark script shares: its command line, its scratch folder and the cache of
synthetic raw data kept between runs."""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from . import REPO
from .report import print_section

# the code that writes the cached raw data: when it changes, the cache is written anew
GENERATORS = ("mvitac/synthetic/*.py", "bench/data.py", "bench/tag_data.py", "bench/convert_tag.py",
              "bench/convert_calandra.py")


def bench_argv(description: str):
    """The ``--smoke`` / ``--repeats`` command line every benchmark script shares."""
    import argparse

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--smoke", action="store_true", help="tiny sizes (seconds), for tests")
    parser.add_argument("--repeats", type=int, default=None, help="repeats per variant")
    parser.add_argument("--workdir", default=None, help="scratch folder [default: a temp dir]")
    return parser


def bench_main(run, doc: str) -> None:
    """The command line every single benchmark module shares: parse, run, print its section."""
    args = bench_argv(doc.splitlines()[0]).parse_args()
    print_section(run(args.smoke, args.repeats, args.workdir))


def cache_root() -> Path | None:
    """Where synthetic raw data is kept between runs (generation is not what is measured and
    takes minutes): ``$MVITAC_BENCH_CACHE``, default ``~/.cache/mvitac/bench``; "off" = never."""
    value = os.environ.get("MVITAC_BENCH_CACHE", "")
    if value.lower() == "off":
        return None
    return Path(value) if value else Path.home() / ".cache" / "mvitac" / "bench"


def generator_digest() -> str:
    """A digest of the generators' source, part of every cache name: data written by another
    version of them (e.g. earlier synthetic textures) is never reused."""
    digest = hashlib.sha256()
    for path in sorted(p for pattern in GENERATORS for p in REPO.glob(pattern)):
        digest.update(path.relative_to(REPO).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:12]


def cached(name: str, make: Callable[[Path], None], scratch: Path) -> tuple[Path, bool]:
    """``(folder, reused)``: the cached folder ``name`` (of these generators) if complete, else
    ``make(folder)`` into a temporary folder renamed into place when done (in ``scratch`` when
    caching is off)."""
    import shutil

    root = cache_root() or Path(scratch) / "generated"
    name = f"{name}-{generator_digest()}"
    final, done = root / name, root / name / ".complete"
    if done.exists():
        return final, True
    shutil.rmtree(final, ignore_errors=True)
    tmp = root / f".tmp-{name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        make(tmp)
        (tmp / ".complete").write_text("")
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final, False


@dataclass
class Scratch:
    """A scratch folder: the given one, or a temporary one removed at the end."""

    path: str | None = None

    def __enter__(self) -> Path:
        if self.path:
            Path(self.path).mkdir(parents=True, exist_ok=True)
            return Path(self.path)
        self._tmp = tempfile.TemporaryDirectory(prefix="mvitac-bench-")
        return Path(self._tmp.name)

    def __exit__(self, *exc) -> None:
        if not self.path:
            self._tmp.cleanup()
