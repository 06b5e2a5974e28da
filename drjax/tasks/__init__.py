"""What the one trainer can train: a task is a model, its loss and its held-out scores.

`drjax.train` runs any task the same way (jitted sharded step, optax, Orbax checkpoints, metrics
files, progress bar); `config.task` picks one:
- "refiner" (the default, and what a config without the key means): the DR network on top of a
  backbone's disparity (drjax.tasks.refiner);
- "backbone": the learned stereo network that produces such a disparity (drjax.tasks.backbone).
"""

from __future__ import annotations

from drjax.errors import ConfigError

TASKS = ("refiner", "backbone")
DEFAULT_TASK = "refiner"


def task_name(config) -> str:
    """config.task, "refiner" when the config predates the key; ConfigError if unknown."""
    name = config.get("task", DEFAULT_TASK) if hasattr(config, "get") else DEFAULT_TASK
    name = name or DEFAULT_TASK
    if name not in TASKS:
        raise ConfigError(f"config.task must be one of {TASKS}, got {name!r}")
    return name


def get_task(config):
    """The task module `config.task` names (drjax.tasks.refiner or drjax.tasks.backbone)."""
    name = task_name(config)
    if name == "backbone":
        from drjax.tasks import backbone

        return backbone
    from drjax.tasks import refiner

    return refiner


__all__ = ["DEFAULT_TASK", "TASKS", "get_task", "task_name"]
