"""`drjax backbone {evaluate,compare,package}`: score the learned backbone beside SGBM, compare
weights pair by pair on fresh scenes, and turn a backbone training run into a weights folder
(what drjax ships in drjax/backbones/weights/)."""

from __future__ import annotations

import json
import pathlib

from drjax.commands._packaging import machine, run_record


def configure(parser):
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    evaluate = sub.add_parser(
        "evaluate", help="EPE, D1 and depth error of the learned backbone beside SGBM",
        description="Prepares the demo's synthetic set (seed 0, SGBM disparities) and scores the "
        "learned backbone on its held-out split beside SGBM; optionally the Middlebury scenes.")
    evaluate.add_argument("--out", required=True, help="folder for data sets and the report")
    evaluate.add_argument("--backbone-checkpoint", default=None,
                          help="weights folder or training workdir (default: shipped weights)")
    evaluate.add_argument("--num-examples", type=int, default=200)
    evaluate.add_argument("--height", type=int, default=192)
    evaluate.add_argument("--width", type=int, default=384)
    evaluate.add_argument("--seed", type=int, default=0, help="synthetic data seed (the demo's)")
    evaluate.add_argument("--max-depth", type=float, default=100.0)
    evaluate.add_argument("--middlebury", metavar="DIR",
                          help="Middlebury v2 scenes (e.g. shared/data/middlebury-v2)")
    evaluate.add_argument("--middlebury-scale", type=int, action="append", metavar="K",
                          help="--middlebury: score the scenes enlarged K times (ground truth "
                          "and SGBM's search range times K; repeatable, default 1); K > 1 is "
                          "reported as middlebury_xK")
    evaluate.add_argument("--publish", metavar="MARKDOWN", action="append", default=[],
                          help="also write the targets table into this markdown file, e.g. "
                          "docs/RESULTS.md (its earlier table is replaced; repeatable)")
    evaluate.add_argument("--bench", metavar="JSON",
                          help="`drjax bench --only backbone` JSON whose speeds the published "
                          "table shows")
    compare = sub.add_parser(
        "compare", help="paired per-image comparison of backbone weights on fresh synthetic scenes",
        description="Renders NUM_EXAMPLES synthetic pairs of each --seed (use seeds no weights "
        "were trained on, and not the demo's seed 0), scores every weights on the same pairs and "
        "reports each candidate's per-image difference from the baseline with its standard error.")
    compare.add_argument("--out", required=True, help="folder for compare.json and compare.md")
    compare.add_argument("--baseline", default="shipped",
                         help="weights folder, training workdir or 'shipped' (default)")
    compare.add_argument("--candidate", action="append", required=True, metavar="WEIGHTS",
                         help="weights folder or training workdir (repeatable)")
    compare.add_argument("--seed", type=int, action="append", required=True,
                         help="synthetic world to render (repeatable: one table per seed and "
                         "one for all of them)")
    compare.add_argument("--num-examples", type=int, default=300, help="pairs per seed")
    compare.add_argument("--height", type=int, default=192)
    compare.add_argument("--width", type=int, default=384)
    compare.add_argument("--max-depth", type=float, default=100.0)
    compare.add_argument("--world", choices=("classic", "rich", "mixed"), default="classic",
                         help="the synthetic world to render (drjax prepare --world)")
    package = sub.add_parser(
        "package", help="write a backbone training run as a weights folder with its manifest")
    package.add_argument("--workdir", required=True, help="drjax train --workdir of the backbone")
    package.add_argument("--out", required=True, help="weights folder to write")
    package.add_argument("--evaluation", help="JSON from `drjax backbone evaluate` to record")
    add_package_arguments(package, "configs/backbone_synthetic.py:stage=21")
    interpolate = sub.add_parser(
        "interpolate", help="weights between two fine-tuned copies of one network",
        description="Writes (1 - ALPHA) x START + ALPHA x END, parameter by parameter, as a "
        "weights folder: e.g. the shipped weights and a fine-tuning of them on a new world, to "
        "keep what the start knew while taking part of what the end learned. The manifest is "
        "END's, with both weights' hashes and ALPHA under \"interpolation\".")
    interpolate.add_argument("--start", default="shipped",
                             help="weights folder, training workdir or 'shipped' (default)")
    interpolate.add_argument("--end", required=True, help="weights folder or training workdir")
    interpolate.add_argument("--alpha", type=float, required=True, help="END's share, in [0, 1]")
    interpolate.add_argument("--out", required=True, help="weights folder to write")
    interpolate.add_argument("--evaluation", help="JSON from `drjax backbone evaluate` to record")
    interpolate.add_argument("--command", dest="made_by", help="the command that made the weights")
    interpolate.add_argument("--stage", help="the stage name to record")
    interpolate.add_argument("--stage-config", metavar="FILE.py:ARG",
                             help="the config END was trained with, to record")


