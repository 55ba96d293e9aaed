"""The supervised baseline (``mvitac-probe --supervised``): ResNet-18(s) trained end to end with
labels, the paper's "pair of ResNet-18 encoders that independently generate tactile and visual
representations, which are subsequently concatenated and directly subjected to the classification".

The backbones start from ``--encoders`` (``imagenet``, as in the paper's baselines; ``random``; or an
encoders.pt to fine-tune) and train with the same augmentations as pre-training (grayscale off for
6-channel grasp data), in ``train()``; evaluation uses the test transform in ``eval()``. Epoch
selection follows the probe's rule: final epoch, or best accuracy on a validation split carved
from train by episode; the test set is evaluated once, at the end.
"""

from __future__ import annotations

import copy
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from ..errors import ProbeError, ShardError, reraise_one_line
from ..model.augment import GRAYSCALE_P, test_transform, train_transform
from ..runtime.seeding import derive_seed, seeded
from ..shards import ShardSet, schema
from ..shards.pipeline import SampleStream
from ..shards.reader import decode_sample, raw_meta, tactile_image
from ..shards.tarread import read_shard
from ..shards.tasks import Task, task_labels
from . import evaluate
from .backbones import resolve_encoders, resolve_image_size
from .config import ProbeConfig
from .features import check_phase, refuse_shared_samples
from .linear import BEST_VALIDATION, FINAL_EPOCH, PAPER_ADAM, LinearClassifier, fit_epochs
from .validation import validation_split


class SupervisedNet(nn.Module):
    """Tactile backbone (+ vision backbone) → concatenated features → dropout + Linear."""

    def __init__(self, tactile: nn.Module, vision: nn.Module | None, num_classes: int,
                 dropout: float):
        super().__init__()
        self.tactile, self.vision = tactile, vision
        dim = tactile.out_dim + (vision.out_dim if vision is not None else 0)
        self.head = LinearClassifier(dim, num_classes, dropout)

    def forward(self, tactile: torch.Tensor, vision: torch.Tensor | None = None) -> torch.Tensor:
        features = self.tactile(tactile)
        if self.vision is not None:
            features = torch.cat([features, self.vision(vision)], dim=1)
        return self.head(features)


def scan_labels(shards: ShardSet, task: Task, where: str) -> tuple[dict[str, int], dict, dict]:
    """({key: label} of the usable samples, {key: episode}, {reason: count} excluded), from the
    json of every sample (images are skipped unread)."""
    metas, excluded = [], {}
    for raw in (r for shard in shards.shards for r in read_shard(shard, fields=(schema.META,))):
        meta = raw_meta(raw)
        check_phase(meta, task, raw.get("__url__"))
        if task.phase is not None and meta.get("phase") != task.phase:
            reason = f"phase is {meta.get('phase')!r}, task {task.name} uses {task.phase!r}"
            excluded[reason] = excluded.get(reason, 0) + 1
            continue
        metas.append(meta)
    try:
        idx, labels, null = task_labels(metas, task, where)
    except ValueError as exc:
        raise ProbeError(str(exc)) from None
    keys = [metas[i]["key"] for i in idx]
    episodes = {k: metas[i]["episode"] for k, i in zip(keys, idx)}
    return dict(zip(keys, labels)), episodes, dict(sorted({**excluded, **null}.items()))


class _Prepare:
    """Raw sample → (tactile, vision or empty, label), or None for samples outside ``labels``."""

    def __init__(self, labels: dict[str, int], transform, fields: Sequence[str]):
        self.labels, self.transform, self.fields = labels, transform, list(fields)
        self.with_vision = schema.VISION in self.fields

    def __call__(self, raw: dict):
        label = self.labels.get(raw["__key__"])
        if label is None:
            return None
        missing = [f for f in self.fields if f not in raw]
        if missing:
            raise ProbeError(f"sample {raw['__key__']!r} in {raw.get('__url__')} lacks "
                             f"{', '.join(missing)}")
        decoded = decode_sample(raw, self.fields)
        vision = self.transform(decoded[schema.VISION]) if self.with_vision else torch.zeros(0)
        return self.transform(tactile_image(decoded)), vision, label


def _collate(items):
    tactile, vision, labels = zip(*items)
    return torch.stack(tactile), torch.stack(vision), torch.tensor(labels)


def _loader(shards, labels, transform, fields, batch_size, workers, shuffle_seed=None):
    samples = SampleStream(shards, prepare=_Prepare(labels, transform, fields),
                           shuffle=0 if shuffle_seed is None else 1000, seed=shuffle_seed or 0)
    return DataLoader(samples, batch_size=batch_size, collate_fn=_collate, num_workers=workers)


