"""The paper's figures as PNG files (matplotlib, Agg backend: no display needed).

The numbers behind each figure are computed elsewhere (drjax.metrics, drjax.shading); these
functions only draw and save them, each to a temporary name first so that a crash never leaves a
truncated PNG under the final name.
"""

from __future__ import annotations

import io
import os
import pathlib
from collections.abc import Sequence

import numpy as np

from drjax.evaluate import write_text_atomic


def _pyplot():
    # matplotlib takes about a second to import and most callers of this module draw nothing.
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(figure, path: os.PathLike | str, *, dpi: int) -> pathlib.Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    _pyplot().close(figure)
    return write_text_atomic(path, buffer.getvalue())


def quadratic_plot(
    path: os.PathLike | str,
    centres: np.ndarray,
    medians: dict[str, np.ndarray],
    coefficients: dict[str, Sequence[float]],
    *,
    title: str = "Median depth error per 1 m bin of true depth",
    dpi: int = 120,
) -> pathlib.Path:
    """The Fig. 2 plot: binned median errors (markers) and their fitted quadratics (lines).

    Args:
      path: PNG to write.
      centres: (B,) bin centres, metres.
      medians: label (e.g. "SGBM", "SGBM + DR") -> (B,) median absolute depth error, metres
        (NaN bins are not drawn).
      coefficients: label -> (a, b, c) of a z^2 + b z + c.
    """
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(6.4, 4.2))
    drawn = np.isfinite(np.stack([np.asarray(v, float) for v in medians.values()])).any(axis=0)
    top = float(np.max(np.asarray(centres)[drawn])) if drawn.any() else float(np.max(centres))
    grid = np.linspace(0.0, top + 0.5, 200)  # the fits only where there are data
    for index, (label, values) in enumerate(medians.items()):
        colour = f"C{index}"
        values = np.asarray(values, dtype=float)
        keep = np.isfinite(values)
        axes.plot(np.asarray(centres)[keep], values[keep], "o", ms=3, color=colour, alpha=0.6)
        a, b, c = coefficients[label]
        axes.plot(grid, np.polyval((a, b, c), grid), "-", color=colour,
                  label=f"{label}: {a:.2e} z² {b:+.2e} z {c:+.2e}")
    axes.set_xlabel("ground-truth depth z (m)")
    axes.set_ylabel("median |depth error| (m)")
    axes.set_title(title)
    axes.set_ylim(bottom=0.0)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    return _save(figure, path, dpi=dpi)


def shading_panel(
    path: os.PathLike | str,
    rows: Sequence[tuple[str, Sequence[np.ndarray]]],
    *,
    column_titles: Sequence[str] = ("left image", "backbone shading", "refined shading"),
    dpi: int = 110,
) -> pathlib.Path:
    """The Fig. 1 layout: per row the left image, then shading images, side by side.

    Args:
      path: PNG to write.
      rows: (name, panels) per example: panels[0] the left image (H, W, 3) uint8 or float in
        [0, 1], the others (H, W) grey or (H, W, 3) colour images in [0, 1]; one title per
        panel.
    """
    if not rows:
        raise ValueError("shading_panel needs at least one row")
    columns = len(column_titles)
    if any(len(panels) != columns for _, panels in rows):
        raise ValueError(f"every row needs {columns} panels, one per column title")
    plt = _pyplot()
    height, width = np.asarray(rows[0][1][0]).shape[:2]
    panel_width = 3.2
    figure, axes = plt.subplots(len(rows), columns, squeeze=False, figsize=(
        columns * panel_width, len(rows) * height * panel_width / max(width, 1) + 0.5))
    for row_axes, (name, panels) in zip(axes, rows, strict=True):
        for column, (ax, image) in enumerate(zip(row_axes, panels, strict=True)):
            image = np.asarray(image)
            image = image / 255.0 if image.dtype == np.uint8 else image
            ax.imshow(np.clip(image, 0.0, 1.0), cmap="gray", vmin=0.0, vmax=1.0,
                      interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if ax is axes[0][column]:
                ax.set_title(column_titles[column], fontsize=9)
        row_axes[0].set_ylabel(name, fontsize=8)
    figure.tight_layout()
    return _save(figure, path, dpi=dpi)


def bar_plot(
    path: os.PathLike | str,
    values: dict[str, float],
    *,
    ylabel: str,
    title: str,
    dpi: int = 110,
) -> pathlib.Path:
    """A small bar chart of named values (e.g. the ablation's relative improvements)."""
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(4.8, 3.4))
    names = list(values)
    axes.bar(names, [values[name] for name in names], color=[f"C{i}" for i in range(len(names))])
    axes.axhline(0.0, color="black", lw=0.8)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    return _save(figure, path, dpi=dpi)
