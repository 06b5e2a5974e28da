"""What `drjax backbone package` and `drjax refiner package` both write into a weights
manifest about the training run the weights come from."""

from __future__ import annotations

import json
import pathlib
from typing import Any


def machine() -> str:
    """The CPU model and core count (or the platform's processor name)."""
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                import os

                return f"{line.split(':', 1)[1].strip()}, {os.cpu_count()} cores"
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def run_record(args, config_file: str) -> tuple[int | None, dict[str, Any]]:
    """(the step to package, None for the latest; the manifest entries every package has):
    stage, stage_config, made_by (default `drjax train --config CONFIG_FILE --workdir ...`),
    machine, train_wall_seconds and train_final_metrics (None with --step: the final metrics
    are of a later step than the weights). InputError naming the kept steps for a --step the
    workdir does not keep."""
    from drjax import checkpoints

    step = getattr(args, "step", None)
    if step is not None:
        step = checkpoints.chosen_step(args.workdir, step)
    final = pathlib.Path(args.workdir) / "final_metrics.json"
    return step, {
        **({"stage": str(args.stage)} if getattr(args, "stage", None) else {}),
        **({"stage_config": args.stage_config} if getattr(args, "stage_config", None) else {}),
        "made_by": args.made_by or f"drjax train --config {config_file} --workdir {args.workdir}",
        "machine": machine(),
        "train_wall_seconds": args.wall_seconds,
        "train_final_metrics": (json.loads(final.read_text())
                                if final.is_file() and step is None else None),
    }