def add_package_arguments(package, example_config: str) -> None:
    """The provenance and step flags `drjax backbone package` and `drjax refiner package` share."""
    package.add_argument("--command", dest="made_by", help="the command that made the weights")
    package.add_argument("--wall-seconds", type=float, help="training wall time to record")
    package.add_argument("--stage", help="the stage name to record (a row of the config's "
                         "stage table)")
    package.add_argument("--stage-config", metavar="FILE.py:ARG",
                         help=f"the config the stage was trained with, to record (e.g. "
                         f"{example_config})")
    package.add_argument("--step", type=int, default=None, metavar="N",
                         help="package the checkpoint of step N (one the workdir keeps) "
                         "instead of the latest")


REGION_FIGURE_ROWS = 4  # held-out pairs drawn in backbone_regions.png


def run_evaluate(args) -> dict:
    from drjax import backbone_report as report
    from drjax.backbones import make_backbone
    from drjax.data import pipeline
    from drjax.evaluate import write_json, write_text_atomic
    from drjax.experiments import _common

    out = pathlib.Path(args.out)
    bench = _read_json(args.bench, "--bench") if args.bench else None  # refused before any work
    scales = getattr(args, "middlebury_scale", None) or [1]
    if not args.middlebury and getattr(args, "middlebury_scale", None):
        raise ValueError("--middlebury-scale only applies with --middlebury")
    if any(k < 1 for k in scales):
        raise ValueError(f"--middlebury-scale must be an integer >= 1, got {scales}")
    backbone = make_backbone("learned", checkpoint=args.backbone_checkpoint)
    data_dir = _common.prepare_once(
        out / "data" / "synthetic", source="synthetic", num_examples=args.num_examples,
        height=args.height, width=args.width, seed=args.seed, backbone="sgbm")
    panels = []

    def keep_panels(example, disparity, labels, mask):
        if len(panels) < REGION_FIGURE_ROWS:
            name = example["id"].decode() if isinstance(example["id"], bytes) else example["id"]
            panels.append((str(name), report.region_panels(example, disparity, labels, mask)))

    results = {"synthetic": report.compare_backbones(
        backbone, pipeline.iterate_examples(data_dir, split="test"), max_depth=args.max_depth,
        reference="sgbm", visit=keep_panels)}
    results["synthetic"]["data"] = {"seed": args.seed, "num_examples": args.num_examples,
                                    "size": [args.height, args.width], "split": "test"}
    text = report.markdown(results["synthetic"], reference="sgbm",
                           title=f"Synthetic held-out split ({results['synthetic']['num_images']} "
                           f"pairs {args.height}x{args.width}, depth <= {args.max_depth:g} m)")
    if panels:
        from drjax.figures import shading_panel

        figure = shading_panel(out / "backbone_regions.png", panels, dpi=80, column_titles=(
            "left image", "regions: interior grey, edge yellow, occluded blue, out of view red",
            f"|error| learned (white >= {report.ERROR_DISPLAY_MAX:g} px)", "|error| SGBM"))
        text += f"\nRegions and error maps of the first held-out pairs: {figure.name}\n"
    for scale in dict.fromkeys(scales) if args.middlebury else ():
        key = "middlebury" if scale == 1 else f"middlebury_x{scale}"
        # SGBM searches k times as far on scenes k times larger: the same search, enlarged.
        enlarged = {} if scale == 1 else {
            "upsample": scale, "backbone_options": {"num_disparities": 128 * scale}}
        middlebury = _common.prepare_once(out / "data" / key.replace("_", "-"),
                                          source="middlebury-v2", root=str(args.middlebury),
                                          num_folds=4, test_fraction=0.0, backbone="sgbm",
                                          **enlarged)
        results[key] = report.compare_backbones(
            backbone, pipeline.iterate_examples(middlebury, split="all"),
            max_depth=args.max_depth, reference="sgbm")
        size = "" if scale == 1 else f" enlarged x{scale} (disparities x{scale})"
        text += "\n" + report.markdown(results[key], reference="sgbm",
                                       title=f"Middlebury v2 scenes{size}, zero-shot (mean of "
                                       "scenes)")
        text += "\n| scene | EPE learned | EPE SGBM | D1-3px learned | D1-3px SGBM |\n"
        text += "|---|---|---|---|---|\n"
        for row in results[key]["rows"]:
            text += (f"| {row['id']} | {row['learned']['epe']:.2f} | {row['sgbm']['epe']:.2f} | "
                     f"{100 * row['learned']['d1_3px']:.1f} % | "
                     f"{100 * row['sgbm']['d1_3px']:.1f} % |\n")
    results["weights"] = args.backbone_checkpoint or "shipped"
    results["machine"] = machine()
    write_json(out / "backbone_eval.json", results)
    write_text_atomic(out / "backbone_eval.md", text)
    if args.publish:
        weights = args.backbone_checkpoint or "the shipped weights"
        section = report.targets_markdown(
            results, bench, reference="sgbm",
            source=f"`drjax backbone evaluate` of {weights} on {results['machine']}")
        for target in map(pathlib.Path, args.publish):
            old = target.read_text() if target.is_file() else ""
            write_text_atomic(target, report.replace_section(old, section))
            print(f"wrote the targets table into {target}")
    print(text, end="")
    return results


