"""One measured call in a fresh interpreter: its time, CPU and peak RSS.

Why child processes: peak RSS is a per-process high-water mark, so each measured job that reports
memory runs in a fresh interpreter (``python -m bench.child MODULE:FUNC ARGS``). Its time is
taken inside the child around the call only, so interpreter start-up and imports count for nobody.
"""

from __future__ import annotations

import importlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from . import REPO

MIB = 1 << 20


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
    except OSError:  # the process is gone (or no /proc): nothing to report
        return 0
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


CORES_ENV = "MVITAC_BENCH_CORES"


def run_child(target: str, kwargs: dict, *, preload: tuple[str, ...] = (),
              timeout: float | None = None, sample_every: float = 0.05,
              cores: int | None = None) -> ChildRun:
    """Run ``module:function(**kwargs)`` in a fresh interpreter and measure it. The modules in
    ``preload`` are imported before the clock starts (library import time is nobody's work).
    With ``cores`` the child (and every process it starts) may run on that many of the usable
    CPUs only, as on a smaller machine. The child's output goes to a log that is shown if it
    fails."""
    with tempfile.TemporaryDirectory(prefix="mvitac-bench-") as tmp:
        result_path, log_path = Path(tmp) / "result.json", Path(tmp) / "log.txt"
        cmd = [sys.executable, "-m", "bench.child", target, json.dumps(kwargs),
               str(result_path), ",".join(preload)]
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                                    env={**os.environ, "TQDM_DISABLE": "1",
                                         CORES_ENV: str(cores or "")})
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
    if os.environ.get(CORES_ENV):  # before any import starts a thread pool sized to the CPUs
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:int(os.environ[CORES_ENV])])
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


if __name__ == "__main__":
    if len(sys.argv) == 5:
        _child_main(*sys.argv[1:])
    else:
        sys.exit("usage: python -m bench.child MODULE:FUNC KWARGS_JSON RESULT_PATH PRELOAD")
