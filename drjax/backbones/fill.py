"""Filling a backbone's holes so depth is defined at every pixel."""

from __future__ import annotations

import numpy as np

# The smallest disparity a filled map holds, pixels: depth stays finite (f b / 0.5 px) even where
# the backbone matched nothing in a whole row.
MIN_DISPARITY = 0.5


def fill_invalid_along_rows(
    disparity, valid, *, min_disparity: float = MIN_DISPARITY
) -> np.ndarray:
    """Fills invalid pixels from the nearest valid pixels in the same row.

    Each hole takes the *smaller* of its left and right valid neighbours (the background side,
    as KITTI's devkit interpolates: holes are mostly occlusions, which belong to the background);
    at a row end the one neighbour there is; a row without any valid pixel gets min_disparity.
    The result is clamped to >= min_disparity.

    Args:
      disparity: (H, W) disparity in pixels (values at invalid pixels are ignored).
      valid: (H, W) bool/uint8, True where `disparity` is trusted.

    Returns:
      (H, W) float32 disparity, finite and >= min_disparity everywhere.
    """
    disparity = np.asarray(disparity, np.float32)
    valid = np.asarray(valid).astype(bool) & np.isfinite(disparity) & (disparity > 0)
    height, width = disparity.shape
    columns = np.broadcast_to(np.arange(width), (height, width))
    rows = np.arange(height)[:, None]
    last_left = np.maximum.accumulate(np.where(valid, columns, -1), axis=1)
    next_right = np.minimum.accumulate(np.where(valid, columns, width)[:, ::-1], axis=1)[:, ::-1]
    has_left, has_right = last_left >= 0, next_right < width
    left_value = np.where(has_left, disparity[rows, np.clip(last_left, 0, width - 1)], np.inf)
    right_value = np.where(has_right, disparity[rows, np.clip(next_right, 0, width - 1)], np.inf)
    filled = np.minimum(left_value, right_value)
    filled = np.where(np.isfinite(filled), filled, min_disparity)
    out = np.where(valid, disparity, filled)
    return np.maximum(out, min_disparity).astype(np.float32)
