"""The linear classifier on frozen features: dropout 0.2 → Linear, Adam lr 1e-4, 60 epochs
(the paper's appendix). One output per class of the task: 2 for the binary tasks, 20 for material
(the published code trained the binary tasks as 10-way).

Epoch selection: with a validation split (carved from train by episode) the epoch with the best
validation accuracy is kept (the earliest on ties); without one, the final epoch. The test set is
never seen here: callers evaluate it once, on the returned model.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
import torch
from torch import nn

from ..runtime.seeding import seeded

PAPER_ADAM = {"betas": (0.9, 0.999), "eps": 1e-7}  # the paper's Adam parameters


class LinearClassifier(nn.Module):
    def __init__(self, in_dim: int, num_classes: int, dropout: float = 0.2):
        super().__init__()
        self.dropout = nn.Dropout(dropout)
        self.linear = nn.Linear(in_dim, num_classes)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.linear(self.dropout(features))


@dataclass
class LinearOptions:
    epochs: int = 60
    lr: float = 1e-4
    batch_size: int = 256
    dropout: float = 0.2


@dataclass
class TrainedLinear:
    model: LinearClassifier
    selected_epoch: int  # 1-based
    rule: str
    history: list[dict] = field(default_factory=list)  # per epoch: train loss (and val accuracy)


FINAL_EPOCH = "final epoch (no validation split; the test set is never used for selection)"
BEST_VALIDATION = "best validation accuracy (validation carved from train by episode)"


def predict(model: nn.Module, features: np.ndarray, device="cpu", batch_size: int = 4096) -> np.ndarray:
    """Class predictions with the classifier in eval() (dropout off)."""
    model.eval()
    out = []
    with torch.no_grad():
        for start in range(0, len(features), batch_size):
            x = torch.from_numpy(features[start:start + batch_size]).to(device)
            out.append(model(x).argmax(dim=1).cpu().numpy())
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def fit_epochs(model: nn.Module, epochs: Iterable[int], train_epoch: Callable[[int], float],
               validate: Callable[[], float] | None = None) -> tuple[int, list[dict]]:
    """The probe's epoch selection. ``train_epoch(epoch)`` trains one epoch and returns its mean
    loss; with ``validate`` (the validation accuracy of the model as it is), the weights of the
    epoch with the best accuracy (the earliest on ties) are loaded back at the end, else the
    final epoch's stay. Returns (the selected epoch, the history: one record per epoch)."""
    best_acc, best_state, selected, history = -1.0, None, 0, []
    for epoch in epochs:
        record = {"epoch": epoch, "train_loss": train_epoch(epoch)}
        if validate is None:
            selected = epoch
        else:
            record["val_accuracy"] = validate()
            if record["val_accuracy"] > best_acc:
                best_acc, selected = record["val_accuracy"], epoch
                best_state = copy.deepcopy(model.state_dict())
        history.append(record)
    if best_state is not None:
        model.load_state_dict(best_state)
    return selected, history


def linear_epoch(model: nn.Module, optimizer, loss_fn, x: torch.Tensor, y: torch.Tensor,
                 batch_size: int, generator: torch.Generator) -> float:
    """One epoch over (x, y) in the order ``generator`` draws; returns the mean loss."""
    model.train()
    order = torch.randperm(len(x), generator=generator).to(x.device)
    total = 0.0
    for start in range(0, len(x), batch_size):
        idx = order[start:start + batch_size]
        loss = loss_fn(model(x[idx]), y[idx])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total += loss.item() * len(idx)
    return total / len(x)


def train_linear(features: np.ndarray, labels: np.ndarray, num_classes: int, options: LinearOptions,
                 seed: int, validation: tuple[np.ndarray, np.ndarray] | None = None,
                 device="cpu") -> TrainedLinear:
    """Train a classifier on ``features`` (N×D float32) and ``labels`` (N, 0..num_classes-1)."""
    device = torch.device(device)
    if len(features) == 0:
        raise ValueError("no training samples")
    if labels.min() < 0 or labels.max() >= num_classes:
        raise ValueError(f"labels outside 0..{num_classes - 1}")
    x = torch.from_numpy(np.ascontiguousarray(features, np.float32)).to(device)
    y = torch.from_numpy(np.asarray(labels, np.int64)).to(device)
    with seeded(seed, device):  # classifier init, dropout masks
        model = LinearClassifier(x.shape[1], num_classes, options.dropout).to(device)
        optimizer = torch.optim.Adam(model.parameters(), lr=options.lr, **PAPER_ADAM)
        loss_fn = nn.CrossEntropyLoss()
        generator = torch.Generator().manual_seed(seed)

        def train_epoch(epoch: int) -> float:
            return linear_epoch(model, optimizer, loss_fn, x, y, options.batch_size, generator)

        def validate() -> float:
            return float(np.mean(predict(model, validation[0], device) == validation[1]))

        selected, history = fit_epochs(model, range(1, options.epochs + 1), train_epoch,
                                       validate if validation is not None else None)
    rule = BEST_VALIDATION if validation is not None else FINAL_EPOCH
    return TrainedLinear(model.eval(), selected, rule, history)
