"""`drjax refiner package`: turn a refiner training run into a weights folder (what drjax ships
in drjax/models/weights/ and what config.train.init_from fine-tunes from)."""

from __future__ import annotations

import json
import pathlib


def configure(parser):
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    package = sub.add_parser(
        "package", help="write a refiner training run as a weights folder with its manifest")
    package.add_argument("--workdir", required=True, help="drjax train --workdir of the refiner")
    package.add_argument("--out", required=True, help="weights folder to write")
    package.add_argument("--command", dest="made_by", help="the command that made the weights")
    package.add_argument("--wall-seconds", type=float, help="training wall time to record")


def run_package(args) -> pathlib.Path:
    from drjax import checkpoints
    from drjax.commands.backbone import _machine
    from drjax.data import pipeline
    from drjax.models import pretrained

    config = checkpoints.read_config(args.workdir)
    final = pathlib.Path(args.workdir) / "final_metrics.json"
    data_dir = config.data.dir or None
    info = pipeline.dataset_info(str(data_dir)) if data_dir else {}
    extra = {
        "made_by": args.made_by or f"drjax train --config configs/synthetic_paper.py "
                                   f"--workdir {args.workdir}",
        "data": {key: info.get(key) for key in ("source", "num_examples", "seed", "image_shape",
                                               "backbone", "backbone_checkpoint")
                 if key in info} or config.data.auto_prepare.to_dict(),
        "machine": _machine(),
        "train_wall_seconds": args.wall_seconds,
        "train_final_metrics": json.loads(final.read_text()) if final.is_file() else None,
    }
    if config.train.get("init_from"):
        extra["init_from"] = _init_from_record(str(config.train.init_from), args.workdir)
    path = pretrained.package(args.workdir, args.out, extra=extra)
    print(f"wrote {path} (params.msgpack, manifest.json)")
    return path


def _init_from_record(init_from: str, workdir=None) -> dict:
    """What a fine-tuned run started from: the manifest of a weights folder (so the stages
    that made shipped weights stay on record; the one the run in `workdir` saved when it
    started, where it saved one), or a training workdir's config and scores and,
    in turn, what that run started from. "total_steps" counts every stage."""
    from drjax import checkpoints, lineage
    from drjax.tasks.refiner import init_manifest

    def weights_stage(init_from, manifest=None):
        if manifest is None:
            manifest = init_manifest(init_from)
        if manifest is None:
            return None
        return {"from": init_from, **manifest,
                "total_steps": manifest.get("total_steps") or manifest.get("steps")}

    def workdir_stage(workdir):
        final = pathlib.Path(workdir) / "final_metrics.json"
        saved = checkpoints.read_config(workdir)
        stage = {"from": workdir, "config": saved.to_dict(),
                 "steps": checkpoints.latest_step(workdir), "planned_steps": int(saved.train.steps),
                 "train_final_metrics": json.loads(final.read_text()) if final.is_file() else None}
        return stage, saved.train.get("init_from")

    started = lineage.started_from(workdir) if workdir else None
    return lineage.follow(init_from, weights_stage, workdir_stage, started)


def run(args) -> int:
    run_package(args)
    return 0
