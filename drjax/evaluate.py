"""Evaluation of backbone and refined depth under the paper's protocol.

Every image is refined at full size, one at a time (batch of 1, jitted, so each distinct image
size compiles once). Metrics are computed per image over the pixels of the evaluation mask
(ground truth defined, true disparity below the backbone's maximum, true depth at most
`max_depth`), and the reported numbers are means over images, each image weighing the same. The
refined depth is turned back into disparity with `depth_to_disparity` for the disparity metrics;
the backbone's disparity metrics use its own (filled) disparity.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
import os
import pathlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any

import jax
import numpy as np
from jax.typing import ArrayLike
from tqdm import tqdm

from drjax import geometry, losses, metrics, pixel_regions
from drjax.atomic_files import atomic_write
from drjax.errors import InputError

METRIC_NAMES = ("depth_error", "epe", "d1_1px", "d1_3px", "kitti_d1")
METHODS = ("backbone", "refined")
METRIC_TITLES = {
    "depth_error": "Depth error (m)",
    "epe": "EPE (px)",
    "d1_1px": "D1-1px",
    "d1_3px": "D1-3px",
    "kitti_d1": "KITTI D1",
}
_FRACTION_METRICS = ("d1_1px", "d1_3px", "kitti_d1")


def image_metrics(
    *,
    depth: ArrayLike,
    disparity: ArrayLike,
    depth_gt: ArrayLike,
    disparity_gt: ArrayLike,
    mask: ArrayLike,
) -> dict[str, jax.Array]:
    """All reported metrics of one estimate, per image.

    Args:
      depth: (..., H, W) estimated depth, metres.
      disparity: (..., H, W) estimated disparity, pixels.
      depth_gt: (..., H, W) true depth, metres.
      disparity_gt: (..., H, W) true disparity, pixels.
      mask: (..., H, W) pixels to count (the evaluation mask).

    Returns:
      dict of METRIC_NAMES to (...) values: depth error in metres, EPE in pixels, the bad-pixel
      rates as fractions in [0, 1].
    """
    return {
        "depth_error": metrics.depth_error(depth, depth_gt, mask),
        "epe": metrics.end_point_error(disparity, disparity_gt, mask),
        "d1_1px": metrics.bad_pixel_rate(disparity, disparity_gt, mask, threshold=1.0),
        "d1_3px": metrics.bad_pixel_rate(disparity, disparity_gt, mask, threshold=3.0),
        "kitti_d1": metrics.kitti_d1(disparity, disparity_gt, mask),
    }


@jax.jit
def _both_metrics(depth_backbone, disparity_backbone, depth_refined, disparity_refined,
                  depth_gt, disparity_gt, mask):
    truth = dict(depth_gt=depth_gt, disparity_gt=disparity_gt, mask=mask)
    return {
        "backbone": image_metrics(depth=depth_backbone, disparity=disparity_backbone, **truth),
        "refined": image_metrics(depth=depth_refined, disparity=disparity_refined, **truth),
    }


def _as_variables(params) -> Mapping[str, Any]:
    """Accepts either the `params` collection or a full variables dict."""
    if isinstance(params, Mapping) and "params" in params:
        return params
    return {"params": params}


@functools.lru_cache(maxsize=16)
def _jitted_apply(model):
    """One jitted function per model definition (flax modules hash by their attributes), so
    evaluating several checkpoints of one architecture compiles each image size only once."""

    @jax.jit
    def apply(variables, left, right, disparity_backbone, focal, baseline, doffs, backbone_valid):
        out = model.apply(variables, left, right, disparity_backbone, focal, baseline, doffs,
                          backbone_valid)
        camera = dict(focal=focal[:, None, None], baseline=baseline[:, None, None],
                      doffs=doffs[:, None, None])
        # The backbone as it is, not as the model saw it (a model may clamp its input depth):
        # the baseline numbers must be the backbone's own.
        depth_backbone = geometry.disparity_to_depth(disparity_backbone, **camera)
        disparity = geometry.depth_to_disparity(out["depth"], **camera)
        return {"depth": out["depth"], "depth_backbone": depth_backbone, "disparity": disparity}

    return apply


def make_predict_fn(model, params) -> Callable[[Mapping[str, np.ndarray]], dict[str, np.ndarray]]:
    """A function that refines one full-size example (numpy feature dict) with `model`.

    The returned function takes an example as given by `drjax.data.pipeline.iterate_examples`
    (uint8 images (H, W, 3), float disparity (H, W), scalar calibration) and returns numpy arrays
    (H, W): "depth" (refined, metres), "depth_backbone" (the backbone's own depth, metres,
    before any clamping inside the model), "disparity" (refined, px).
    """
    variables = _as_variables(params)
    try:
        apply = _jitted_apply(model)
    except TypeError:  # a model with unhashable attributes (e.g. lists): no cache
        apply = _jitted_apply.__wrapped__(model)

    def predict(example: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        image = lambda key: np.asarray(example[key], np.float32)[None] / 255.0  # noqa: E731
        scalar = lambda key: np.asarray(example.get(key, 0.0), np.float32).reshape(1)  # noqa: E731
        disparity = np.asarray(example["disparity_backbone"], np.float32)[None]
        backbone_valid = example.get("backbone_valid")
        backbone_valid = (np.ones_like(disparity) if backbone_valid is None
                          else np.asarray(backbone_valid, np.float32)[None])
        out = apply(variables, image("left"), image("right"), disparity, scalar("focal"),
                    scalar("baseline"), scalar("doffs"), backbone_valid)
        return {key: np.asarray(value[0]) for key, value in out.items()}

    return predict


def predict_examples(model, params, examples: Iterable[Mapping[str, np.ndarray]]
                     ) -> Iterator[tuple[Mapping[str, np.ndarray], dict[str, np.ndarray]]]:
    """Yields (example, prediction) for every example; see `make_predict_fn`."""
    predict = make_predict_fn(model, params)
    for example in examples:
        _check_example(example)
        yield example, predict(example)


_REQUIRED_KEYS = ("left", "right", "disparity_backbone", "disparity_gt", "depth_gt", "valid",
                  "focal", "baseline")


def _check_example(example: Mapping[str, Any]) -> None:
    missing = [key for key in _REQUIRED_KEYS if key not in example]
    if missing:
        raise InputError(f"example {_example_id(example)!r} lacks features {missing}")


def _example_id(example: Mapping[str, Any]) -> str:
    value = example.get("id", "")
    return value.decode() if isinstance(value, bytes) else str(value)


def evaluation_mask_for(example: Mapping[str, Any], *, max_depth: float,
                        max_disparity: float | None) -> tuple[np.ndarray, float]:
    """The protocol's mask of one example and the max disparity it used.

    `max_disparity=None` takes the example's own `max_disparity` (the backbone's range).
    """
    if max_disparity is None:
        if "max_disparity" not in example:
            raise InputError(f"example {_example_id(example)!r} has no max_disparity; "
                             "pass max_disparity explicitly")
        max_disparity = float(np.asarray(example["max_disparity"]))
    mask = losses.evaluation_mask(
        np.asarray(example["depth_gt"], np.float32),
        np.asarray(example["disparity_gt"], np.float32),
        max_depth=float(max_depth), max_disparity=float(max_disparity),
    )
    return np.asarray(mask) & (np.asarray(example["valid"]) > 0), float(max_disparity)


@dataclasses.dataclass
class EvaluationResult:
    """Per-image rows and their summary.

    rows: one dict per image: id, fold, num_pixels, max_disparity, then `<method>_<metric>`.
    summary: the metrics.json content (see `summarize`).
    regions: regions.json: per method, the pixel-pooled scores per pixel region
      (`drjax.pixel_regions.pooled_regions`: where the refinement gains or loses).
    """

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    regions: dict[str, Any] | None = None


def evaluate(
    model,
    params,
    examples: Iterable[Mapping[str, np.ndarray]],
    *,
    max_depth: float = 100.0,
    max_disparity: float | None = None,
    on_image: Callable[[Mapping, dict, np.ndarray], None] | None = None,
    progress: bool = True,
) -> EvaluationResult:
    """Evaluates backbone and refined depth of `model` on `examples`.

    Args:
      model: a `DepthRefiner`; params: its parameters (or full variables dict).
      examples: full-size numpy feature dicts (see `drjax.data.pipeline.iterate_examples`).
      max_depth: farthest true depth counted, metres.
      max_disparity: true disparities at or above are not counted, pixels; None takes each
        example's `max_disparity` (the backbone's range).
      on_image: called as on_image(example, prediction, mask) for every image (for figures and
        pooled analyses).
      progress: show a progress bar on stderr.

    Returns:
      EvaluationResult. Images without any counted pixel are listed with num_pixels 0 and left
      out of the means.
    """
    return evaluate_predictions(predict_examples(model, params, examples), max_depth=max_depth,
                                max_disparity=max_disparity, on_image=on_image,
                                progress=progress)


def evaluate_predictions(
    pairs: Iterable[tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray]]],
    *,
    max_depth: float = 100.0,
    max_disparity: float | None = None,
    on_image: Callable[[Mapping, dict, np.ndarray], None] | None = None,
    progress: bool = True,
) -> EvaluationResult:
    """`evaluate` on given (example, prediction) pairs; a prediction holds (H, W) "depth",
    "disparity" (the refined estimate) and "depth_backbone", as `make_predict_fn` returns."""
    rows, region_rows = [], {method: [] for method in METHODS}
    for example, prediction in tqdm(pairs, desc="eval", unit="img",
                                    disable=None if progress else True):
        _check_example(example)
        mask, used_max_disparity = evaluation_mask_for(
            example, max_depth=max_depth, max_disparity=max_disparity)
        values = _both_metrics(
            prediction["depth_backbone"], np.asarray(example["disparity_backbone"], np.float32),
            prediction["depth"], prediction["disparity"],
            np.asarray(example["depth_gt"], np.float32),
            np.asarray(example["disparity_gt"], np.float32), mask,
        )
        row = {"id": _example_id(example), "fold": int(np.asarray(example.get("fold", -1))),
               "num_pixels": int(mask.sum()), "max_disparity": used_max_disparity}
        for method in METHODS:
            for name in METRIC_NAMES:
                row[f"{method}_{name}"] = float(values[method][name])
        rows.append(row)
        labels = pixel_regions.region_labels(example["disparity_gt"], example.get("valid"))
        for method, disparity, depth in (
                ("backbone", example["disparity_backbone"], prediction["depth_backbone"]),
                ("refined", prediction["disparity"], prediction["depth"])):
            region_rows[method].append(pixel_regions.region_sums(disparity, example, mask,
                                                                 labels, depth))
        if on_image is not None:
            on_image(example, prediction, mask)
    regions = {method: pixel_regions.pooled_regions(parts) for method, parts in region_rows.items()}
    return EvaluationResult(rows=rows, summary=summarize(rows, max_depth=max_depth),
                            regions=regions)


def clamped_backbone(example: Mapping[str, np.ndarray], *, max_input_depth: float
                     ) -> dict[str, np.ndarray]:
    """The prediction of "no network, backbone depth clamped at max_input_depth metres": the
    part of a clamping model's gain that needs no learning."""
    camera = {key: float(np.asarray(example.get(key, 0.0)))
              for key in ("focal", "baseline", "doffs")}
    depth_backbone = np.asarray(geometry.disparity_to_depth(
        np.asarray(example["disparity_backbone"], np.float32), **camera))
    depth = np.where(depth_backbone > 0, np.minimum(depth_backbone, max_input_depth), 0.0)
    return {"depth": depth, "depth_backbone": depth_backbone,
            "disparity": np.asarray(geometry.depth_to_disparity(depth, **camera))}


