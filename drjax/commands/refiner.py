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
    from drjax.commands.backbone import add_package_arguments

    add_package_arguments(package, "configs/refiner_pretrain.py:stage=17")


def run_package(args) -> pathlib.Path:
    from drjax import checkpoints, lineage
    from drjax.commands._packaging import run_record
    from drjax.data import pipeline
    from drjax.models import pretrained

    config = checkpoints.read_config(args.workdir)
    step, extra = run_record(args, "configs/synthetic_paper.py")
    data_dir = config.data.dir or None
    info = pipeline.dataset_info(str(data_dir)) if data_dir else {}
    extra.update({
        "data": {key: info.get(key) for key in ("source", "num_examples", "seed", "image_shape",
                                               "backbone", "backbone_checkpoint")
                 if key in info} or config.data.auto_prepare.to_dict(),
        # The scenes' seed, as `drjax backbone package` records it: comparisons refuse it.
        "data_seed": info.get("seed") if info.get("seed") is not None else config.seed,
    })
    if config.train.get("init_from"):
        # A flat list, stage 1 first, as the shipped manifest holds it.
        extra["init_from"] = lineage.flatten(
            _init_from_record(str(config.train.init_from), args.workdir))
    path = pretrained.package(args.workdir, args.out, extra=extra, step=step)
    print(f"wrote {path} (params.msgpack, manifest.json)")
    return path


def _init_from_record(init_from: str, workdir=None) -> dict:
    """What a fine-tuned run started from: the manifest of a weights folder (so the stages
    that made shipped weights stay on record; the one the run in `workdir` saved when it
    started, where it saved one), or a training workdir's config and scores and,
    in turn, what that run started from. "total_steps" counts every stage."""
    from drjax import checkpoints, lineage, weights_folder
    from drjax.errors import CheckpointError
    from drjax.models import pretrained
    from drjax.tasks.refiner import init_manifest

    def weights_stage(init_from, manifest=None):
        saved = manifest is not None  # the manifest a run saved when it started
        if manifest is None:
            manifest = init_manifest(init_from)
        if manifest is None:
            return None
        folder = None if saved else pretrained.resolve(init_from)
        return {"from": init_from, **manifest,
                "data_seed": manifest.get("data_seed", (manifest.get("data") or {}).get("seed")),
                "total_steps": manifest.get("total_steps") or manifest.get("steps"),
                # The folder's weights now are the ones recorded only when the record is read
                # from it (not from the manifest a run saved when it started).
                "weights_hash": manifest.get("weights_hash") or (
                    _fingerprint(folder / weights_folder.PARAMS_NAME) if folder else None)}

    def workdir_stage(workdir):
        final = pathlib.Path(workdir) / "final_metrics.json"
        saved = checkpoints.read_config(workdir)
        try:
            weights_hash = weights_folder.fingerprint(checkpoints.restore_params(workdir)[0])
        except CheckpointError:  # no checkpoint left: not on record
            weights_hash = None
        stage = {"from": workdir, "config": saved.to_dict(),
                 "steps": checkpoints.latest_step(workdir), "planned_steps": int(saved.train.steps),
                 "train_final_metrics": json.loads(final.read_text()) if final.is_file() else None,
                 "weights_hash": weights_hash}
        return stage, saved.train.get("init_from")

    def _fingerprint(params_file: pathlib.Path) -> str | None:
        from flax import serialization

        try:
            return weights_folder.fingerprint(serialization.msgpack_restore(
                params_file.read_bytes()))
        except Exception:  # unreadable or damaged: not on record (loading reports it)
            return None

    started = lineage.started_from(workdir) if workdir else None
    return lineage.follow(init_from, weights_stage, workdir_stage, started)


def run(args) -> int:
    run_package(args)
    return 0
