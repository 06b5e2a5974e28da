"""Cross-calibration: a model trained on one camera, evaluated on a camera with another f*b.

The same synthetic world seen by two rectified cameras whose focal * baseline differ: every
disparity scales by the ratio while depths stay. A refiner whose inputs are calibration-free
(see drjax.models.refiner) should keep its improvement on the second camera; one that learnt
metres would not. Reported: backbone and refined metrics on the training camera's held-out
split and on the other camera's.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping
from typing import Any

from drjax import evaluate
from drjax.experiments import _common
from drjax.experiments.ablation import improvement


def run_cross_calibration(
    *,
    workdir: os.PathLike | str,
    cameras: Mapping[str, Mapping[str, Any]],
    out_dir: os.PathLike | str,
    max_depth: float = 100.0,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluates the checkpoint in `workdir` on each camera's prepared data set.

    Args:
      workdir: the trained model (trained on the first camera of `cameras`).
      cameras: name -> {"data_dir": prepared data set, "focal": px, "baseline": m, "split":
        split to evaluate (default "test")}; the first entry is the training camera.
      out_dir: writes crosscal.json, crosscal.md and one evaluation folder per camera.

    Returns:
      The crosscal.json content: per camera its focal, baseline, f*b and metrics summary.
    """
    out_dir = pathlib.Path(out_dir)
    report: dict[str, Any] = {"cameras": {}}
    for name, camera in cameras.items():
        # Each camera's own backbone range: SGBM searched the same pixels on both.
        result = _common.evaluate_checkpoint(workdir, camera["data_dir"],
                                             split=camera.get("split", "test"),
                                             max_depth=max_depth, progress=progress)
        evaluate.write_evaluation(result, out_dir / name.replace(" ", "_"),
                                  label=_common.backbone_label(camera["data_dir"]))
        report["cameras"][name] = {
            "focal": float(camera["focal"]), "baseline": float(camera["baseline"]),
            "focal_baseline": float(camera["focal"]) * float(camera["baseline"]),
            "improvement": improvement(result.summary), **result.summary,
        }
    evaluate.write_json(out_dir / "crosscal.json", report)
    evaluate.write_text_atomic(out_dir / "crosscal.md", crosscal_markdown(report))
    return report


def crosscal_markdown(report: Mapping[str, Any]) -> str:
    names = list(report["cameras"])
    rows = {}
    for index, name in enumerate(names):
        camera = report["cameras"][name]
        role = "training camera" if index == 0 else "other camera"
        rows[f"{name} ({role}: f {camera['focal']:g} px, b {camera['baseline']:g} m, "
             f"f·b {camera['focal_baseline']:.1f})"] = camera
    improvements = ", ".join(
        f"{name} {100.0 * report['cameras'][name]['improvement']:.1f} %" for name in names)
    lines = [evaluate.markdown_table(rows),
             f"Depth-error improvement over the backbone: {improvements}."]
    return "\n".join(lines) + "\n"
