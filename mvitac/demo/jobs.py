"""The demo's heavy work as independent jobs (one pre-training run; every probe of one encoder
pair), run side by side in worker processes of one intra-op thread each.

Thread use is fixed, not tuned to the machine: every job runs with one torch/OpenMP/OpenCV thread,
so its floating-point reductions, and therefore its numbers, are the same whatever the machine
and however many jobs run beside it (a thread count changes reduction order). Parallelism comes
from running as many jobs at once as the process may use cores (``os.sched_getaffinity``);
single-threaded jobs never spin against each other the way OpenMP threads do on a busy machine.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def single_thread() -> None:
    """One thread for torch, OpenMP and OpenCV in this process (a worker's initialiser)."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    import cv2
    import torch

    torch.set_num_threads(1)
    cv2.setNumThreads(1)


def _procs_running() -> int | None:
    """Runnable tasks on the machine now, this one included (Linux /proc/stat), else None."""
    try:
        with open("/proc/stat") as stat:
            return next((int(line.split()[1]) for line in stat if line.startswith("procs_running ")),
                        None)
    except (OSError, ValueError):
        return None


def other_load(cores: int, samples: int = 10, interval_s: float = 0.05) -> float:
    """Runnable processes besides this one: the mean of the kernel's runnable count over half a
    second, less this process. Not the 1-minute load average, which lags: just after `make demo`
    installed mvitac it still counts pip. Where the count is unknown, the load average."""
    counts = []
    for i in range(samples):
        count = _procs_running()
        if count is None:
            break
        counts.append(count - 1)
        if i + 1 < samples:
            time.sleep(interval_s)
    if counts:
        load = sum(counts) / len(counts)
    else:
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):
            load = 0.0
    return min(max(load, 0.0), 4.0 * cores)


@dataclass
class Job:
    name: str
    fn: Callable
    args: tuple
    cpu_s: float  # planned CPU seconds (for the estimate)
    after: str | None = None  # a job whose result this one's args need (appended to args)
    log: Path | None = None


def _run_logged(fn, args, log: str | None):
    """A job in a worker: its prints go to its log file; returns (result, wall seconds, CPU
    seconds) of the job itself (not its wait in the queue)."""
    start, cpu = time.monotonic(), time.process_time()
    if log is None:
        result = fn(*args)
    else:
        Path(log).parent.mkdir(parents=True, exist_ok=True)
        with open(log, "w") as stream, contextlib.redirect_stdout(stream), \
                contextlib.redirect_stderr(stream):
            result = fn(*args)
    return result, time.monotonic() - start, time.process_time() - cpu


class Pool:
    """Runs ``Job``s in ``workers`` single-threaded worker processes (started once, kept for every
    stage), honouring ``after``; a context manager."""

    def __init__(self, workers: int):
        self.workers = workers
        self.cpu = 0.0  # CPU seconds the jobs used
        self._executor = None

    def __enter__(self) -> "Pool":
        context = multiprocessing.get_context("spawn")
        self._executor = ProcessPoolExecutor(self.workers, mp_context=context,
                                             initializer=single_thread)
        return self

    def __exit__(self, *exc) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)

    def run(self, jobs: list[Job], report: Callable[[Job, object, float, float], None]) -> dict:
        """Every job's result by name; a job's error stops the run and is raised here."""
        pending, done, running = {j.name: j for j in jobs}, {}, {}

        def submit_ready():
            for name, job in list(pending.items()):
                if job.after is None or job.after in done:
                    args = job.args + ((done[job.after],) if job.after else ())
                    future = self._executor.submit(_run_logged, job.fn, args,
                                                   str(job.log) if job.log else None)
                    running[future] = job
                    del pending[name]

        submit_ready()
        while running:
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for future in finished:
                job = running.pop(future)
                result, wall, cpu = future.result()
                done[job.name] = result
                self.cpu += cpu
                report(job, result, wall, cpu)
            submit_ready()
        return done


# CPU seconds on one core, measured on the demo's 2-core machine (x86-64, torch 2.x, one thread).
STEP_BASE_S, STEP_PER_SAMPLE_S = 0.15, 0.011  # a pre-training step at 32 px: base + per sample
EXTRACT_PER_IMAGE_S = 0.0016  # one image through a ResNet-18 at 32 px, decoded and transformed
PROBE_S = {"fair": 1.5, "paper": 0.4}  # one classifier (grid + refit, or 60 epochs)


def step_cpu_s(batch_size: int, image_size: int) -> float:
    return STEP_BASE_S + STEP_PER_SAMPLE_S * batch_size * (image_size / 32) ** 2


def share(processes: int, cores: int, load: float) -> float:
    """Cores that ``processes`` single-threaded processes get among ``load`` other runnable
    ones (the kernel shares the cores out evenly)."""
    return max(min(processes, cores * processes / (processes + load)), 0.1)


def estimate_wall_s(serial_cpu: float, parallel_cpu: float, workers: int, cores: int,
                    load: float) -> float:
    """Wall time: the serial stages on one process's share, the jobs on the workers' share."""
    return serial_cpu / share(1, cores, load) + parallel_cpu / share(workers, cores, load)
