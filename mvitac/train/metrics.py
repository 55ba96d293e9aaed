"""``metrics.jsonl`` (one json object per logged step), ``metrics.csv`` (the same numbers, one row
per record) and the loss-curve PNG drawn from them."""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

from ..shards.tario import atomic_path, write_bytes_atomic

METRICS = "metrics.jsonl"
LOSS_CURVE = "loss_curve.png"
TERM_LABELS = {"loss": "total", "loss_vv": "vv (vision-vision)", "loss_tt": "tt (tactile-tactile)",
               "loss_vt": "vt (vision-tactile)", "loss_tv": "tv (tactile-vision)"}


class MetricsLog:
    """Appends records to ``metrics.jsonl`` and the same numbers to ``metrics.csv`` beside it
    (one column per key, ``CSV_COLUMNS`` order). On resume, records after the resumed step
    (written after the checkpoint by the interrupted run) are dropped from both, so the files
    match the run."""

    def __init__(self, path: Path, resume_step: int | None = None):
        self.path = Path(path)
        self.csv_path = self.path.with_suffix(".csv")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        kept: list[str] = []
        if resume_step is not None and self.path.exists():
            kept = [line for line in self.path.read_text().splitlines()
                    if line.strip() and json.loads(line)["step"] <= resume_step]
        write_bytes_atomic(self.path, "".join(line + "\n" for line in kept).encode())
        self.records = [json.loads(line) for line in kept]
        self.columns = csv_columns(self.records)
        self._write_csv()

    def write(self, record: dict) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(record, sort_keys=True) + "\n")
        self.records.append(record)
        if set(record) <= set(self.columns):
            with open(self.csv_path, "a", newline="") as f:
                csv.DictWriter(f, self.columns).writerow(record)
        else:  # a column the header lacks (the first record, or epoch appearing on resume)
            self.columns = csv_columns(self.records)
            self._write_csv()

    def _write_csv(self) -> None:
        text = io.StringIO(newline="")
        if self.columns:
            writer = csv.DictWriter(text, self.columns, lineterminator="\r\n")
            writer.writeheader()
            writer.writerows(self.records)
        write_bytes_atomic(self.csv_path, text.getvalue().encode())


CSV_COLUMNS = ("step", "loss", "loss_vv", "loss_tt", "loss_vt", "loss_tv", "lr", "momentum",
               "samples_per_s", "samples_seen", "epoch")


def csv_columns(records: list[dict]) -> list[str]:
    """The columns of ``metrics.csv``: the keys the records hold, in ``CSV_COLUMNS`` order (any
    other key after them, sorted)."""
    keys = {k for r in records for k in r}
    return [c for c in CSV_COLUMNS if c in keys] + sorted(keys - set(CSV_COLUMNS))


class LossWindow:
    """Loss terms of the steps since the last record, and the time they took."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.terms: dict[str, list[float]] = {}
        self.start = time.perf_counter()

    def add(self, terms: dict[str, float]) -> None:
        for name, value in terms.items():
            self.terms.setdefault(name, []).append(value)

    def record(self, step: int, *, lr: float, momentum: float, global_batch: int,
               dataset_samples: int | None) -> dict:
        """The metrics.jsonl record for the window ending at ``step`` (then starts a new one)."""
        count = len(self.terms["loss"])
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        record = {"step": step, "lr": lr, "momentum": momentum,
                  "samples_per_s": count * global_batch / elapsed,
                  "samples_seen": step * global_batch}
        if dataset_samples:
            record["epoch"] = step * global_batch / dataset_samples
        for name, values in self.terms.items():
            record["loss" if name == "loss" else f"loss_{name}"] = sum(values) / count
        self.reset()
        return record


def read_metrics(path: Path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def chance_levels(records: list[dict], weights: dict[str, float] | None = None
                  ) -> tuple[int, float, float] | None:
    """(N, ln N, total at chance) for the logged run: N = keys per InfoNCE term = the global batch
    (samples_seen / step), an InfoNCE term at chance is ln N, the total is the weighted sum of the
    logged terms. None without records."""
    if not records or not records[-1].get("step"):
        return None
    keys = round(records[-1]["samples_seen"] / records[-1]["step"])
    terms = {k[len("loss_"):] for r in records for k in r if k.startswith("loss_")}
    scale = sum((weights or {}).get(t, 1.0) for t in terms) or 1.0
    return keys, math.log(keys), scale * math.log(keys)


def plot_loss_curve(metrics_path: Path, png_path: Path, *, dataset: str = "?",
                    objective: str = "mvitac", weights: dict[str, float] | None = None) -> Path:
    """Total loss and every logged term against the step, titled by dataset and objective, with
    each InfoNCE term's value at chance, ln N (N = keys per term = the global batch), and the
    total's, sum of the term weights × ln N."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    records = read_metrics(metrics_path)
    terms = sorted({k for r in records for k in r if k.startswith("loss_")})
    chance = chance_levels(records, weights)
    keys = chance[0] if chance else None
    fig, (total_ax, terms_ax) = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for ax, names, title in ((total_ax, ["loss"], "total loss"), (terms_ax, terms, "terms")):
        for name in names:
            points = [(r["step"], r[name]) for r in records if name in r]
            if points:
                steps, values = zip(*points)
                ax.plot(steps, values, label=TERM_LABELS.get(name, name))
        if keys and keys > 1:
            _, per_term, total = chance
            if ax is total_ax:
                ax.axhline(total, color="grey", linestyle="--",
                           label=f"chance: {total / per_term:g} × ln {keys} = {total:.2f}")
            else:
                ax.axhline(per_term, color="grey", linestyle="--",
                           label=f"chance per term: ln {keys} = {per_term:.2f}")
        ax.set_xlabel("step")
        ax.set_ylabel("InfoNCE loss")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        if names and records:
            ax.legend(fontsize=8)
    fig.suptitle(f"pre-training loss: {dataset}, objective {objective}"
                 + (f", N = {keys} keys per term" if keys else ""))
    fig.tight_layout()
    png_path = Path(png_path)
    with atomic_path(png_path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return png_path
