"""The paper's two analyses of one trained model: quadratic error (Fig. 2) and shading (Fig. 1).

Both run the model once over the held-out images (drjax.evaluate) and look at the predictions:
the quadratic analysis pools every evaluated pixel, the shading figure draws the first few images.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from drjax import figures, metrics, shading
from drjax.evaluate import write_json


class PixelPool:
    """Collects true, backbone and refined depth of every evaluated pixel (an on_image hook)."""

    def __init__(self):
        self._parts: dict[str, list[np.ndarray]] = {"gt": [], "backbone": [], "refined": [],
                                                    "matched": []}

    def __call__(self, example, prediction, mask) -> None:
        mask = np.asarray(mask, bool)
        matched = np.asarray(example.get("backbone_valid", np.ones(mask.shape)), bool)
        self._parts["matched"].append(matched[mask])
        self._parts["gt"].append(np.asarray(example["depth_gt"], np.float32)[mask])
        self._parts["backbone"].append(np.asarray(prediction["depth_backbone"])[mask])
        self._parts["refined"].append(np.asarray(prediction["depth"])[mask])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) if v else np.zeros(0, np.float32)
                for k, v in self._parts.items()}


def quadratic_analysis(
    depth_gt: np.ndarray,
    depth_backbone: np.ndarray,
    depth_refined: np.ndarray,
    *,
    bin_width: float = 1.0,
    max_depth: float = 100.0,
    min_count: int = 20,
) -> dict[str, Any]:
    """Median absolute depth error per true-depth bin, before and after refinement, and the
    least-squares quadratic a z^2 + b z + c through each (bins with >= min_count pixels).

    Args:
      depth_gt, depth_backbone, depth_refined: (N,) pooled pixels, metres (already masked).
      bin_width: metres per bin; max_depth: last bin edge, metres.

    Returns:
      A JSON-ready dict: centres, counts, median_error {backbone, refined} (metres, None for
      empty bins), coefficients {backbone, refined} as {a, b, c}, and quadratic_ratio =
      a_refined / a_backbone (below 1: a weaker quadratic trend after refinement).
    """
    valid = np.ones(np.shape(depth_gt), bool)
    result: dict[str, Any] = {"bin_width": bin_width, "max_depth": max_depth,
                              "min_count": min_count, "num_pixels": int(np.size(depth_gt)),
                              "median_error": {}, "coefficients": {}}
    for name, pred in (("backbone", depth_backbone), ("refined", depth_refined)):
        centres, medians, counts = metrics.binned_depth_error(
            pred, depth_gt, valid, bin_width=bin_width, max_depth=max_depth)
        a, b, c = metrics.fit_quadratic(centres, medians, counts, min_count=min_count)
        result["centres"] = [float(x) for x in centres]
        result["counts"] = [int(x) for x in counts]
        result["median_error"][name] = [None if not np.isfinite(m) else float(m)
                                        for m in medians]
        result["coefficients"][name] = {"a": float(a), "b": float(b), "c": float(c)}
    a_backbone = result["coefficients"]["backbone"]["a"]
    result["quadratic_ratio"] = (result["coefficients"]["refined"]["a"] / a_backbone
                                 if a_backbone else None)
    result["far_bins"] = far_bins(result, beyond=FAR_RANGE)
    return result


FAR_RANGE = 50.0  # metres: the paper's claim is about the far range


def far_bins(result, *, beyond: float = FAR_RANGE) -> dict[str, Any]:
    """Of the bins centred beyond `beyond` metres with >= min_count pixels: how many there are
    and in how many the refined median error is lower than the backbone's."""
    lower = total = 0
    for centre, count, before, after in zip(
            result["centres"], result["counts"], result["median_error"]["backbone"],
            result["median_error"]["refined"], strict=True):
        if centre <= beyond or count < result["min_count"] or before is None or after is None:
            continue
        total += 1
        lower += int(after < before)
    return {"beyond_m": beyond, "bins": total, "bins_lower_after": lower}


