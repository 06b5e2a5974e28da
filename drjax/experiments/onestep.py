"""Two-step vs one-step (the paper's Table 3): a refiner on top of a stereo backbone, or the same
extra compute spent fine-tuning the backbone itself on depth.

- two-step: the learned backbone (trained with the disparity loss) and the DR refiner trained on
  its disparities (`Setup.model()`, OUT/runs/twostep_refiner);
- one-step: the same backbone fine-tuned with the depth loss (smooth L1 on Z = f b / d, the
  Pseudo-LiDAR++ regime) on the refiner's training split, for as many steps as fit in the
  refiner's training wall time (a short probe measures seconds per step; OUT/runs/onestep_backbone);
- both: the same synthetic data set prepared with the fine-tuned backbone
  (OUT/data/synthetic-onestep) and the same refiner config trained on it (OUT/runs/onestep_refiner).

All four are scored on the held-out split: OUT/onestep/{onestep.json, onestep.md}.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from collections.abc import Mapping, Sequence
from typing import Any

from drjax import evaluate
from drjax.errors import ConfigError, InputError
from drjax.experiments import _common
from drjax.tasks.backbone import SHIPPED

# The one-step fine-tune keeps stage 1's schedule keys (batch 4, 200 warm-up steps, ...): the
# model and loss weights come from the weights' manifest.
BACKBONE_CONFIG = "backbone_synthetic:stage=1"
REFINER_CONFIG = "synthetic_paper"  # the paper's refiner, as `drjax demo` trains on this backbone
ROWS = ("learned (disparity loss)", "+ DR (two-step)", "learned fine-tuned on depth (one-step)",
        "one-step + DR")
PLAN_NAME = "onestep_plan.json"


def finetune_config(setup, data_dir: str, *, steps: int, learning_rate: float,
                    overrides: Sequence[str] = ()):
    """The backbone config that fine-tunes setup.backbone_checkpoint (None = shipped) on the
    depth loss for `steps` steps: its model from the weights' manifest, crops as the refiner's,
    augmentation and cross-entropy weight as the weights were trained with (when recorded)."""
    from ml_collections import ConfigDict

    from drjax import configuration
    from drjax.backbones import learned

    _, _, manifest = learned.load(setup.backbone_checkpoint)
    config = _common.load_config(BACKBONE_CONFIG)
    config.model = ConfigDict(manifest["model"])
    trained = dict(manifest.get("config", {}).get("train", {}))
    train = config.train
    train.steps = int(steps)
    train.warmup_steps = min(int(train.warmup_steps), int(steps) // 10)
    train.learning_rate = float(learning_rate)
    train.backbone_loss = "depth"
    train.init_from = str(setup.backbone_checkpoint or SHIPPED)
    train.max_depth = float(setup.max_depth)
    for key in ("augment_strength", "cross_entropy_weight", "out_of_view_weight",
                "occluded_weight"):
        train[key] = float(trained.get(key, train[key]))
    train.loss_reduction = str(trained.get("loss_reduction", train.loss_reduction))
    config.eval.max_examples = 0  # scored by the experiment on the data set it prepares
    config.seed = int(setup.seed)
    config.data.dir = str(data_dir)
    config.data.crop_size = tuple(setup.config_for().data.crop_size)
    configuration.apply_overrides(config, overrides)
    return config


def fine_tune(setup, data_dir: str, workdir, *, budget_seconds: float, probe_steps: int,
              learning_rate: float, max_steps: int | None, overrides: Sequence[str] = ()
              ) -> dict[str, Any]:
    """Fine-tunes the backbone on depth in `workdir` for about `budget_seconds` of wall time, in
    two legs as `drjax demo` trains: a `probe_steps` run measures seconds per step, then the run
    resumes to the steps that fit the time left (it recompiles once more), at least the probe's,
    at most `max_steps`. Returns the plan; reuses or resumes an earlier run in `workdir`."""
    from drjax.demo import _train_iterator
    from drjax.train import train_and_evaluate

    saved = workdir / PLAN_NAME
    probe_steps = min(probe_steps, max_steps or probe_steps)
    if saved.is_file():
        plan = json.loads(saved.read_text())
    else:
        if probe_steps < 3:
            raise ConfigError(f"the probe needs at least 3 steps to time one, got {probe_steps}")
        shutil.rmtree(workdir, ignore_errors=True)  # an interrupted probe would time no step
        probe = finetune_config(setup, data_dir, steps=probe_steps,
                                learning_rate=learning_rate, overrides=overrides)
        iterator = _train_iterator(probe, data_dir)
        start = time.perf_counter()
        train_and_evaluate(probe, workdir, train_iterator=iterator)
        elapsed = time.perf_counter() - start
        per_step = iterator.seconds_per_step()
        first = iterator.times[1] - iterator.times[0]
        if not per_step > 0:
            raise InputError(f"the {probe_steps}-step probe timed no step", workdir)
        fitted = probe_steps + int((budget_seconds - elapsed - first) / per_step)
        steps = max(probe_steps, min(fitted, max_steps) if max_steps else fitted)
        plan = {"budget_seconds": budget_seconds, "probe_steps": probe_steps,
                "probe_seconds": elapsed, "seconds_per_step": per_step,
                "first_step_seconds": first, "fitted_steps": fitted, "steps": steps,
                "learning_rate": learning_rate}
        evaluate.write_json(saved, plan)
    if plan["steps"] > plan["probe_steps"]:
        _common.train(finetune_config(setup, data_dir, steps=plan["steps"],
                                      learning_rate=learning_rate, overrides=overrides), workdir)
    return plan


def run_one_step(setup, *, probe_steps: int = 10, learning_rate: float = 1e-4,
                 max_steps: int | None = None, backbone_overrides: Sequence[str] = ()
                 ) -> dict[str, Any]:
    """Table 3 on the synthetic world seen through the learned backbone (setup.backbone_checkpoint,
    None = shipped); the refiner config is setup.config (default configs/synthetic_paper.py).

    Returns the onestep.json content: "rows" (label -> held-out metrics), "seconds" (the extra
    training each row took), "plan" (the fine-tuning's probe and steps), "summaries".
    """
    if setup.data_dir or setup.checkpoint:
        raise InputError("the one-step experiment prepares and trains everything itself on the "
                         "synthetic world; drop --data-dir / --checkpoint",
                         setup.data_dir or setup.checkpoint)
    timer = setup.timer
    setup = dataclasses.replace(setup, backbone="learned", config=setup.config or REFINER_CONFIG)
    setup.timer = timer  # one timings.json: a caller's timer (drjax experiment results) sees these
    runs = setup.out / "runs"
    data_dir = setup.data()
    # Its own workdir: OUT/runs/multiplicative may hold a refiner of another experiment's
    # backbone or config, which would be reused silently.
    two_step = setup.model(variant="twostep_refiner")
    refiner_seconds = float(setup.timer.seconds["train twostep_refiner"])

    workdir = runs / "onestep_backbone"
    plan_file = workdir / PLAN_NAME
    reused = plan_file.is_file() and _common.finished(
        workdir, json.loads(plan_file.read_text())["steps"]) is not None
    with setup.timer.stage("train onestep_backbone", skip=reused):
        plan = fine_tune(setup, data_dir, workdir, budget_seconds=refiner_seconds,
                         probe_steps=probe_steps, learning_rate=learning_rate,
                         max_steps=max_steps, overrides=backbone_overrides)

    options = setup.synthetic_options()
    options["backbone_options"] = {"checkpoint": str(workdir)}
    folder = setup.out / "data" / "synthetic-onestep"
    reused = (folder / _common.PREPARED_MARKER).is_file()
    with setup.timer.stage("prepare synthetic-onestep", skip=reused):
        onestep_data = _common.prepare_once(folder, source="synthetic", **options)
    refiner = setup.config_for(["model.mode=multiplicative"])
    refiner.data.dir = onestep_data
    one_step = runs / "onestep_refiner"
    reused = _common.finished(one_step, refiner.train.steps) is not None
    with setup.timer.stage("train onestep_refiner", skip=reused):
        _common.train(refiner, one_step)

    summaries = {}
    with setup.timer.stage("onestep evaluate"):
        for name, (run, data) in {"two_step": (two_step, data_dir),
                                  "one_step": (one_step, onestep_data)}.items():
            summaries[name] = _common.evaluate_checkpoint(
                run, data, split="test", max_depth=setup.max_depth,
                max_disparity=setup.max_disparity, progress=setup.progress).summary
    timings = setup.timer.seconds
    finetune = float(timings["train onestep_backbone"])
    report = {
        "rows": dict(zip(ROWS, [summaries[run][method] for run in ("two_step", "one_step")
                                for method in ("backbone", "refined")], strict=True)),
        "seconds": dict(zip(ROWS, (0.0, refiner_seconds, finetune,
                                   finetune + float(timings["train onestep_refiner"])),
                            strict=True)),
        "plan": plan,
        "summaries": summaries,
        "workdirs": {"two_step_refiner": str(two_step), "onestep_backbone": str(workdir),
                     "onestep_refiner": str(one_step)},
        "data": {"two_step": data_dir, "one_step": onestep_data},
    }
    out = setup.out / "onestep"
    evaluate.write_json(out / "onestep.json", report)
    evaluate.write_text_atomic(out / "onestep.md", onestep_markdown(report))
    return report


def onestep_markdown(report: Mapping[str, Any]) -> str:
    """One row per method: the five held-out metrics and the extra training seconds."""
    names = evaluate.METRIC_NAMES
    lines = ["| Method | " + " | ".join(evaluate.METRIC_TITLES[n] for n in names)
             + " | Extra training (s) |", "|---" * (len(names) + 2) + "|"]
    for label, values in report["rows"].items():
        cells = [evaluate.format_value(n, values[n]) if math.isfinite(values[n]) else "n/a"
                 for n in names]
        lines.append(f"| {label} | " + " | ".join(cells)
                     + f" | {report['seconds'][label]:.1f} |")
    plan = report["plan"]
    return ("Two-step (backbone + DR) vs one-step (the backbone fine-tuned on depth for the "
            "refiner's training time), held-out split:\n\n" + "\n".join(lines) + "\n\n"
            f"One-step fine-tuning: {plan['steps']} steps at learning rate "
            f"{plan['learning_rate']:g}: a {plan['probe_steps']}-step probe "
            f"({plan['seconds_per_step']:.3f} s/step), then the steps that fit the refiner's "
            f"{plan['budget_seconds']:.1f} s of training (fit: {plan['fitted_steps']}; at least "
            "the probe's).\n")
