"""`drjax experiment {ablation,quadratic,shading,ripple,cross-calibration,one-step,results,
paper} --out DIR`.

Each runs from nothing on the embedded default (synthetic world + SGBM): it prepares the data set
and trains the model unless --data-dir / --checkpoint are given, and reuses what an earlier run
left under --out.
"""

ACCEPTS_CONFIG_OVERRIDES = True

EXPERIMENTS = {
    "ablation": "multiplicative vs additive residual under the same budget (Table 4)",
    "quadratic": "median depth error per 1 m bin and fitted quadratics (Fig. 2)",
    "shading": "shading images (|grad Z| + eps)^-1 beside the left image (Fig. 1)",
    "ripple": "how much of the depth error and of Fig. 1's surface number is a period-4/2 px "
              "ripple locked to the pixel grid, and whether DR removes it (validation scenes)",
    "cross-calibration": "a model trained on one camera, evaluated on another f*b",
    "one-step": "learned backbone + DR vs the backbone fine-tuned on depth, same compute "
                "(Table 3; the refiner's --config defaults to synthetic_paper)",
    "results": "everything, plus Middlebury k-fold, into RESULTS.md: a quick smoke run of the "
               "pipeline at a budget of minutes, not results (those are `experiment paper`)",
    "paper": "the paper's comparisons (Tables 1, 3, 4, Figs 1, 2) on the sealed test set: five "
             "arms, training seeds, 95-percent intervals and verdicts; rerun to resume",
}


def _common_options(parser):
    parser.add_argument("--out", required=True, metavar="DIR", help="results folder")
    parser.add_argument("--config", metavar="FILE",
                        help="training config (path, or a name in configs/; default synthetic)")
    parser.add_argument("--steps", type=int, help="training steps (= --config.train.steps)")
    parser.add_argument("--data-dir", metavar="DIR",
                        help="a prepared data set instead of the synthetic one")
    parser.add_argument("--num-examples", type=int, help="synthetic pairs to prepare")
    parser.add_argument("--height", type=int, help="synthetic image height, px")
    parser.add_argument("--width", type=int, help="synthetic image width, px")
    parser.add_argument("--seed", type=int, default=0, help="synthetic data seed")
    parser.add_argument("--backbone", choices=("sgbm", "learned"), default=None,
                        help="backbone of the synthetic data set (default: the config's, sgbm "
                        "in configs/synthetic.py)")
    parser.add_argument("--backbone-checkpoint", default=None,
                        help="--backbone learned: weights folder or training workdir "
                        "(default: the shipped weights)")
    parser.add_argument("--max-depth", type=float, default=100.0, metavar="M")
    parser.add_argument("--max-disparity", type=float, default=None, metavar="PX",
                        help="default: the data set's backbone max disparity")


