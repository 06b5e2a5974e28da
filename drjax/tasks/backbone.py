"""The "backbone" task: the learned stereo network (drjax.backbones.stereo_net.DrStereo).

Trained on prepared data sets like the refiner (it reads left, right and the ground truth; a
backbone disparity in the shards, e.g. SGBM's, is only scored beside it), with smooth L1 on
disparity or on depth plus a cross-entropy term (drjax.backbones.objectives), and photometric
augmentation inside the jitted step.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib

import flax
import jax
import jax.numpy as jnp
import numpy as np

from drjax import checkpoints, configuration, geometry, losses, metrics
from drjax.backbones import learned, objectives
from drjax.backbones.objectives import LOSS_REDUCTIONS, LOSS_TYPES
from drjax.errors import CheckpointError, ConfigError

NAME = "backbone"
MODEL_KEYS = learned.MODEL_KEYS
BATCH_KEYS = ("left", "right", "disparity_gt", "depth_gt", "valid", "focal", "baseline", "doffs")
# A shard's own backbone disparity, scored beside the network when present.
REFERENCE_KEY = "disparity_backbone"


build_model = learned.build_model
model_defaults = learned.model_defaults


def example_batch(crop_size, batch_size: int = 1) -> dict:
    height, width = (int(v) for v in crop_size)
    image = np.zeros((batch_size, height, width, 3), np.float32)
    plane = np.zeros((batch_size, height, width), np.float32)
    scalar = np.ones((batch_size,), np.float32)
    return dict(left=image, right=image, disparity_gt=plane, depth_gt=plane, valid=plane,
                focal=scalar, baseline=scalar, doffs=0 * scalar)


def init_params(model, key, batch):
    return model.init(key, batch["left"], batch["right"])["params"]


def scored_mask(batch, *, max_disparity: float, max_depth: float | None = None) -> jax.Array:
    """(B, H, W) pixels trained on or scored: ground truth known, 0 < d_gt < max_disparity (px),
    and depth <= max_depth (m) when given (the evaluation protocol)."""
    disparity = batch["disparity_gt"]
    mask = (batch["valid"] > 0) & (disparity > 0) & (disparity < max_disparity)
    mask = mask & jnp.isfinite(disparity)
    if max_depth is not None:
        mask = mask & (batch["depth_gt"] > 0) & (batch["depth_gt"] <= max_depth)
    return mask


def disparity_scores(disparity, batch, mask) -> dict:
    """Per-batch means of EPE (px), D1-1px and D1-3px (fractions) and depth error (m)."""
    per_image = lambda v: jnp.reshape(v, (-1, 1, 1))  # noqa: E731
    depth = geometry.disparity_to_depth(
        jnp.maximum(disparity, 1e-3), focal=per_image(batch["focal"]),
        baseline=per_image(batch["baseline"]), doffs=per_image(batch["doffs"]))
    gt = batch["disparity_gt"]
    return {
        "epe": jnp.mean(metrics.end_point_error(disparity, gt, mask)),
        "d1_1px": jnp.mean(metrics.bad_pixel_rate(disparity, gt, mask, threshold=1.0)),
        "d1_3px": jnp.mean(metrics.bad_pixel_rate(disparity, gt, mask, threshold=3.0)),
        "depth_error": jnp.mean(metrics.depth_error(depth, batch["depth_gt"], mask)),
    }


@dataclasses.dataclass(frozen=True)
class Objective:
    """The backbone's loss on a batch, photometric augmentation included:
    (loss, {"loss", "epe", "d1_1px", "d1_3px", "depth_error"})."""

    loss_type: str = "disparity"
    cross_entropy_weight: float = 0.1
    augment_strength: float = 1.0
    max_depth: float = 100.0
    out_of_view_weight: float = 1.0
    occluded_weight: float = 1.0
    loss_reduction: str = "pixel"

    def __call__(self, model, params, batch, rng):
        left, right = batch["left"], batch["right"]
        if self.augment_strength > 0:
            left, right = objectives.photometric_augment(rng, left, right,
                                                         strength=self.augment_strength)
        outputs = model.apply({"params": params}, left, right)
        mask = scored_mask(batch, max_disparity=model.max_disparity,
                           max_depth=self.max_depth if self.loss_type == "depth" else None)
        loss = objectives.stereo_loss(outputs, batch, mask, loss_type=self.loss_type,
                                      ce_weight=self.cross_entropy_weight,
                                      out_of_view_weight=self.out_of_view_weight,
                                      occluded_weight=self.occluded_weight,
                                      reduction=self.loss_reduction)
        scores = disparity_scores(outputs["disparity"], batch, mask)
        return loss, {"loss": loss, **scores}


def make_objective(config) -> Objective:
    train = config.train
    loss_type = str(train.get("backbone_loss", "disparity"))
    if loss_type not in LOSS_TYPES:
        raise ConfigError(f"config.train.backbone_loss must be one of {LOSS_TYPES}, got "
                          f"{loss_type!r}")
    weight = float(train.get("cross_entropy_weight", 0.1))
    strength = float(train.get("augment_strength", 1.0))
    if weight < 0 or strength < 0:
        raise ConfigError("config.train.cross_entropy_weight and augment_strength must be >= 0")
    out_of_view_weight = float(train.get("out_of_view_weight", 1.0))
    if not out_of_view_weight > 0:
        raise ConfigError("config.train.out_of_view_weight must be > 0 (1 weighs out-of-view "
                          f"pixels like the others), got {out_of_view_weight}")
    occluded_weight = float(train.get("occluded_weight", 1.0))
    if not occluded_weight > 0:
        raise ConfigError("config.train.occluded_weight must be > 0 (1 weighs occluded pixels "
                          f"like the others), got {occluded_weight}")
    reduction = str(train.get("loss_reduction", "pixel"))
    if reduction not in LOSS_REDUCTIONS:
        raise ConfigError(f"config.train.loss_reduction must be one of {LOSS_REDUCTIONS}, got "
                          f"{reduction!r}")
    return Objective(loss_type=loss_type, cross_entropy_weight=weight, augment_strength=strength,
                     max_depth=float(train.max_depth), out_of_view_weight=out_of_view_weight,
                     occluded_weight=occluded_weight, loss_reduction=reduction)


def required_batch_keys(config) -> set:
    return set(BATCH_KEYS)


def _to_batch(example) -> dict:
    batch = {}
    for key in BATCH_KEYS + (REFERENCE_KEY,):
        if key not in example:
            continue
        value = np.asarray(example[key])
        if key in ("left", "right"):
            value = value.astype(np.float32) / (255.0 if value.dtype == np.uint8 else 1.0)
        batch[key] = value.astype(np.float32)[None]
    return batch


@functools.lru_cache(maxsize=8)
def _heldout_scores(model, max_depth: float, with_reference: bool):
    def score(params, batch):
        mask = scored_mask(batch, max_disparity=model.max_disparity, max_depth=max_depth)
        mask = losses.evaluation_mask(batch["depth_gt"], batch["disparity_gt"],
                                      max_depth=max_depth, max_disparity=1e9) & mask
        disparity = model.apply({"params": params}, batch["left"], batch["right"])["disparity"]
        result = disparity_scores(disparity, batch, mask)
        if with_reference:
            reference = disparity_scores(batch[REFERENCE_KEY], batch, mask)
            result.update({f"{k}_backbone": v for k, v in reference.items()})
        return result

    return jax.jit(score)


def evaluate_heldout(model, params, examples, config) -> dict:
    """Mean per-image EPE, D1-1px, D1-3px and depth error (depth <= config.train.max_depth) of
    the network on up to config.eval.max_examples full-size examples, and of the data set's own
    backbone disparity (keys suffixed "_backbone") when the examples carry one."""
    max_depth, limit = float(config.train.max_depth), int(config.eval.max_examples)
    totals: dict[str, float] = {}
    count = 0
    for example in examples:
        if count >= limit:
            break
        batch = _to_batch(example)
        score = _heldout_scores(model, max_depth, REFERENCE_KEY in batch)
        for name, value in jax.device_get(score(params, batch)).items():
            totals[name] = totals.get(name, 0.0) + float(value)
        count += 1
    result = {name: total / max(count, 1) for name, total in totals.items()}
    result["num_examples"] = count
    return result


SHIPPED = "shipped"  # config.train.init_from naming the weights shipped with drjax


def _weights_folder(init_from) -> pathlib.Path | None:
    """The backbone weights folder config.train.init_from names ("shipped" or a folder with a
    manifest.json); None when it names anything else (a training workdir)."""
    if str(init_from) == SHIPPED:
        return learned.WEIGHTS_DIR
    folder = pathlib.Path(str(init_from))
    return folder if (folder / learned.MANIFEST_NAME).is_file() else None


def init_manifest(init_from) -> dict | None:
    """The manifest of the backbone weights config.train.init_from names ("shipped" or a weights
    folder), as it is now; None when it names a training workdir."""
    folder = _weights_folder(init_from)
    return None if folder is None else learned._read_manifest(folder)


def pretrained_params(init_from, model_config):
    """The params to fine-tune from when config.train.init_from names backbone weights ("shipped"
    or a weights folder with manifest.json), from drjax.backbones.learned.load, or a training
    workdir of a smaller DrStereo that grows into `model_config` (GROWABLE); None when it names
    anything else (a workdir of the same model, restored by the trainer as for every task).

    CheckpointError naming both model configs when the weights are of another DrStereo than
    `model_config` (config.model) describes.
    """
    shipped = str(init_from) == SHIPPED
    folder = pathlib.Path(str(init_from))
    if _weights_folder(init_from) is not None:
        _, params, manifest = learned.load(None if shipped else init_from)
        saved_model = manifest["model"]
        where = learned.WEIGHTS_DIR if shipped else init_from
        what, whose = "weights", "the weights'"
    elif (folder / checkpoints.CONFIG_NAME).is_file():
        saved_config = checkpoints.read_config(folder)
        if configuration.task_name(saved_config) != NAME:
            return None  # the trainer names the task mismatch
        saved_model, params, where = saved_config.model, None, init_from
        what, whose = "a checkpoint", "the checkpoint's"
    else:
        return None
    saved, wanted = _normalised_model(saved_model), _normalised_model(model_config)
    differing = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
    keys = [k for k in differing if k not in PARAMETER_FREE]
    if differing and not keys:  # the same parameters, run another way
        return params if params is not None else checkpoints.restore_params(folder)[0]
    if keys and all(_grows(k, saved, wanted) for k in keys):
        if params is None:
            params, _ = checkpoints.restore_params(folder)
        return grow_params(params, build_model(model_config))
    if keys:
        raise CheckpointError(
            f"{where}: config.train.init_from holds {what} of another model (differing "
            f"{', '.join(f'model.{k}' for k in keys)}): {whose} model {saved} vs "
            f"config.model {wanted}")
    return params


# Model keys whose value here adds to a network that weights trained without it can start from,
# computing exactly the old network's function: new kernel inputs start at zero
# (in_view_channels), a new module's output layer starts at zero (context_refine,
# stacked_aggregation, edge_refine). Keys that only shape such an addition (context_widths,
# edge_refine_width) may differ when the addition is being made.
GROWABLE = {"in_view_channels": True, "context_refine": True, "stacked_aggregation": True,
            "edge_refine": True}
SHAPES_AN_ADDITION = {"context_widths": "context_refine", "edge_refine_width": "edge_refine"}
# Model keys that change how the network runs but not its parameters: weights fine-tune into
# any value of them as they are.
PARAMETER_FREE = frozenset({"mode_window", "mode_threshold"})


def _grows(key, saved, wanted) -> bool:
    if key in GROWABLE:
        return wanted[key] == GROWABLE[key]
    added = SHAPES_AN_ADDITION.get(key)
    return added is not None and not saved[added] and wanted[added]


def grow_params(params, model, seed: int = 0):
    """`params` of a DrStereo without the GROWABLE additions, grown to `model`'s parameters.

    A parameter whose shape grew (only input axes do: extra channels appended last) keeps its
    values in the leading slice and zeros elsewhere; a module the old network lacks gets its
    fresh initialisation (PRNG `seed`); every other parameter is copied.
    """
    def grow(old, new):
        old = np.asarray(old)
        if old.shape == new.shape:
            return old
        if old.ndim != new.ndim or any(o > n for o, n in zip(old.shape, new.shape, strict=True)):
            raise CheckpointError(f"cannot grow a parameter of shape {old.shape} to {new.shape}")
        grown = np.zeros(new.shape, old.dtype)
        grown[tuple(slice(0, size) for size in old.shape)] = old
        return grown

    size = (1, 64, 64, 3)
    fresh = model.init(jax.random.key(seed), jnp.zeros(size), jnp.zeros(size))["params"]
    old = flax.traverse_util.flatten_dict(flax.core.unfreeze(params))
    new = flax.traverse_util.flatten_dict(flax.core.unfreeze(fresh))
    missing = sorted(set(old) - set(new))
    if missing:
        raise CheckpointError(f"cannot grow: the new model lacks parameters {missing[:3]}")
    grown = {path: grow(old[path], np.asarray(value)) if path in old else np.asarray(value)
             for path, value in new.items()}
    return flax.traverse_util.unflatten_dict(grown)


def _normalised_model(values) -> dict:
    """A model config as plain JSON values (tuples as lists), defaults filled in."""
    values = {**model_defaults(), **learned.config_values(values)}
    return json.loads(json.dumps(values, default=list))
