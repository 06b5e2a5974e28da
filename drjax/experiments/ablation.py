"""Ablation of the residual's form (the paper's Table 4): multiplicative vs additive.

Both models share every setting (data, architecture, steps, batch, learning rate, seed); only
config.model.mode differs, so they get the same training budget. The number reported per mode is
the relative improvement in depth error over the backbone on the held-out split.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

from drjax import evaluate
from drjax.experiments import _common

MODES = ("multiplicative", "additive")


def improvement(summary: Mapping[str, Any], metric: str = "depth_error") -> float:
    """(backbone - refined) / backbone: positive when refinement lowered the metric."""
    return -evaluate.relative_change(summary["backbone"][metric], summary["refined"][metric])


def run_ablation(
    *,
    data_dir: os.PathLike | str,
    out_dir: os.PathLike | str,
    config=None,
    overrides: Sequence[str] = (),
    runs_dir: os.PathLike | str | None = None,
    max_depth: float = 100.0,
    max_disparity: float | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Trains one model per mode and writes ablation.json, ablation.md, ablation.png.

    Args:
      data_dir: a prepared data set with train and test splits.
      out_dir: results folder.
      config: config file (path or configs/ name; default the embedded synthetic config).
      overrides: "a.b=value" overrides applied to both runs (e.g. the step budget).
      runs_dir: where the two workdirs live (default out_dir/runs): runs_dir/<mode>.

    Returns:
      The ablation.json content.
    """
    out_dir = pathlib.Path(out_dir)
    runs_dir = pathlib.Path(runs_dir) if runs_dir else out_dir / "runs"
    label = _common.backbone_label(data_dir)
    summaries, budgets = {}, {}
    for mode in MODES:
        config_m = _common.load_config(config, list(overrides) + [f"model.mode={mode}"])
        config_m.data.dir = str(data_dir)
        workdir = runs_dir / mode
        _common.train(config_m, workdir)
        result = _common.evaluate_checkpoint(workdir, data_dir, split="test",
                                             max_depth=max_depth, max_disparity=max_disparity,
                                             progress=progress)
        evaluate.write_evaluation(result, out_dir / mode, label=label)
        summaries[mode] = result.summary
        budgets[mode] = {"steps": int(config_m.train.steps),
                         "batch_size": int(config_m.train.batch_size),
                         "learning_rate": float(config_m.train.learning_rate)}
    report = {
        "improvement": {mode: improvement(summaries[mode]) for mode in MODES},
        "summaries": summaries,
        "budget": budgets,
    }
    evaluate.write_json(out_dir / "ablation.json", report)
    evaluate.write_text_atomic(out_dir / "ablation.md", ablation_markdown(report, label=label))
    from drjax import figures

    figures.bar_plot(out_dir / "ablation.png",
                     {mode: 100.0 * value for mode, value in report["improvement"].items()},
                     ylabel="depth-error improvement over backbone (%)",
                     title=f"{label}: multiplicative vs additive residual")
    return report


def ablation_markdown(report: Mapping[str, Any], *, label: str) -> str:
    """Table 4 layout (improvement per mode) and the full metrics of both models."""
    lines = [f"| Residual | {label} |", "|---|---|"]
    titles = {"multiplicative": "Multiplicative (paper)",
              "additive": "Additive (rescaled per image)"}
    for mode, value in report["improvement"].items():
        lines.append(f"| {titles[mode]} | {100.0 * value:.1f} % |")
    table = "\n".join(lines) + "\n"
    full = evaluate.markdown_table(
        {f"{label}, {mode}": summary for mode, summary in report["summaries"].items()})
    budget = report["budget"]["multiplicative"]
    return (f"Relative improvement in depth error over {label} (higher is better):\n\n{table}\n"
            f"All metrics:\n\n{full}\nSame budget for both: {budget['steps']} steps, batch "
            f"{budget['batch_size']}, learning rate {budget['learning_rate']:g}.\n")
