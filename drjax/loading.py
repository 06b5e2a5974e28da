"""Loading what training made, whatever its task: a model and its params for inference, the
check that a checkpoint holds the model a config describes, and the backbone a refiner saw.

drjax.checkpoints reads and writes workdirs and knows no task; this module adds the task
(drjax.tasks) and the shipped refiner weights (drjax.models.pretrained) on top of it.
"""

from __future__ import annotations

import pathlib

from drjax import checkpoints, tasks
from drjax.errors import CheckpointError
from drjax.models import pretrained


def require_same_model(saved_config, config, *, where) -> None:
    """CheckpointError naming the task or the differing model keys if the two configs describe
    different models (a key one config lacks means its task's default value)."""
    saved_task, task = tasks.task_name(saved_config), tasks.task_name(config)
    if saved_task != task:
        raise CheckpointError(f"{where}: holds a checkpoint of task {saved_task!r}, not "
                              f"{task!r}; use another workdir or the saved config")
    checkpoints.require_same_model_section(
        saved_config.model, config.model, defaults=tasks.get_task(task).model_defaults(),
        where=where)


def restore_params(workdir, *, sharding=None, config=None, step: int | None = None):
    """checkpoints.restore_params, after checking (with `config`) that `workdir` holds the model
    `config` describes."""
    if config is not None:
        require_same_model(checkpoints.read_config(workdir), config, where=str(workdir))
    return checkpoints.restore_params(workdir, sharding=sharding, step=step)


def build_model(config):
    """The model `config` trains: its task's model from config.model."""
    return tasks.get_task(tasks.task_name(config)).build_model(config.model)


def load_for_inference(workdir):
    """(model, params, config) from the latest checkpoint in `workdir`, on the first local
    device; or from refiner weights ("shipped": the pretrained refiner drjax ships, or a
    weights folder, drjax.models.pretrained)."""
    folder = pretrained.resolve(workdir)
    if folder is not None:
        return pretrained.load_for_inference(folder)
    params, config = checkpoints.restore_params(workdir)
    return build_model(config), params, config


def read_backbone_record(source) -> dict | None:
    """The backbone a refiner was trained on: from a training workdir's backbone.json
    (checkpoints.write_backbone_record) or from refiner weights' manifest ("shipped" or a
    weights folder); None for a checkpoint written before drjax recorded it."""
    folder = pretrained.resolve(source)
    if folder is not None:
        return pretrained.read_manifest(folder).get("backbone")
    return checkpoints.read_backbone_record(pathlib.Path(source))


__all__ = ["build_model", "load_for_inference", "read_backbone_record", "require_same_model",
           "restore_params"]
