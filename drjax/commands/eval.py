"""`drjax eval --checkpoint WORKDIR --data-dir PREPARED_DIR --split test --out DIR`."""


def configure(parser):
    parser.add_argument("--checkpoint", required=True, metavar="WORKDIR",
                        help="a training workdir; its latest checkpoint is evaluated")
    parser.add_argument("--data-dir", required=True, metavar="DIR",
                        help="a data set written by `drjax prepare`")
    parser.add_argument("--split", default="test", choices=("train", "test", "all"))
    parser.add_argument("--folds", type=int, nargs="+", metavar="K",
                        help="evaluate only these folds of the split")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="writes metrics.json, per_image.csv and table.md here")
    parser.add_argument("--max-depth", type=float, default=100.0, metavar="M",
                        help="farthest true depth counted, metres (default 100, the paper's)")
    parser.add_argument("--max-disparity", type=float, default=None, metavar="PX",
                        help="true disparities at or above are not counted (default: the data "
                             "set's backbone max disparity)")
    parser.add_argument("--label", help="row label of the table (default: the backbone's name)")


def run(args) -> int:
    import json

    from drjax import evaluate
    from drjax.experiments import _common

    result = _common.evaluate_checkpoint(
        args.checkpoint, args.data_dir, split=args.split, folds=args.folds,
        max_depth=args.max_depth, max_disparity=args.max_disparity)
    paths = evaluate.write_evaluation(result, args.out,
                                      label=args.label or _common.backbone_label(args.data_dir))
    print(paths["table"].read_text(), end="")
    print(json.dumps({k: str(v) for k, v in paths.items()}))
    return 0
