"""The embedded default, end to end: synthetic raw Touch-and-Go and Calandra data → shards →
validation and leakage audit → MViTac pre-training with several seeds → linear probes (fair and
paper protocols) against random init with as many weight seeds → the paper's tables, each cell a
mean over seeds with its interval, each claim a paired comparison with its verdict.

``mvitac demo OUT`` (what ``make demo`` runs) or ``run_demo(OUT)`` from Python. Everything lands in
OUT: raw data, shards, runs, probe results, ``results.md``/``results.json``, ``audit.json``, loss
curves and contact sheets. ``DemoSize`` sets how much data and training; ``QUICK`` is the reduced
version the tests run. The heavy work runs as independent single-threaded jobs side by side
(``mvitac.demo.jobs``): the numbers do not depend on the machine's core count or load.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from ..errors import DemoError
from ..shards import schema
from ..shards.manifest import read_manifest
from ..shards.resolve import resolve_split
from . import jobs as demo_jobs
from .plan import Plan, plan_jobs


@dataclass(frozen=True)
class DemoSize:
    tag_videos: int = 36  # 108 touches: 28 in the material test list, 12 in the rough test list
    tag_frames: int = 90
    calandra_files: int = 18  # 720 grasps: 166 of the mvitac-40 test objects
    calandra_grasps: int = 40
    image_size: int = 32
    batch_size: int = 32
    train_steps: int = 150
    seeds: tuple[int, ...] = (0, 1, 2)  # MViTac pre-training seeds = random-init weight seeds
    probe_seeds: tuple[int, ...] = (0,)  # classifier seeds per probe
    protocols: tuple[str, ...] = ("fair", "paper")  # the fair probe judges; paper for fidelity


FULL = DemoSize()
QUICK = DemoSize(tag_videos=8, tag_frames=60, calandra_files=4, calandra_grasps=24, batch_size=16,
                 train_steps=20, seeds=(0, 1))

# (dataset, task, probe train split, probe test split): TAG material and hard/soft on the official
# material split, rough/smooth on the official rough split (as the paper), grasp on `during` only.
PROBES = [
    ("tag", "material", "official/material_train", "official/material_test"),
    ("tag", "hard_soft", "official/material_train", "official/material_test"),
    ("tag", "rough_smooth", "official/rough_train", "official/rough_test"),
    ("calandra", "grasp", "mvitac-40/train_during", "mvitac-40/test_during"),
]
# Pre-training sees the training side only (no labels): TAG's material train split, and every
# phase of Calandra's training objects.
PRETRAIN = {"tag": ["official/material_train"],
            "calandra": [f"mvitac-40/train_{phase}" for phase in schema.CALANDRA_PHASES]}
MODALITIES = ("tactile", "tactile+vision")
ABLATION_OBJECTIVES = ("inter", "intra")  # inter-modal only (SSVTP-style), intra-modal only
NOTES = [
    "Grasp, tactile+vision: the synthetic Kinect frame of the 'during' phase carries no "
    "information on the outcome (docs/synthetic-calandra.md), so tactile+vision is not expected "
    "to beat tactile on grasp: 512 uninformative dimensions can only cost the probe accuracy.",
    "TAG: the camera's colours are drawn per touch, independently of the material "
    "(docs/synthetic-tag.md): vision and touch share structure (layout, profile, grain), "
    "never colour, so tactile+vision rows do not measure a colour shortcut.",
]


@contextlib.contextmanager
def _stage(title: str):
    """Print a stage's title, then (when it succeeds) the seconds it took."""
    print(f"\n== {title}", flush=True)
    start = time.monotonic()
    yield
    print(f"   ({time.monotonic() - start:.1f} s)", flush=True)


def split_urls(shards: Path, dataset: str, spec: str) -> list[str]:
    """Shard paths of ``split_set/split`` in a converted dataset, from its manifest."""
    split_set, split = spec.split("/")
    dataset_dir = schema.dataset_dir(shards, dataset)
    return resolve_split(dataset_dir, split_set, split).urls


def make_tag(raw: Path, size: DemoSize) -> tuple[Path, Path]:
    from ..synthetic.tag import generate_tag

    return generate_tag(raw / "tag", videos=size.tag_videos, frames=size.tag_frames, seed=0)


def make_calandra(raw: Path, size: DemoSize) -> Path:
    from ..synthetic.calandra import generate_calandra

    generate_calandra(raw / "calandra", files=size.calandra_files,
                      grasps_per_file=size.calandra_grasps, seed=0)
    return raw / "calandra"


