"""k-fold cross-validation (the paper's KITTI protocol, Table 2).

For every fold k: fine-tune from a pretrained checkpoint (config.train.init_from) on the examples
of the other folds (config.data.folds, drawn from config.data.train_split), then evaluate the
held-out fold at full size. Reports per-fold metrics and their mean ± sample std over folds.
"""

from __future__ import annotations

import json
import os
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from drjax import evaluate
from drjax.errors import ConfigError, InputError
from drjax.experiments import _common


def fold_ids(data_dir, split: str) -> dict[int, list[str]]:
    """Example ids per fold of a prepared data set's split."""
    from drjax.data import pipeline

    folds: dict[int, list[str]] = {}
    for example in pipeline.iterate_examples(str(data_dir), split=split):
        name = example["id"].decode() if isinstance(example["id"], bytes) else str(example["id"])
        folds.setdefault(int(np.asarray(example["fold"])), []).append(name)
    return dict(sorted(folds.items()))


def fold_config(base, *, data_dir, pretrained, train_folds: Sequence[int], split: str,
                steps: int | None):
    """The fine-tuning config of one fold (a copy of `base`)."""
    config = base.copy_and_resolve_references()
    config.data.dir = str(data_dir)
    config.data.train_split = split
    config.data.folds = tuple(int(k) for k in train_folds)
    config.train.init_from = str(pretrained)
    config.eval.max_examples = 0  # the held-out fold is scored here, at full size
    if steps is not None:
        config.train.steps = int(steps)
    # A short fine-tune must not inherit a warm-up longer than itself.
    config.train.warmup_steps = min(int(config.train.warmup_steps), int(config.train.steps))
    return config


def aggregate(fold_summaries: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and sample standard deviation (ddof=1; 0 for one fold) over folds of every metric."""
    if not fold_summaries:
        raise InputError("k-fold: no fold had an image to evaluate")
    result: dict[str, Any] = {"mean": {}, "std": {}}
    for method in evaluate.METHODS:
        result["mean"][method], result["std"][method] = {}, {}
        for name in evaluate.METRIC_NAMES:
            values = np.array([s[method][name] for s in fold_summaries.values()], float)
            result["mean"][method][name] = float(values.mean())
            result["std"][method][name] = float(values.std(ddof=1)) if values.size > 1 else 0.0
    return result


def run_kfold(
    *,
    pretrained: os.PathLike | str,
    data_dir: os.PathLike | str,
    out_dir: os.PathLike | str,
    config=None,
    overrides: Sequence[str] = (),
    split: str = "all",
    steps: int | None = None,
    max_depth: float = 100.0,
    max_disparity: float | None = None,
    label: str | None = None,
    progress: bool = True,
    num_folds: int | None = None,
) -> dict[str, Any]:
    """Runs every fold and writes kfold.json, kfold.md and per_image.csv into `out_dir`.

    Args:
      pretrained: workdir of the model to fine-tune from, or refiner weights: "shipped"
        (the refiner drjax ships, pretrained on synthetic scenes) or a weights folder.
      data_dir: a prepared data set whose examples carry a `fold`.
      out_dir: results; fold k trains in out_dir/fold_k (a finished fold is not retrained).
      config: a config file (path or configs/ name) for the fine-tuning hyperparameters; None
        takes the pretrained run's own config. The model section is always the pretrained one.
      overrides: "a.b=value" config overrides (e.g. "train.learning_rate=1e-4").
      split: the split the folds are drawn from ("all" for a data set with no test split).
      steps: fine-tuning steps per fold (None: the config's train.steps).
      num_folds: when given, the number of folds the data set must have (InputError if not).

    Returns:
      The kfold.json content.
    """
    from drjax import configuration

    out_dir = pathlib.Path(out_dir)
    saved = _pretrained_config(pretrained)
    base = saved if config is None else _common.load_config(config)
    base.model = saved.model
    configuration.apply_overrides(base, list(overrides))
    if base.model.to_dict() != saved.model.to_dict():
        raise ConfigError("k-fold fine-tuning must keep the pretrained model's config.model")
    folds = fold_ids(data_dir, split)
    if len(folds) < 2:
        raise InputError(f"k-fold needs examples in at least 2 folds of split {split!r}, found "
                         f"{sorted(folds)}", data_dir)
    if num_folds is not None and len(folds) != int(num_folds):
        raise InputError(f"--folds {num_folds}: split {split!r} has examples in {len(folds)} "
                         f"folds; prepare the data set with --num-folds {num_folds} (the folds "
                         "are fixed when it is prepared)", data_dir)
    label = label or _common.backbone_label(data_dir)
    summaries, rows = {}, []
    for fold in folds:
        workdir = out_dir / f"fold_{fold}"
        config_k = fold_config(base, data_dir=data_dir, pretrained=pretrained, split=split,
                               train_folds=[k for k in folds if k != fold], steps=steps)
        _common.train(config_k, workdir)
        result = _common.evaluate_checkpoint(workdir, data_dir, split=split, folds=[fold],
                                             max_depth=max_depth, max_disparity=max_disparity,
                                             progress=progress)
        evaluate.write_evaluation(result, workdir / "eval", label=label)
        summaries[fold] = result.summary
        rows.extend(result.rows)
    report = {
        "num_folds": len(folds),
        "folds": [{"fold": k, "ids": folds[k], **summaries[k]} for k in folds],
        **aggregate(summaries),
        "num_images": sum(s["num_images"] for s in summaries.values()),
        "protocol": {"max_depth": float(max_depth), "max_disparity": sorted(
            {r["max_disparity"] for r in rows if r["num_pixels"] > 0})},
        "fine_tuning": {"pretrained": str(pretrained), "steps": int(base.train.steps
                                                                     if steps is None else steps),
                        "split": split},
    }
    evaluate.write_json(out_dir / "kfold.json", report)
    evaluate.write_text_atomic(out_dir / "per_image.csv", evaluate.rows_to_csv(rows))
    evaluate.write_text_atomic(out_dir / "kfold.md", kfold_markdown(report, label=label))
    return report


def _pretrained_config(pretrained):
    """The config of a training workdir, or the one a refiner weights folder was trained with
    ("shipped" included)."""
    from drjax import checkpoints, configuration
    from drjax.models import pretrained as weights

    folder = weights.resolve(pretrained)
    if folder is None:
        return checkpoints.read_config(pretrained)
    manifest = weights.read_manifest(folder)
    saved = manifest.get("config") or {"task": "refiner", "model": manifest["model"]}
    return configuration.from_json(json.dumps(saved))


def kfold_markdown(report: Mapping[str, Any], *, label: str) -> str:
    """Mean ± std table (Table 2 layout) followed by one row per fold."""
    table = evaluate.markdown_table({f"{label} ({report['num_folds']}-fold)": report["mean"]},
                                    {f"{label} ({report['num_folds']}-fold)": report["std"]})
    per_fold = evaluate.markdown_table(
        {f"fold {f['fold']} ({', '.join(f['ids'])})": f for f in report["folds"]})
    return (f"{table}\n{evaluate.change_line(report['mean'])}\n\nMean ± sample std over "
            f"{report['num_folds']} folds ({report['num_images']} images).\n\n"
            f"Per fold:\n\n{per_fold}")
