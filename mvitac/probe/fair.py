"""The fair probe (``--protocol fair``, the default): a linear classifier that treats every
encoder alike, whatever the scale of its features.

- Features are standardised with the statistics of the samples the classifier is fit on (mean and
  std per dimension; the test set never contributes).
- The L2 weight (on the weights, not the bias) and the epoch count are chosen by accuracy on a
  validation split carved from train by whole episodes (TAG video, Calandra object): never on test.
  Ties go to the larger L2 weight, then to fewer epochs (the simpler classifier).
- The chosen setting is refit on all training samples (standardised with their statistics) and
  the test set is evaluated once, on that model.

The paper's fixed protocol (raw features, Adam 1e-4, 60 epochs, final epoch) gives a large-scale
encoder hundreds of times more effective step size than a small-scale one; this one does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from ..runtime.seeding import seeded
from .config import DEFAULT_EPOCHS, DEFAULT_LR, L2_GRID
from .linear import PAPER_ADAM, predict

EPOCH_STEPS = (5, 10, 20, 50, 100, 200, 500, 1000)  # epoch counts tried, up to the maximum
RULE = ("fair: features standardised with training statistics; L2 weight and epoch count chosen "
        "by accuracy on a validation split carved from train by episode; refit on all of train; "
        "the test set is never used for selection")


class StandardisedLinear(nn.Module):
    """(x - mean) / scale → Linear; mean and scale are fixed buffers."""

    def __init__(self, mean: torch.Tensor, scale: torch.Tensor, weight: torch.Tensor,
                 bias: torch.Tensor):
        super().__init__()
        self.register_buffer("mean", mean)
        self.register_buffer("scale", scale)
        self.linear = nn.Linear(weight.shape[1], weight.shape[0])
        with torch.no_grad():
            self.linear.weight.copy_(weight)
            self.linear.bias.copy_(bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.linear((features - self.mean) / self.scale)


def standardiser(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std per dimension (a constant dimension gets scale 1)."""
    mean = x.mean(0)
    std = x.std(0, unbiased=False)
    return mean, torch.where(std > 1e-8, std, torch.ones_like(std))


def epoch_steps(max_epochs: int) -> list[int]:
    return sorted({e for e in EPOCH_STEPS if e < max_epochs} | {max_epochs})


@dataclass
class FairOptions:
    epochs: int = DEFAULT_EPOCHS  # the longest epoch count tried
    lr: float = DEFAULT_LR
    batch_size: int = 256
    l2_grid: tuple[float, ...] = L2_GRID


@dataclass
class FairTrained:
    model: StandardisedLinear
    l2: float
    epochs: int
    grid: list[dict] = field(default_factory=list)  # per (l2, epochs): validation accuracy
    history: list[dict] = field(default_factory=list)  # the refit: train loss per epoch


def fit_grid(x: torch.Tensor, y: torch.Tensor, num_classes: int, l2s, options: FairOptions,
             seed: int, checkpoints: list[int], on_checkpoint) -> list[dict]:
    """One classifier per L2 weight in ``l2s``, trained side by side on the same batches from the
    same initial weights (Adam is elementwise: the same as training them one by one), on ``x``
    standardised with its own statistics. After each epoch in ``checkpoints``,
    ``on_checkpoint(epoch, [StandardisedLinear per l2])``. Returns the mean training loss
    (cross-entropy, averaged over the L2 weights' classifiers) per epoch."""
    mean, scale = standardiser(x)
    z = (x - mean) / scale
    count = len(l2s)
    with seeded(seed, x.device):
        init = nn.Linear(x.shape[1], num_classes).to(x.device)
    weight = init.weight.detach().repeat(count, 1, 1).requires_grad_(True)
    bias = init.bias.detach().repeat(count, 1).requires_grad_(True)
    optimizer = torch.optim.Adam([weight, bias], lr=options.lr, **PAPER_ADAM)
    penalty = torch.tensor(list(l2s), dtype=torch.float32, device=x.device).view(count, 1, 1)
    generator = torch.Generator().manual_seed(seed)
    history = []
    for epoch in range(1, max(checkpoints) + 1):
        order = torch.randperm(len(z), generator=generator).to(z.device)
        total = 0.0
        for start in range(0, len(z), options.batch_size):
            idx = order[start:start + options.batch_size]
            logits = torch.einsum("nd,gcd->gnc", z[idx], weight) + bias[:, None, :]
            ce = nn.functional.cross_entropy(logits.reshape(-1, num_classes), y[idx].repeat(count),
                                             reduction="none").view(count, -1).mean(1)
            loss = ce.sum() + 0.5 * (penalty * weight * weight).sum()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += ce.mean().item() * len(idx)
        history.append({"epoch": epoch, "train_loss": total / len(z)})
        if epoch in checkpoints:
            on_checkpoint(epoch, [StandardisedLinear(mean, scale, weight[g].detach(),
                                                     bias[g].detach()).eval()
                                  for g in range(count)])
    return history


