"""The linear classifier on frozen features: dropout 0.2 → Linear, Adam lr 1e-4, 60 epochs
(the paper's appendix). One output per class of the task: 2 for the binary tasks, 20 for material
(the published code trained the binary tasks as 10-way).

Epoch selection: with a validation split (carved from train by episode) the epoch with the best
validation accuracy is kept (the earliest on ties); without one, the final epoch. The test set is
never seen here: callers evaluate it once, on the returned model.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

PAPER_ADAM = {"betas": (0.9, 0.999), "eps": 1e-7}  # the paper's Adam parameters


@contextlib.contextmanager
def seeded(seed: int, device: torch.device):
    """Seed torch's RNG (CPU, and the CUDA device in use) for the block, then restore it, so a
    probe is reproducible without changing the caller's random state."""
    cuda = [device.index if device.index is not None else torch.cuda.current_device()] \
        if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        yield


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
        best_acc, best_state, best_epoch, history = -1.0, None, options.epochs, []
        for epoch in range(1, options.epochs + 1):
            model.train()
            order = torch.randperm(len(x), generator=generator).to(device)
            total = 0.0
            for start in range(0, len(x), options.batch_size):
                idx = order[start:start + options.batch_size]
                loss = loss_fn(model(x[idx]), y[idx])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                total += loss.item() * len(idx)
            record = {"epoch": epoch, "train_loss": total / len(x)}
            if validation is not None:
                val_pred = predict(model, validation[0], device)
                record["val_accuracy"] = float(np.mean(val_pred == validation[1]))
                if record["val_accuracy"] > best_acc:
                    best_acc, best_epoch = record["val_accuracy"], epoch
                    best_state = copy.deepcopy(model.state_dict())
            history.append(record)
    if validation is not None:
        model.load_state_dict(best_state)
        return TrainedLinear(model.eval(), best_epoch, BEST_VALIDATION, history)
    return TrainedLinear(model.eval(), options.epochs, FINAL_EPOCH, history)
