"""Honest numbers: top-1, per-class accuracy, the chance rate, mean ± std over seeds.

Chance is the majority-class rate of the *test* set: what predicting its most frequent class
would score (the paper's "Chance" row).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def top1(predicted: np.ndarray, labels: np.ndarray) -> float:
    if len(labels) == 0:
        raise ValueError("no samples to evaluate")
    return float(np.mean(np.asarray(predicted) == np.asarray(labels)))


def class_counts(labels: np.ndarray, num_classes: int) -> list[int]:
    return np.bincount(np.asarray(labels, dtype=np.int64), minlength=num_classes).tolist()


def per_class_accuracy(predicted: np.ndarray, labels: np.ndarray,
                       num_classes: int) -> list[float | None]:
    """Recall of each class; None for a class the test set does not contain."""
    predicted, labels = np.asarray(predicted), np.asarray(labels)
    out = []
    for c in range(num_classes):
        members = labels == c
        out.append(float(np.mean(predicted[members] == c)) if members.any() else None)
    return out


def confusion_matrix(predicted: np.ndarray, labels: np.ndarray, num_classes: int) -> list[list[int]]:
    """``[true][predicted]`` counts."""
    matrix = np.zeros((num_classes, num_classes), dtype=np.int64)
    np.add.at(matrix, (np.asarray(labels, np.int64), np.asarray(predicted, np.int64)), 1)
    return matrix.tolist()


def chance_rate(labels: np.ndarray, num_classes: int) -> dict:
    """The majority-class rate of ``labels`` and which class that is."""
    counts = class_counts(labels, num_classes)
    majority = int(np.argmax(counts))
    return {"rate": counts[majority] / max(sum(counts), 1), "majority_class": majority}


def mean_std(values: Sequence[float]) -> dict:
    """Mean and sample standard deviation (ddof = 1; 0 for a single seed)."""
    values = [float(v) for v in values]
    mean = sum(values) / len(values)
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else 0.0
    return {"mean": mean, "std": std, "n": len(values)}


def mean_per_class(per_seed: list[list[float | None]]) -> list[float | None]:
    """Per-class accuracy averaged over seeds (None stays None: class absent from the test set)."""
    out = []
    for values in zip(*per_seed):
        present = [v for v in values if v is not None]
        out.append(sum(present) / len(present) if present else None)
    return out


def split_summary(fingerprints, labels, excluded, episodes, num_classes) -> dict:
    """A split's entry of results.json: its shards, samples, exclusions, classes and episodes."""
    return {"shards": fingerprints, "count": len(labels), "excluded": excluded,
            "class_counts": class_counts(np.asarray(labels), num_classes),
            "episodes": len(set(episodes))}


def seed_result(seed: int, predicted: np.ndarray, labels: np.ndarray, num_classes: int,
                selected_epoch: int, history: list[dict]) -> dict:
    """One classifier seed's entry of results.json: its test-set numbers and how it was chosen."""
    return {"seed": seed, "accuracy": top1(predicted, labels),
            "per_class_accuracy": per_class_accuracy(predicted, labels, num_classes),
            "confusion_matrix": confusion_matrix(predicted, labels, num_classes),
            "selected_epoch": selected_epoch, "history": history}
