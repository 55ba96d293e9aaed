"""``probe(config) -> results``: one task, one modality, one encoder pair, several seeds.

Order of work: resolve and freeze the encoders → features of train and test (cached) → labels
(null labels excluded and counted) → validation split by episode (the fair protocol's default) →
one linear classifier per seed under the protocol (``classify``) → test accuracy, evaluated once
→ check that the encoders did not change → results.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..config_fields import check_fields
from ..errors import ProbeError
from ..report.tables import RESULTS_FORMAT
from ..shards import ShardSet, resolve_shards
from ..shards.tario import write_bytes_atomic
from ..shards.tasks import check_dataset, check_modality, get_task, task_labels
from . import evaluate
from .backbones import assert_unchanged, resolve_encoders, resolve_image_size, snapshot
from .classify import classify
from .config import ProbeConfig, resolve_device
from .features import load_features, refuse_shared_samples, shard_fingerprints

RESULTS = "results.json"
OBJECTIVE_METHODS = {"mvitac": "MViTac", "inter": "inter-modal only (SSVTP-style)",
                     "intra": "intra-modal only"}
BASELINE_METHODS = {"random": "random init", "imagenet": "ImageNet"}


def method_name(config: ProbeConfig, encoder_meta: dict | None) -> str:
    """The table's row label: given, or derived from the encoders (objective of the run)."""
    if config.method:
        return config.method
    if config.supervised:
        return "supervised"
    if config.encoders in BASELINE_METHODS:
        return BASELINE_METHODS[config.encoders]
    objective = (encoder_meta or {}).get("objective", "mvitac")
    return OBJECTIVE_METHODS.get(objective, objective)


def resolve(specs: list[str], what: str) -> ShardSet:
    try:
        return resolve_shards(specs)
    except FileNotFoundError as exc:
        raise ProbeError(f"--{what}: {exc}") from None


def labelled_features(fs, streams: list[str], task, name: str, fingerprints: list[dict]):
    """(features, labels, episodes, keys) of the samples with a label, and the split's summary."""
    try:
        idx, labels, null = task_labels(fs.metas, task, f" in --{name}")
    except ValueError as exc:
        raise ProbeError(str(exc)) from None
    if not idx:
        raise ProbeError(f"--{name}: no sample has a {task.label} label")
    x = np.concatenate([fs.features[s][idx] for s in streams], axis=1)
    episodes = [fs.metas[i]["episode"] for i in idx]
    summary = evaluate.split_summary(fingerprints, labels, {**fs.excluded, **null}, episodes,
                                     task.num_classes)
    summary["feature_cache"] = fs.cache
    return (x, np.asarray(labels, np.int64), episodes, [fs.keys[i] for i in idx]), summary


def _inputs(config: ProbeConfig):
    """The task, the train and test shards, the device and the shards' fingerprints, checked:
    the task reads these shards' dataset, and no shard is in both sets."""
    try:
        task = get_task(config.task)
        check_modality(config.modality)
    except ValueError as exc:
        raise ProbeError(str(exc)) from None
    if not config.seeds:
        raise ProbeError("--seeds: give at least one seed")
    train, test = resolve(config.train, "train"), resolve(config.test, "test")
    for dataset, folder in {**train.datasets, **test.datasets}.items():
        try:
            check_dataset(task, dataset, folder)
        except ValueError as exc:
            raise ProbeError(str(exc)) from None
    device = resolve_device(config.device)
    prints = {"train": shard_fingerprints(train), "test": shard_fingerprints(test)}
    shared = {f["sha256"] for f in prints["train"]} & {f["sha256"] for f in prints["test"]} - {None}
    if shared:
        name = next(f["url"] for f in prints["test"] if f["sha256"] in shared)
        raise ProbeError(f"{len(shared)} shard(s) are in both --train and --test (e.g. {name}); "
                         "pass each split's shards (a glob per split, not the split-set folder)")
    return task, train, test, device, prints


