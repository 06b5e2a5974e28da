"""docs/RESULTS.md from one command: `drjax experiment results --out DIR [--publish docs]`.

Runs every experiment on the embedded default (reusing what DIR already holds), optionally the
Middlebury 4-fold cross-validation, and writes DIR/RESULTS.md with its figures in DIR/results/.
Every sentence about the outcome is derived from the measured numbers, so a rerun can not leave
a stale claim behind.
"""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import platform
import shutil
from collections.abc import Mapping
from typing import Any

from drjax import evaluate
from drjax.experiments import _common, embedded, kfold
from drjax.models import pretrained as pretrained_weights

SMOKE_LABEL = "a quick smoke run of the pipeline, not results"
FIGURES = {"quadratic": "quadratic/quadratic.png", "shading": "shading/shading.png",
           "ablation": "ablation/ablation.png"}


def hardware() -> str:
    """The CPU model and core count (and JAX's devices), for stating where numbers come from."""
    import jax

    model = platform.processor() or "unknown CPU"
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"{model}, {cores} cores usable, {platform.system()}; jax {jax.__version__} on "
            f"{jax.devices()[0].platform.upper()}")


def _first_start(out: pathlib.Path) -> datetime.datetime:
    """When the first run into `out` started (a rerun reuses its trainings: keep that date)."""
    path = out / "started.txt"
    if path.is_file():
        return datetime.datetime.fromisoformat(path.read_text().strip())
    now = datetime.datetime.now(datetime.UTC)
    evaluate.write_text_atomic(path, now.isoformat() + "\n")
    return now


