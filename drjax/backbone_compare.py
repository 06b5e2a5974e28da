"""Is one set of backbone weights better than another? A paired comparison on fresh scenes.

Two weights scored on the same images differ far less from each other than either differs from
one set of images to the next: on 100-pair synthetic worlds the per-image mean D1-3px of one
network moves by more than half a point between worlds, while two candidates on the same pairs
differ by a few tenths. So a choice between weights is made on the per-image *differences*
(candidate minus baseline, image by image), with their standard error, on scenes that neither
was trained on (`drjax backbone compare`).

Protocol: the demo's (`drjax.backbone_report`): per-image means over pixels with ground truth,
depth <= max_depth metres and true disparity below max_disparity px; EPE in pixels, D1 as
fractions, depth error in metres.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from drjax.backbone_report import METRICS, image_metrics
from drjax.data.synthetic import SyntheticConfig, synthetic_example
from drjax.evaluate import evaluation_mask_for

# A difference counts as real when it lies this many standard errors from zero (about 95 %).
DEFAULT_Z = 2.0


def synthetic_examples(seed: int, num_examples: int, *, height: int = 192, width: int = 384,
                       max_disparity: float = 192.0, world: str = "classic") -> Iterator[dict]:
    """The synthetic scenes (seed, 0) ... (seed, num_examples - 1), as prepared examples are
    (the same scenes `drjax prepare --source synthetic --seed SEED --world WORLD` renders),
    without SGBM.

    Yields dicts: "id", "left"/"right" (H, W, 3) uint8, "disparity_gt" (H, W) px,
    "depth_gt" (H, W) m, "valid" (H, W) uint8, "focal" px, "baseline" m, "doffs" px,
    "max_disparity" px (the searched range: truer disparities are not scored).
    """
    config = SyntheticConfig(height=height, width=width, world=world)
    for index in range(num_examples):
        example = synthetic_example((seed, index), config=config)
        calibration = example.calibration
        yield {"id": example.id, "left": example.left, "right": example.right,
               "disparity_gt": example.disparity_gt, "depth_gt": example.depth_gt,
               "valid": example.valid, "focal": np.float32(calibration.focal),
               "baseline": np.float32(calibration.baseline),
               "doffs": np.float32(calibration.doffs), "max_disparity": np.float32(max_disparity)}


def score_weights(backbones: Mapping[str, object], examples: Iterable[Mapping], *,
                  max_depth: float = 100.0, progress: bool = True) -> dict:
    """Per-image scores of several backbones on the same examples.

    Args:
      backbones: name -> drjax backbone callable ((left, right, calibration) -> disparity px).
      examples: dicts as `synthetic_examples` yields them.

    Returns:
      {"ids": [image id], "scores": {name: [{metric: value}]}}, one entry per image with
      scored pixels, in the same order for every backbone.
    """
    ids, scores = [], {name: [] for name in backbones}
    for example in tqdm(examples, desc="pairs", unit="img", disable=None if progress else True):
        mask, _ = evaluation_mask_for(example, max_depth=max_depth, max_disparity=None)
        if not mask.any():
            continue
        ids.append(str(example["id"]))
        for name, backbone in backbones.items():
            disparity, _ = backbone(np.asarray(example["left"]), np.asarray(example["right"]),
                                    None)
            scores[name].append(image_metrics(np.asarray(disparity, np.float32), example, mask))
    return {"ids": ids, "scores": scores}


def paired_differences(scores: Mapping[str, Sequence[Mapping[str, float]]], baseline: str, *,
                       metrics: Sequence[str] = METRICS, z: float = DEFAULT_Z) -> dict:
    """Each candidate's per-image mean beside the baseline's, and their paired difference.

    Pure: no I/O. Args:
      scores: name -> one {metric: value} per image, the same images in the same order for
        every name (as `score_weights` returns them).
      baseline: the name the others are compared with.
      z: how many standard errors from zero make a difference "lower" or "higher".

    Returns:
      {"num_images": N, "baseline": name, "means": {name: {metric: mean}},
       "differences": {candidate: {metric: {"mean": candidate - baseline (the metric's units),
       "standard_error", "lower_in": images where the candidate is lower, "higher_in",
       "verdict": "lower" | "higher" | "within noise"}}}}.

    Raises:
      ValueError: when the baseline is missing, the names score different numbers of images,
        or there are fewer than two images (no standard error).
    """
    if baseline not in scores:
        raise ValueError(f"baseline {baseline!r} is not among the scored weights "
                         f"{sorted(scores)}")
    counts = {name: len(rows) for name, rows in scores.items()}
    if len(set(counts.values())) != 1:
        raise ValueError(f"the weights were scored on different numbers of images: {counts}")
    count = counts[baseline]
    if count < 2:
        raise ValueError(f"a paired comparison needs at least 2 scored images, got {count}")
    values = {name: {m: np.array([row[m] for row in rows], np.float64) for m in metrics}
              for name, rows in scores.items()}
    result = {"num_images": count, "baseline": baseline,
              "means": {name: {m: float(v[m].mean()) for m in metrics}
                        for name, v in values.items()},
              "differences": {}}
    for name in scores:
        if name == baseline:
            continue
        result["differences"][name] = {}
        for m in metrics:
            delta = values[name][m] - values[baseline][m]
            mean = float(delta.mean())
            error = float(delta.std(ddof=1) / np.sqrt(count))
            verdict = ("lower" if mean + z * error < 0 else
                       "higher" if mean - z * error > 0 else "within noise")
            result["differences"][name][m] = {
                "mean": mean, "standard_error": error, "lower_in": int((delta < 0).sum()),
                "higher_in": int((delta > 0).sum()), "verdict": verdict}
    return result


def _value(metric: str, value: float) -> str:
    return f"{100 * value:.2f} %" if metric.startswith("d1") else f"{value:.3f}"


def _delta(metric: str, part: Mapping) -> str:
    scale, unit, digits = (100.0, " pt", 2) if metric.startswith("d1") else (1.0, "", 3)
    return (f"{scale * part['mean']:+.{digits}f} ± {scale * part['standard_error']:.{digits}f}"
            f"{unit} ({part['verdict']})")


COLUMNS = (("epe", "EPE (px)"), ("d1_3px", "D1-3px"), ("depth_error", "depth error (m)"))


def markdown(result: Mapping, *, title: str = "") -> str:
    """A table of each weights' means and, for the candidates, difference ± standard error."""
    lines = [f"### {title}", ""] if title else []
    header = " | ".join(label for _, label in COLUMNS)
    deltas = " | ".join(f"Δ {label}" for _, label in COLUMNS)
    lines += [f"| weights | {header} | {deltas} |", "|---" * (1 + 2 * len(COLUMNS)) + "|"]
    for name, means in result["means"].items():
        cells = [_value(m, means[m]) for m, _ in COLUMNS]
        part = result["differences"].get(name)
        changes = ([_delta(m, part[m]) for m, _ in COLUMNS] if part is not None
                   else ["baseline"] * len(COLUMNS))
        lines.append(f"| {name} | " + " | ".join(cells + changes) + " |")
    lines += ["", f"{result['num_images']} pairs scored; a difference is \"lower\" or "
              f"\"higher\" when it lies {DEFAULT_Z:g} standard errors of the paired "
              "per-image differences from zero.", "", ""]
    return "\n".join(lines)


def training_seeds(manifest: Mapping) -> set[int]:
    """The synthetic data seeds a weights folder's manifest says it was trained on, stage by
    stage back through "init_from" (a training workdir's manifest names none): a flat list of
    earlier stages (the shipped manifests), a record nesting each one (as packaged), or both;
    weights interpolated from two (`drjax backbone interpolate`) add the start's
    "interpolation" "training_seeds"."""
    seeds, pending = set(), [manifest]
    while pending:
        stage = pending.pop()
        if isinstance(stage, Sequence) and not isinstance(stage, str):
            pending.extend(stage)
        elif isinstance(stage, Mapping):
            if stage.get("data_seed") is not None:
                seeds.add(int(stage["data_seed"]))
            pending.append(stage.get("init_from"))
            start = (stage.get("interpolation") or {}).get("start") or {}
            seeds.update(int(seed) for seed in start.get("training_seeds") or ())
    return seeds