def summarize(rows: Sequence[Mapping[str, Any]], *, max_depth: float) -> dict[str, Any]:
    """metrics.json: means over images with counted pixels, fractions not percent.

    Shape: {"backbone": {metric: value}, "refined": {...}, "num_images": N,
    "protocol": {"max_depth": m, "max_disparity": px or a sorted list when images differ}}.
    """
    counted = [row for row in rows if row["num_pixels"] > 0]
    if not counted:
        raise InputError(f"no image has a pixel inside the evaluation mask ({len(rows)} images; "
                         f"max_depth={max_depth})")
    summary: dict[str, Any] = {
        method: {name: float(np.mean([row[f"{method}_{name}"] for row in counted]))
                 for name in METRIC_NAMES}
        for method in METHODS
    }
    disparities = sorted({row["max_disparity"] for row in counted})
    summary["num_images"] = len(counted)
    summary["protocol"] = {"max_depth": float(max_depth),
                           "max_disparity": disparities[0] if len(disparities) == 1
                           else disparities}
    return summary


def relative_change(before: float, after: float) -> float:
    """(after - before) / before; negative means the refinement lowered the value."""
    return (after - before) / before if before else math.nan


def format_value(name: str, value: float, std: float | None = None) -> str:
    """One table cell: bad-pixel rates in percent, depth in metres, EPE in pixels."""
    scale, unit, digits = (100.0, " %", 1) if name in _FRACTION_METRICS else (1.0, "", 3)
    text = f"{value * scale:.{digits}f}"
    if std is not None:
        text += f" ± {std * scale:.{digits}f}"
    return text + unit