def probe(config: ProbeConfig) -> dict:
    """Run the probe described by ``config``; write ``results.json`` to ``config.out`` if set."""
    check_fields(config, ProbeError)  # bounds and choices from the options' metadata, as on the CLI
    check_out(config)
    config = config.resolved()
    task, train, test, device, prints = _inputs(config)
    if config.supervised:
        from .supervised import probe_supervised

        return finish(config, probe_supervised(config, task, train, test, device, prints))
    encoders = resolve_encoders(config.encoders, task.tactile_channels, config.arch,
                                config.encoder_seed)
    image_size, config = resolve_image_size(config, encoders.source)
    before = {m: snapshot(encoders.backbone(m)) for m in ("vision", "tactile")}
    streams = ["tactile"] + (["vision"] if "vision" in config.modality else [])
    backbones = {s: encoders.backbone(s).to(device) for s in streams}
    identities = {s: encoders.identity(s) for s in streams}
    cache_dir = config.resolved_cache_dir()
    sets, summaries = {}, {}
    for name, shards in (("train", train), ("test", test)):
        fs = load_features(backbones, identities, shards, task, config.image_size, cache_dir,
                           fingerprints=prints[name], batch_size=config.extract_batch_size,
                           device=device, workers=config.workers, progress=config.progress)
        sets[name], summaries[name] = labelled_features(fs, streams, task, name, prints[name])
    (x_train, y_train, ep_train, keys_train), (x_test, y_test, ep_test, keys_test) = (
        sets["train"], sets["test"])
    refuse_shared_samples(keys_train, keys_test)
    classified = classify(config, task, (x_train, y_train, ep_train), (x_test, y_test), device)
    fit_part = classified.pop("fit", None)
    if fit_part is not None:  # the paper protocol with validation fits on the rest of train
        summaries["train"].update(fit_part)
    if "validation" in classified:
        summaries["validation"] = classified.pop("validation")
    for modality, state in before.items():
        assert_unchanged(encoders.backbone(modality), state, modality)
    results = {
        "encoders": {"spec": config.encoders, **encoders.source},
        "image_size": image_size,
        "feature_dim": int(x_train.shape[1]),
        "protocol": classified["protocol"],
        "epoch_selection": classified["epoch_selection"],
        "constant_classifier_seeds": classified["constant_classifier_seeds"],
        "encoders_unchanged": True,
        **summaries,
        "episodes_shared_by_train_and_test": len(set(ep_train) & set(ep_test)),
        "samples_shared_by_train_and_test": len(set(keys_train) & set(keys_test)),
        "chance": evaluate.chance_rate(y_test, task.num_classes),
        "per_seed": classified["per_seed"],
    }
    return finish(config, results, task, encoders.source.get("meta"))


def check_out(config: ProbeConfig) -> None:
    """An existing results.json is someone's table: replaced only when asked (``--overwrite``)."""
    if config.out and (Path(config.out) / RESULTS).exists() and not config.overwrite:
        raise ProbeError(f"{Path(config.out) / RESULTS} exists: pass --overwrite to replace it, "
                         "or choose another --out")


def finish(config: ProbeConfig, results: dict, task=None, encoder_meta=None) -> dict:
    """Common fields, the seed summary, and results.json."""
    task = task or get_task(config.task)
    per_seed = results["per_seed"]
    if config.supervised:
        results = {"protocol": "supervised (end to end)", **results}
    ordered = {
        "format": RESULTS_FORMAT, "tool_version": __version__,
        "task": task.name, "dataset": task.dataset, "label": task.label,
        "classes": list(task.class_names), "num_classes": task.num_classes,
        "modality": config.modality, "method": method_name(config, encoder_meta),
        "supervised": config.supervised,
        "accuracy": {**evaluate.mean_std([r["accuracy"] for r in per_seed]),
                     "per_seed": [r["accuracy"] for r in per_seed], "seeds": list(config.seeds)},
        "per_class_accuracy": evaluate.mean_per_class([r["per_class_accuracy"] for r in per_seed]),
        **results,
        "options": {**config.to_dict(),
                    "image_size": results.get("image_size", {}).get("used", config.image_size)},
    }
    if config.out:
        out = Path(config.out)
        out.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(out / RESULTS, (json.dumps(ordered, indent=2) + "\n").encode())
    return ordered
