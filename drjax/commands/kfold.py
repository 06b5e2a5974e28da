"""`drjax kfold --checkpoint PRETRAINED --data-dir DIR --out DIR`: k-fold fine-tune + evaluate."""

ACCEPTS_CONFIG_OVERRIDES = True


def configure(parser):
    parser.add_argument("--checkpoint", required=True, metavar="WORKDIR",
                        help="the pretrained run to fine-tune from (config.train.init_from): a "
                             "workdir, a refiner weights folder, or 'shipped'")
    parser.add_argument("--folds", type=int, metavar="K",
                        help="the number of folds expected (the paper's KITTI protocol: 10); "
                             "the data set's folds are fixed by `drjax prepare --num-folds K`")
    parser.add_argument("--data-dir", required=True, metavar="DIR",
                        help="a prepared data set; its examples' `fold` feature defines the folds")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="kfold.json, kfold.md, per_image.csv; fold k trains in DIR/fold_k")
    parser.add_argument("--config", metavar="FILE",
                        help="fine-tuning hyperparameters (default: the pretrained run's config; "
                             "the model section always stays the pretrained one)")
    parser.add_argument("--split", default="all", choices=("train", "test", "all"),
                        help="the split whose folds are cross-validated (default all)")
    parser.add_argument("--steps", type=int, help="fine-tuning steps per fold")
    parser.add_argument("--max-depth", type=float, default=100.0, metavar="M")
    parser.add_argument("--max-disparity", type=float, default=None, metavar="PX",
                        help="default: the data set's backbone max disparity")
    parser.epilog = "Config overrides apply to every fold: --config.train.learning_rate=1e-4"


def run(args) -> int:
    from drjax import configuration
    from drjax.experiments import kfold

    overrides, rest = configuration.split_overrides(getattr(args, "config_overrides", []))
    if rest:
        raise ValueError(f"unrecognized arguments: {' '.join(rest)}")
    report = kfold.run_kfold(
        pretrained=args.checkpoint, data_dir=args.data_dir, out_dir=args.out,
        config=args.config, overrides=overrides, split=args.split, steps=args.steps,
        max_depth=args.max_depth, max_disparity=args.max_disparity, num_folds=args.folds)
    import pathlib

    print((pathlib.Path(args.out) / "kfold.md").read_text(), end="")
    print(f"{report['num_folds']} folds, {report['num_images']} images -> {args.out}")
    return 0
