"""Timing helpers shared by the benchmarks: interleaved repeats and medians, isolated child
processes with their peak RSS, the machine description, and the table/section model that
``run_all`` prints and writes to ``docs/performance.md``.

Why child processes: peak RSS is a per-process high-water mark, so each measured job that reports
memory runs in a fresh interpreter (``python -m bench.common child MODULE:FUNC ARGS``). Its time is
taken inside the child around the call only, so interpreter start-up and imports count for nobody.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parent.parent
MIB = 1 << 20


# --- repeats ------------------------------------------------------------------------------------


def median(values) -> float:
    return float(statistics.median(values))


def timed(fn: Callable, *args, **kwargs) -> tuple[float, object]:
    start = time.perf_counter()
    value = fn(*args, **kwargs)
    return time.perf_counter() - start, value


def interleaved(variants: dict[str, Callable[[int], object]], repeats: int, *,
                budget_s: float | None = None, min_repeats: int = 3) -> dict[str, list]:
    """Run every variant once per repeat, rotating their order each repeat so that a slow phase of
    a noisy machine does not always hit the same variant. ``fn(repeat)`` returns a measurement
    (seconds, or anything the caller wants); returns ``{name: [measurement per repeat]}``.
    With ``budget_s``, repeats beyond ``min_repeats`` start only while the budget lasts."""
    names = list(variants)
    out: dict[str, list] = {n: [] for n in names}
    start = time.perf_counter()
    for r in range(repeats):
        if budget_s is not None and r >= min_repeats and time.perf_counter() - start > budget_s:
            break
        shift = r % len(names)
        for name in names[shift:] + names[:shift]:
            out[name].append(variants[name](r))
    return out


class one_thread:
    """``with one_thread():`` torch on one intra-op thread (as in a DataLoader worker). On a
    shared 2-core machine two OpenMP threads stall whenever another process takes a core;
    one thread per process makes interleaved comparisons far steadier."""

    def __enter__(self):
        import torch

        self.threads = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc):
        import torch

        torch.set_num_threads(self.threads)


# --- child processes and peak memory --------------------------------------------------------------


@dataclass
class ChildRun:
    seconds: float  # measured inside the child, around the call only
    peak_rss: int  # bytes: the largest per-process high-water mark (the child or any worker;
    # a worker's mark includes what it shares with its parent at fork)
    tree_peak_rss: int  # bytes: largest sampled sum of RSS over the child and its descendants
    value: object  # what the function returned (json)
    cpu_seconds: float = 0.0  # user + system CPU of the call, its threads and its worker processes

    @property
    def cores(self) -> float:
        """Average number of cores the call kept busy."""
        return self.cpu_seconds / self.seconds if self.seconds else 0.0


def _children_map() -> dict[int, list[int]]:
    children: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    return children


def _status_kb(field: str, pid: int | str = "self") -> int:
    """A ``kB`` field of /proc/PID/status (VmRSS, VmHWM); 0 if the process is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(f"{field}:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _rss(pid: int) -> int:
    return _status_kb("VmRSS", pid) * 1024


def tree_rss(pid: int) -> int:
    """Current RSS of ``pid`` plus all its descendants (from /proc; no psutil)."""
    children, total, todo = _children_map(), 0, [pid]
    while todo:
        p = todo.pop()
        total += _rss(p)
        todo += children.get(p, [])
    return total


def run_child(target: str, kwargs: dict, *, preload: tuple[str, ...] = (),
              timeout: float | None = None, sample_every: float = 0.05) -> ChildRun:
    """Run ``module:function(**kwargs)`` in a fresh interpreter and measure it. The modules in
    ``preload`` are imported before the clock starts (library import time is nobody's work).
    The child's output goes to a log that is shown if it fails."""
    with tempfile.TemporaryDirectory(prefix="mvitac-bench-") as tmp:
        result_path, log_path = Path(tmp) / "result.json", Path(tmp) / "log.txt"
        cmd = [sys.executable, "-m", "bench.common", "child", target, json.dumps(kwargs),
               str(result_path), ",".join(preload)]
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                                    env={**os.environ, "TQDM_DISABLE": "1"})
            peak, stop = [0], threading.Event()

            def sample() -> None:
                while not stop.is_set():
                    peak[0] = max(peak[0], tree_rss(proc.pid))
                    stop.wait(sample_every)

            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
            try:
                code = proc.wait(timeout=timeout)
            finally:
                stop.set()
                sampler.join()
                if proc.poll() is None:
                    proc.kill()
        if code != 0 or not result_path.exists():
            tail = log_path.read_text(errors="replace")[-3000:]
            raise RuntimeError(f"benchmark child {target} failed (exit {code}):\n{tail}")
        result = json.loads(result_path.read_text())
    return ChildRun(result["seconds"], max(result["maxrss_self"], result["maxrss_children"]),
                    peak[0], result["value"], result["cpu_seconds"])