def data_seed(config) -> int:
    """The seed the training scenes were rendered with: the prepared data set's own record
    (config.data.dir/metadata.json) when there is one, else config.seed, which also renders
    auto-prepared data. A stage that reuses another's data under a new config.seed (a new
    shuffle) still names the scenes it saw."""
    from drjax.data.pipeline import dataset_info
    from drjax.errors import InputError

    seed = None
    if config.data.dir:
        try:
            seed = dataset_info(config.data.dir).get("seed")
        except InputError:  # the data set is gone: only the config is left to say
            pass
    return int(config.seed if seed is None else seed)


def run_package(args) -> pathlib.Path:
    from drjax import checkpoints, lineage
    from drjax.backbones.learned import package_weights

    config = checkpoints.read_config(args.workdir)
    step, extra = run_record(args, "configs/backbone_synthetic.py")
    extra.update({
        "steps": int(config.train.steps) if step is None else step,
        "data_seed": data_seed(config),
        "data": config.data.auto_prepare.to_dict() if not config.data.dir else config.data.dir,
    })
    previous = _previous_stage(config.train.init_from, args.workdir)
    if previous:
        extra["total_steps"] = extra["steps"] + int(previous.get("total_steps") or 0)
    extra["init_from"] = lineage.flatten(previous)  # a flat list, stage 1 first
    if args.evaluation:
        evaluation = json.loads(pathlib.Path(args.evaluation).read_text())
        extra["heldout"] = {
            name: {k: v for k, v in part.items() if k != "rows"}
            for name, part in evaluation.items() if isinstance(part, dict)}
    path = package_weights(args.workdir, args.out, extra=extra, step=step)
    print(f"wrote {path} (params.msgpack, manifest.json)")
    return path


def _read_json(path, flag):
    from drjax.errors import InputError

    try:
        return json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as error:
        raise InputError(f"{flag}: not a readable JSON file ({error})", path) from None