def error_by_backbone_validity(depth_gt: np.ndarray, depth_backbone: np.ndarray,
                               depth_refined: np.ndarray, matched: np.ndarray) -> dict[str, Any]:
    """Where the depth error sits: pixels the backbone matched vs pixels it left unmatched
    (filled), before and after refinement.

    Args:
      depth_gt, depth_backbone, depth_refined: (N,) pooled pixels, metres.
      matched: (N,) True where the backbone matched (`backbone_valid`).

    Returns:
      {"filled_fraction": share of pixels filled, and per estimate ("backbone", "refined"):
      {"matched_error", "filled_error" (mean absolute error, metres; None if no such pixel),
      "filled_error_share": share of the summed absolute error carried by filled pixels}}.
    """
    matched = np.asarray(matched, bool)
    result: dict[str, Any] = {"filled_fraction": float(1.0 - matched.mean()) if matched.size
                              else 0.0}
    for name, pred in (("backbone", depth_backbone), ("refined", depth_refined)):
        error = np.abs(np.asarray(pred, np.float64) - np.asarray(depth_gt, np.float64))
        total = error.sum()
        result[name] = {
            "matched_error": float(error[matched].mean()) if matched.any() else None,
            "filled_error": float(error[~matched].mean()) if (~matched).any() else None,
            "filled_error_share": float(error[~matched].sum() / total) if total > 0 else 0.0,
        }
    return result


def write_quadratic(analysis: Mapping[str, Any], out_dir: os.PathLike | str, *,
                    label: str = "SGBM") -> dict[str, pathlib.Path]:
    """quadratic.json and quadratic.png (the Fig. 2 plot) in `out_dir`."""
    out_dir = pathlib.Path(out_dir)
    names = {"backbone": label, "refined": f"{label} + DR"}
    fitted = np.asarray(analysis["counts"]) >= analysis.get("min_count", 1)
    # Only the bins the fit used are drawn: a 3-pixel bin's median is noise.
    medians = {names[k]: np.where(fitted, [np.nan if v is None else v for v in vals], np.nan)
               for k, vals in analysis["median_error"].items()}
    coefficients = {names[k]: (v["a"], v["b"], v["c"])
                    for k, v in analysis["coefficients"].items()}
    return {
        "json": write_json(out_dir / "quadratic.json", dict(analysis)),
        "png": figures.quadratic_plot(
            out_dir / "quadratic.png", np.array(analysis["centres"]), medians, coefficients,
            title=f"Median depth error per {analysis['bin_width']:g} m bin of true depth"),
    }


class ShadingRows:
    """Collects the first `count` images' panels for the Fig. 1 shading figure (an on_image hook).

    Per image: the left image, the shading of the backbone depth, of the refined depth, and of
    the ground truth (where defined), the three shadings on one shared display stretch.
    """

    def __init__(self, count: int = 3, *, epsilon: float = 0.05, with_ground_truth: bool = True):
        self.count, self.epsilon, self.with_ground_truth = count, epsilon, with_ground_truth
        self.rows: list[tuple[str, list[np.ndarray]]] = []

    def __call__(self, example, prediction, mask) -> None:
        if len(self.rows) >= self.count:
            return
        depths = [prediction["depth_backbone"], prediction["depth"]]
        if self.with_ground_truth:
            gt = np.asarray(example["depth_gt"], np.float32)
            # Unknown truth (0) would draw as a fake edge: fill it from the refined depth.
            depths.append(np.where(gt > 0, gt, prediction["depth"]))
        shaded = shading.shading_image(np.stack(depths), epsilon=self.epsilon)
        shown = np.asarray(shading.normalize_for_display(shaded))
        name = example["id"].decode() if isinstance(example["id"], bytes) else str(example["id"])
        self.rows.append((name, [np.asarray(example["left"])] + list(shown)))

    def titles(self, label: str) -> list[str]:
        titles = ["left image", f"{label} shading", f"{label} + DR shading"]
        return titles + (["ground-truth shading"] if self.with_ground_truth else [])


def write_shading(rows: ShadingRows, out_dir: os.PathLike | str, *, label: str = "SGBM"
                  ) -> pathlib.Path:
    """shading.png in `out_dir`."""
    return figures.shading_panel(pathlib.Path(out_dir) / "shading.png", rows.rows,
                                 column_titles=rows.titles(label))


def _laplacian(values: np.ndarray) -> np.ndarray:
    """(H, W) 4-neighbour Laplacian of (H, W) values; 0 on the border (no full neighbourhood)."""
    values = np.asarray(values, np.float64)
    out = np.zeros_like(values)
    out[1:-1, 1:-1] = (values[:-2, 1:-1] + values[2:, 1:-1] + values[1:-1, :-2]
                       + values[1:-1, 2:] - 4.0 * values[1:-1, 1:-1])
    return out