def _evaluate(model, loader, device) -> tuple[np.ndarray, np.ndarray]:
    model.eval()
    predicted, labels = [], []
    with torch.no_grad():
        for tactile, vision, y in reraise_one_line(loader, (ProbeError, ShardError)):
            logits = model(tactile.to(device), vision.to(device) if model.vision is not None else None)
            predicted.append(logits.argmax(1).cpu().numpy())
            labels.append(y.numpy())
    return np.concatenate(predicted), np.concatenate(labels)


def train_supervised(config: ProbeConfig, task: Task, initial, train_labels, val_labels,
                     test_labels, train_shards: ShardSet, test_shards: ShardSet, seed: int,
                     device) -> tuple[dict, nn.Module]:
    """One seed: train from a copy of ``initial``; returns (per-seed results, trained model)."""
    with_vision = "vision" in config.modality
    fields = task.fields(config.modality)
    grayscale = 0.0 if task.tactile_channels == 6 else GRAYSCALE_P
    evaluation = test_transform(config.image_size)
    with seeded(seed, device):
        model = SupervisedNet(copy.deepcopy(initial.tactile).requires_grad_(True),
                              copy.deepcopy(initial.vision).requires_grad_(True) if with_vision else None,
                              task.num_classes, config.dropout).to(device)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, **PAPER_ADAM)
        loss_fn = nn.CrossEntropyLoss()
        augmented = train_transform(config.image_size, grayscale)

        def train_epoch(epoch: int) -> float:
            model.train()
            total, count = 0.0, 0
            loader = _loader(train_shards, train_labels, augmented, fields, config.batch_size,
                             config.workers, shuffle_seed=derive_seed("supervised", seed, epoch))
            for tactile, vision, y in reraise_one_line(loader, (ProbeError, ShardError)):
                logits = model(tactile.to(device), vision.to(device) if with_vision else None)
                loss = loss_fn(logits, y.to(device))
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                total, count = total + loss.item() * len(y), count + len(y)
            return total / max(count, 1)

        def validate() -> float:
            pred, y = _evaluate(model, _loader(train_shards, val_labels, evaluation, fields,
                                               config.batch_size, config.workers), device)
            return evaluate.top1(pred, y)

        epochs = tqdm(range(1, config.epochs + 1), desc=f"supervised seed {seed}",
                      disable=not config.progress, leave=False)
        selected, history = fit_epochs(model, epochs, train_epoch,
                                       validate if val_labels else None)
        predicted, y_test = _evaluate(model, _loader(test_shards, test_labels, evaluation, fields,
                                                     config.batch_size, config.workers), device)
    return evaluate.seed_result(seed, predicted, y_test, task.num_classes, selected,
                                history), model


def probe_supervised(config: ProbeConfig, task: Task, train_shards: ShardSet,
                     test_shards: ShardSet, device, fingerprints: dict[str, list]) -> dict:
    """The supervised baseline's results (same fields as the linear probe's)."""
    initial = resolve_encoders(config.encoders, task.tactile_channels, config.arch,
                               config.encoder_seed)
    image_size, config = resolve_image_size(config, initial.source)
    train_labels, train_episodes, train_excluded = scan_labels(train_shards, task, " in --train")
    test_labels, test_episodes, test_excluded = scan_labels(test_shards, task, " in --test")
    refuse_shared_samples(train_labels, test_labels)
    for name, labels in (("train", train_labels), ("test", test_labels)):
        if not labels:
            raise ProbeError(f"--{name}: no sample has a {task.label} label")
    summaries, val_labels = {}, {}
    if config.val_fraction:
        keys = sorted(train_labels)
        mask, summaries["validation"] = validation_split([train_episodes[k] for k in keys],
                                                         config.val_fraction)
        val_labels = {k: train_labels[k] for k, m in zip(keys, mask) if m}
        train_labels = {k: v for k, v in train_labels.items() if k not in val_labels}
    for name, labels, episodes, excluded in (
            ("train", train_labels, train_episodes, train_excluded),
            ("test", test_labels, test_episodes, test_excluded)):
        summaries[name] = evaluate.split_summary(fingerprints[name], list(labels.values()), excluded,
                                                 [episodes[k] for k in labels], task.num_classes)
    per_seed = [train_supervised(config, task, initial, train_labels, val_labels, test_labels,
                                 train_shards, test_shards, seed, device)[0]
                for seed in config.seeds]
    return {
        "encoders": {"spec": config.encoders, "role": "initialisation, trained end to end",
                     **initial.source},
        "image_size": image_size,
        "epoch_selection": BEST_VALIDATION if val_labels else FINAL_EPOCH,
        **summaries,
        "episodes_shared_by_train_and_test": len(set(train_episodes.values()) & set(test_episodes.values())),
        "samples_shared_by_train_and_test": len(set(train_episodes) & set(test_episodes)),
        "chance": evaluate.chance_rate(np.array(list(test_labels.values())), task.num_classes),
        "per_seed": per_seed,
    }
