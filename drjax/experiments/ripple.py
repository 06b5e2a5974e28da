"""The shading grid of Fig. 1: how much of a depth map's error and of its surface number
(analysis.surface_error) is a ripple locked to the pixel grid with a period of 4 or 2 px (what a
1/4-resolution cost volume upsampled to full size leaves), and whether DR removes it.

A diagnostic for validation scenes, never the sealed set (`drjax experiment ripple --checkpoint
WORKDIR --data-dir DATA --out DIR`): it scores the refiner on the data set image by image: the
backbone, DR,
and the backbone with the ripple filtered out where the truth is planar (an oracle: it knows
where the planes are, so it bounds what removing the ripple can gain), each with its depth error
and surface number; and the power of the backbone's and DR's disparity error at 1/4 and 1/2
cycles per pixel against the mean power at the same radius (a ratio well above 1: a grid).
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Symmetric and summing to 1, so it keeps planes (disparity is linear in the image on a plane);
# its response cos(2πf) (1 + cos 2πf) / 2 is 0 at f = 1/4 and f = 1/2 cycles per pixel.
RIPPLE_TAPS = np.array([1.0, 2.0, 2.0, 2.0, 1.0]) / 8.0
GRID_FREQUENCIES = (0.25, 0.5)


def ripple_free(disparity: np.ndarray) -> np.ndarray:
    """`disparity` with its period-4 and period-2 components along both axes removed.

    Args:
      disparity: (H, W) px, H and W >= 3. Returns (H, W) float64; borders mirror the image,
      and any plane (a x + b y + c) comes back unchanged away from the borders.
    """
    from scipy import ndimage

    values = np.asarray(disparity, np.float64)
    if values.ndim != 2 or min(values.shape) < 3:
        raise ValueError(f"disparity must be (H, W) with H, W >= 3, got {values.shape}")
    rows = ndimage.convolve1d(values, RIPPLE_TAPS, axis=0, mode="mirror")
    return ndimage.convolve1d(rows, RIPPLE_TAPS, axis=1, mode="mirror")


def grid_power(error: np.ndarray, pixels: np.ndarray) -> dict[str, float]:
    """Power of `error` on `pixels` at the grid frequencies, each over the mean power on the
    ring of the same radius (1: nothing locked to the grid), and the power itself.

    Args:
      error: (H, W) disparity error, px; pixels: (H, W) bool, where it counts.
    Returns {"x=1/4", "y=1/4", "x=1/2", "y=1/2"}: ratios; with " power" appended: px^2 per pixel.
    """
    pixels = np.asarray(pixels, bool)
    if not pixels.any():
        return {}
    centred = np.where(pixels, error - np.asarray(error)[pixels].mean(), 0.0)
    power = np.abs(np.fft.fft2(centred)) ** 2 / pixels.sum()
    fy, fx = np.meshgrid(*(np.fft.fftfreq(n) for n in power.shape), indexing="ij")
    radius = np.hypot(fy, fx)
    out = {}
    for frequency in GRID_FREQUENCIES:
        ring = float(power[np.abs(radius - frequency) <= 0.01].mean())
        for axis, along in (("x", fx), ("y", fy)):
            other = fy if axis == "x" else fx
            peak = float(power[(np.abs(np.abs(along) - frequency) <= 0.01)
                               & (np.abs(other) <= 0.01)].mean())
            name = f"{axis}=1/{round(1 / frequency)}"
            out[name] = peak / ring if ring > 0 else float("nan")
            out[name + " power"] = peak
    return out


class RippleHook:
    """An evaluate on_image hook: per image, depth error and surface number on the planar
    evaluated pixels for the backbone, DR and the oracle ripple-free backbone, and the grid
    power of the backbone's and DR's disparity error (`skipped`: images with no planar pixel)."""

    def __init__(self, *, tolerance: float = 1e-3):
        self.tolerance = tolerance
        self.rows: list[dict[str, float]] = []
        self.skipped = 0

    def __call__(self, example, prediction, mask) -> None:
        from drjax.experiments.analysis import planar_pixels, surface_error

        gt = np.asarray(example["depth_gt"], np.float64)
        scale = float(example["focal"]) * float(example["baseline"])
        planar = planar_pixels(gt, tolerance=self.tolerance) & np.asarray(mask, bool)
        if not planar.any():
            self.skipped += 1
            return
        disparity_gt = _reciprocal(gt, scale)
        depths = {"backbone": np.asarray(prediction["depth_backbone"], np.float64),
                  "DR": np.asarray(prediction["depth"], np.float64)}
        disparity = _reciprocal(depths["backbone"], scale)
        # only where the filter's whole 5x5 footprint is planar: an edge is no ripple
        from scipy import ndimage

        inside = ndimage.minimum_filter(planar, size=len(RIPPLE_TAPS), mode="constant")
        depths["backbone, ripple filtered (oracle)"] = np.where(
            inside, _reciprocal(ripple_free(disparity), scale), depths["backbone"])
        row = {"planar_pixels": float(planar.sum())}
        for name, depth in depths.items():
            row[f"{name} depth_error"] = float(np.abs(depth - gt)[planar].mean())
            total, count = surface_error(depth, gt, planar)
            row[f"{name} surface"] = total / count
        for name in ("backbone", "DR"):
            error = _reciprocal(depths[name], scale) - disparity_gt
            for key, value in grid_power(error, planar).items():
                row[f"{name} grid {key}"] = value
        self.rows.append(row)


def summary(rows: list[dict[str, float]]) -> dict[str, Any]:
    """Means over images and, for DR and the oracle, the paired difference from the backbone
    with its standard error, absolute and in percent of the backbone's mean."""
    keys = [key for key in rows[0] if key != "planar_pixels"]
    table = {key: np.array([row[key] for row in rows]) for key in keys}
    out: dict[str, Any] = {"images": len(rows), "planar_pixels": int(
        sum(row["planar_pixels"] for row in rows)),
        "means": {key: float(np.nanmean(values)) for key, values in table.items()},
        "against backbone": {}}
    for metric in ("depth_error", "surface"):
        base = table[f"backbone {metric}"]
        for name in ("DR", "backbone, ripple filtered (oracle)"):
            delta = table[f"{name} {metric}"] - base
            ok = np.isfinite(delta)
            se = float(delta[ok].std(ddof=1) / np.sqrt(ok.sum())) if ok.sum() > 1 else None
            out["against backbone"][f"{name} {metric}"] = {
                "difference": float(delta[ok].mean()), "se": se,
                "percent": float(100 * delta[ok].mean() / base[ok].mean()),
                "se_percent": None if se is None else float(100 * se / base[ok].mean())}
    return out


