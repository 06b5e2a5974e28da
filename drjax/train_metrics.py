"""What a batch of refined depth scores: the training loss and the metrics logged beside it.

Pure functions of (model outputs, batch); the held-out evaluation after training also lives here
so that training and evaluation count exactly the same pixels.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from drjax import geometry, losses, metrics

# Keys of a training batch (drjax.data.pipeline.make_train_iterator) the train step reads.
BATCH_KEYS = (
    "left", "right", "disparity_backbone", "backbone_valid", "disparity_gt", "depth_gt", "valid",
    "focal", "baseline", "doffs", "max_disparity",
)
# An upper bound for evaluation_mask's static check; the per-image bound is applied after.
_NO_DISPARITY_BOUND = 1e9


def example_batch(crop_size, batch_size: int = 1) -> dict:
    """Zeros shaped like a refiner training batch (for init and shape inference)."""
    height, width = (int(v) for v in crop_size)
    image = np.zeros((batch_size, height, width, 3), np.float32)
    plane = np.zeros((batch_size, height, width), np.float32)
    scalar = np.ones((batch_size,), np.float32)
    batch = {key: plane for key in BATCH_KEYS}
    batch.update(left=image, right=image, focal=scalar, baseline=scalar, doffs=0 * scalar,
                 max_disparity=scalar)
    return batch


def model_inputs(batch: Mapping) -> dict:
    """The DepthRefiner arguments in a batch (B, H, W, ...) as keyword arguments."""
    return dict(
        left=batch["left"], right=batch["right"], disparity_backbone=batch["disparity_backbone"],
        focal=batch["focal"], baseline=batch["baseline"], doffs=batch["doffs"],
        backbone_valid=batch.get("backbone_valid"),
    )


def training_mask(batch: Mapping, *, max_depth: float) -> jax.Array:
    """(B, H, W) pixels scored: ground truth known, depth <= max_depth metres, disparity below
    each image's backbone max_disparity (px)."""
    mask = losses.evaluation_mask(
        batch["depth_gt"], batch["disparity_gt"], max_depth=max_depth,
        max_disparity=_NO_DISPARITY_BOUND,
    )
    below = batch["disparity_gt"] < jnp.reshape(batch["max_disparity"], (-1, 1, 1))
    return mask & below & (batch["valid"] > 0)


# Share of the depth weight in the pixel weights (1 - share) + share * Z_a / mean(Z_a).
LOSS_WEIGHTINGS = {"none": 0.0, "balanced": 0.5, "depth": 1.0}


def depth_weighted_relative_loss(residual, depth_backbone, depth_gt, mask, *,
                                 depth_share: float = 1.0) -> jax.Array:
    """The relative loss with pixel weights (1 - s) + s Z_a / (per-image mean Z_a), s =
    `depth_share` (arrays (B, H, W)).

    |(Z_gt - Z_a)/Z_a - f| * Z_a / mean(Z_a) = |Z_gt - Z| / mean(Z_a): the depth error the
    evaluation counts, in units of the image's mean depth, so it stays scale-invariant
    (calibration-equivariant) while far pixels, which carry most of the error in metres, count
    as much as they do there. With s = 1 near pixels (large disparities) count little, which
    lets the EPE grow; s = 0.5 ("balanced") keeps half of the paper's relative loss.
    """
    usable = mask & (depth_backbone > 0)
    safe = jnp.where(usable, depth_backbone, 1.0)
    scale = losses.masked_mean(safe, usable, axis=(-2, -1))[..., None, None]
    weights = jnp.where(usable, (1 - depth_share) + depth_share * safe / jnp.maximum(scale, 1e-6),
                        0.0)
    target = (depth_gt - safe) / safe
    return losses.masked_mean(jnp.abs(target - residual), weights)


def score(outputs: Mapping, batch: Mapping, *, mode: str, max_depth: float,
          loss_weighting: str = "none") -> dict:
    """Loss, depth error (m) and EPE (px) of the refined depth, means over the batch's images.

    Args:
      outputs: DepthRefiner outputs, "depth", "residual", "depth_backbone" (B, H, W).
      batch: the batch they came from.
      mode: the refinement mode (which loss trains the residual).
      max_depth: farthest depth scored, metres.
      loss_weighting: "none" (the paper), "balanced" or "depth" (multiplicative only; see
        `depth_weighted_relative_loss`).
    """
    mask = training_mask(batch, max_depth=max_depth)
    if loss_weighting != "none" and mode == "multiplicative":
        loss = depth_weighted_relative_loss(
            outputs["residual"], outputs["depth_backbone"], batch["depth_gt"], mask,
            depth_share=LOSS_WEIGHTINGS[loss_weighting])
    else:
        loss = losses.depth_loss(
            outputs["residual"], outputs["depth_backbone"], batch["depth_gt"], mask, mode=mode
        )
    per_image = lambda v: jnp.reshape(v, (-1, 1, 1))  # noqa: E731
    disparity = geometry.depth_to_disparity(
        outputs["depth"], focal=per_image(batch["focal"]), baseline=per_image(batch["baseline"]),
        doffs=per_image(batch["doffs"]),
    )
    return {
        "loss": loss,
        "depth_error": jnp.mean(metrics.depth_error(outputs["depth"], batch["depth_gt"], mask)),
        "epe": jnp.mean(metrics.end_point_error(disparity, batch["disparity_gt"], mask)),
    }


def _example_to_batch(example: Mapping) -> dict:
    batch = {}
    for key in BATCH_KEYS:
        value = np.asarray(example[key]) if key in example else None
        if value is None:
            continue
        if key in ("left", "right"):
            value = value.astype(np.float32) / (255.0 if value.dtype == np.uint8 else 1.0)
        batch[key] = value.astype(np.float32)[None]
    return batch


@functools.lru_cache(maxsize=8)
def _heldout_scores(model, max_depth: float):
    def both(params, batch):
        outputs = model.apply({"params": params}, **model_inputs(batch))
        # The backbone as it came (no clamp): what the refinement has to beat.
        per_image = lambda v: jnp.reshape(v, (-1, 1, 1))  # noqa: E731
        raw = geometry.disparity_to_depth(
            batch["disparity_backbone"], focal=per_image(batch["focal"]),
            baseline=per_image(batch["baseline"]), doffs=per_image(batch["doffs"]),
        )
        identity = {"depth": raw, "depth_backbone": raw, "residual": jnp.zeros_like(raw)}
        refined = score(outputs, batch, mode=model.mode, max_depth=max_depth)
        backbone = score(identity, batch, mode=model.mode, max_depth=max_depth)
        return {**refined, **{f"{k}_backbone": v for k, v in backbone.items()}}

    return jax.jit(both)


def evaluate_heldout(
    model, params, examples: Iterable[Mapping], *, max_depth: float, max_examples: int
) -> dict:
    """Mean per-image loss, depth error and EPE of the refined depth and of the backbone alone
    (identity refinement, keys suffixed "_backbone") over up to `max_examples` full-size
    examples (drjax.data.pipeline.iterate_examples)."""
    both = _heldout_scores(model, max_depth)
    totals: dict[str, float] = {}
    count = 0
    for example in examples:
        if count >= max_examples:
            break
        for name, value in jax.device_get(both(params, _example_to_batch(example))).items():
            totals[name] = totals.get(name, 0.0) + float(value)
        count += 1
    result = {name: total / max(count, 1) for name, total in totals.items()}
    result["num_examples"] = count
    return result
