"""The paper experiment's per-image scores of a run: its backbone alone or its refiner on a
prepared data set, cached in the run's folder (drjax.experiments.paper, paper_more)."""

from __future__ import annotations

import json
import pathlib
from typing import Any

from drjax import evaluate
from drjax.experiments import _common


def backbone_scores(data_dir, max_depth: float, progress: bool = True, on_image=None):
    """evaluate's result for the data set's backbone alone (its "refined" = its "backbone")."""
    import numpy as np

    from drjax.data import pipeline

    pairs = ((example, evaluate.clamped_backbone(example, max_input_depth=np.inf))
             for example in pipeline.iterate_examples(str(data_dir), split="all"))
    return evaluate.evaluate_predictions(pairs, max_depth=max_depth, on_image=on_image,
                                         progress=progress)


def sealed_scores(run_dir: pathlib.Path, data_dir: str, *, workdir=None, max_depth: float,
                  progress: bool = True, name: str = "sealed.json") -> list[dict[str, Any]]:
    """Per-image rows of a run on the sealed set (cached in run_dir/<name>): the refiner in
    `workdir`, or with workdir None the data set's backbone alone."""
    from drjax.data import pipeline

    path = pathlib.Path(run_dir) / name
    info = pipeline.dataset_info(data_dir)
    key = {"weights": info.get("backbone_weights"), "pairs": info.get("num_examples"),
           "seed": info.get("seed"), "max_depth": float(max_depth)}
    if path.is_file():
        cached = json.loads(path.read_text())
        if cached["key"] == key:
            return cached["rows"]
    if workdir is None:
        result = backbone_scores(data_dir, max_depth, progress)
    else:
        result = _common.evaluate_checkpoint(workdir, data_dir, split="all",
                                             max_depth=max_depth, progress=progress)
    evaluate.write_json(path, {"key": key, "rows": result.rows})
    return result.rows
