"""``mvitac-train``: MViTac pre-training on visuo-tactile shards.

- ``train(config, resume=False) -> RunResult``: run from code (the demo, the probe's baselines).
- ``mvitac.cli.train.main(argv)``: the command line, callable in-process.
"""

from ..errors import ConfigError, NonFiniteLossError
from .config import DataConfig, ModelConfig, ObjectiveConfig, OptimConfig, RunConfig, TrainConfig
from .loop import RunResult, train


def __getattr__(name: str):
    if name == "main":  # moved with every command line into mvitac.cli
        import importlib
        import warnings

        warnings.warn("mvitac.train.main is deprecated: use mvitac.cli.train.main", DeprecationWarning,
                      stacklevel=2)
        return importlib.import_module("mvitac.cli.train").main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["train", "RunResult", "TrainConfig", "DataConfig", "ModelConfig",
           "ObjectiveConfig", "OptimConfig", "RunConfig", "ConfigError", "NonFiniteLossError"]
