"""Choosing a fine-tuned refiner on a validation fold: early stopping that can also say "keep
the pretrained weights".

Fine-tuning a pretrained refiner on a few hundred pairs can cost held-out accuracy as easily as
it buys it (docs/BACKBONE.md, the demo's fine-tuning). So `drjax demo` trains on all folds of
its training split but one, keeps a checkpoint every few steps, and scores each of them, and
the pretrained weights as step 0, on the fold it held out; the lowest mean depth error wins.
The test split is never looked at to choose.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import Any

from drjax import checkpoints, evaluate
from drjax.data import pipeline
from drjax.errors import ConfigError
from drjax.models import pretrained as pretrained_weights
from drjax.train import build_model

PRETRAINED_STEP = 0  # the candidate "no fine-tuning": the weights the run started from
SELECTION_NAME = "selection.json"


def validation_split(num_folds: int) -> tuple[tuple[int, ...], int]:
    """(folds to train on, fold to validate on) of a data set with `num_folds` folds: the last
    fold is held out."""
    if int(num_folds) < 2:
        raise ConfigError(f"choosing on a validation fold needs >= 2 folds, the data set has "
                          f"{num_folds}")
    return tuple(range(int(num_folds) - 1)), int(num_folds) - 1


def choose(scores: Sequence[dict]) -> dict:
    """The candidate with the lowest "depth_error" (m); a tie goes to the fewer steps.

    scores: [{"step": int, "depth_error": float, ...}], one per candidate; non-finite errors
    never win. Pure."""
    finite = [s for s in scores if s["depth_error"] == s["depth_error"]
              and abs(s["depth_error"]) != float("inf")]
    if not finite:
        raise ConfigError("no candidate has a finite validation depth error")
    return min(finite, key=lambda s: (s["depth_error"], s["step"]))


def score_candidates(workdir, data_dir, *, fold: int, pretrained: pathlib.Path | None,
                     progress: bool = False) -> list[dict[str, Any]]:
    """Validation scores of every checkpoint kept in `workdir` and of the `pretrained` weights
    folder it started from (step 0): [{"step", "depth_error" (m), "epe" (px), "num_images"}],
    on fold `fold` of the data set's training split."""
    config = checkpoints.read_config(workdir)
    trained_on = tuple(config.data.folds)
    if not trained_on or int(fold) in trained_on:
        raise ConfigError(f"{workdir}: its run trained on fold {fold} "
                          f"(folds {list(trained_on) or 'all'}), so that fold cannot choose "
                          "among its checkpoints; use another output folder or --no-select")
    model = build_model(config)

    def score(params) -> dict:
        examples = pipeline.iterate_examples(str(data_dir), split="train", folds=(fold,))
        summary = evaluate.evaluate(model, params, examples, progress=progress).summary
        refined = summary["refined"]
        return {"depth_error": float(refined["depth_error"]), "epe": float(refined["epe"]),
                "num_images": int(summary["num_images"])}

    scores = []
    if pretrained is not None:
        params = pretrained_weights.load_params(pretrained, config.model)
        scores.append({"step": PRETRAINED_STEP, **score(params)})
    for step in checkpoints.kept_steps(workdir):
        params, _ = checkpoints.restore_params(workdir, step=step)
        scores.append({"step": step, **score(params)})
    return scores


def selected_refiner(workdir, choice: dict, *, pretrained: pathlib.Path | None,
                     out_dir: pathlib.Path) -> pathlib.Path:
    """The refiner that `choice` names, loadable by drjax.loading.load_for_inference: the
    workdir itself for its latest step, the `pretrained` folder for step 0, else that step's
    checkpoint written as a weights folder into `out_dir`."""
    step = int(choice["step"])
    if step == PRETRAINED_STEP and pretrained is not None:
        return pathlib.Path(pretrained)
    if step == checkpoints.latest_step(workdir):
        return pathlib.Path(workdir)
    return pretrained_weights.package(workdir, out_dir, step=step,
                                      extra={"selected_on": "validation fold"})


def describe(scores: Sequence[dict], choice: dict, *, fold: int) -> str:
    """One line: each candidate's validation depth error and the one chosen."""
    def name(step):
        return "pretrained" if step == PRETRAINED_STEP else f"step {step}"

    listed = ", ".join(f"{name(s['step'])} {s['depth_error']:.3f} m" for s in scores)
    images = scores[0]["num_images"] if scores else 0
    return (f"validation fold {fold} of the training split ({images} pairs, never trained on): "
            f"{listed}; chosen: {name(int(choice['step']))}")