def select(x: torch.Tensor, y: torch.Tensor, val: tuple[np.ndarray, np.ndarray], num_classes: int,
           options: FairOptions, seed: int, device) -> tuple[float, int, list[dict]]:
    """(L2 weight, epochs, the grid with each validation accuracy), fit on ``x, y``."""
    grid = []

    def record(epoch, models):
        for l2, model in zip(options.l2_grid, models):
            accuracy = float(np.mean(predict(model, val[0], device) == val[1]))
            grid.append({"l2": l2, "epochs": epoch, "val_accuracy": accuracy})

    fit_grid(x, y, num_classes, options.l2_grid, options, seed, epoch_steps(options.epochs), record)
    best = max(grid, key=lambda g: (g["val_accuracy"], g["l2"], -g["epochs"]))
    return best["l2"], best["epochs"], grid


def train_fair(features: np.ndarray, labels: np.ndarray, num_classes: int, options: FairOptions,
               seed: int, validation_mask: np.ndarray, device="cpu") -> FairTrained:
    """Choose (L2, epochs) on the ``validation_mask`` samples, then refit on every sample."""
    device = torch.device(device)
    if validation_mask.all() or not validation_mask.any():
        raise ValueError("the validation split must leave samples on both sides")
    if len(labels) and (labels.min() < 0 or labels.max() >= num_classes):
        raise ValueError(f"labels outside 0..{num_classes - 1}")
    x_all = torch.from_numpy(np.ascontiguousarray(features, np.float32)).to(device)
    y_all = torch.from_numpy(np.asarray(labels, np.int64)).to(device)
    fit_part = torch.from_numpy(~validation_mask).to(device)
    val = (np.ascontiguousarray(features[validation_mask], np.float32), labels[validation_mask])
    l2, epochs, grid = select(x_all[fit_part], y_all[fit_part], val, num_classes, options, seed,
                              device)
    refit = []
    history = fit_grid(x_all, y_all, num_classes, [l2], options, seed, [epochs],
                       lambda epoch, models: refit.extend(models))
    return FairTrained(refit[0], l2, epochs, grid, history)


def final_state(model: nn.Module, x: np.ndarray, y: np.ndarray, test_predicted: np.ndarray,
                device="cpu") -> dict:
    """What the trained classifier ended on: its cross-entropy and accuracy on the training
    samples (eval mode), and whether it predicts one class for every train and test sample."""
    model.eval()
    with torch.no_grad():
        logits = model(torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(device))
        loss = nn.functional.cross_entropy(logits, torch.from_numpy(np.asarray(y, np.int64))
                                           .to(device)).item()
    train_predicted = logits.argmax(1).cpu().numpy()
    classes = set(train_predicted.tolist()) | set(np.asarray(test_predicted).tolist())
    return {"final_train_loss": float(loss),
            "train_accuracy": float(np.mean(train_predicted == np.asarray(y))),
            "predicted_classes": len(classes), "constant_classifier": len(classes) == 1}