def _previous_stage(init_from, workdir=None) -> dict | None:
    """What the run being packaged started from (config.train.init_from): for weights
    ("shipped" or a weights folder) their manifest's provenance (the manifest the run in
    `workdir` saved when it started, where it saved one), for a training workdir its
    config's steps and data and, in turn, what that run started from; None for a run from
    random init. "total_steps" counts every stage back to random init."""
    from drjax import checkpoints, lineage
    from drjax.errors import CheckpointError, InputError
    from drjax.tasks.backbone import init_manifest

    def weights_stage(init_from, manifest=None):
        saved = manifest is not None  # the manifest a run saved when it started
        if manifest is None:
            manifest = init_manifest(init_from)
        if manifest is None:
            return None
        keys = ("stage", "stage_config", "made_by", "steps", "total_steps",
                "train_wall_seconds", "data", "data_seed", "heldout", "machine", "init_from")
        return {"weights": init_from, **{k: manifest[k] for k in keys if k in manifest},
                "total_steps": manifest.get("total_steps") or manifest.get("steps"),
                # The folder's weights now are the ones recorded only when the record is read
                # from it (not from the manifest a run saved when it started).
                "weights_hash": manifest.get("weights_hash") or (
                    None if saved else _fingerprint(init_from))}

    def workdir_stage(workdir):
        config = checkpoints.read_config(workdir)
        stage = {"workdir": workdir, "steps": int(config.train.steps),
                 "data": config.data.dir or config.data.auto_prepare.to_dict(),
                 "data_seed": data_seed(config), "weights_hash": _fingerprint(workdir)}
        return stage, config.train.get("init_from")

    def _fingerprint(weights) -> str | None:
        from drjax.backbones import learned

        try:
            return learned.weights_fingerprint(None if str(weights) == "shipped" else weights)
        except (CheckpointError, InputError):  # gone or without a checkpoint: not on record
            return None

    started = lineage.started_from(workdir) if workdir else None
    return lineage.follow(init_from, weights_stage, workdir_stage, started)


def _weights_name(weights: str) -> str:
    return "shipped" if weights == "shipped" else pathlib.Path(weights).name or str(weights)


def _trained_seeds(weights: str) -> set[int]:
    """The data seeds `weights` (or what it was fine-tuned from) were trained on, as far as
    their manifest or training config records them."""
    from drjax import backbone_compare as paired
    from drjax import checkpoints
    from drjax.backbones import learned

    folder = learned.WEIGHTS_DIR if weights == "shipped" else pathlib.Path(weights)
    if (folder / learned.MANIFEST_NAME).is_file():
        return paired.training_seeds(learned._read_manifest(folder))
    config = checkpoints.read_config(folder)
    return paired.training_seeds({"data_seed": data_seed(config),
                                  "init_from": _previous_stage(config.train.init_from, folder)})


def run_compare(args) -> dict:
    from drjax import backbone_compare as paired
    from drjax.backbones import make_backbone
    from drjax.errors import InputError
    from drjax.evaluate import write_json, write_text_atomic

    weights = {}
    for path in [args.baseline, *args.candidate]:
        name = _weights_name(path)
        if name in weights:
            raise InputError(f"two weights are both called {name!r}: give folders of "
                             "different names", path)
        weights[name] = path
    if args.num_examples < 2:
        raise InputError(f"--num-examples must be at least 2 (a standard error needs two "
                         f"pairs), got {args.num_examples}")
    backbones = {name: make_backbone("learned", checkpoint=None if path == "shipped" else path)
                 for name, path in weights.items()}
    warnings = []
    if 0 in args.seed:
        warnings.append("seed 0 holds the demo's held-out test split: weights chosen on it are "
                        "tuned to the test")
    for name, path in weights.items():
        seen = sorted(_trained_seeds(path) & set(args.seed))
        if seen:
            warnings.append(f"{name} was trained on scenes of seed {', '.join(map(str, seen))}")
    for warning in warnings:
        print(f"warning: {warning}")
    per_seed, pooled = {}, {"ids": [], "scores": {name: [] for name in weights}}
    for seed in args.seed:
        examples = paired.synthetic_examples(seed, args.num_examples, height=args.height,
                                             width=args.width,
                                             world=getattr(args, "world", "classic"))
        scored = paired.score_weights(backbones, examples, max_depth=args.max_depth)
        per_seed[seed] = scored
        pooled["ids"] += [f"{seed}/{image}" for image in scored["ids"]]
        for name in weights:
            pooled["scores"][name] += scored["scores"][name]
    baseline = _weights_name(args.baseline)

    def differences(scores, where):
        try:
            return paired.paired_differences(scores, baseline)
        except ValueError as error:  # e.g. too few pairs with scored pixels
            raise InputError(f"{where}: {error}") from None

    result = {"weights": weights, "warnings": warnings, "machine": machine(),
              "protocol": {"max_depth": args.max_depth, "size": [args.height, args.width],
                           "world": getattr(args, "world", "classic"),
                           "num_examples_per_seed": args.num_examples, "per_image_means": True},
              "seeds": {str(seed): {**differences(scored["scores"], f"seed {seed}"),
                                    "rows": scored}
                        for seed, scored in per_seed.items()}}
    world = getattr(args, "world", "classic")
    text = f"## Paired comparison against {baseline} ({args.height}x{args.width}, " \
           f"{'' if world == 'classic' else world + ' world, '}depth <= " \
           f"{args.max_depth:g} m)\n\n" + "".join(f"warning: {w}\n\n" for w in warnings)
    for seed in args.seed:
        text += paired.markdown(result["seeds"][str(seed)], title=f"seed {seed}")
    if len(args.seed) > 1:
        result["all"] = differences(pooled["scores"], "all seeds")
        text += paired.markdown(result["all"], title="all seeds")
    out = pathlib.Path(args.out)
    write_json(out / "compare.json", result)
    write_text_atomic(out / "compare.md", text)
    print(text, end="")
    return result


