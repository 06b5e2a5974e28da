"""`drjax demo`: the main job on the embedded default, everything under one folder."""

from __future__ import annotations


def configure(parser):
    parser.add_argument("--out", default="drjax-demo",
                        help="folder for everything the demo writes (default: ./drjax-demo)")
    parser.add_argument("--minutes", type=float, default=9.0,
                        help="wall-clock budget; more minutes buy more data and training "
                             "(default: 9, about 10 in all on 2 CPU cores)")
    parser.add_argument("--config", default=None,
                        help="config file or configs/ name (default: configs/synthetic.py)")
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                        help="config override, e.g. --override train.batch_size=4 (repeatable)")
    parser.add_argument("--smoke", action="store_true",
                        help="a tiny data set and network that finish in seconds (for tests)")


def run(args) -> int:
    from drjax import demo

    result = demo.run_demo(args.out, minutes=args.minutes, smoke=args.smoke, config=args.config,
                           overrides=args.override)
    print(result["text"])
    return 0