def _reciprocal(values: np.ndarray, scale: float) -> np.ndarray:
    """scale / values where values > 0, else 0: depth from disparity and back (scale = f·b)."""
    return np.where(values > 0, scale / np.where(values > 0, values, 1.0), 0.0)


def run(workdir: str, data_dir: str, *, images: int, split: str = "test",
        max_depth: float = 100.0) -> dict[str, Any]:
    """summary() of RippleHook over the first `images` images of the data set's `split`, with
    the refiner in `workdir` (its latest checkpoint)."""
    from drjax.errors import InputError
    from drjax.experiments import _common

    if images < 1:
        raise ValueError(f"--images must be >= 1, got {images}")
    hook = RippleHook()
    _common.evaluate_checkpoint(workdir, data_dir, split=split, max_depth=max_depth,
                                on_image=hook, progress=False, max_examples=images)
    if not hook.rows:
        raise InputError(f"has no image with planar ground truth in its {split!r} split",
                         data_dir)
    return {**summary(hook.rows), "skipped_images": hook.skipped, "split": split}


def markdown(report: dict[str, Any]) -> str:
    """The summary as a short table: depth error and surface number per variant, with the
    change from the backbone, and the grid power ratios."""
    means, against = report["means"], report["against backbone"]
    lines = [f"{report['images']} images, {report['planar_pixels']} planar evaluated pixels.",
             "", "| | depth error on them (m) | change | surface number | change |",
             "|---|---|---|---|---|"]
    for name in ("backbone", "DR", "backbone, ripple filtered (oracle)"):
        cells = [name]
        for metric in ("depth_error", "surface"):
            cells.append(f"{means[f'{name} {metric}']:.4g}")
            change = against.get(f"{name} {metric}")
            if change is None:
                cells.append("")
            else:
                spread = "" if change["se_percent"] is None else f" ± {change['se_percent']:.1f}"
                cells.append(f"{change['percent']:+.1f} %{spread}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Disparity error power at the grid frequencies over the mean at the same "
              "radius (1: no grid):", "", "| | x=1/4 | y=1/4 | x=1/2 | y=1/2 |",
              "|---|---|---|---|---|"]
    for name in ("backbone", "DR"):
        lines.append(f"| {name} | " + " | ".join(
            f"{means[f'{name} grid {key}']:.1f}" for key in ("x=1/4", "y=1/4", "x=1/2", "y=1/2"))
            + " |")
    return "\n".join(lines) + "\n"
