"""Evaluation metrics for depth and disparity (pure).

Each metric takes `(pred, gt, valid)` with arrays of shape (..., H, W) and reduces the last two
axes: it returns one value per image (shape (...)), so a batch gives a vector. The numbers drjax
reports are the mean of per-image values over images (as in the KITTI devkit), which weighs every
image equally whatever its count of valid pixels. An image with no valid pixel gives 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from drjax import _checks
from drjax.losses import masked_mean

_IMAGE_AXES = (-2, -1)


def _prepare(pred, gt, valid):
    _checks.require_min_rank("pred", pred, 2, "(..., H, W)")
    _checks.require_same_shape(("pred", "gt", "valid"), (pred, gt, valid))
    pred = jnp.asarray(pred, dtype=jnp.result_type(pred, float))
    gt = jnp.asarray(gt, dtype=pred.dtype)
    usable = jnp.asarray(valid).astype(bool) & jnp.isfinite(gt) & jnp.isfinite(pred)
    error = jnp.where(usable, jnp.abs(pred - gt), 0.0)
    return error, gt, usable


def depth_error(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike) -> jax.Array:
    """Mean absolute depth error per image, metres. Shapes (..., H, W) -> (...)."""
    error, _, usable = _prepare(pred, gt, valid)
    return masked_mean(error, usable, axis=_IMAGE_AXES)


def end_point_error(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike) -> jax.Array:
    """Mean absolute disparity error (EPE) per image, pixels. Shapes (..., H, W) -> (...)."""
    error, _, usable = _prepare(pred, gt, valid)
    return masked_mean(error, usable, axis=_IMAGE_AXES)


def bad_pixel_rate(
    pred: ArrayLike, gt: ArrayLike, valid: ArrayLike, *, threshold: float
) -> jax.Array:
    """Fraction of valid pixels whose disparity error exceeds `threshold` px (D1-1px, D1-3px).

    Shapes (..., H, W) -> (...); a fraction in [0, 1], not percent.
    """
    _checks.require_positive_number("threshold", threshold)
    error, _, usable = _prepare(pred, gt, valid)
    return masked_mean((error > threshold).astype(error.dtype), usable, axis=_IMAGE_AXES)


def kitti_d1(
    pred: ArrayLike,
    gt: ArrayLike,
    valid: ArrayLike,
    *,
    abs_threshold: float = 3.0,
    rel_threshold: float = 0.05,
) -> jax.Array:
    """KITTI 2015 D1: fraction of pixels with error > 3 px AND > 5 % of the true disparity.

    Shapes (..., H, W) -> (...), a fraction in [0, 1].
    """
    _checks.require_positive_number("abs_threshold", abs_threshold)
    _checks.require_positive_number("rel_threshold", rel_threshold)
    error, gt, usable = _prepare(pred, gt, valid)
    outlier = (error > abs_threshold) & (error > rel_threshold * jnp.abs(gt))
    return masked_mean(outlier.astype(error.dtype), usable, axis=_IMAGE_AXES)


def binned_depth_error(
    depth_pred: ArrayLike,
    depth_gt: ArrayLike,
    valid: ArrayLike,
    *,
    bin_width: float = 1.0,
    max_depth: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median absolute depth error per ground-truth depth bin (the paper's Fig. 2 analysis).

    Pools all valid pixels of all images (a median is not averaged over images). Not jittable:
    the number of bins depends on the data, so it returns numpy arrays.

    Args:
      depth_pred: (...) predicted depth, metres.
      depth_gt: (...) ground-truth depth, metres.
      valid: (...) mask of pixels to count.
      bin_width: bin width in metres.
      max_depth: last bin edge in metres; default the largest valid ground-truth depth.

    Returns:
      centres (B,) bin centres in metres, medians (B,) median absolute error per bin in metres
      (NaN for empty bins), counts (B,) pixels per bin.
    """
    _checks.require_same_shape(("depth_pred", "depth_gt", "valid"), (depth_pred, depth_gt, valid))
    _checks.require_positive_number("bin_width", bin_width)
    pred = np.asarray(depth_pred, dtype=np.float64).ravel()
    gt = np.asarray(depth_gt, dtype=np.float64).ravel()
    keep = np.asarray(valid).astype(bool).ravel() & np.isfinite(gt) & np.isfinite(pred) & (gt > 0)
    pred, gt = pred[keep], gt[keep]
    top = max_depth if max_depth is not None else (gt.max() if gt.size else bin_width)
    num_bins = max(int(np.ceil(top / bin_width)), 1)
    index = np.minimum((gt // bin_width).astype(np.int64), num_bins - 1)
    inside = gt <= num_bins * bin_width
    error = np.abs(pred - gt)[inside]
    index = index[inside]
    counts = np.bincount(index, minlength=num_bins)
    order = np.argsort(index, kind="stable")
    groups = np.split(error[order], np.cumsum(counts)[:-1])
    medians = np.array([np.median(g) if g.size else np.nan for g in groups])
    centres = (np.arange(num_bins) + 0.5) * bin_width
    return centres, medians, counts


def fit_quadratic(
    centres: ArrayLike, errors: ArrayLike, counts: ArrayLike | None = None, *, min_count: int = 1
) -> np.ndarray:
    """Least-squares fit error ~ a z^2 + b z + c to the binned errors; returns (a, b, c).

    Bins with fewer than `min_count` pixels or a NaN error are left out. Needs three bins.
    """
    centres = np.asarray(centres, dtype=np.float64)
    errors = np.asarray(errors, dtype=np.float64)
    keep = np.isfinite(errors)
    if counts is not None:
        keep &= np.asarray(counts) >= min_count
    if keep.sum() < 3:
        raise ValueError(f"fit_quadratic needs at least 3 non-empty bins, got {int(keep.sum())}")
    return np.polyfit(centres[keep], errors[keep], deg=2)
