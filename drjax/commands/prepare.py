"""`drjax prepare`: run a backbone over a data set and write TFDS array_record shards."""

SOURCES = ("synthetic", "sceneflow", "kitti2015", "middlebury2014", "middlebury-v2", "folder")


def configure(parser):
    parser.add_argument(
        "--source", required=True, choices=SOURCES, help="where the pairs come from"
    )
    parser.add_argument("--root", help="the source's folder (all sources but synthetic)")
    parser.add_argument("--backbone", default="sgbm", choices=("sgbm", "files", "learned"),
                        help="sgbm: OpenCV SGBM; files: precomputed disparities (--backbone-dir);"
                        " learned: drjax's stereo network (shipped weights unless "
                        "--backbone-checkpoint)")
    parser.add_argument("--backbone-checkpoint", default=None,
                        help="--backbone learned: a weights folder or a backbone training "
                        "workdir (default: the weights shipped with drjax)")
    parser.add_argument(
        "--backbone-dir", help="folder of precomputed disparities (--backbone files)"
    )
    parser.add_argument("--data-dir", required=True, help="the data set folder to write")
    parser.add_argument(
        "--num-examples",
        type=int,
        help="synthetic: how many pairs (default 200); others: keep only this many",
    )
    parser.add_argument("--height", type=int, help="synthetic image height (default 256)")
    parser.add_argument("--width", type=int, help="synthetic image width (default 512)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic world")
    parser.add_argument(
        "--sky",
        action="store_true",
        default=None,
        help="synthetic: a sky at infinity above a random horizon (no ground truth)",
    )
    parser.add_argument(
        "--world", choices=("classic", "rich", "mixed"),
        help="synthetic: classic (default: background plane, boxes, spheres), rich (floors, "
        "roads, walls, tables, stairs, photographed and weak textures, unequal cameras) or "
        "mixed (each scene one or the other, --mix-fraction rich)",
    )
    parser.add_argument("--mix-fraction", type=float,
                        help="synthetic --world mixed: share of rich scenes (default 0.5)")
    parser.add_argument("--camera-mismatch", type=float,
                        help="synthetic rich world: scale of the two cameras' differences in "
                        "exposure, colour balance, blur and noise (default 1; 0: equal cameras)")
    parser.add_argument("--texture-dir",
                        help="synthetic rich world: photographs to texture with (default: "
                        "scikit-image's sample photographs)")
    parser.add_argument("--num-folds", type=int, default=5)
    parser.add_argument("--test-fraction", type=float, default=0.2)
    parser.add_argument("--workers", type=int, help="processes (default: all cores)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing data set")
    parser.add_argument(
        "--runner",
        choices=("local", "beam"),
        default="local",
        help="local: a process pool; beam: TFDS's Apache Beam path (drjax[beam])",
    )
    parser.add_argument(
        "--beam-option",
        action="append",
        default=None,
        metavar="FLAG",
        help="a Beam pipeline flag, repeatable (default: DirectRunner with "
        "--workers processes), e.g. --beam-option=--runner=DataflowRunner",
    )
    camera = parser.add_argument_group("calibration (synthetic, folder, middlebury-v2, sceneflow)")
    camera.add_argument("--focal", type=float, help="focal length, px")
    camera.add_argument("--baseline", type=float, help="baseline, metres")
    camera.add_argument("--doffs", type=float, help="principal-point offset, px")
    camera.add_argument("--calib", help="folder source: a KITTI or Middlebury calibration file")
    folder = parser.add_argument_group("folder source")
    folder.add_argument("--left-glob", help="left images, relative to --root (default left/*.png)")
    folder.add_argument("--right-glob", help="right images (default right/*.png)")
    folder.add_argument("--disparity-glob", help="optional ground-truth disparities")
    folder.add_argument("--list-file", help="lines 'left right [disparity]' relative to --root")
    parser.add_argument(
        "--mask", choices=("all", "nonocc"), help="Middlebury: which pixels are valid"
    )
    sgbm = parser.add_argument_group("--backbone sgbm")
    sgbm.add_argument("--num-disparities", type=int, default=128, help="search range, px")
    sgbm.add_argument("--block-size", type=int, default=5, help="matching window (odd)")
    sgbm.add_argument("--sgbm-mode", choices=("sgbm", "hh", "sgbm_3way"), default="sgbm_3way")
    parser.add_argument(
        "--max-disparity",
        type=float,
        default=192.0,
        help="--backbone files: the network's largest disparity, px",
    )
    parser.add_argument(
        "--disparity-scale", choices=("none", "auto"), default="none",
        help="--backbone files: 'auto' resizes a disparity map of another size than its image "
        "(a network run at half size) and multiplies it by the width ratio; 'none' refuses it",
    )
    parser.add_argument(
        "--pfm-rows", choices=("bottom-up", "top-down"), default="bottom-up",
        help="--backbone files: row order of .pfm disparities; 'top-down' for a writer that "
        "stored the top row first (the PFM standard is bottom-up)",
    )


def run(args) -> int:
    from drjax.data.prepare import prepare_dataset

    if args.backbone == "sgbm":
        backbone_options = {
            "num_disparities": args.num_disparities,
            "block_size": args.block_size,
            "mode": args.sgbm_mode,
        }
    elif args.backbone == "learned":
        backbone_options = {"checkpoint": args.backbone_checkpoint}
    else:
        backbone_options = {"max_disparity": args.max_disparity,
                            "disparity_scale": args.disparity_scale, "pfm_rows": args.pfm_rows}
    if args.backbone != "files" and (args.disparity_scale, args.pfm_rows) != ("none",
                                                                             "bottom-up"):
        raise ValueError("--disparity-scale and --pfm-rows only apply to --backbone files")
    if args.backbone_checkpoint is not None and args.backbone != "learned":
        raise ValueError("--backbone-checkpoint only applies to --backbone learned")
    options = dict(
        focal=args.focal, baseline=args.baseline, doffs=args.doffs, mask=args.mask, sky=args.sky,
        world=args.world, mix_fraction=args.mix_fraction, texture_dir=args.texture_dir,
        camera_mismatch=args.camera_mismatch,
    )
    if args.source == "folder":
        options.update(
            calib=args.calib,
            left_glob=args.left_glob,
            right_glob=args.right_glob,
            disparity_glob=args.disparity_glob,
            list_file=args.list_file,
        )
    else:
        for flag in ("calib", "left_glob", "right_glob", "disparity_glob", "list_file"):
            if getattr(args, flag) is not None:
                raise ValueError(f"--{flag.replace('_', '-')} only applies to --source folder")
    path = prepare_dataset(
        args.source,
        data_dir=args.data_dir,
        backbone=args.backbone,
        root=args.root,
        backbone_dir=args.backbone_dir,
        num_examples=args.num_examples,
        height=args.height,
        width=args.width,
        seed=args.seed,
        num_folds=args.num_folds,
        test_fraction=args.test_fraction,
        workers=args.workers,
        overwrite=args.overwrite,
        backbone_options=backbone_options,
        runner=args.runner,
        beam_options=args.beam_option,
        on_summary=lambda line: print(f"drjax prepare: {line}", flush=True),
        **options,
    )
    from drjax.data.pipeline import dataset_info

    info = dataset_info(path)
    sizes = ", ".join(f"{k} {v}" for k, v in info["splits"].items())
    print(f"prepared {path}: {sizes} ({info['source']}, backbone {info['backbone']})")
    return 0