def convert_dataset(dataset: str, source, shards: Path) -> None:
    """One conversion with the default options, as ``mvitac-convert tag`` / ``calandra``."""
    from ..converters.calandra.convert import convert_calandra
    from ..converters.options import ConvertOptions
    from ..converters.reporter import Reporter
    from ..converters.tag.convert import convert_tag

    reporter = Reporter(echo=print)
    if dataset == "tag":
        convert_tag(source[0], shards, source[1], opts=ConvertOptions(), reporter=reporter)
    else:
        convert_calandra(source, shards, split="mvitac-40", phases=schema.CALANDRA_PHASES,
                         opts=ConvertOptions(), reporter=reporter)


def check(shards: Path, out: Path) -> None:
    from ..shards.contact_sheet import contact_sheet
    from ..shards.summary import format_summary
    from ..shards.validate import validate_dataset

    for dataset in ("tag", "calandra"):
        dataset_dir = schema.dataset_dir(shards, dataset)
        problems = validate_dataset(dataset_dir, progress=False)
        if problems:
            raise DemoError(f"{dataset_dir} failed validation: {problems[0]} "
                            f"(+{len(problems) - 1} more)")
        manifest = read_manifest(dataset_dir)
        print(f"{dataset}: valid")
        print(format_summary(dataset_dir, manifest))
        split_set, split = PROBES[0][2].split("/") if dataset == "tag" else PROBES[3][2].split("/")
        sheet = contact_sheet(dataset_dir, manifest, split_set, split, 12,
                              out / f"contact_sheet_{dataset}.png")
        print(f"contact sheet: {sheet}")


def audit(shards: Path, tag_splits: Path, out: Path) -> dict:
    """The leakage audit of both datasets and of the TAG split files alone → audit.json."""
    from ..audit import audit_paths, format_audit

    found = audit_paths([shards, tag_splits])
    (out / "audit.json").write_text(json.dumps(found, indent=2) + "\n")
    print(format_audit(found))
    return found


def pretrain_one(shards: str, runs: str, dataset: str, objective: str, seed: int,
                 size: DemoSize) -> dict:
    """One pre-training run from random init (a job: runs in a worker process)."""
    from ..train import DataConfig, ModelConfig, ObjectiveConfig, RunConfig, TrainConfig, train

    urls = [u for spec in PRETRAIN[dataset] for u in split_urls(Path(shards), dataset, spec)]
    config = TrainConfig(
        data=DataConfig(shards=urls, image_size=size.image_size, batch_size=size.batch_size,
                        shuffle_buffer=500, workers=0),
        model=ModelConfig(init="random"),
        objective=ObjectiveConfig(objective=objective),
        run=RunConfig(out=str(Path(runs) / f"{dataset}_{objective}_s{seed}"),
                      steps=size.train_steps, checkpoint_every=size.train_steps, log_every=10,
                      seed=seed, progress=False),
    )
    result = train(config)
    return {"encoders": str(result.encoders), "steps": result.steps,
            "final_loss": result.final_loss, "loss_curve": str(result.loss_curve)}


def probe_encoder(shards: str, probes: str, cache: str, dataset: str, slug: str, seed: int,
                  size: DemoSize, pretrained: dict | None = None) -> list[dict]:
    """Every task × modality × protocol of one encoder pair (a job): ``pretrained`` is the
    pre-training job's result; without it, randomly initialised encoders of weight seed ``seed``."""
    from ..probe import ProbeConfig, probe

    spec = pretrained["encoders"] if pretrained else "random"
    done = []
    for _, task, train_spec, test_spec in (p for p in PROBES if p[0] == dataset):
        for modality in MODALITIES:
            for protocol in size.protocols:
                name = f"{task}-{modality.replace('+', '_')}-{slug}-s{seed}-{protocol}"
                config = ProbeConfig(
                    encoders=spec, train=split_urls(Path(shards), dataset, train_spec),
                    test=split_urls(Path(shards), dataset, test_spec), task=task,
                    modality=modality, out=str(Path(probes) / name), protocol=protocol,
                    seeds=list(size.probe_seeds), encoder_seed=seed,
                    image_size=None if pretrained else size.image_size, cache_dir=cache,
                    workers=0, progress=False)
                result = probe(config)
                done.append({"path": str(Path(probes) / name), "task": task, "modality": modality,
                             "protocol": protocol, "accuracy": result["accuracy"]["mean"],
                             "constant": result["constant_classifier_seeds"]})
    return done


MARKER = ".mvitac-demo"


def _fresh_folder(out: Path) -> None:
    """Empty ``out`` for a new run, but only if it is missing, empty or an earlier demo's output:
    never delete a folder the demo did not make."""
    if out.exists() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise DemoError(f"{out} exists and is not a demo output folder; choose "
                            "another OUT or remove it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by mvitac demo; the next demo run may delete this folder\n")