def run_interpolate(args) -> pathlib.Path:
    from drjax import backbone_compare as paired
    from drjax import weights_folder
    from drjax.backbones import learned
    from drjax.errors import InputError

    if not 0.0 <= args.alpha <= 1.0:
        raise InputError(f"--alpha must be in [0, 1], got {args.alpha:g}", args.end)
    start = None if args.start == "shipped" else args.start
    start_model, start_params, start_manifest = learned.load(start)
    end_model, end_params, end_manifest = learned.load(args.end)
    if start_model != end_model:
        raise InputError(f"not the same network as {args.start} (its model config differs), so "
                         "the weights cannot be interpolated", args.end)
    params = weights_folder.interpolate(start_params, end_params, args.alpha)
    manifest = {key: value for key, value in end_manifest.items()
                if key not in ("num_parameters", "source")}
    if not weights_folder.is_weights_folder(args.end):  # a training workdir: its config
        from drjax import checkpoints

        saved = checkpoints.read_config(args.end)
        manifest.update(model=saved.model.to_dict(), config=saved.to_dict())
    manifest["interpolation"] = {
        "alpha": args.alpha,
        "start": {"weights": _weights_name(args.start),
                  "weights_hash": weights_folder.fingerprint(start_params),
                  "stage": start_manifest.get("stage"),
                  # END's manifest names only END's own scenes; a soup of two fine-tunings
                  # trained on START's too, and no comparison may score on them.
                  "training_seeds": sorted(paired.training_seeds(start_manifest))},
        "end": {"weights": _weights_name(args.end),
                "weights_hash": weights_folder.fingerprint(end_params),
                "stage": end_manifest.get("stage"), "steps": end_manifest.get("steps")}}
    if args.made_by:
        manifest["made_by"] = args.made_by
    if args.stage:
        manifest["stage"] = str(args.stage)
    if args.stage_config:
        manifest["stage_config"] = args.stage_config
    if args.evaluation:
        evaluation = _read_json(args.evaluation, "--evaluation")
        manifest["heldout"] = {name: {k: v for k, v in part.items() if k != "rows"}
                               for name, part in evaluation.items() if isinstance(part, dict)}
    path = weights_folder.write(args.out, params, weights_folder.portable(manifest))
    print(f"wrote {path} (params.msgpack, manifest.json): {1 - args.alpha:g} x {args.start} + "
          f"{args.alpha:g} x {args.end}")
    return path


def run(args) -> int:
    if args.action == "interpolate":
        run_interpolate(args)
    elif args.action == "evaluate":
        run_evaluate(args)
    elif args.action == "compare":
        run_compare(args)
    else:
        run_package(args)
    return 0
