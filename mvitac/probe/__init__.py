"""``mvitac-probe``: linear probing of frozen encoders (and the supervised baseline) on the
paper's four downstream tasks.

- ``probe(config: ProbeConfig) -> dict``: run from code (the demo); also writes results.json.
- ``main``: the ``mvitac-probe`` command (``mvitac.cli.probe``).
"""

from ..errors import ProbeError
from ..shards.tasks import TASKS, Task, get_task
from .config import ProbeConfig
from .run import RESULTS, probe

__all__ = ["probe", "ProbeConfig", "ProbeError", "RESULTS", "TASKS", "Task", "get_task"]