def source_revision() -> str:
    """The git commit of the drjax source tree that produced the numbers, if it is a checkout."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=10, cwd=pathlib.Path(__file__).parent)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def run_middlebury(setup: embedded.Setup, root: str, *, kfold_steps: int) -> dict[str, Any]:
    """Zero-shot evaluation of the synthetic model on the Middlebury v2 scenes, then 4-fold
    cross-validation over scenes, each fold fine-tuned from the synthetic model."""
    workdir = setup.model()
    name = setup.synthetic_name().replace("synthetic", "middlebury")
    marker = setup.out / "data" / name / _common.PREPARED_MARKER
    options = {k: v for k, v in setup.synthetic_options().items()
               if k in ("backbone", "backbone_options")}
    with setup.timer.stage("prepare middlebury", skip=marker.is_file()):
        data_dir = _common.prepare_once(setup.out / "data" / name, source="middlebury-v2",
                                        root=str(root), num_folds=4, test_fraction=0.0,
                                        **options)
    label = _common.backbone_label(data_dir)
    with setup.timer.stage("middlebury zero-shot"):
        zero = _common.evaluate_checkpoint(workdir, data_dir, split="all",
                                           max_depth=setup.max_depth, progress=setup.progress)
        evaluate.write_evaluation(zero, setup.out / "middlebury" / "zero_shot", label=label)
    previous = setup.out / "middlebury" / "kfold" / "kfold.json"
    reused = previous.is_file() and json.loads(previous.read_text())[
        "fine_tuning"]["steps"] == kfold_steps
    with setup.timer.stage("middlebury 4-fold", skip=reused):
        report = kfold.run_kfold(pretrained=workdir, data_dir=data_dir, split="all",
                                 out_dir=setup.out / "middlebury" / "kfold", steps=kfold_steps,
                                 max_depth=setup.max_depth, label=label, progress=setup.progress)
    camera = _common.dataset_camera(data_dir, split="all")
    return {"zero_shot": zero, "kfold": report, "camera": camera, "label": label,
            "data_dir": data_dir}


def runs_one_step(setup: embedded.Setup) -> bool:
    """Whether the results include Table 3 (two-step vs one-step): it fine-tunes the learned
    backbone itself, so only on the synthetic world it prepares with that backbone."""
    return setup.backbone_name() == "learned" and not setup.data_dir and not setup.checkpoint


def run_results(setup: embedded.Setup, *, middlebury: str | None = None, kfold_steps: int = 100,
                other_focal: float = 1000.0, other_baseline: float = 0.25,
                publish: str | None = None, command: str = "drjax experiment results",
                paper_faithful: bool = True, one_step: bool = True) -> pathlib.Path:
    """Runs everything and writes OUT/RESULTS.md (+ OUT/results/*.png); returns its path.
    `one_step`: also Table 3 (drjax.experiments.onestep) where `runs_one_step` allows it."""
    started = _first_start(setup.out)
    ablation = embedded.run_ablation(setup)
    table1 = embedded.run_eval(setup)
    paper = embedded.run_paper_faithful(setup) if paper_faithful else None
    pretrained = embedded.run_pretrained(setup)
    if one_step and runs_one_step(setup):
        from drjax.experiments import onestep

        onestep.run_one_step(setup)
    quadratic = embedded.run_quadratic(setup)
    embedded.run_shading(setup)
    cross = embedded.run_cross_calibration(setup, focal=other_focal, baseline=other_baseline)
    cross_paper = None if paper is None else embedded.run_cross_calibration(
        setup, focal=other_focal, baseline=other_baseline,
        workdir=str(setup.out / "runs" / "paper_faithful"), name="crosscal_paper_faithful")
    real = run_middlebury(setup, middlebury, kfold_steps=kfold_steps) if middlebury else None
    if real is not None and paper is not None:
        real["zero_shot_paper"] = _common.evaluate_checkpoint(
            setup.out / "runs" / "paper_faithful", real["data_dir"], split="all",
            max_depth=setup.max_depth, progress=setup.progress).summary
    if real is not None and pretrained is not None:
        real["zero_shot_pretrained"] = _common.evaluate_checkpoint(
            pretrained_weights.SHIPPED, real["data_dir"], split="all", max_depth=setup.max_depth,
            progress=setup.progress).summary
    config = setup.config_for()
    clamp = config.model.max_input_depth
    if clamp is not None:  # how much of the gain the clamp alone gives, with no network
        table1_clamp = _common.evaluate_clamp_only(
            setup.data(), max_input_depth=clamp, max_depth=setup.max_depth,
            max_disparity=setup.max_disparity, progress=setup.progress).summary
        if real is not None:
            real["clamp"] = _common.evaluate_clamp_only(
                real["data_dir"], max_input_depth=clamp, split="all",
                max_depth=setup.max_depth, progress=setup.progress).summary
    else:
        table1_clamp = None
    context = {
        "command": command, "hardware": hardware(), "started": started,
        "revision": source_revision(),
        "timings": dict(setup.timer.seconds), "config": config,
        "config_name": _shown_path(_common.config_path(setup.config)),
        "data": setup.synthetic_options() if not setup.data_dir else {"data_dir": setup.data_dir},
        "label": _common.backbone_label(setup.data()),
        "backbone_weights": _weights_text(_dataset_info(setup.data())),
        "splits": _splits(setup.data()),
        "onestep_md": ((setup.out / "onestep" / "onestep.md").read_text()
                       if (setup.out / "onestep" / "onestep.md").is_file() else None),
    }
    text = render(context, table1=table1, ablation=ablation, quadratic=quadratic, cross=cross,
                  real=real, table1_clamp=table1_clamp, paper=paper, cross_paper=cross_paper,
                  pretrained=pretrained)
    figures_dir = setup.out / "results"
    figures_dir.mkdir(parents=True, exist_ok=True)
    for name, relative in FIGURES.items():
        shutil.copyfile(setup.out / relative, figures_dir / f"{name}.png")
    path = evaluate.write_text_atomic(setup.out / "RESULTS.md", text)
    if publish:
        docs = pathlib.Path(publish)
        (docs / "results").mkdir(parents=True, exist_ok=True)
        for name in FIGURES:
            shutil.copyfile(figures_dir / f"{name}.png", docs / "results" / f"{name}.png")
        evaluate.write_text_atomic(docs / "RESULTS.md", _keep_targets(docs / "RESULTS.md", text))
    return path


def _keep_targets(old_path: pathlib.Path, text: str) -> str:
    """`text` carrying over the backbone-targets table that `drjax backbone evaluate
    --publish` wrote into the page it replaces (that table is not this command's to remake),
    and the paper section and the Seeds section (`paper_report.carry_over`)."""
    from drjax.backbones import report
    from drjax.experiments import paper_report

    old = old_path.read_text() if old_path.is_file() else ""
    section = report.published_section(old)
    text = text if section is None else report.replace_section(text, section)
    return paper_report.carry_over(old, text)


def shown_command(argv, root: pathlib.Path | None = None) -> str:
    """`argv` as a shell command with absolute paths under the repository (or beside it, as
    ../shared is) written relative to the repository, so RESULTS.md names no machine's paths."""
    import os
    import shlex

    root = pathlib.Path(root or _common.CONFIG_DIR.parent).resolve()

    def relative(text: str) -> str:
        flag, sep, value = text.partition("=") if text.startswith("--") else ("", "", text)
        if not value.startswith(os.sep):
            return text
        try:
            shown = os.path.relpath(pathlib.Path(value).resolve(), root)
        except ValueError:
            return text
        if shown.startswith(os.pardir + os.sep + os.pardir):  # not beside the repository
            return text
        return f"{flag}{sep}{shown}"

    return " ".join(shlex.quote(relative(arg)) for arg in argv)


def _shown_path(path: pathlib.Path) -> str:
    """A config inside the repository as `configs/x.py`, anything else as given."""
    try:
        return str(path.resolve().relative_to(_common.CONFIG_DIR.parent))
    except ValueError:
        return str(path)


def _dataset_info(data_dir) -> dict:
    from drjax.data import pipeline

    return dict(pipeline.dataset_info(str(data_dir)))


def _splits(data_dir) -> dict[str, int]:
    return dict(sorted(_dataset_info(data_dir)["splits"].items()))


def _describe_data(data: Mapping[str, Any]) -> str:
    if "data_dir" in data:
        return f"the prepared data set {data['data_dir']}"
    return (f"the synthetic world, {data['num_examples']} pairs of {data['height']}×"
            f"{data['width']} px (seed {data['seed']}; default camera f 720 px, b 0.54 m)")


def _describe_clamp(max_input_depth: float | None) -> str:
    return "none" if max_input_depth is None else f"{max_input_depth:g} m"


def _weights_text(info: Mapping[str, Any]) -> str:
    """Which weights a prepared data set's learned backbone ran with ("" for one without)."""
    weights = info.get("backbone_weights")
    if not weights:
        return ""
    checkpoint = info.get("backbone_checkpoint")
    return f" (weights {weights}, " + (f"from {checkpoint})" if checkpoint else "the shipped ones)")


def _percent(value: float) -> str:
    text = f"{100.0 * value:+.1f}"
    return ("0.0" if text in ("+0.0", "-0.0") else text) + " %"


def _verdict(summary: Mapping[str, Any]) -> str:
    """One honest sentence on what refinement did to depth error and the disparity metrics."""
    change = {k: evaluate.relative_change(summary["backbone"][k], summary["refined"][k])
              for k in evaluate.METRIC_NAMES}
    percent = abs(100 * change["depth_error"])
    depth = "lowered" if change["depth_error"] < 0 else "raised"
    worse = [evaluate.METRIC_TITLES[k] for k in ("epe", "d1_1px", "d1_3px", "kitti_d1")
             if change[k] > 0.005]
    better = [evaluate.METRIC_TITLES[k] for k in ("epe", "d1_1px", "d1_3px", "kitti_d1")
              if change[k] < -0.005]
    # "raised by 0.0 %" would read as a loss where there is none
    text = (f"Refinement {depth} the depth error by {percent:.1f} %" if round(percent, 1) else
            "Refinement left the depth error unchanged (within 0.05 %)")
    if worse:
        text += f"; it made {', '.join(worse)} worse"
    if better:
        text += f"{' and' if worse else ';'} improved {', '.join(better)}"
    return text + "."


def _clamp_rows(label, summary, clamp_summary, clamp) -> tuple[dict, str]:
    """Table rows with an extra "clamp only" row when the model clamps its input depth."""
    rows = {label: summary}
    if clamp_summary is None:
        return rows, ""
    rows[f"{label}, depth clamped at {clamp:g} m, no network"] = clamp_summary
    verdict = _verdict(clamp_summary).replace("Refinement", "the clamp alone")
    share = _network_share(summary, clamp_summary)
    return rows, (f" The second row is the model's input clamp alone (Z_a capped at {clamp:g} m, "
                  f"no network) in the DR columns: {verdict} {share}")


def _network_share(summary, clamp_summary) -> str:
    """What the network adds on top of its input clamp (the honest share of the learning)."""
    change = evaluate.relative_change(clamp_summary["refined"]["depth_error"],
                                      summary["refined"]["depth_error"])
    return f"On top of the clamp, the network changed the depth error by {_percent(change)}."


def pretrained_name(manifest) -> str:
    """The shipped pretrained refiner in a row label: its steps and scenes."""
    data = manifest.get("data") or {}
    return (f"shipped pretrained refiner ({pretrained_weights.training_steps(manifest)} steps on "
            f"{data.get('num_examples', '?')} scenes of seed {data.get('seed', '?')})")


def _pretrained_section(pretrained, label) -> list[str]:
    """The shipped pretrained refiner, as it is, on Table 1's images, with its Fig. 2 fit."""
    if pretrained is None:
        return []
    summary, quadratic = pretrained["summary"], pretrained["quadratic"]
    a_bb, a_ref = (quadratic["coefficients"][k]["a"] for k in ("backbone", "refined"))
    return [
        "The pretrained refiner drjax ships (drjax/models/weights/, made by "
        "`bash launch/pretrain_refiner.sh` on scenes of its own seed; what `drjax demo` "
        "fine-tunes), applied as it is to the same held-out images. Its training took far more "
        "compute than the budget above, so it is no equal-budget comparison:", "",
        evaluate.markdown_table({f"{label}, {pretrained_name(pretrained['manifest'])}":
                                 summary}),
        f"{_verdict(summary)} Its Fig. 2 quadratic coefficient went from "
        f"{a_bb:.3e} to {a_ref:.3e}." + _far_line(quadratic), "",
    ]


def render(ctx: Mapping[str, Any], *, table1, ablation, quadratic, cross, real,
           table1_clamp=None, paper=None, cross_paper=None, pretrained=None) -> str:
    """The RESULTS.md text."""
    cfg, label, t = ctx["config"], ctx["label"], ctx["timings"]
    data = ctx["data"]
    lines = [
        "# drjax results" + ("" if label == "SGBM" else f" on the {label} backbone"), "",
        ("The same experiments on drjax's learned backbone: [learned/RESULTS.md]"
         "(learned/RESULTS.md); the backbone itself: [BACKBONE.md](BACKBONE.md)."
         if label == "SGBM" else
         "The same experiments on OpenCV's SGBM: [../RESULTS.md](../RESULTS.md); the backbone "
         "itself: [../BACKBONE.md](../BACKBONE.md)."), "",
        f"**This page is {SMOKE_LABEL}**: every model here trains for a budget of minutes "
        "from random weights, on one training seed, on held-out scenes that earlier choices "
        "looked at. The paper's comparisons at a budget that can decide them, on a sealed test "
        "set, are `drjax experiment paper` (docs/learned/paper_comparisons.json).", "",
        "Measured by drjax itself; regenerate everything (reusing finished runs in the output "
        "folder) with:", "", "```", ctx["command"], "```", "",
        f"Hardware: {ctx['hardware']}. First run into this folder started "
        f"{ctx['started']:%Y-%m-%d %H:%M} UTC; this text was written from drjax commit "
        f"{ctx['revision']}. "
        "Times are wall-clock seconds on that machine; other jobs beside it make them longer.",
        "",
        "## Setup", "",
        f"- Data: {_describe_data(data)}, backbone "
        f"{label}{ctx.get('backbone_weights', '')}; split as `drjax prepare` wrote it: "
        + ", ".join(f"{n} {name}" for name, n in ctx["splits"].items()) + " pairs.",
        f"- Model and training: `{ctx['config_name']}` with features {tuple(cfg.model.features)}, "
        f"extra inputs {tuple(cfg.model.extra_inputs) or 'none (the paper)'}, input-depth clamp "
        f"{_describe_clamp(cfg.model.max_input_depth)}, {cfg.train.steps} steps of batch "
        f"{cfg.train.batch_size} on {tuple(cfg.data.crop_size)} crops, learning rate "
        f"{cfg.train.learning_rate:g}.",
        f"- Protocol: per-image metrics averaged over images; pixels with true depth <= "
        f"{table1['protocol']['max_depth']:g} m and true disparity < the backbone's max "
        f"disparity ({table1['protocol']['max_disparity']} px); refined depth turned back into "
        "disparity for EPE and D1. D1 rates are in percent here, fractions in metrics.json.", "",
        "Time per stage (s):", "", "| stage | seconds |", "|---|---|",
        *[f"| {name} | {seconds:.1f} |" for name, seconds in t.items()],
        f"| total | {sum(t.values()):.1f} |", "",
        "## Synthetic held-out split (Table 1 layout)", "",
        evaluate.markdown_table(_clamp_rows(label, table1, table1_clamp,
                                            cfg.model.max_input_depth)[0]),
        f"{table1['num_images']} held-out images. {_verdict(table1)}"
        + _clamp_rows(label, table1, table1_clamp, cfg.model.max_input_depth)[1], "",
        "Paper, for orientation (SceneFlow, learnt backbones, 30 epochs on a GPU): depth error "
        "-15 % to -39 % without worse EPE or D1.", "",
        *_pretrained_section(pretrained, label),
    ]
    if paper is not None:
        lines += [
            "Extensions against the paper-faithful network: the same config and budget with "
            "extra inputs, input clamp and gate switched off (`" + "`, `".join(
                embedded.PAPER_FAITHFUL) + "`):", "",
            evaluate.markdown_table({f"{label}, config as above": table1,
                                     f"{label}, paper-faithful": paper}),
            "Paper-faithful: " + _verdict(paper), "",
        ]
    lines += ["## Ablation: multiplicative vs additive residual (Table 4 layout)", ""]
    lines += _ablation_section(ablation, label)
    a_bb, a_ref = (quadratic["coefficients"][k]["a"] for k in ("backbone", "refined"))
    lines += [
        "## Quadratic error analysis (Fig. 2)", "",
        "Median absolute depth error per 1 m bin of true depth (bins with at least "
        f"{quadratic['min_count']} pixels; {quadratic['num_pixels']} pixels pooled over the "
        "held-out images), with least-squares quadratics a z² + b z + c:", "",
        "| | a (1/m) | b | c (m) |", "|---|---|---|---|",
        *[f"| {name} | {c['a']:.3e} | {c['b']:.3e} | {c['c']:.3e} |" for name, c in
          (((label, quadratic['coefficients']['backbone'])),
           (f"{label} + DR", quadratic['coefficients']['refined']))], "",
        f"The quadratic coefficient went from {a_bb:.3e} to {a_ref:.3e} "
        f"({'a weaker' if abs(a_ref) < abs(a_bb) else 'no weaker'} quadratic trend after "
        "refinement)." + _far_line(quadratic), "", "![quadratic](results/quadratic.png)", "",
        *_validity_lines(quadratic.get("by_backbone_validity"), label),
        "## Shading images (Fig. 1)", "",
        "(‖∇Z‖ + ε)⁻¹ with ε = 0.05 m/px, the three shadings of a row on one shared stretch; "
        "first held-out images.", "", "![shading](results/shading.png)", "",
        "## Cross-calibration", "",
        "The model trained on the default camera, evaluated on synthetic scenes seen by a camera "
        "with another focal length and baseline (no retraining):", "",
        *cross_lines(cross), "",
    ]
    if cross_paper is not None:
        lines += ["The paper-faithful model (no metric clamp, so exactly calibration-equivariant "
                  "inputs) on the same two cameras:", "", *cross_lines(cross_paper), ""]
    onestep = ctx.get("onestep_md")
    if onestep:
        lines += ["## Two-step vs one-step (Table 3 layout)", "",
                  "The learned backbone fine-tuned with a depth loss for the compute the "
                  "refiner's training took (`drjax experiment one-step` runs it alone), "
                  "against the backbone + DR, and both together (same held-out split).", "",
                  onestep.strip(), ""]
    lines += _middlebury_section(real, cfg.model.max_input_depth)
    lines += [
        "## Limits", "",
        "- Training budgets are minutes on 2 CPU cores, not the paper's 30 epochs on a GPU.",
        ("- The backbone is OpenCV SGBM, far weaker than the paper's networks, and its failures "
         "are of another kind (unmatched pixels filled along rows, near-zero disparities)."
         if label == "SGBM" else
         f"- The backbone ({label}) is drjax's own small stereo network, trained on this "
         "synthetic world (other scenes, seed 1) for hours on 2 CPU cores, not days on GPUs "
         "(docs/BACKBONE.md): smaller and less trained than the paper's LEAStereo or "
         "RAFT-Stereo."),
        "- The synthetic world is not SceneFlow; four Middlebury scenes are not KITTI's 200; "
        "with few test images the means are noisy (see the per-fold rows).",
    ]
    return "\n".join(lines) + "\n"


def _far_line(quadratic) -> str:
    far = quadratic.get("far_bins")
    if not far or not far["bins"]:
        return ""
    return (f" Beyond {far['beyond_m']:g} m the refined median error is lower in "
            f"{far['bins_lower_after']} of {far['bins']} bins.")


def _validity_lines(split, label) -> list[str]:
    """Where the error sits: the backbone's matched vs filled pixels."""
    if not split:
        return []

    def cell(value):
        return "-" if value is None else f"{value:.3f}"

    rows = [f"| {name} | {cell(split[key]['matched_error'])} | {cell(split[key]['filled_error'])}"
            f" | {100 * split[key]['filled_error_share']:.0f} % |"
            for key, name in (("backbone", label), ("refined", f"{label} + DR"))]
    return [f"Where the error sits: {100 * split['filled_fraction']:.0f} % of the evaluated pixels "
            f"were left unmatched by {label} and filled; mean absolute depth error (m) on each:",
            "",
            "| | matched pixels | filled pixels | share of total error on filled |",
            "|---|---|---|---|", *rows, ""]


def _ablation_section(ablation, label) -> list[str]:
    improvement = ablation["improvement"]
    budget = ablation["budget"]["multiplicative"]
    return [
        f"Relative improvement in depth error over {label} (higher is better), same budget "
        f"({budget['steps']} steps, batch {budget['batch_size']}, lr "
        f"{budget['learning_rate']:g}) and same seed:", "",
        "| Residual | improvement |", "|---|---|",
        f"| Multiplicative (paper) | {100 * improvement['multiplicative']:.1f} % |",
        f"| Additive (rescaled per image) | {100 * improvement['additive']:.1f} % |", "",
        evaluate.markdown_table({f"{label}, {m}": s for m, s in ablation["summaries"].items()}),
        _ablation_verdict(improvement) + " One training seed at this budget: a difference, "
        "not a verdict (`drjax experiment paper` decides it).", "",
        "![ablation](results/ablation.png)", "",
    ]


def _ablation_verdict(improvement) -> str:
    """Which residual did better, by how many points; a margin the table's one decimal cannot
    show is a tie (one training seed cannot tell such a margin from noise)."""
    paper = "(paper: multiplicative better everywhere, e.g. 39.7 % vs 33.9 % with LEAStereo)"
    margin = 100 * (improvement["multiplicative"] - improvement["additive"])
    if abs(margin) < 0.05:
        return f"Here the two residuals did the same to a tenth of a point {paper}."
    winner = "multiplicative" if margin > 0 else "additive"
    return f"Here the {winner} residual did better, by {abs(margin):.1f} points {paper}."


def cross_lines(cross) -> list[str]:
    rows = {f"{name} (f {c['focal']:g} px, b {c['baseline']:g} m, f·b {c['focal_baseline']:.0f})":
            c for name, c in cross["cameras"].items()}
    names = list(cross["cameras"])
    return [evaluate.markdown_table(rows).rstrip(), "", "Depth-error change with DR: " + ", ".join(
        f"{name} {_percent(-cross['cameras'][name]['improvement'])}" for name in names) + "."]


def _middlebury_section(real, clamp) -> list[str]:
    if real is None:
        return ["## Middlebury", "", "Not run (pass --middlebury DIR).", ""]
    zero, report, label = real["zero_shot"].summary, real["kfold"], real["label"]
    camera = real["camera"]
    lines = [
        "## Real scenes: Middlebury 2001/2003 (tsukuba, venus, teddy, cones)", "",
        f"No metric calibration ships with these scenes; nominal focal {camera['focal']:g} px and "
        f"baseline {camera['baseline']:.2f} m (drjax's Middlebury v2 reader defaults) turn "
        "disparity into depth, so depth errors are in nominal metres. Ground truth: all pixels "
        "with a known disparity (occluded ones included). Nothing was tuned on these scenes.", "",
        f"Synthetic model applied as is (no fine-tuning, {zero['num_images']} scenes):", "",
        evaluate.markdown_table({
            **_clamp_rows(label, zero, real.get("clamp"), clamp)[0],
            **({f"{label}, paper-faithful model": real["zero_shot_paper"]}
               if "zero_shot_paper" in real else {}),
            **({f"{label}, shipped pretrained refiner": real["zero_shot_pretrained"]}
               if "zero_shot_pretrained" in real else {})}),
        _verdict(zero) + _clamp_rows(label, zero, real.get("clamp"), clamp)[1]
        + (" Paper-faithful model: " + _verdict(real["zero_shot_paper"])
           if "zero_shot_paper" in real else "")
        + (" Shipped pretrained refiner: " + _verdict(real["zero_shot_pretrained"])
           if "zero_shot_pretrained" in real else ""), "",
        f"4-fold cross-validation over scenes, each fold fine-tuned from the synthetic model for "
        f"{report['fine_tuning']['steps']} steps on the other three scenes (Table 2 layout, mean "
        "± sample std over folds):", "",
    ]
    lines += kfold.kfold_markdown(report, label=label).rstrip().splitlines()
    lines += ["", _verdict(report["mean"])]
    if real.get("clamp") is not None:
        per_fold_clamp = real["clamp"]["refined"]["depth_error"]
        lines[-1] += (f" For comparison, the input clamp alone on the same {zero['num_images']} "
                      f"scenes gives a mean depth error of {per_fold_clamp:.3f} m (one scene per "
                      "fold, so the means are over the same images). " + _network_share(
                          {"refined": report["mean"]["refined"]}, real["clamp"]))
    return lines + [""]