def _child_main(target: str, kwargs_json: str, result_path: str, preload: str) -> None:
    for module in filter(None, preload.split(",")):
        importlib.import_module(module)
    module_name, func_name = target.split(":")
    func = getattr(importlib.import_module(module_name), func_name)
    kwargs = json.loads(kwargs_json)

    def cpu() -> float:
        usage = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        return sum(u.ru_utime + u.ru_stime for u in usage)

    cpu_start, start = cpu(), time.perf_counter()
    value = func(**kwargs)
    seconds, cpu_seconds = time.perf_counter() - start, cpu() - cpu_start
    # VmHWM, not RUSAGE_SELF: Linux carries the parent's RSS at fork into ru_maxrss across exec,
    # so a child started by a big parent would report the parent's size.
    self_kb = _status_kb("VmHWM")
    children_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    Path(result_path).write_text(json.dumps({
        "seconds": seconds, "maxrss_self": self_kb * 1024, "maxrss_children": children_kb * 1024,
        "cpu_seconds": cpu_seconds, "value": value}))


def _allocate(mib: int) -> int:
    """Touch ``mib`` MiB and return the count (checks the peak-memory measurement)."""
    if mib < 0:
        raise ValueError("mib must be positive")
    block = b"\x01" * (mib * MIB)  # written, so every page is resident
    return len(block) // MIB


# --- the machine ----------------------------------------------------------------------------------


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def memory_total() -> str:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return f"{int(line.split()[1]) / (1 << 20):.1f} GiB"
    except OSError:
        pass
    return "unknown"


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


# --- results ----------------------------------------------------------------------------------


@dataclass
class Target:
    """One target of issue 7, e.g. "conversion vs baseline ≥ 3×"."""

    name: str
    measured: float | None  # None: not measured (e.g. no GPU)
    goal: float | None  # None: reported, no goal set
    unit: str = "×"
    higher_is_better: bool = True

    @property
    def met(self) -> bool | None:
        if self.measured is None or self.goal is None:
            return None
        return self.measured >= self.goal if self.higher_is_better else self.measured <= self.goal

    def verdict(self) -> str:
        if self.goal is None:
            return "reported (no goal)"
        if self.met is None:
            return "not measured"
        if self.met:
            return "met"
        if self.higher_is_better:
            return f"MISSED by {100 * (1 - self.measured / self.goal):.0f} %"
        unit = "points" if self.unit == "%" else self.unit  # 18 % vs ≤ 15 %: 3 points over
        return f"MISSED by {fmt(self.measured - self.goal)} {unit}".rstrip()

    def row(self) -> list[str]:
        sign = "≥" if self.higher_is_better else "≤"
        measured = "—" if self.measured is None else f"{fmt(self.measured)} {self.unit}".strip()
        goal = "—" if self.goal is None else f"{sign} {fmt(self.goal)} {self.unit}".strip()
        return [self.name, measured, goal, self.verdict()]


@dataclass
class Section:
    """One benchmark's results: a table, its targets and what the reader must know."""

    key: str
    title: str
    setup: str  # sizes and what was compared, one paragraph
    headers: list[str]
    rows: list[list[str]]
    targets: list[Target] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0  # wall time of the whole benchmark


def fmt(x: float, digits: int = 3) -> str:
    """A number with about ``digits`` significant digits, no exponent for everyday sizes."""
    if x is None:
        return "—"
    if x == 0:
        return "0"
    magnitude = abs(x)
    if magnitude >= 10 ** digits:
        return f"{x:,.0f}"
    decimals = max(digits - 1 - int(f"{magnitude:e}".split("e")[1]), 0)
    return f"{x:,.{decimals}f}"


def table(headers: list[str], rows: list[list[str]]) -> str:
    """A markdown pipe table, padded so it also reads well on a terminal."""
    cells = [headers] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(cells[0]), rule] + [line(r) for r in cells[1:]])


def render_section(section: Section, level: str = "##") -> str:
    took = f" (This benchmark took {section.seconds:.0f} s.)" if section.seconds else ""
    parts = [f"{level} {section.title}", "", section.setup + took, "",
             table(section.headers, section.rows)]
    if section.targets:
        parts += ["", table(["target", "measured", "goal", "verdict"],
                            [t.row() for t in section.targets])]
    if section.notes:
        parts += [""] + [f"- {n}" for n in section.notes]
    return "\n".join(parts)


def print_section(section: Section) -> None:
    print(render_section(section), flush=True)
    print(flush=True)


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


def cached(name: str, make: Callable[[Path], None], scratch: Path) -> tuple[Path, bool]:
    """``(folder, reused)``: the cached folder ``name`` if complete, else ``make(folder)`` into a
    temporary folder renamed into place when done (in ``scratch`` when caching is off)."""
    import shutil

    root = cache_root() or Path(scratch) / "generated"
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


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "child":
        _child_main(*sys.argv[2:])
    else:
        sys.exit("usage: python -m bench.common child MODULE:FUNC KWARGS_JSON RESULT_PATH PRELOAD")
