"""The refinement rule, its training losses and the evaluation mask (all pure)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from drjax import _checks

# "additive" rescales f by the image's typical depth (calibration-equivariant); the paper's
# naive additive (f in metres as the network outputs it) is "additive_naive".
REFINEMENT_MODES = ("multiplicative", "additive", "additive_naive")


def refine_depth(
    depth_backbone: ArrayLike, residual: ArrayLike, *, mode: str = "multiplicative"
) -> jax.Array:
    """Applies the network's residual to the backbone depth.

    Args:
      depth_backbone: (...) backbone depth Z_a, metres.
      residual: (...) network output f; unitless for "multiplicative", metres for "additive".
      mode: "multiplicative" (the paper: Z = Z_a + f * Z_a), or "additive" / "additive_naive"
        (Z = Z_a + f).

    Returns:
      (...) refined depth Z in metres.
    """
    if mode not in REFINEMENT_MODES:
        raise ValueError(f"mode must be one of {REFINEMENT_MODES}, got {mode!r}")
    _checks.require_same_shape(("depth_backbone", "residual"), (depth_backbone, residual))
    depth_backbone = jnp.asarray(depth_backbone)
    residual = jnp.asarray(residual)
    if mode == "multiplicative":
        return depth_backbone + residual * depth_backbone
    return depth_backbone + residual


def masked_mean(values: ArrayLike, valid: ArrayLike, axis=None) -> jax.Array:
    """Mean of `values` over pixels where `valid` is non-zero; 0 (not NaN) for an empty mask."""
    values = jnp.asarray(values)
    weights = jnp.asarray(valid).astype(values.dtype)
    total = jnp.sum(jnp.where(weights > 0, values, 0.0) * weights, axis=axis)
    count = jnp.sum(weights, axis=axis)
    return total / jnp.maximum(count, 1.0)


def _check_loss_inputs(residual, depth_backbone, depth_gt, valid) -> None:
    _checks.require_same_shape(
        ("residual", "depth_backbone", "depth_gt", "valid"),
        (residual, depth_backbone, depth_gt, valid),
    )


def relative_depth_loss(
    residual: ArrayLike, depth_backbone: ArrayLike, depth_gt: ArrayLike, valid: ArrayLike
) -> jax.Array:
    """The range-invariant loss: mean over valid pixels of |(Z_gt - Z_a)/Z_a - f|.

    Args:
      residual: (...) multiplicative residual f (unitless).
      depth_backbone: (...) backbone depth Z_a, metres; pixels with Z_a <= 0 are ignored.
      depth_gt: (...) ground-truth depth, metres.
      valid: (...) mask (bool or 0/1) of pixels to count, e.g. `evaluation_mask`.

    Returns:
      Scalar loss; 0 for an empty mask. Invariant to scaling all depths by one factor.
    """
    _check_loss_inputs(residual, depth_backbone, depth_gt, valid)
    depth_backbone = jnp.asarray(depth_backbone)
    usable = jnp.asarray(valid).astype(bool) & (depth_backbone > 0)
    safe_backbone = jnp.where(usable, depth_backbone, 1.0)
    target = (jnp.asarray(depth_gt) - safe_backbone) / safe_backbone
    return masked_mean(jnp.abs(target - jnp.asarray(residual)), usable)


def additive_depth_loss(
    residual: ArrayLike, depth_backbone: ArrayLike, depth_gt: ArrayLike, valid: ArrayLike
) -> jax.Array:
    """The additive ablation: mean over valid pixels of |Z_gt - (Z_a + f)|, metres.

    Args and Returns as `relative_depth_loss`, with the residual f in metres.
    """
    _check_loss_inputs(residual, depth_backbone, depth_gt, valid)
    refined = jnp.asarray(depth_backbone) + jnp.asarray(residual)
    return masked_mean(jnp.abs(jnp.asarray(depth_gt) - refined), valid)


def depth_loss(
    residual: ArrayLike,
    depth_backbone: ArrayLike,
    depth_gt: ArrayLike,
    valid: ArrayLike,
    *,
    mode: str = "multiplicative",
) -> jax.Array:
    """The loss that trains `mode`'s residual: relative for multiplicative, L1 for additive."""
    if mode not in REFINEMENT_MODES:
        raise ValueError(f"mode must be one of {REFINEMENT_MODES}, got {mode!r}")
    loss = relative_depth_loss if mode == "multiplicative" else additive_depth_loss
    return loss(residual, depth_backbone, depth_gt, valid)


def evaluation_mask(
    depth_gt: ArrayLike,
    disparity_gt: ArrayLike,
    *,
    max_depth: float = 100.0,
    max_disparity: float = 192.0,
) -> jax.Array:
    """The paper's protocol: ground truth defined, disparity below the backbone's max, Z <= 100 m.

    Args:
      depth_gt: (...) ground-truth depth, metres; 0, negative or non-finite means unknown.
      disparity_gt: (...) ground-truth disparity, pixels.
      max_depth: farthest depth counted, metres.
      max_disparity: the backbone's maximum disparity, pixels (pixels at or above are dropped).

    Returns:
      (...) boolean mask.
    """
    _checks.require_same_shape(("depth_gt", "disparity_gt"), (depth_gt, disparity_gt))
    _checks.require_positive_number("max_depth", max_depth)
    _checks.require_positive_number("max_disparity", max_disparity)
    depth_gt = jnp.asarray(depth_gt)
    disparity_gt = jnp.asarray(disparity_gt)
    return (
        jnp.isfinite(depth_gt)
        & jnp.isfinite(disparity_gt)
        & (depth_gt > 0)
        & (disparity_gt > 0)
        & (depth_gt <= max_depth)
        & (disparity_gt < max_disparity)
    )
