"""What the one trainer can train: a task is a model, its loss and its held-out scores.

`drjax.train` runs any task the same way (jitted sharded step, optax, Orbax checkpoints, metrics
files, progress bar); `config.task` picks one, looked up by name with `get_task(name)`:
- "refiner" (the default, and what a config without the key means): the DR network on top of a
  backbone's disparity (drjax.tasks.refiner);
- "backbone": the learned stereo network that produces such a disparity (drjax.tasks.backbone).
"""

from __future__ import annotations

from drjax.configuration import DEFAULT_TASK, TASKS, task_name
from drjax.errors import ConfigError
from drjax.tasks import backbone, refiner

_BY_NAME = {refiner.NAME: refiner, backbone.NAME: backbone}
assert tuple(_BY_NAME) == TASKS


def get_task(name=DEFAULT_TASK):
    """The task module called `name` ("refiner" or "backbone"); ConfigError if unknown.

    A config (anything with .get, e.g. a ConfigDict or a dict) is also accepted, for callers
    written before lookup by name: its config.task, "refiner" when it has none.
    """
    if not isinstance(name, str):
        name = task_name(name)
    if name not in _BY_NAME:
        raise ConfigError(f"config.task must be one of {TASKS}, got {name!r}")
    return _BY_NAME[name]


__all__ = ["DEFAULT_TASK", "TASKS", "get_task", "task_name"]
