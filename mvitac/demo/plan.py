"""What the demo will run, as jobs, and how long it should take: the planned work in CPU seconds
(pre-training steps, images through the encoders, classifiers) spread over the worker processes,
given the cores this process may use and the machine's load when it starts."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..converters.packing import usable_cores
from . import jobs

MVITAC40_SHARE = 9 / 13  # of the synthetic Calandra grasps: objects of the mvitac-40 split
SYNTH_S = {"tag_video": 0.30, "calandra_file": 0.25}  # per 90-frame video, per 40-grasp file
CONVERT_S, CHECK_S, REPORT_S = 6.0, 12.0, 3.0
JOB_OVERHEAD_S = 3.0  # a job's set-up: model building, checkpoint and plot writing


def tag_lines(size) -> tuple[int, int]:
    """(material list lines, rough list lines) of the synthetic TAG set (from its plan)."""
    from ..synthetic.tag_plan import plan_videos

    plans = plan_videos(size.tag_videos, size.tag_frames, seed=0)
    material = sum(len(seg.labelled_frames()) for p in plans for seg in p.segments)
    rough = sum(len(seg.labelled_frames()) for p in plans if p.rough_split
                for seg in p.segments)
    return material, rough


@dataclass
class Plan:
    out: Path
    size: object
    objectives: tuple[str, ...]
    pretrain_fn: Callable
    probe_fn: Callable
    workers: int
    cores: int
    load: float
    estimate_s: float = 0.0
    work: dict = field(default_factory=dict)  # CPU seconds per kind of work

    def _job(self, name: str, fn, args: tuple, cpu: float, after: str | None = None) -> jobs.Job:
        log = self.out / "logs" / (name.replace(" ", "_") + ".log")
        return jobs.Job(name, fn, args, cpu, after, log)

    def synth_jobs(self, make_tag, make_calandra) -> list[jobs.Job]:
        raw = self.out / "raw"
        return [self._job("synth tag", make_tag, (raw, self.size), 0),
                self._job("synth calandra", make_calandra, (raw, self.size), 0)]

    def convert_jobs(self, convert, made: dict) -> list[jobs.Job]:
        shards = self.out / "shards"
        return [self._job("convert tag", convert, ("tag", made["synth tag"], shards), 0),
                self._job("convert calandra", convert, ("calandra", made["synth calandra"], shards),
                          0)]

    def model_jobs(self) -> list[jobs.Job]:
        """Pre-training runs first (the longest), then the random-init probes; each pre-trained
        encoder pair's probes once its run is done."""
        out, size = self.out, self.size
        common = (str(out / "shards"), str(out / "probes"), str(out / "feature_cache"))
        pretrain, probes = [], []
        for seed in size.seeds:
            for objective in self.objectives:
                for dataset in ("tag", "calandra"):
                    name = f"pretrain {dataset} {objective} s{seed}"
                    pretrain.append(self._job(name, self.pretrain_fn,
                                              (str(out / "shards"), str(out / "runs"), dataset,
                                               objective, seed, size), self.work["pretrain"]))
                    probes.append(self._job(f"probe {dataset} {objective} s{seed}", self.probe_fn,
                                            (*common, dataset, objective, seed, size),
                                            self.work[f"probe {dataset}"], after=name))
        randoms = [self._job(f"probe {dataset} random s{seed}", self.probe_fn,
                             (*common, dataset, "random", seed, size), self.work[f"probe {dataset}"])
                   for seed in size.seeds for dataset in ("tag", "calandra")]
        return pretrain + randoms + probes

    def announce(self) -> str:
        size = self.size
        runs = len(size.seeds) * len(self.objectives) * 2
        encoders = runs + 2 * len(size.seeds)
        probes = len(size.protocols) * 2 * (3 + 1) * encoders // 2
        return (f"plan: {runs} pre-training runs of {size.train_steps} steps (batch "
                f"{size.batch_size}, {size.image_size} px; seeds {', '.join(map(str, size.seeds))}; "
                f"{', '.join(self.objectives)} on TAG and Calandra), {encoders} encoder pairs "
                f"probed ({probes} probes: {' and '.join(size.protocols)} protocols), "
                f"{sum(self.work.get(k, 0) for k in ('pretrain_total', 'probe_total')) / 60:.1f} "
                f"CPU-minutes of jobs on {self.workers} single-threaded worker processes "
                f"({self.cores} usable cores, {self.load:.1f} other runnable processes): estimated "
                f"{self.estimate_s / 60:.1f} min")


def plan_jobs(out: Path, size, objectives, pretrain_fn, probe_fn) -> Plan:
    cores = usable_cores()
    load = jobs.other_load(cores)
    plan = Plan(Path(out), size, tuple(objectives), pretrain_fn, probe_fn,
                workers=max(1, min(cores, 8)), cores=cores, load=load)
    material, rough = tag_lines(size)
    grasps = size.calandra_files * size.calandra_grasps * MVITAC40_SHARE
    step = jobs.step_cpu_s(size.batch_size, size.image_size)
    extract = jobs.EXTRACT_PER_IMAGE_S * (size.image_size / 32) ** 2
    classifiers = len(size.probe_seeds) * sum(jobs.PROBE_S[p] for p in size.protocols) * 2
    plan.work = {"pretrain": size.train_steps * step + JOB_OVERHEAD_S,
                 "probe tag": 2 * (material + rough) * extract + 3 * classifiers + JOB_OVERHEAD_S,
                 "probe calandra": 2 * grasps * extract + classifiers + JOB_OVERHEAD_S}
    runs = len(size.seeds) * len(objectives)
    plan.work["pretrain_total"] = 2 * runs * plan.work["pretrain"]
    plan.work["probe_total"] = ((runs + len(size.seeds))
                                * (plan.work["probe tag"] + plan.work["probe calandra"]))
    synth = max(size.tag_videos * SYNTH_S["tag_video"] * size.tag_frames / 90,
                size.calandra_files * SYNTH_S["calandra_file"] * size.calandra_grasps / 40)
    serial = synth + CONVERT_S + CHECK_S + REPORT_S
    plan.estimate_s = jobs.estimate_wall_s(serial, plan.work["pretrain_total"]
                                           + plan.work["probe_total"], plan.workers, cores, load)
    return plan