def configure(parser):
    sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    for name, summary in EXPERIMENTS.items():
        child = sub.add_parser(name, help=summary, description=summary)
        if name == "paper":
            _paper_options(child)
            continue
        _common_options(child)
        if name not in ("ablation", "results", "one-step"):
            child.add_argument("--checkpoint", metavar="WORKDIR",
                               help="a trained workdir instead of training one")
        if name == "ripple":
            child.add_argument("--images", type=int, default=60, help="images to score")
            child.add_argument("--split", choices=("test", "train", "all"), default="test",
                               help="split of the data set (a validation set: all)")
        if name == "shading":
            child.add_argument("--count", type=int, default=3, help="images to draw")
            child.add_argument("--epsilon", type=float, default=0.05,
                               help="eps of (|grad Z| + eps)^-1, metres per pixel")
        if name in ("cross-calibration", "results"):
            child.add_argument("--other-focal", type=float, default=1000.0, metavar="PX")
            child.add_argument("--other-baseline", type=float, default=0.25, metavar="M")
        if name == "one-step":
            child.add_argument("--probe-steps", type=int, default=10,
                               help="fine-tuning steps timed to fit the refiner's training time")
            child.add_argument("--finetune-lr", type=float, default=1e-4, metavar="LR",
                               help="learning rate of the backbone's fine-tuning on depth")
            child.add_argument("--max-finetune-steps", type=int, default=None, metavar="N",
                               help="cap on the fitted fine-tuning steps")
            child.add_argument("--backbone-override", action="append", default=[],
                               metavar="KEY=VALUE",
                               help="override of the backbone fine-tuning config "
                               "(configs/backbone_synthetic.py:stage=1), e.g. train.batch_size=8")
        if name == "results":
            child.add_argument("--quick", action="store_true",
                               help="say so: this command is always the quick smoke run (its "
                               "--steps budget); the paper's comparisons are `experiment paper`")
            child.add_argument("--middlebury", metavar="DIR",
                               help="Middlebury v2 scenes to cross-validate on (4-fold)")
            child.add_argument("--kfold-steps", type=int, default=100,
                               help="fine-tuning steps per Middlebury fold")
            child.add_argument("--publish", metavar="DOCS_DIR",
                               help="also copy RESULTS.md and its figures into DOCS_DIR")
            child.add_argument("--no-paper-faithful", action="store_true",
                               help="skip the extra run with the extensions switched off")
            child.add_argument("--no-one-step", action="store_true",
                               help="skip Table 3 (two-step vs one-step), which the learned "
                               "backbone's results include by default")
    parser.epilog = "Config overrides apply to every training run: --config.train.batch_size=4"


def _paper_options(parser):
    from drjax.experiments.paper import ARMS

    parser.add_argument("--out", required=True, metavar="DIR", help="results folder (resumable)")
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes and steps: a smoke run of the pipeline, not results")
    parser.add_argument("--publish", metavar="DOCS_DIR",
                        help="also write DOCS_DIR/paper_comparisons.json, DOCS_DIR/paper/*.png "
                        "and the section in DOCS_DIR/RESULTS.md (e.g. docs/learned)")
    parser.add_argument("--arms", metavar="LIST", default=None,
                        help=f"comma-separated arms among {','.join(ARMS)} (default: all)")
    parser.add_argument("--budget", metavar="N|auto", default="auto",
                        help="optimizer steps of every arm, or auto: from M's validation curve")
    parser.add_argument("--training-seeds", default="2", metavar="K[,ARM=N]",
                        help="training seeds per arm (default 2); ARM=N gives the arms a "
                        "comparison needs more seeds of their own count, e.g. 2,M=3,A=3")
    parser.add_argument("--runs", metavar="ARM:SEED,...", default=None,
                        help="train only these runs of the grid, e.g. M:0,A:1 (SEED: 0 to K-1; "
                        "'budget': only the auto budget's curve); recorded runs are skipped, "
                        "the tables still cover the whole grid (not --arms)")
    parser.add_argument("--status", action="store_true",
                        help="print where the grid stands (recorded, finished, training at "
                        "checkpoint N, not started) and exit: trains nothing, takes no lock, "
                        "so it runs beside a training")
    parser.add_argument("--records", metavar="DIR", default=None,
                        help="the committed records of finished runs (default with --publish: "
                        "DOCS_DIR/paper_runs): runs recorded there are reused, not retrained")
    parser.add_argument("--backbone-checkpoint", default=None,
                        help="learned-backbone weights folder or workdir (default: shipped)")
    parser.add_argument("--height", type=int, help="scene height, px (default 192; quick 64)")
    parser.add_argument("--width", type=int, help="scene width, px (default 384; quick 128)")
    parser.add_argument("--max-depth", type=float, default=100.0, metavar="M")


