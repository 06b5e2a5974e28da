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
    """Labels each left pixel with its region (pure; numpy). `drjax.backbones.objectives.occluded`
    is the same occluded region in JAX, for a jitted loss (a test keeps the two equal).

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


def error_sums(disparity, example, selections, depth=None) -> list[dict]:
    """Pixel sums of one image's errors over each boolean (H, W) selection.

    Args:
      disparity: (H, W) predicted disparity, px. example: "disparity_gt" (H, W) px,
        "depth_gt" (H, W) m and optionally "doffs" (px, default 0).
      depth: (H, W) predicted depth, m; None derives it from `disparity` (a model that
        predicts depth passes its own: where it is <= 0 its disparity says nothing).

    Returns:
      one dict per selection: "pixels", "abs_error" (sum of |d - d_gt|, px), "bad_3px" (count
      of errors > 3 px), "depth_abs_error" (sum of |Z - Z_gt|, m).
    """
    disparity = np.asarray(disparity, np.float64)
    gt = np.asarray(example["disparity_gt"], np.float64)
    depth_gt = np.asarray(example["depth_gt"], np.float64)
    error = np.abs(disparity - gt)
    doffs = float(np.asarray(example.get("doffs", 0.0)))
    if depth is None:
        # Z (d + doffs) = f b for both, so the prediction's depth follows from the true one.
        depth = depth_gt * (gt + doffs) / np.maximum(disparity + doffs, 1e-3)
    depth = np.asarray(depth, np.float64)
    return [{"pixels": int(inside.sum()), "abs_error": float(error[inside].sum()),
             "bad_3px": int((error[inside] > 3.0).sum()),
             "depth_abs_error": float(np.abs(depth - depth_gt)[inside].sum())}
            for inside in selections]


def region_sums(disparity, example, mask, labels, depth=None) -> list[dict]:
    """`error_sums` per region (REGIONS order) of the pixels in `mask`, given the image's
    (H, W) `labels` from `region_labels`."""
    mask = np.asarray(mask, bool)
    return error_sums(disparity, example, [mask & (labels == index)
                                           for index in range(len(REGIONS))], depth)


EMPTY_PART = {"pixel_share": 0.0, "epe": float("nan"), "d1_3px": float("nan"),
              "depth_error": float("nan"), "bad_3px_share": float("nan")}


def pool(rows_per_image: list[list[dict]]) -> list[dict]:
    """Pixel-pooled EPE (px), D1-3px (fraction) and depth error (m) per part of `error_sums`
    rows (one list per image), with each part's share of the pixels and of all bad (> 3 px)
    pixels; [] for no images."""
    total = sum(row["pixels"] for image in rows_per_image for row in image) or 1
    bad_total = sum(row["bad_3px"] for image in rows_per_image for row in image) or 1
    pooled = []
    for index in range(len(rows_per_image[0]) if rows_per_image else 0):
        rows = [image[index] for image in rows_per_image]
        pixels = sum(row["pixels"] for row in rows)

        def mean(key, rows=rows, pixels=pixels):
            return sum(row[key] for row in rows) / pixels if pixels else float("nan")

        pooled.append({"pixel_share": pixels / total, "epe": mean("abs_error"),
                       "d1_3px": mean("bad_3px"), "depth_error": mean("depth_abs_error"),
                       "bad_3px_share": sum(row["bad_3px"] for row in rows) / bad_total})
    return pooled


def pooled_regions(per_image: list[list[dict]]) -> list[dict]:
    """`pool` of `region_sums` rows, each part named by its "region"."""
    pooled = pool(per_image) or [dict(EMPTY_PART) for _ in REGIONS]
    for row, name in zip(pooled, REGIONS, strict=True):
        row["region"] = name
    return pooled


def matchable_d1(regions: list[dict]) -> float:
    """Pooled D1-3px over the interior and edge parts of a `pooled_regions` list (nan if none)."""
    rows = [row for row in regions if row["region"] in ("interior", "edge")]
    share = sum(row["pixel_share"] for row in rows)
    if share == 0:
        return float("nan")
    return sum(row["pixel_share"] * row["d1_3px"] for row in rows) / share


def markdown_lines(by_region, columns, *, depth: bool = False) -> list[str]:
    """A markdown table of `pooled_regions` results, one column per (key, label) in `columns`
    (`by_region[key]` a pooled list), with the matchable pixels' D1-3px under it; `depth` adds
    each part's depth error (m)."""
    unit = "EPE px / D1-3px / " + ("depth error m / " if depth else "") + "share of all bad pixels"
    lines = [f"By pixel region (`drjax.pixel_regions`; pixels pooled; {unit}):", "",
             "| region | share of pixels | " + " | ".join(label for _, label in columns) + " |",
             "|---|---|" + "---|" * len(columns)]

    def cell(part):
        if part["pixel_share"] == 0:
            return "-"
        metres = f"{part['depth_error']:.2f} / " if depth else ""
        return (f"{part['epe']:.2f} / {100 * part['d1_3px']:.1f} % / {metres}"
                f"{100 * part['bad_3px_share']:.0f} %")

    for index, name in enumerate(REGIONS):
        parts = [by_region[key][index] for key, _ in columns]
        lines.append(f"| {name.replace('_', ' ')} | {100 * parts[0]['pixel_share']:.1f} % | "
                     + " | ".join(cell(part) for part in parts) + " |")
    matchable = [matchable_d1(by_region[key]) for key, _ in columns]
    if all(np.isfinite(matchable)):
        lines += ["", "D1-3px on the matchable pixels (interior and edges): " + ", ".join(
            f"{label} {100 * value:.1f} %"
            for (_, label), value in zip(columns, matchable, strict=True))
            + "."]
    return lines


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
