"""Which kind of pixel a stereo error sits on: out of view, occluded, at a depth edge, interior.

A stereo network cannot match a left pixel whose match left the right image (out of view) or is
hidden there behind a nearer surface (occluded); it can only guess from context. Splitting the
scores by these regions says whether a backbone's error is matching (interior, edges) or guessing
(out of view, occluded), which decides what would fix it. The labels come from the left view's
true disparity alone (a z-buffered forward warp), so every data set with dense left ground truth
can be split this way.
"""

from __future__ import annotations

import cv2
import numpy as np

# Label values; a pixel gets the first region of this order that applies to it.
REGIONS = ("interior", "edge", "occluded", "out_of_view")
INTERIOR, EDGE, OCCLUDED, OUT_OF_VIEW = range(len(REGIONS))


def region_labels(disparity_gt, valid=None, *, edge_jump: float = 1.0, edge_radius: int = 3,
                  occlusion_tolerance: float = 1.0) -> np.ndarray:
    """Labels each left pixel with its region (pure; numpy).

    - out_of_view: its match x - d lies left of the right image's first column;
    - occluded: its match is covered in the right view by a surface nearer by more than
      `occlusion_tolerance` px of disparity (the left view's valid pixels forward-warped to the
      right with a z-buffer, splatting each to the two columns around x - d);
    - edge: within `edge_radius` px (a square window) of a disparity jump of more than
      `edge_jump` px between horizontal or vertical neighbours;
    - interior: the rest.

    Args:
      disparity_gt: (H, W) true left-view disparity, px (>= 0; values at invalid pixels ignored).
      valid: (H, W) bool/uint8 pixels with ground truth (None: all finite disparities > 0).
        Invalid pixels take part in nothing: they neither occlude nor make edges.

    Returns:
      (H, W) int8 labels, indices into REGIONS (invalid pixels are labelled interior; mask them
      out with `valid` when scoring).
    """
    disparity = np.asarray(disparity_gt, np.float64)
    if disparity.ndim != 2:
        raise ValueError(f"region_labels needs an (H, W) disparity, got shape {disparity.shape}")
    usable = np.isfinite(disparity) & (disparity > 0)
    if valid is not None:
        usable &= np.asarray(valid).astype(bool)
    height, width = disparity.shape
    disparity = np.where(usable, disparity, 0.0)
    columns = np.broadcast_to(np.arange(width, dtype=np.float64), (height, width))
    target = columns - disparity

    labels = np.full((height, width), INTERIOR, np.int8)
    labels[_edge_pixels(disparity, usable, edge_jump, edge_radius)] = EDGE

    right_disparity = np.full(height * width, -np.inf)
    rows = np.broadcast_to(np.arange(height)[:, None], (height, width))
    in_view = usable & (target >= 0)
    for column in (np.floor(target), np.ceil(target)):
        inside = in_view & (column <= width - 1)
        flat = rows[inside] * width + column[inside].astype(np.int64)
        np.maximum.at(right_disparity, flat, disparity[inside])
    nearest = np.clip(np.rint(target), 0, width - 1).astype(np.int64)
    seen = right_disparity.reshape(height, width)[rows, nearest]
    labels[in_view & (seen > disparity + occlusion_tolerance)] = OCCLUDED
    labels[usable & (target < 0)] = OUT_OF_VIEW
    return labels


def _edge_pixels(disparity, usable, jump: float, radius: int) -> np.ndarray:
    step = np.zeros(disparity.shape, bool)
    horizontal = (np.abs(np.diff(disparity, axis=1)) > jump) & usable[:, 1:] & usable[:, :-1]
    vertical = (np.abs(np.diff(disparity, axis=0)) > jump) & usable[1:] & usable[:-1]
    step[:, 1:] |= horizontal
    step[:, :-1] |= horizontal
    step[1:] |= vertical
    step[:-1] |= vertical
    window = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(step.astype(np.uint8), window).astype(bool) & usable
