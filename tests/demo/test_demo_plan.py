"""The demo's plan and its job pool: which jobs, in which order, with which thread settings, and
the time estimate's arithmetic."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from mvitac.demo import FULL, QUICK, pretrain_one, probe_encoder
from mvitac.demo import jobs as demo_jobs
from mvitac.demo.plan import plan_jobs, tag_lines


def thread_settings(tag):
    import torch

    return tag, torch.get_num_threads(), os.environ.get("OMP_NUM_THREADS")


def joined(first, second):
    return (first, *second)


def test_the_default_demo_has_the_issues_test_units():
    """36 videos x 3 touches, a quarter per class in the material test list; every other video in
    the rough lists: the test units the science issue asks for (checked on the plan itself)."""
    from mvitac.synthetic.tag_plan import plan_videos

    plans = plan_videos(FULL.tag_videos, FULL.tag_frames, seed=0)
    material_test = sum(s.material_split == "test" for p in plans for s in p.segments)
    rough_test = sum(len(p.segments) for p in plans if p.rough_split == "test")
    assert material_test >= 28 and rough_test >= 12 and len(FULL.seeds) >= 3
    material, rough = tag_lines(FULL)
    assert material > rough > 0


def test_jobs_per_seed_and_objective_and_dependencies():
    plan = plan_jobs("/tmp/unused", QUICK, ("mvitac", "inter", "intra"), pretrain_one,
                     probe_encoder)
    jobs = plan.model_jobs()
    pretrain = [j for j in jobs if j.name.startswith("pretrain")]
    assert len(pretrain) == len(QUICK.seeds) * 3 * 2
    probes = [j for j in jobs if j.name.startswith("probe")]
    assert len(probes) == len(QUICK.seeds) * 4 * 2  # three objectives and random init
    for job in probes:
        if " random " in job.name:
            assert job.after is None
        else:
            assert job.after == job.name.replace("probe", "pretrain")
    assert jobs.index(pretrain[-1]) < min(jobs.index(p) for p in probes)  # longest first


def test_estimate_arithmetic():
    assert demo_jobs.share(2, 2, 0.0) == 2 and demo_jobs.share(2, 2, 1.0) == pytest.approx(4 / 3)
    assert demo_jobs.share(1, 2, 1.0) == 1
    assert demo_jobs.estimate_wall_s(10, 100, 2, 2, 0.0) == pytest.approx(60)
    idle = plan_jobs("/tmp/unused", FULL, ("mvitac",), pretrain_one, probe_encoder)
    assert idle.work["pretrain_total"] == pytest.approx(6 * idle.work["pretrain"])
    assert "estimated" in idle.announce()


@pytest.mark.slow  # two spawned processes importing torch: seconds idle, a minute on a busy machine
def test_pool_runs_jobs_single_threaded_in_dependency_order():
    jobs = [demo_jobs.Job("b", joined, ("x",), 1.0, after="a"),
            demo_jobs.Job("a", thread_settings, ("t",), 1.0)]
    with demo_jobs.Pool(2) as pool:
        done = pool.run(jobs, lambda *args: None)
    assert done["a"] == ("t", 1, "1")
    assert done["b"] == ("x", "t", 1, "1")  # "a"'s result appended to "b"'s arguments


def test_other_load_is_the_runnable_count_less_this_process(monkeypatch):
    counts = iter([3, 1, 2, 2])
    monkeypatch.setattr(demo_jobs, "_procs_running", lambda: next(counts))
    assert demo_jobs.other_load(2, samples=4, interval_s=0) == pytest.approx((2 + 0 + 1 + 1) / 4)
    monkeypatch.setattr(demo_jobs, "_procs_running", lambda: None)  # no /proc: the load average
    monkeypatch.setattr(demo_jobs.os, "getloadavg", lambda: (1.5, 0.0, 0.0))
    assert demo_jobs.other_load(2, samples=4, interval_s=0) == 1.5


@pytest.mark.skipif(demo_jobs._procs_running() is None, reason="needs Linux /proc/stat")
def test_other_load_counts_two_busy_processes():
    """Two spinning processes are runnable at every sample, whatever else the machine runs."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        time.sleep(0.3)
        assert demo_jobs.other_load(2) >= 1.9
    finally:
        for spinner in spinners:
            spinner.kill()
            spinner.wait()
