"""The main job, `drjax demo`: from nothing to a trained refiner, its table, figures and outputs.

Everything goes under one folder (default ./drjax-demo):

  data/synthetic/      the rendered synthetic world with the backbone's disparities (TFDS
                       array_record); the backbone is drjax's learned stereo network with its
                       shipped weights (`--backbone sgbm` for OpenCV's SGBM)
  runs/multiplicative/ the training workdir: config.json, checkpoints/, metrics.jsonl
  eval/                metrics.json (with "network_off": the refiner with its network output
                       zeroed, i.e. only its input processing), per_image.csv, table.md (the
                       paper's Table 1 layout), network_off.json
  quadratic/           quadratic.json, quadratic.png (error vs distance, the paper's Fig. 2)
  shading/             shading.png (the paper's Fig. 1)
  infer/input, infer/output   a few held-out pairs as files, and what `drjax infer` made of them
  timings.json         seconds per stage

Time budget: the data set is sized and the training steps are fitted to `minutes`. Training runs
in two legs: a short probe (the warm-up steps) measures seconds per step on this machine, then
the run resumes from the probe's checkpoint to the step count that fills the time left after a
reserve for evaluation and inference. A second `drjax demo` on the same folder reuses the data
set and a finished run.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from drjax import checkpoints, distributed, evaluate, infer, loading, selection
from drjax.backbones import learned, make_backbone
from drjax.data import formats, pipeline
from drjax.errors import ConfigError
from drjax.evaluate import write_json
from drjax.experiments import _common, analysis
from drjax.geometry import Calibration
from drjax.models import pretrained
from drjax.train import build_model, train_and_evaluate

SMOKE_OVERRIDES = (
    "data.crop_size=(32, 64)", "model.features=(8, 16)", "train.batch_size=4",
    "train.warmup_steps=2", "train.log_every=2", "train.checkpoint_every=1000",
    "train.init_from=",  # the shipped refiner has the full-size network
)


@dataclasses.dataclass(frozen=True)
class Plan:
    """Sizes of one demo run."""

    num_examples: int
    height: int
    width: int
    probe_steps: int
    min_steps: int
    max_steps: int
    reserve_seconds: float  # kept for evaluation, figures and inference
    infer_pairs: int = 3
    select: bool = False  # choose the refiner on a validation fold (drjax.selection)


def make_plan(minutes: float, *, smoke: bool, config) -> Plan:
    """The data size and step bounds for a budget of `minutes` (the config's sizes at >= 8)."""
    if not minutes > 0:
        raise ConfigError(f"--minutes must be positive, got {minutes}")
    spec = config.data.auto_prepare
    if smoke:
        return Plan(10, 48, 96, probe_steps=3, min_steps=4, max_steps=8, reserve_seconds=0,
                    infer_pairs=2)
    share = min(1.0, minutes / 8.0)
    return Plan(
        num_examples=max(40, int(round(int(spec.num_examples) * share))),
        height=int(spec.height), width=int(spec.width),
        probe_steps=max(1, int(config.train.warmup_steps)),
        min_steps=int(config.train.warmup_steps) + 10, max_steps=20000,
        reserve_seconds=max(40.0, 0.12 * minutes * 60),
    )


class _TimedIterator:
    """Delegates to a training iterator and records when each batch is taken (one per step)."""

    def __init__(self, iterator):
        self.iterator, self.times = iterator, []

    def __iter__(self):
        return self

    def __next__(self):
        self.times.append(time.perf_counter())
        return next(self.iterator)

    def get_state(self):
        return self.iterator.get_state()

    def set_state(self, state):
        self.iterator.set_state(state)

    def seconds_per_step(self) -> float:
        """Median gap between batches over the later half (past compilation and warm-up)."""
        gaps = [b - a for a, b in zip(self.times[1:], self.times[2:], strict=False)]
        steady = sorted(gaps[len(gaps) // 2 :])
        return steady[len(steady) // 2] if steady else float("nan")


def _train_iterator(config, data_dir):
    batch = distributed.local_batch_size(int(config.train.batch_size),
                                         device_count=jax.device_count(),
                                         process_count=jax.process_count())
    return _TimedIterator(pipeline.make_train_iterator(
        data_dir, batch_size=batch, crop_size=tuple(config.data.crop_size),
        seed=int(config.seed), split=config.data.train_split,
        folds=tuple(config.data.folds) or None))


# Checkpoints kept for choosing on the validation fold: about this many over the run.
SELECTION_CHECKPOINTS = 4
SELECTION_SECONDS = 30.0  # reserved for scoring them (about 5 s each at the demo's size)


def train_within(config, workdir, data_dir, *, seconds: float, plan: Plan, say) -> dict:
    """Trains `config` so that the whole run takes about `seconds`; returns the final metrics."""
    config.data.dir = str(data_dir)
    config.eval.max_examples = 0  # the demo evaluates the held-out split itself
    if (pathlib.Path(workdir) / checkpoints.CONFIG_NAME).is_file():
        planned = int(checkpoints.read_config(workdir).train.steps)
        if planned > plan.probe_steps:  # an earlier demo got past its probe: finish that plan
            done = _common.finished(workdir, planned)
            say(f"{'reusing' if done else 'resuming'} the training run in {workdir}")
            config.train.steps = planned
            return done or _common.train(config, workdir)
    start = time.perf_counter()
    probe = config.copy_and_resolve_references()
    probe.train.steps = plan.probe_steps
    iterator = _train_iterator(probe, data_dir)
    train_and_evaluate(probe, workdir, train_iterator=iterator)
    per_step = iterator.seconds_per_step()
    first_step = iterator.times[1] - iterator.times[0] if len(iterator.times) > 1 else 0.0
    left = seconds - (time.perf_counter() - start) - first_step  # the resumed leg recompiles
    # 10 % slack: the step time drifts when the machine gets busier after the probe.
    fitted = plan.probe_steps + 0.9 * left / per_step if per_step > 0 else plan.min_steps
    steps = int(min(plan.max_steps, max(plan.min_steps, fitted)))
    say(f"training: {per_step:.2f} s/step here, {steps} steps fit the budget")
    if plan.select:  # candidates for the validation fold, spread over the run
        config.train.checkpoint_every = max(1, -(-steps // SELECTION_CHECKPOINTS))
        config.train.keep_checkpoints = SELECTION_CHECKPOINTS + 2
    write_json(pathlib.Path(workdir) / "demo_plan.json", {
        "budget_seconds": seconds, "probe_steps": plan.probe_steps, "seconds_per_step": per_step,
        "first_step_seconds": first_step, "steps": steps})
    config.train.steps = steps
    return _common.train(config, workdir) if steps > plan.probe_steps else {}


def _held_out_pairs(data_dir, folder: pathlib.Path, count: int) -> list[dict]:
    """Writes the first `count` held-out pairs as PNG files; returns their cameras."""
    for side in ("left", "right"):
        (folder / side).mkdir(parents=True, exist_ok=True)
    cameras = []
    for example in pipeline.iterate_examples(str(data_dir), split="test"):
        name = example["id"].decode() if isinstance(example["id"], bytes) else str(example["id"])
        name = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
        formats.write_png(folder / "left" / f"{name}.png", np.asarray(example["left"]))
        formats.write_png(folder / "right" / f"{name}.png", np.asarray(example["right"]))
        cameras.append({k: float(np.asarray(example[k])) for k in
                        ("focal", "baseline", "doffs", "max_disparity")})
        if len(cameras) >= count:
            break
    return cameras


# The refiner config each backbone's demo trains by default (see `default_config`).
DEFAULT_CONFIGS = {"learned": "synthetic_paper_finetune", "sgbm": "synthetic"}
FROM_SCRATCH_CONFIGS = {"learned": "synthetic_paper", "sgbm": "synthetic"}


def default_config(backbone: str, *, from_scratch: bool = False) -> str:
    """The paper's refiner on the learned backbone, fine-tuned from the shipped pretrained
    refiner (from random weights with `from_scratch`); on SGBM the extensions (backbone_valid
    input, 100 m clamp) that measured best there (configs/synthetic.py)."""
    if backbone not in DEFAULT_CONFIGS:
        raise ConfigError(f"--backbone must be one of {tuple(DEFAULT_CONFIGS)}, got {backbone!r}")
    return (FROM_SCRATCH_CONFIGS if from_scratch else DEFAULT_CONFIGS)[backbone]


def _refiner_start(config, *, say, backbone="learned", backbone_checkpoint=None) -> str:
    """What the demo's refiner starts from, in words; notes a pretrained refiner made on another
    backbone than the demo's (fine-tuning goes on: its training split adapts it)."""
    init_from = str(config.train.get("init_from") or "")
    if not init_from:
        return "trained from random weights"
    folder = pretrained.resolve(init_from)  # missing shipped weights: fail before any work
    if folder is None:
        return f"fine-tuned from the training run {init_from}"
    manifest = pretrained.read_manifest(folder)
    made_on = manifest.get("backbone") or {}
    if backbone == "learned" and not learned.recorded_on_weights(made_on, backbone_checkpoint):
        trained_on = made_on.get("checkpoint") or "shipped with drjax"
        if made_on.get("weights"):
            trained_on += f", weights {made_on['weights']}"
        say(f"note: the pretrained refiner in {folder} was trained on the backbone "
            f"{trained_on}, not {backbone_checkpoint or 'the shipped one'}; fine-tuning adapts it")
    data = manifest.get("data") or {}
    where = "the shipped pretrained refiner" if init_from == pretrained.SHIPPED else str(folder)
    return (f"fine-tuned from {where} ({pretrained.training_steps(manifest)} steps on "
            f"{data.get('num_examples', '?')} synthetic scenes of seed {data.get('seed', '?')})")


def _pretrained_folder(config) -> pathlib.Path | None:
    """The weights folder config.train.init_from names (None: random weights or a workdir)."""
    init_from = str(config.train.get("init_from") or "")
    return pretrained.resolve(init_from) if init_from else None


def infer_held_out(workdir, data_dir, out: pathlib.Path, *, count: int, refiner=None):
    """`drjax infer` (the data set's backbone and camera) on `count` held-out pairs with the
    `refiner` (default: the latest checkpoint of `workdir`)."""
    cameras = _held_out_pairs(data_dir, out / "input", count)
    camera = cameras[0]  # the synthetic world has one camera
    model, params, _ = loading.load_for_inference(refiner or workdir)
    pairs, skipped = infer.match_pairs(str(out / "input" / "left" / "*.png"),
                                       str(out / "input" / "right" / "*.png"))
    record = checkpoints.read_backbone_record(workdir) or {}
    if record.get("name") == "learned":
        backbone = make_backbone("learned", checkpoint=record.get("checkpoint"))
    else:
        backbone = make_backbone("sgbm",
                                 num_disparities=int(-(-camera["max_disparity"] // 16) * 16))
    return infer.infer_files(
        pairs, refiner=infer.BatchRefiner(model, params), backbone=backbone,
        camera=infer.CameraInfo(Calibration(camera["focal"], camera["baseline"], camera["doffs"])),
        out_dir=out / "output", save_backbone=True, skipped=skipped,
    )


def evaluate_held_out(workdir, data_dir, out: pathlib.Path, *, label: str, progress: bool,
                      refiner=None) -> dict[str, Any]:
    """One pass over the held-out split: Table 1, the quadratic-error plot and shading images,
    of the `refiner` (default: the latest checkpoint of `workdir`)."""
    pool, rows = analysis.PixelPool(), analysis.ShadingRows(3)

    def both(example, prediction, mask):
        pool(example, prediction, mask)
        rows(example, prediction, mask)

    result = _common.evaluate_checkpoint(refiner or workdir, data_dir, split="test",
                                         on_image=both, progress=progress)
    network_off = evaluate_network_off(refiner or workdir, data_dir, out, progress=progress)
    result.summary["network_off"] = network_off["refined"]
    before = evaluate_before_fine_tuning(workdir, data_dir, out, progress=progress)
    if before is not None:
        result.summary["before_fine_tuning"] = before["refined"]
    written = {"eval": evaluate.write_evaluation(result, out / "eval", label=label)}
    pixels = pool.arrays()
    quadratic = analysis.quadratic_analysis(pixels["gt"], pixels["backbone"], pixels["refined"])
    written["quadratic"] = analysis.write_quadratic(quadratic, out / "quadratic", label=label)
    written["shading"] = analysis.write_shading(rows, out / "shading", label=label)
    return {"summary": result.summary, "written": written, "quadratic": quadratic,
            "network_off": network_off, "before_fine_tuning": before}


def evaluate_before_fine_tuning(workdir, data_dir, out: pathlib.Path, *, progress: bool
                                ) -> dict | None:
    """The held-out scores of the pretrained refiner the run fine-tuned (config.train.init_from
    naming weights, such as the shipped ones) as it was before the demo's training, written to
    eval/before_fine_tuning.json; None for a run from random weights or from a workdir."""
    config = checkpoints.read_config(workdir)  # the fine-tuned params are not needed here
    folder = _pretrained_folder(config)
    if folder is None:
        return None
    params = pretrained.load_params(folder, config.model)
    result = evaluate.evaluate(build_model(config), params,
                               pipeline.iterate_examples(str(data_dir), split="test"),
                               progress=progress)
    evaluate.write_json(out / "eval" / "before_fine_tuning.json", result.summary)
    return result.summary


def evaluate_network_off(workdir, data_dir, out: pathlib.Path, *, progress: bool) -> dict:
    """The held-out scores of the refiner with its network output zeroed (its residual head's
    weights set to 0): only its input processing, such as a clamp, is left. Without a clamp
    "refined" equals the backbone. Written to eval/network_off.json (and clamp_only.json,
    its older name, when the model clamps)."""
    model, params, _ = loading.load_for_inference(workdir)
    silent = jax.tree_util.tree_map_with_path(
        lambda path, leaf: np.zeros_like(leaf) if "residual_head" in jax.tree_util.keystr(path)
        else leaf, params)
    result = evaluate.evaluate(model, silent,
                               pipeline.iterate_examples(str(data_dir), split="test"),
                               progress=progress)
    evaluate.write_json(out / "eval" / "network_off.json", result.summary)
    if getattr(model, "max_input_depth", None) is not None:
        evaluate.write_json(out / "eval" / "clamp_only.json", result.summary)
    return result.summary


def run_demo(
    out="drjax-demo",
    *,
    minutes: float = 9.0,
    smoke: bool = False,
    config: str | None = None,
    overrides: Sequence[str] = (),
    backbone: str = "learned",
    backbone_checkpoint: str | None = None,
    from_scratch: bool = False,
    select: bool | None = None,
    progress: bool = True,
    say: Callable[[str], None] = lambda text: print(text, file=sys.stderr),
) -> dict[str, Any]:
    """Runs the main job into `out` within about `minutes`; returns the summary and the paths.

    Args:
      out: output folder (created).
      minutes: wall-clock budget; more minutes buy more data and training steps.
      smoke: a tiny data set and network (seconds; for tests).
      config: config file or configs/ name (default: configs/synthetic_paper_finetune.py on
        the learned backbone, configs/synthetic.py on SGBM).
      overrides: "key=value" config overrides applied last.
      backbone: "learned" (drjax's stereo network) or "sgbm".
      backbone_checkpoint: the learned backbone's weights (None = the shipped ones).
      from_scratch: train the refiner from random weights (config.train.init_from="").
      select: train on all folds of the training split but one and keep, of the pretrained
        refiner and the run's checkpoints, the one with the lowest depth error on that fold
        (drjax.selection); None = when fine-tuning a pretrained refiner (a weights folder).
    """
    started = time.perf_counter()
    out = pathlib.Path(out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    config = config or default_config(backbone, from_scratch=from_scratch)
    if backbone_checkpoint is not None and backbone != "learned":
        raise ConfigError("--backbone-checkpoint applies to --backbone learned")
    base = _common.load_config(config, list(SMOKE_OVERRIDES if smoke else ())
                               + (["train.init_from="] if from_scratch else []) + list(overrides))
    start_from = _refiner_start(base, say=say, backbone=backbone,
                                backbone_checkpoint=backbone_checkpoint)
    pretrained_folder = _pretrained_folder(base)
    select = pretrained_folder is not None if select is None else bool(select)
    plan = make_plan(minutes, smoke=smoke, config=base)
    if select:  # scoring the candidates on the validation fold takes seconds each
        plan = dataclasses.replace(plan, select=True, reserve_seconds=plan.reserve_seconds + (
            0 if smoke else SELECTION_SECONDS))
    timer = _common.Timer(out)
    label = {"learned": "learned (DrStereo)", "sgbm": "SGBM"}[backbone]
    options = {"checkpoint": backbone_checkpoint} if backbone == "learned" else {}
    if backbone == "learned":
        make_backbone("learned", checkpoint=backbone_checkpoint)  # missing weights: fail now
    with timer.stage("prepare"):
        say(f"[1/4] rendering {plan.num_examples} synthetic {plan.width}x{plan.height} pairs "
            f"and running the {label} backbone")
        data_dir = _common.prepare_once(
            out / "data" / ("synthetic" if backbone == "sgbm" else f"synthetic-{backbone}"),
            source="synthetic", num_examples=plan.num_examples,
            height=plan.height, width=plan.width, seed=int(base.seed),
            backbone=backbone, backbone_options=options)
    workdir = out / "runs" / "multiplicative"
    if select:
        folds, validation_fold = selection.validation_split(
            pipeline.dataset_info(data_dir).get("num_folds", 1))
        base.data.folds = folds
    with timer.stage("train"):
        seconds = minutes * 60 - (time.perf_counter() - started) - plan.reserve_seconds
        say(f"[2/4] training the refiner for about {max(seconds, 0) / 60:.1f} min")
        train_within(base, workdir, data_dir, seconds=seconds, plan=plan, say=say)
    refiner, chosen_line = workdir, None
    if select:
        with timer.stage("select"):
            scores = selection.score_candidates(workdir, data_dir, fold=validation_fold,
                                                pretrained=pretrained_folder, progress=progress)
            choice = selection.choose(scores)
            refiner = selection.selected_refiner(workdir, choice, pretrained=pretrained_folder,
                                                 out_dir=out / "runs" / "selected")
            chosen_line = selection.describe(scores, choice, fold=validation_fold)
            say(f"      {chosen_line}")
            evaluate.write_json(workdir / selection.SELECTION_NAME, {
                "fold": validation_fold, "train_folds": list(folds), "candidates": scores,
                "chosen": choice, "refiner": str(refiner)})
    with timer.stage("evaluate"):
        say("[3/4] evaluating the held-out split")
        evaluation = evaluate_held_out(workdir, data_dir, out, label=label, progress=progress,
                                       refiner=refiner)
        network_off = evaluation["network_off"]
        clamp = checkpoints.read_config(workdir).model.get("max_input_depth")
    with timer.stage("infer"):
        say(f"[4/4] drjax infer on {plan.infer_pairs} held-out pairs")
        report = infer_held_out(workdir, data_dir, out / "infer", count=plan.infer_pairs,
                                refiner=refiner)
    summary = evaluation["summary"]
    rows = {label: summary}
    off_label = (f"{label}, clamp at {clamp:g} m only" if clamp is not None
                 else f"{label}, network off")
    rows[off_label] = network_off
    if evaluation["before_fine_tuning"] is not None:
        rows[f"{label}, pretrained refiner before fine-tuning"] = evaluation["before_fine_tuning"]
    table = evaluate.markdown_table(rows)
    elapsed = time.perf_counter() - started
    lines = [
        "",
        f"Held-out synthetic test split: {summary['num_images']} images, depth <= "
        f"{summary['protocol']['max_depth']:g} m",
        table.rstrip(),
        evaluate.change_line(summary),
    ]
    off_change = evaluate.relative_change(network_off["refined"]["depth_error"],
                                          summary["refined"]["depth_error"])
    what = "only the input clamp" if clamp is not None else "the backbone as it is"
    lines.append(f"(Second row: the refiner with its network output zeroed, i.e. {what}; "
                 f"the network itself changes depth error by {off_change * 100:+.1f} % "
                 "against it.)")
    if evaluation["before_fine_tuning"] is not None:
        before = evaluation["before_fine_tuning"]["refined"]["depth_error"]
        tuned = evaluate.relative_change(before, summary["refined"]["depth_error"])
        kept_pretrained = pretrained_folder is not None and (
            pathlib.Path(refiner) == pathlib.Path(pretrained_folder))
        effect = ("no fine-tuned checkpoint beat it on the validation fold, so the first row is "
                  "this refiner" if kept_pretrained
                  else f"the fine-tuning changes it by {tuned * 100:+.1f} %")
        lines.append(f"(Third row: the pretrained refiner before this run's fine-tuning, depth "
                     f"error {before:.3f} m; {effect}.)")
    if chosen_line:
        lines.append(f"(First row: the refiner chosen on the {chosen_line}.)")
    lines += [
        "",
        f"Refiner: {start_from}.",
        f"drjax demo finished in {elapsed / 60:.1f} min. Everything is under {out}:",
        f"  data set        {data_dir}",
        f"  checkpoint      {refiner}   (drjax infer --checkpoint {refiner} ...)",
        f"  metrics         {evaluation['written']['eval'].get('metrics', out / 'eval')}",
        f"  table           {out / 'eval' / 'table.md'}",
        f"  quadratic plot  {evaluation['written']['quadratic']['png']}",
        f"  shading images  {evaluation['written']['shading']}",
        f"  infer outputs   {report.out_dir}  ({len(report.written)} pairs: "
        ".npy .png .pfm .ply _preview.png .backbone.npy)",
        f"  timings         {out / 'timings.json'}",
    ]
    return {"summary": summary, "table": table, "text": "\n".join(lines), "out": out,
            "seconds": elapsed, "infer": report, "quadratic": evaluation["quadratic"],
            "refiner_start": start_from, "refiner": refiner, "selection": chosen_line}
