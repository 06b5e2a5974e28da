"""`drjax demo`: the main job on the embedded default, everything under one folder."""

from __future__ import annotations


def configure(parser):
    parser.add_argument("--out", default="drjax-demo",
                        help="folder for everything the demo writes (default: ./drjax-demo)")
    parser.add_argument("--minutes", type=float, default=9.0,
                        help="wall-clock budget; more minutes buy more data and training "
                             "(default: 9, about 10 in all on 2 CPU cores)")
    parser.add_argument("--backbone", choices=("learned", "sgbm"), default="learned",
                        help="learned: drjax's stereo network with its shipped weights "
                        "(default); sgbm: OpenCV's semi-global matching")
    parser.add_argument("--backbone-checkpoint", default=None,
                        help="--backbone learned: other weights (a weights folder or a backbone "
                        "training workdir)")
    parser.add_argument("--config", default=None,
                        help="config file or configs/ name (default: "
                        "configs/synthetic_paper_finetune.py on the learned backbone, "
                        "configs/synthetic.py on sgbm)")
    parser.add_argument("--from-scratch", action="store_true",
                        help="train the refiner from random weights instead of fine-tuning the "
                        "pretrained refiner drjax ships (config.train.init_from)")
    parser.add_argument("--no-select", action="store_true",
                        help="fine-tune on the whole training split and keep the last step, "
                        "instead of holding out one fold and keeping, of the pretrained refiner "
                        "and the run's checkpoints, the best on it")
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                        help="config override, e.g. --override train.batch_size=4 (repeatable)")
    parser.add_argument("--smoke", action="store_true",
                        help="a tiny data set and network that finish in seconds (for tests)")


def run(args) -> int:
    from drjax import demo

    result = demo.run_demo(args.out, minutes=args.minutes, smoke=args.smoke, config=args.config,
                           overrides=args.override, backbone=args.backbone,
                           backbone_checkpoint=args.backbone_checkpoint,
                           from_scratch=args.from_scratch,
                           select=False if args.no_select else None)
    print(result["text"])
    return 0