def run_paper(args, overrides) -> int:
    import pathlib
    import sys

    from drjax.errors import ConfigError
    from drjax.experiments import paper, paper_args, results

    if args.runs is not None and args.arms is not None:
        raise ConfigError("--runs and --arms both choose what trains; give one of them")
    records = args.records
    if records is None and args.publish and not args.quick:
        records = str(pathlib.Path(args.publish) / paper.RECORDS_NAME)
    seed_counts = paper_args.parse_training_seeds(args.training_seeds)
    setup = paper.Paper(
        out=args.out, quick=args.quick, arms=paper_args.parse_arms(args.arms),
        budget=paper_args.parse_budget(args.budget), training_seeds=seed_counts,
        backbone_checkpoint=args.backbone_checkpoint, overrides=overrides, height=args.height,
        width=args.width, max_depth=args.max_depth,
        command="drjax " + results.shown_command(sys.argv[1:]),
        runs=paper_args.parse_runs(args.runs, seed_counts), records=records)
    if args.status:
        from drjax.experiments import paper_status

        print(paper_status.markdown(paper_status.grid_status(setup)), end="")
        return 0
    paper.run_paper(setup, publish=args.publish)
    print(setup.out / "PAPER.md")
    if args.quick:
        print(f"(--quick: {paper.SMOKE_LABEL})")
    return 0


def run(args) -> int:
    from drjax import folder_lock

    if getattr(args, "status", False):  # reads only: it must run beside the grid's training
        return _run(args)
    # One writer per results folder: a second experiment on it is refused at once (the
    # trainings inside lock their own workdirs; the lock is re-entrant within a process).
    with folder_lock.hold(args.out, f"drjax experiment {args.experiment}"):
        return _run(args)


def _run(args) -> int:
    from drjax import configuration
    from drjax.experiments import embedded as default

    overrides, rest = configuration.split_overrides(getattr(args, "config_overrides", []))
    if rest:
        raise ValueError(f"unrecognized arguments: {' '.join(rest)}")
    if args.experiment == "paper":
        return run_paper(args, overrides)
    if args.steps is not None:
        overrides.append(f"train.steps={args.steps}")
    if args.experiment == "one-step":
        if args.backbone not in (None, "learned"):
            raise ValueError("one-step compares learned backbones; drop --backbone "
                             f"{args.backbone}")
        args.backbone = "learned"
    setup = default.Setup(
        out=args.out, config=args.config, overrides=overrides, data_dir=args.data_dir,
        checkpoint=getattr(args, "checkpoint", None), num_examples=args.num_examples,
        height=args.height, width=args.width, seed=args.seed, backbone=args.backbone,
        backbone_checkpoint=args.backbone_checkpoint, max_depth=args.max_depth,
        max_disparity=args.max_disparity)
    if args.experiment == "ablation":
        report = default.run_ablation(setup)
        print((setup.out / "ablation" / "ablation.md").read_text(), end="")
    elif args.experiment == "quadratic":
        report = default.run_quadratic(setup)
        print({k: report["coefficients"][k] for k in ("backbone", "refined")})
    elif args.experiment == "shading":
        print(default.run_shading(setup, count=args.count, epsilon=args.epsilon))
    elif args.experiment == "ripple":
        print(default.run_ripple(setup, images=args.images, split=args.split), end="")
    elif args.experiment == "cross-calibration":
        default.run_cross_calibration(setup, focal=args.other_focal,
                                      baseline=args.other_baseline)
        print((setup.out / "crosscal" / "crosscal.md").read_text(), end="")
    elif args.experiment == "one-step":
        from drjax.experiments import onestep

        onestep.run_one_step(setup, probe_steps=args.probe_steps, learning_rate=args.finetune_lr,
                             max_steps=args.max_finetune_steps,
                             backbone_overrides=args.backbone_override)
        print((setup.out / "onestep" / "onestep.md").read_text(), end="")
    else:
        import sys

        from drjax.experiments import results

        path = results.run_results(setup, middlebury=args.middlebury,
                                   kfold_steps=args.kfold_steps, other_focal=args.other_focal,
                                   other_baseline=args.other_baseline, publish=args.publish,
                                   command="drjax " + results.shown_command(sys.argv[1:]),
                                   paper_faithful=not args.no_paper_faithful,
                                   one_step=not args.no_one_step)
        print(path)
    return 0
