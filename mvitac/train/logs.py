"""What a run tells the people watching it, besides ``metrics.jsonl``/``metrics.csv``:

- ``train.log`` in the run folder: when it started (or resumed) and on what, one line per
  record, how it ended (an error's one line included), each line timestamped;
- the same lines on stdout when stdout is not a terminal (a batch job's log must not stay
  empty; on a terminal the progress bar shows the loss instead);
- TensorBoard event files in the run folder (``tensorboard --logdir RUN``), every metric under
  its ``metrics.jsonl`` name at its step. A resumed run hides the events the interrupted run
  wrote after its checkpoint (TensorBoard's ``purge_step``), as ``metrics.jsonl`` drops its records.

Rank 0 alone makes a ``RunLog``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import one_line_message
from .metrics import METRICS, MetricsLog

TRAIN_LOG = "train.log"


def record_line(record: dict, steps: int) -> str:
    """``step 20/100 loss 8.1234 (vv 2.0 tt 2.1 vt 2.0 tv 2.0) lr 0.001 m 0.99 512.3 samples/s
    epoch 0.40``."""
    terms = " ".join(f"{k[len('loss_'):]} {v:.4f}" for k, v in record.items()
                     if k.startswith("loss_"))
    parts = [f"step {record['step']}/{steps}", f"loss {record['loss']:.4f}"]
    parts += [f"({terms})"] if terms else []
    parts += [f"lr {record['lr']:.4g}", f"m {record['momentum']:.4g}",
              f"{record['samples_per_s']:.1f} samples/s"]
    if "epoch" in record:
        parts.append(f"epoch {record['epoch']:.2f}")
    return " ".join(parts)


def stopped_line(exc: BaseException) -> str:
    """How a run that did not finish ended, as ``train.log`` says it."""
    return "stopped: " + ("interrupted" if isinstance(exc, KeyboardInterrupt) else one_line_message(exc))


def _stamped(text: str) -> str:
    return f"{time.strftime('%Y-%m-%d %H:%M:%S')} {text}"


def note_stopped(run_dir: Path, exc: BaseException) -> None:
    """A run that failed before its log was open (checking or reading its first samples) still
    says why in ``train.log``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / TRAIN_LOG, "a", encoding="utf-8") as file:
        file.write(_stamped(stopped_line(exc)) + "\n")


class RunLog:
    """``metrics.jsonl`` and ``.csv``, ``train.log``, the stdout lines and TensorBoard: one
    ``record`` call per logged step."""

    def __init__(self, run_dir: Path, *, steps: int, resume_step: int | None,
                 tensorboard: bool = True, echo: bool | None = None):
        self.run_dir, self.steps = Path(run_dir), steps
        self.metrics = MetricsLog(self.run_dir / METRICS, resume_step=resume_step)
        self.echo = (not _is_terminal(sys.stdout)) if echo is None else echo
        self.file = open(self.run_dir / TRAIN_LOG, "a" if resume_step is not None else "w",
                         buffering=1, encoding="utf-8")
        self.events = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            # hides the events an interrupted run wrote after its checkpoint (steps > resume_step)
            purge = None if resume_step is None else resume_step + 1
            self.events = SummaryWriter(str(self.run_dir), purge_step=purge)

    def line(self, text: str) -> None:
        stamped = _stamped(text)
        self.file.write(stamped + "\n")
        if self.echo:
            print(stamped, flush=True)

    def record(self, record: dict) -> None:
        self.metrics.write(record)
        self.line(record_line(record, self.steps))
        if self.events is not None:
            for name, value in record.items():
                if name != "step":
                    self.events.add_scalar(name, value, record["step"])
            self.events.flush()  # a crash loses nothing that metrics.jsonl holds

    def close(self) -> None:
        if self.events is not None:
            self.events.close()
        self.file.close()


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # replaced or closed streams
        return False


def progress_bar_shown(progress: bool, is_main: bool) -> bool:
    """tqdm on a terminal only: redirected, its carriage returns fill a batch job's log."""
    return progress and is_main and _is_terminal(sys.stderr)
