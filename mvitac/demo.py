"""The embedded default, end to end: synthetic raw Touch-and-Go and Calandra data → shards →
validation → MViTac pre-training → linear probes against random init → the paper's tables.

``mvitac demo OUT`` (what ``make demo`` runs) or ``run_demo(OUT)`` from Python. Everything lands in
OUT: raw data, shards, runs, probe results, ``results.md``/``results.json``, loss curves and contact
sheets. ``DemoSize`` sets how much data and training; ``quick`` is the reduced version the tests run.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import DemoError
from .shards import schema
from .shards.manifest import read_manifest
from .shards.resolve import resolve_split


@dataclass(frozen=True)
class DemoSize:
    tag_videos: int = 12
    tag_frames: int = 150
    calandra_files: int = 6
    calandra_grasps: int = 40
    image_size: int = 64
    batch_size: int = 32
    train_steps: int = 150
    probe_epochs: int = 60


FULL = DemoSize()
QUICK = DemoSize(tag_videos=8, tag_frames=90, calandra_files=4, calandra_grasps=24, batch_size=16,
                 train_steps=40, probe_epochs=40)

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


def _stage(title: str) -> float:
    print(f"\n== {title}", flush=True)
    return time.monotonic()


def _done(start: float) -> None:
    print(f"   ({time.monotonic() - start:.1f} s)", flush=True)


def split_urls(shards: Path, dataset: str, spec: str) -> list[str]:
    """Shard paths of ``split_set/split`` in a converted dataset, from its manifest."""
    split_set, split = spec.split("/")
    return resolve_split(schema.dataset_dir(shards, dataset), split_set, split).urls


def make_raw(raw: Path, size: DemoSize) -> tuple[Path, Path, Path]:
    from .synthetic.calandra import generate_calandra
    from .synthetic.tag import generate_tag

    tag_root, tag_splits = generate_tag(raw / "tag", videos=size.tag_videos,
                                        frames=size.tag_frames, seed=0)
    calandra_dir = raw / "calandra"
    generate_calandra(calandra_dir, files=size.calandra_files,
                      grasps_per_file=size.calandra_grasps, seed=0)
    return tag_root, tag_splits, calandra_dir


def convert(tag_root: Path, tag_splits: Path, calandra_dir: Path, shards: Path) -> None:
    """Both conversions with the default options, as ``mvitac-convert tag`` / ``calandra``."""
    from .converters.calandra.convert import convert_calandra
    from .converters.options import ConvertOptions
    from .converters.reporter import Reporter
    from .converters.tag.convert import convert_tag
    from .shards.schema import CALANDRA_PHASES

    reporter = Reporter.console()
    convert_tag(tag_root, shards, tag_splits, opts=ConvertOptions(), reporter=reporter)
    convert_calandra(calandra_dir, shards, split="mvitac-40", phases=CALANDRA_PHASES,
                     opts=ConvertOptions(), reporter=reporter)


def check(shards: Path, out: Path) -> None:
    from .shards.contact_sheet import contact_sheet
    from .shards.summary import format_summary
    from .shards.validate import validate_dataset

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


def pretrain(shards: Path, runs: Path, size: DemoSize,
             objectives: tuple[str, ...] = ("mvitac",)) -> dict[tuple[str, str], Path]:
    """Encoders per (dataset, objective), each from random init with the same seed and budget."""
    from .train import DataConfig, ModelConfig, ObjectiveConfig, RunConfig, TrainConfig, train

    encoders = {}
    for objective in objectives:
        for dataset, specs in PRETRAIN.items():
            urls = [u for spec in specs for u in split_urls(shards, dataset, spec)]
            config = TrainConfig(
                data=DataConfig(shards=urls, image_size=size.image_size,
                                batch_size=size.batch_size, shuffle_buffer=500, workers=1),
                model=ModelConfig(init="random"),
                objective=ObjectiveConfig(objective=objective),
                run=RunConfig(out=str(runs / f"{dataset}_{objective}"), steps=size.train_steps,
                              checkpoint_every=size.train_steps, log_every=10, seed=0),
            )
            result = train(config)
            print(f"{dataset} ({objective}): {result.steps} steps, final loss "
                       f"{result.final_loss:.3f}, encoders {result.encoders}")
            encoders[(dataset, objective)] = result.encoders
    return encoders


def probe_all(shards: Path, encoders: dict[tuple[str, str], Path], probes: Path, size: DemoSize,
              cache: Path) -> list[Path]:
    """Every task × modality for each pre-trained encoder pair and for random init; the row
    names come from the encoders (their objective), as ``mvitac-probe`` derives them."""
    from .probe import ProbeConfig, probe

    results = []
    for dataset, task, train_spec, test_spec in PROBES:
        specs = [(objective, str(path)) for (d, objective), path in encoders.items()
                 if d == dataset] + [("random", "random")]
        for modality in MODALITIES:
            for slug, spec in specs:
                name = f"{task}-{modality.replace('+', '_')}-{slug}"
                config = ProbeConfig(
                    encoders=spec, train=split_urls(shards, dataset, train_spec),
                    test=split_urls(shards, dataset, test_spec), task=task, modality=modality,
                    out=str(probes / name), epochs=size.probe_epochs,
                    image_size=None if slug != "random" else size.image_size,
                    cache_dir=str(cache), workers=1, progress=False)
                result = probe(config)
                acc = result["accuracy"]["mean"]
                print(f"  {task:<13} {modality:<15} {result['method']:<31} top-1 "
                           f"{100 * acc:5.1f} %  (chance {100 * result['chance']['rate']:.1f} %)")
                results.append(probes / name)
    return results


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


def run_demo(out: Path, size: DemoSize = FULL, ablation: bool = False) -> dict:
    """Run every stage into ``out``; returns the merged tables (as ``mvitac report`` writes them).
    ``ablation`` adds the inter-modal-only (SSVTP-style) and intra-modal-only objectives."""
    from .report.tables import build_tables, write_tables

    out = Path(out)
    begin = time.monotonic()
    _fresh_folder(out)
    t = _stage("1/5 synthetic raw data (Touch-and-Go videos, Calandra HDF5)")
    tag_root, tag_splits, calandra_dir = make_raw(out / "raw", size)
    _done(t)
    t = _stage("2/5 convert to shards (mvitac-convert tag / calandra)")
    convert(tag_root, tag_splits, calandra_dir, out / "shards")
    _done(t)
    t = _stage("3/5 validate and inspect")
    check(out / "shards", out)
    _done(t)
    objectives = ("mvitac",) + (ABLATION_OBJECTIVES if ablation else ())
    t = _stage(f"4/5 pre-train {', '.join(objectives)} ({size.train_steps} steps per dataset, "
               f"{size.image_size} px, random init)")
    encoders = pretrain(out / "shards", out / "runs", size, objectives)
    for dataset, objective in encoders:
        suffix = "" if objective == "mvitac" else f"_{objective}"
        shutil.copy(out / "runs" / f"{dataset}_{objective}" / "loss_curve.png",
                    out / f"loss_curve_{dataset}{suffix}.png")
    _done(t)
    t = _stage("5/5 linear probes: pre-trained vs random init, tactile and tactile+vision")
    runs = probe_all(out / "shards", encoders, out / "probes", size, out / "feature_cache")
    tables = build_tables(runs)
    write_tables(tables, out)
    _done(t)
    print("\n" + (out / "results.md").read_text())
    print(f"demo finished in {time.monotonic() - begin:.0f} s; everything is in {out}")
    return tables
