"""``mvitac-train``: MViTac pre-training on visuo-tactile shards.

- ``train(config, resume=False) -> RunResult``: run from code (the demo, the probe's baselines).
- ``main(argv)``: the command line, callable in-process.
"""

from .config import ConfigError, DataConfig, ModelConfig, ObjectiveConfig, OptimConfig, RunConfig, TrainConfig
from .loop import NonFiniteLossError, RunResult, train


def main(argv: list[str] | None = None) -> int:
    """The ``mvitac-train`` command line, in-process; returns the exit code."""
    from .cli import main as cli_main  # imported late: ``python -m mvitac.train.cli`` stays clean

    return cli_main(argv)


__all__ = ["train", "main", "RunResult", "TrainConfig", "DataConfig", "ModelConfig",
           "ObjectiveConfig", "OptimConfig", "RunConfig", "ConfigError", "NonFiniteLossError"]
