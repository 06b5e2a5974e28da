"""Shading images of depth maps, the paper's Fig. 1 visualisation (pure).

A shading image S = (||grad Z|| + eps)^-1 is bright where the depth surface is smooth and dark at
depth edges and noise, so it shows at a glance whether a depth map has crisp object boundaries and
clean flat surfaces, which a colour-mapped depth image hides at far range.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from drjax import _checks


def depth_gradient_magnitude(depth: ArrayLike) -> jax.Array:
    """Euclidean norm of the image-plane depth gradient, metres per pixel.

    Central differences inside the image, one-sided at the borders.

    Args:
      depth: (..., H, W) depth in metres, H and W at least 2.

    Returns:
      (..., H, W) ||grad Z|| in metres per pixel.
    """
    shape = _checks.require_min_rank("depth", depth, 2, "(..., H, W)")
    if shape[-2] < 2 or shape[-1] < 2:
        raise ValueError(f"depth must be at least 2x2 pixels, got shape {shape}")
    depth = jnp.asarray(depth, dtype=jnp.result_type(depth, float))
    d_row, d_col = jnp.gradient(depth, axis=(-2, -1))
    return jnp.sqrt(d_row**2 + d_col**2)


def shading_image(depth: ArrayLike, *, epsilon: float = 0.05) -> jax.Array:
    """The shading image (||grad Z|| + epsilon)^-1 of a depth map.

    Args:
      depth: (..., H, W) depth in metres.
      epsilon: metres per pixel added to the gradient norm; bounds the image by 1/epsilon on
        flat surfaces, so it sets which slopes still look smooth.

    Returns:
      (..., H, W) shading in pixels per metre, in (0, 1/epsilon].
    """
    _checks.require_positive_number("epsilon", epsilon)
    return 1.0 / (depth_gradient_magnitude(depth) + epsilon)


def normalize_for_display(
    images: ArrayLike, *, lower_percentile: float = 1.0, upper_percentile: float = 99.0
) -> jax.Array:
    """Maps images to [0, 1] with one shared percentile stretch.

    All images in `images` share the same stretch so that two shading images of one scene (say,
    backbone and refined) can be compared by brightness.

    Args:
      images: (..., H, W) any real values; non-finite values map to 0.
      lower_percentile, upper_percentile: percentiles (0-100) mapped to 0 and 1.

    Returns:
      (..., H, W) float values in [0, 1].
    """
    if not 0.0 <= lower_percentile < upper_percentile <= 100.0:
        raise ValueError(
            "need 0 <= lower_percentile < upper_percentile <= 100, got "
            f"{lower_percentile!r}, {upper_percentile!r}"
        )
    images = jnp.asarray(images, dtype=jnp.result_type(images, float))
    finite = jnp.isfinite(images)
    values = jnp.where(finite, images, jnp.nan)
    low = jnp.nanpercentile(values, lower_percentile)
    high = jnp.nanpercentile(values, upper_percentile)
    span = jnp.where(high > low, high - low, 1.0)
    return jnp.where(finite, jnp.clip((images - low) / span, 0.0, 1.0), 0.0)
