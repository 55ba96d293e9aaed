"""``mvitac-train``: MViTac pre-training on visuo-tactile shards.

- ``train(config, resume=False) -> RunResult``: run from code (the demo, the probe's baselines).
- ``main(argv)``: the command line, callable in-process.
"""

from .cli import main
from .config import DataConfig, ModelConfig, ObjectiveConfig, OptimConfig, RunConfig, TrainConfig
from .loop import ConfigError, NonFiniteLossError, RunResult, train

__all__ = ["train", "main", "RunResult", "TrainConfig", "DataConfig", "ModelConfig",
           "ObjectiveConfig", "OptimConfig", "RunConfig", "ConfigError", "NonFiniteLossError"]
