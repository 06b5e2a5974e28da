"""Refiner weights to fine-tune from: the pretrained refiner shipped with drjax, or a folder.

The shipped refiner (drjax/models/weights/) is the paper's network (configs/synthetic_paper.py)
trained by `bash launch/pretrain_refiner.sh` on the learned backbone's disparities over
synthetic scenes of a seed of their own (neither the backbone's training scenes nor the demo's),
so that `drjax demo` fine-tunes a refiner that has already seen thousands of steps of the
backbone's errors instead of starting from random weights on 2 CPU cores. Its manifest says
what made it: the command, config, steps, wall time, machine, data seed, the backbone.
"""

from __future__ import annotations

import json
import pathlib

import jax
import numpy as np

from drjax import checkpoints, configuration, lineage, train_metrics, weights_folder
from drjax.errors import CheckpointError
from drjax.models import build_model, model_defaults

WEIGHTS_DIR = pathlib.Path(__file__).parent / "weights"
SHIPPED = "shipped"  # config.train.init_from naming the refiner weights shipped with drjax
ARCHITECTURE = "DepthRefiner"
REINSTALL_HINT = ("reinstall drjax (pip install --force-reinstall drjax) or retrain them with "
                  "`bash launch/pretrain_refiner.sh`")


def resolve(init_from) -> pathlib.Path | None:
    """The weights folder that config.train.init_from names ("shipped" or a folder with a
    manifest.json), or None when it names a training workdir."""
    if str(init_from) == SHIPPED:
        if not weights_folder.is_weights_folder(WEIGHTS_DIR):
            raise CheckpointError(f"{WEIGHTS_DIR}: the shipped refiner weights are missing (a "
                                  f"broken install); {REINSTALL_HINT}")
        return WEIGHTS_DIR
    path = pathlib.Path(init_from).expanduser()
    return path if weights_folder.is_weights_folder(path) else None


def read_manifest(folder) -> dict:
    return weights_folder.read_manifest(folder, architecture=ARCHITECTURE, what="refiner")


def _template(model) -> dict:
    batch = train_metrics.example_batch((64, 64))
    shapes = jax.eval_shape(
        lambda: model.init(jax.random.key(0), **train_metrics.model_inputs(batch))["params"])
    return jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)


def load_params(folder, model_config):
    """The refiner params in weights `folder`, checked against `model_config` (the config
    that fine-tunes them): CheckpointError naming the differing model keys."""
    manifest = read_manifest(folder)
    checkpoints.require_same_model_section(manifest["model"], model_config,
                                           defaults=model_defaults(), where=str(folder))
    model = build_model(manifest["model"])
    return weights_folder.read_params(folder, _template(model), architecture=ARCHITECTURE,
                                      what="refiner")


def load_for_inference(folder):
    """(DepthRefiner, params on the first local device, config) from weights `folder`; the
    config is the one the weights were trained with (its model only, for older manifests)."""
    manifest = read_manifest(folder)
    saved = manifest.get("config") or {"task": "refiner", "model": manifest["model"]}
    config = configuration.from_json(json.dumps(saved))
    params = load_params(folder, manifest["model"])
    params = jax.device_put(params, jax.local_devices()[0])
    return build_model(manifest["model"]), params, config


def package(workdir, out_dir, *, extra: dict | None = None, step: int | None = None
            ) -> pathlib.Path:
    """Writes the latest checkpoint (or the kept one of `step`; InputError naming the kept
    steps when there is none of it) of a refiner training `workdir` as a weights folder, with
    its config, the backbone it was trained on (backbone.json) and `extra` in the manifest
    (with extra["init_from"], the stages it was fine-tuned from, nested or a flat list, also
    total_steps). Absolute paths in the manifest's provenance are written relative
    (weights_folder.portable); the backbone record keeps its checkpoint's path, which `drjax
    infer` loads (its data_dir, provenance only, is written relative too)."""
    saved = checkpoints.read_config(workdir)
    if configuration.task_name(saved) != "refiner":
        raise CheckpointError(f"{workdir}: holds a checkpoint of task "
                              f"{configuration.task_name(saved)!r}, not a refiner")
    step = checkpoints.chosen_step(workdir, step)
    params, _ = checkpoints.restore_params(workdir, step=step)
    manifest = {
        "architecture": ARCHITECTURE, "model": saved.model.to_dict(), "config": saved.to_dict(),
        "backbone": checkpoints.read_backbone_record(workdir), "steps": step,
        "planned_steps": int(saved.train.steps), **(extra or {})}
    previous = lineage.previous_total_steps(manifest.get("init_from"))
    if previous is not None:
        manifest["total_steps"] = step + previous  # every stage's steps
    run_area = pathlib.Path(workdir).absolute().parent
    backbone = manifest.pop("backbone")  # kept as recorded: `drjax infer` loads it from there
    if backbone and backbone.get("data_dir"):  # only where it was trained: no machine folder
        backbone = {**backbone, "data_dir": weights_folder.portable(backbone["data_dir"],
                                                                    run_area=run_area)}
    return weights_folder.write(out_dir, params, {
        "backbone": backbone, **weights_folder.portable(manifest, run_area=run_area)})


def training_steps(manifest) -> int:
    """All the steps that made the weights: every stage's (total_steps) or their own."""
    return int(manifest.get("total_steps") or manifest.get("steps") or 0)