def planar_pixels(depth_gt: np.ndarray, *, tolerance: float = 1e-3) -> np.ndarray:
    """(H, W) True where the true surface is a plane around the pixel: the pixel and its four
    neighbours have depth, and the Laplacian of inverse depth (exactly 0 on a plane seen by a
    pinhole camera, whose 1/Z is linear in the image) is below `tolerance` times 1/Z.

    Args:
      depth_gt: (H, W) true depth, metres; <= 0 where unknown.
    """
    depth_gt = np.asarray(depth_gt, np.float64)
    known = depth_gt > 0
    inverse = np.where(known, 1.0 / np.where(known, depth_gt, 1.0), 0.0)
    full = np.zeros_like(known)
    full[1:-1, 1:-1] = (known[1:-1, 1:-1] & known[:-2, 1:-1] & known[2:, 1:-1]
                        & known[1:-1, :-2] & known[1:-1, 2:])
    return full & (np.abs(_laplacian(inverse)) <= tolerance * inverse)


def surface_error(depth: np.ndarray, depth_gt: np.ndarray, pixels: np.ndarray
                  ) -> tuple[float, int]:
    """(sum over `pixels` of |Laplacian(Z) - Laplacian(Z_gt)| / Z_gt, their count): the
    curvature an estimate adds where the truth is planar (unitless; what the Fig. 1 shading
    images show as texture on flat surfaces). depth, depth_gt: (H, W) metres; pixels: (H, W)."""
    pixels = np.asarray(pixels, bool)
    if not pixels.any():
        return 0.0, 0
    gt = np.asarray(depth_gt, np.float64)
    excess = np.abs(_laplacian(depth) - _laplacian(gt))[pixels] / gt[pixels]
    return float(excess.sum()), int(pixels.sum())


class SurfacePool:
    """Mean surface error (`surface_error`) of backbone and refined depth over the planar
    evaluated pixels of every image (an on_image hook), and per image, so that DR's change has
    an interval over images."""

    def __init__(self, *, tolerance: float = 1e-3):
        self.tolerance = tolerance
        self.sums = {"backbone": 0.0, "refined": 0.0}
        self.count = 0
        self.images: list[tuple[float, float]] = []  # (backbone, refined) mean per image

    def __call__(self, example, prediction, mask) -> None:
        gt = np.asarray(example["depth_gt"], np.float32)
        pixels = planar_pixels(gt, tolerance=self.tolerance) & np.asarray(mask, bool)
        totals = {}
        for name, key in (("backbone", "depth_backbone"), ("refined", "depth")):
            total, count = surface_error(np.asarray(prediction[key]), gt, pixels)
            self.sums[name] += total
            totals[name] = total
        self.count += count
        if count:
            self.images.append((totals["backbone"] / count, totals["refined"] / count))

    def summary(self) -> dict[str, Any]:
        """{"backbone", "refined"} pooled over pixels, "planar_pixels", "tolerance", and
        "per_image": paired_change of the per-image means (None below 2 images)."""
        means = {k: (v / self.count if self.count else None) for k, v in self.sums.items()}
        per_image = None
        if len(self.images) >= 2:
            before, after = np.array(self.images, np.float64).T
            per_image = paired_change(before, after)
        return {**means, "planar_pixels": self.count, "tolerance": self.tolerance,
                "per_image": per_image}


def paired_change(before: np.ndarray, after: np.ndarray) -> dict[str, Any]:
    """after - before over N >= 2 paired items (images): {"items", "before", "after" (means),
    "difference" (mean), "se", "ci95" (Student's t, N - 1 dof), "relative" (difference /
    mean before)}. before, after: (N,) in one unit."""
    import scipy.stats

    before, after = np.asarray(before, np.float64), np.asarray(after, np.float64)
    if before.shape != after.shape or before.ndim != 1 or len(before) < 2:
        raise ValueError(f"paired_change needs two (N,) arrays with N >= 2, got {before.shape} "
                         f"and {after.shape}")
    delta = after - before
    difference, se = float(delta.mean()), float(delta.std(ddof=1) / np.sqrt(len(delta)))
    half = float(scipy.stats.t.ppf(0.975, len(delta) - 1)) * se
    base = float(before.mean())
    return {"items": int(len(delta)), "before": base, "after": float(after.mean()),
            "difference": difference, "se": se, "ci95": [difference - half, difference + half],
            "relative": difference / base if base else None}