def _report_job(job, result, wall: float, cpu: float) -> None:
    if isinstance(result, dict) and "final_loss" in result:
        detail = f"{result['steps']} steps, final loss {result['final_loss']:.3f}"
    elif isinstance(result, list):
        fair = [r for r in result if r["protocol"] == result[0]["protocol"]
                and r["modality"] == "tactile"]
        detail = ", ".join(f"{r['task']} {100 * r['accuracy']:.1f} %" for r in fair)
        detail = f"{result[0]['protocol']} probe, tactile: {detail}"
    else:
        detail = "done"
    print(f"   {job.name}: {detail} ({wall:.0f} s, {cpu:.0f} CPU-s)", flush=True)


def run_demo(out: Path, size: DemoSize = FULL, ablation: bool = False) -> dict:
    """Run every stage into ``out``; returns the merged tables (as ``mvitac report`` writes them,
    plus the demo's ``demo`` record: size, audit, timing). ``ablation`` adds the inter-modal-only
    (SSVTP-style) and intra-modal-only objectives, pre-trained with the same seeds and budget."""
    out = Path(out)
    begin = time.monotonic()
    _fresh_folder(out)
    objectives = ("mvitac",) + (ABLATION_OBJECTIVES if ablation else ())
    plan = plan_jobs(out, size, objectives, pretrain_one, probe_encoder)
    print(plan.announce(), flush=True)
    demo_jobs.single_thread()
    with demo_jobs.Pool(plan.workers) as pool:
        with _stage("1/6 synthetic raw data (Touch-and-Go videos, Calandra HDF5)"):
            made = pool.run(plan.synth_jobs(make_tag, make_calandra), _report_job)
        with _stage("2/6 convert to shards (mvitac-convert tag / calandra)"):
            pool.run(plan.convert_jobs(convert_dataset, made), _report_job)
        with _stage("3/6 validate, inspect and audit the splits for leakage"):
            check(out / "shards", out)
            found = audit(out / "shards", made["synth tag"][1], out)
        with _stage(f"4+5/6 pre-train {', '.join(objectives)} (seeds "
                    f"{', '.join(map(str, size.seeds))}; {size.train_steps} steps, "
                    f"{size.image_size} px) and probe every encoder pair, fair and paper "
                    f"protocols, against random init (weight seeds {', '.join(map(str, size.seeds))})"):
            done = pool.run(plan.model_jobs(), _report_job)
            cpu = pool.cpu
    with _stage("6/6 tables: cells over seeds, paired claims"):
        tables = _tables(out, done, plan, found, size, begin, cpu)
    print("\n" + (out / "results.md").read_text())
    print(f"demo finished in {time.monotonic() - begin:.0f} s (estimated "
          f"{plan.estimate_s:.0f} s); everything is in {out}")
    return tables


def _tables(out: Path, done: dict, plan: Plan, found: dict, size: DemoSize, begin: float,
            cpu: float) -> dict:
    from ..report.tables import build_tables, write_tables

    for name, result in done.items():
        if isinstance(result, dict) and "loss_curve" in result and name.endswith(" s0"):
            dataset, objective = name.split()[1:3]
            suffix = "" if objective == "mvitac" else f"_{objective}"
            shutil.copy(result["loss_curve"], out / f"loss_curve_{dataset}{suffix}.png")
    runs = [r["path"] for result in done.values() if isinstance(result, list) for r in result]
    tables = build_tables(runs)
    tables["demo"] = {"size": asdict(size), "notes": NOTES, "audit": "audit.json",
                      "workers": plan.workers, "estimated_s": plan.estimate_s,
                      "wall_s": time.monotonic() - begin, "job_cpu_s": cpu,
                      "leakage": _leakage_summary(found)}
    tables = json.loads(json.dumps(tables))  # as results.json holds it (lists, not tuples)
    write_tables(tables, out)
    with (out / "results.md").open("a") as md:
        md.write("\nNotes on the synthetic data:\n\n" + "".join(f"- {n}\n" for n in NOTES))
    return tables


def _leakage_summary(found: dict) -> list[dict]:
    """One line per audited pair: shared groups and near-duplicates (the rest is in audit.json)."""
    rows = []
    for data in found["datasets"]:
        for name, info in data["split_sets"].items():
            rows += [{"dataset": data["dataset"], "split_set": name, "test": p["test"],
                      "shared_groups": p["shared_group_count"], "test_groups": p["test_groups"],
                      "near_duplicate_fraction": p["near_duplicate_fraction"]}
                     for p in info["pairs"]]
    return rows
