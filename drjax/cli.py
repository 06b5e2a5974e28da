"""The `drjax` command line: parse, then call one library function.

Each subcommand lives in `drjax.commands.<name>` with `configure(parser)` and `run(args) -> int`;
its module imports nothing heavy at top level so that `drjax --help` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import importlib
import signal
import sys

from drjax.errors import DrjaxError

SUBCOMMANDS = {
    "version": "print the drjax version and the JAX devices",
    "prepare": "run a backbone over a data set and write TFDS shards",
    "train": "train the depth-refinement network or the learned backbone (config.task)",
    "eval": "evaluate backbone and refined depth on a prepared data set",
    "kfold": "k-fold cross-validation: fine-tune and evaluate every fold",
    "experiment": "the paper's experiments: ablation, quadratic error, shading, cross-calibration",
    "infer": "refine depth for your own stereo pairs from a checkpoint",
    "export": "serialise the inference function with jax.export",
    "backbone": "the learned stereo backbone: evaluate it beside SGBM, package its weights",
    "refiner": "the refiner's weights: package a training run as a weights folder",
    "demo": "the main job: synthetic data, learned backbone, training, evaluation and inference",
    "bench": "speed benchmark of drjax against its PyTorch twin",
}


def dump_stacks_on_sigusr1() -> bool:
    """`kill -USR1 PID` prints every thread's Python stack of a running drjax to stderr and
    lets it go on: what a run that seems stuck is waiting for. False where there is no SIGUSR1."""
    if not hasattr(signal, "SIGUSR1"):
        return False
    try:
        faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)
    except (AttributeError, ValueError, OSError):  # no usable stderr (a daemon), another thread
        return False
    return True


def stop_like_ctrl_c_on_sigterm() -> bool:
    """SIGTERM (`kill PID`, a scheduler's stop) ends a drjax command the way Ctrl-C does: its
    `finally` blocks run (a paper run keeps the time it trained in run.json; the default
    handler would drop it) and it exits 130 with one line. False off the main thread."""
    def stop(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        signal.signal(signal.SIGTERM, stop)
    except (AttributeError, ValueError):  # no SIGTERM here, or not the main thread
        return False
    return True


def _load(name: str):
    try:
        return importlib.import_module(f"drjax.commands.{name}")
    except ModuleNotFoundError as err:
        if err.name == f"drjax.commands.{name}":
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drjax",
        description="Depth refinement for stereo: better depth where it is worst, far away.",
    )
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, summary in SUBCOMMANDS.items():
        module = _load(name)
        if module is None:
            continue
        sub = subparsers.add_parser(name, help=summary, description=summary)
        # Also after the command (`drjax train ... --debug`); SUPPRESS keeps a --debug given
        # before it.
        sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help="show full tracebacks on errors")
        module.configure(sub)
        sub.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    # `--config.a.b=value` overrides go to commands that declare ACCEPTS_CONFIG_OVERRIDES.
    args, extra = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if extra and not getattr(args._module, "ACCEPTS_CONFIG_OVERRIDES", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.config_overrides = extra
    dump_stacks_on_sigusr1()
    stop_like_ctrl_c_on_sigterm()
    from drjax import write_faults

    # Without --debug, a library thread's traceback (Orbax's save threads log each failure)
    # stays hidden: the main thread raises the same error and it is shown once, below.
    quiet = contextlib.nullcontext() if args.debug else write_faults.quiet_background_errors()
    try:
        with quiet:
            return int(args._module.run(args) or 0)
    except (DrjaxError, ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as err:
        if args.debug:
            raise
        print(f"drjax {args.command}: error: {write_faults.one_line(err) or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"drjax {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # a full disk or a read-only folder: one line like bad input
        line = None if args.debug else write_faults.one_line(err)
        if line is None:
            raise
        print(f"drjax {args.command}: error: {line}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
