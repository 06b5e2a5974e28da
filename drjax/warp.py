"""Differentiable bilinear warping of the right image into the left view."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from drjax import _checks


def warp_right_to_left(right: ArrayLike, disparity: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Samples the right image at x - disparity:
    warped[..., y, x, :] = right[..., y, x - d(y, x), :].

    Bilinear along x (rectified images: rows match, so only horizontal interpolation is needed),
    differentiable with respect to both the image and the disparity.

    Args:
      right: (..., H, W, C) right image, any float scale (the output keeps it).
      disparity: (..., H, W) left-view disparity in pixels; leading dims match `right`'s.

    Returns:
      warped: (..., H, W, C) the right image resampled into the left view; 0 where invalid.
      valid: (..., H, W) float 1 where the sample x - d lies inside [0, W - 1], else 0.
    """
    shape = _checks.require_min_rank("right", right, 3, "(..., H, W, C)")
    dshape = _checks.require_min_rank("disparity", disparity, 2, "(..., H, W)")
    if shape[:-1] != dshape:
        raise ValueError(
            f"disparity shape {dshape} must equal right's (..., H, W) = {shape[:-1]}"
        )
    right = jnp.asarray(right, dtype=jnp.result_type(right, float))
    disparity = jnp.asarray(disparity, dtype=right.dtype)
    width = shape[-2]
    columns = jnp.arange(width, dtype=right.dtype)
    source_x = columns - disparity
    valid = (source_x >= 0) & (source_x <= width - 1)

    clamped = jnp.clip(source_x, 0.0, width - 1.0)
    x0 = jnp.floor(clamped)
    weight1 = clamped - x0
    # Where clamping happened the weight is stopped from the clamp, but an in-range sample keeps
    # d(weight)/d(disparity) = -1 so the warp is differentiable in the disparity.
    weight1 = jnp.where(valid, source_x - x0, weight1)
    index0 = x0.astype(jnp.int32)
    index1 = jnp.minimum(index0 + 1, width - 1)
    sample0 = jnp.take_along_axis(right, index0[..., None], axis=-2)
    sample1 = jnp.take_along_axis(right, index1[..., None], axis=-2)
    warped = sample0 * (1.0 - weight1[..., None]) + sample1 * weight1[..., None]
    valid = valid.astype(right.dtype)
    return warped * valid[..., None], valid