def markdown_table(summaries: Mapping[str, Mapping[str, Any]],
                   stds: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    """A table shaped like the paper's Table 1: one row per method (backbone), with DR / w/o DR.

    Args:
      summaries: row label (e.g. "SGBM") -> a metrics.json-shaped dict.
      stds: optional row label -> {"backbone": {metric: std}, "refined": {...}} for "mean ± std".
    """
    header = "| Method | " + " | ".join(
        f"{METRIC_TITLES[name]} with DR | {METRIC_TITLES[name]} w/o DR" for name in METRIC_NAMES)
    lines = [header + " |", "|---" * (1 + 2 * len(METRIC_NAMES)) + "|"]
    for label, summary in summaries.items():
        spread = (stds or {}).get(label)
        cells = []
        for name in METRIC_NAMES:
            for method in ("refined", "backbone"):
                std = None if spread is None else spread[method][name]
                cells.append(format_value(name, summary[method][name], std))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def change_line(summary: Mapping[str, Any]) -> str:
    """One sentence with the relative change of every metric under refinement."""
    parts = []
    for name in METRIC_NAMES:
        change = relative_change(summary["backbone"][name], summary["refined"][name])
        parts.append(f"{METRIC_TITLES[name]} {change * 100:+.1f} %")
    return "Change with DR (relative): " + ", ".join(parts) + "."


def rows_to_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """The per-image CSV text (header + one line per image)."""
    columns = ["id", "fold", "num_pixels", "max_disparity"] + [
        f"{method}_{name}" for method in METHODS for name in METRIC_NAMES]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_text_atomic(path: os.PathLike | str, text: str | bytes) -> pathlib.Path:
    """Writes a file under a temporary name, then renames it: never a half-written file."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, text)


def write_json(path: os.PathLike | str, value: Any) -> pathlib.Path:
    return write_text_atomic(path, json.dumps(value, indent=2, sort_keys=False) + "\n")


def write_evaluation(result: EvaluationResult, out_dir: os.PathLike | str, *,
                     label: str = "backbone") -> dict[str, pathlib.Path]:
    """Writes metrics.json, per_image.csv, table.md (Table 1 layout, then the split by pixel
    region) and, when the result has it, regions.json into `out_dir`."""
    out_dir = pathlib.Path(out_dir)
    table = markdown_table({label: result.summary})
    table += "\n" + change_line(result.summary) + "\n"
    table += (f"\n{result.summary['num_images']} images; depth <= "
              f"{result.summary['protocol']['max_depth']:g} m, disparity < "
              f"{result.summary['protocol']['max_disparity']} px.\n")
    paths = {"metrics": write_json(out_dir / "metrics.json", result.summary),
             "per_image": write_text_atomic(out_dir / "per_image.csv", rows_to_csv(result.rows))}
    if result.regions is not None:
        table += "\n" + "\n".join(pixel_regions.markdown_lines(
            result.regions, (("backbone", "w/o DR"), ("refined", "with DR")), depth=True)) + "\n"
        paths["regions"] = write_json(out_dir / "regions.json", result.regions)
    paths["table"] = write_text_atomic(out_dir / "table.md", table)
    return paths
