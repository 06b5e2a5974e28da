"""One benchmark worker process: one framework, one workload, driven over stdin/stdout.

Run by path (`python .../worker.py --framework pytorch ...`) so that the PyTorch worker never
imports drjax or jax and its peak memory is PyTorch's alone. The backbone task has its own
"frameworks", sgbm and learned (backbone_side), one pair per call. Protocol, one line each way:
  harness -> worker: "run N" (time N calls), "stats", "quit"
  worker -> harness: "@@bench {json}" lines; anything else on stdout is ignored.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

PREFIX = "@@bench "


def peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def reset_peak_rss() -> bool:
    """Restarts the kernel's peak-RSS counter (VmHWM) at the current RSS; False if not Linux."""
    try:
        with open("/proc/self/clear_refs", "w") as clear_refs:
            clear_refs.write("5")
        return True
    except OSError:
        return False


def peak_rss_since_reset_bytes() -> int | None:
    """VmHWM: the peak RSS since the last `reset_peak_rss` (or since start), None if unknown."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def current_rss_bytes() -> int:
    with open("/proc/self/statm") as statm:
        pages = int(statm.read().split()[1])
    return pages * resource.getpagesize()


def send(message: dict) -> None:
    sys.stdout.write(PREFIX + json.dumps(message) + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--framework", choices=("drjax", "pytorch", "sgbm", "learned"),
                        required=True)
    parser.add_argument("--task", choices=("train", "infer", "refiner", "peak", "backbone"),
                        required=True)
    parser.add_argument("--batch", type=int, required=True)
    parser.add_argument("--height", type=int, required=True)
    parser.add_argument("--width", type=int, required=True)
    parser.add_argument("--features", type=int, nargs="+", default=None)
    parser.add_argument("--checkpoint", default=None,
                        help="learned backbone: weights folder or workdir (default: shipped)")
    parser.add_argument("--num-disparities", type=int, default=192, help="sgbm: search range")
    args = parser.parse_args(argv)
    if (args.task == "backbone") != (args.framework in ("sgbm", "learned")):
        parser.error("the backbone task runs with --framework sgbm or learned, and only it")

    start = time.perf_counter()
    # Imported here, not at the top: the side's framework import is part of what is timed
    # (import_s), and a worker loads only its own framework.
    if __package__:
        from . import workload as wl
    else:
        import workload as wl
    backbone_options = {}
    if args.task == "backbone":
        if __package__:
            from . import backbone_side as side_module
        else:
            side_module = __import__("backbone_side")
        side_class = {"sgbm": side_module.SGBMSide, "learned": side_module.LearnedSide}[
            args.framework]
        backbone_options = {"checkpoint": args.checkpoint,
                            "num_disparities": args.num_disparities}
    elif args.framework == "pytorch":
        side_module = __import__("torch_twin") if not __package__ else None
        if side_module is None:
            from . import torch_twin as side_module
        side_class = side_module.TorchSide
    else:
        side_module = __import__("jax_side") if not __package__ else None
        if side_module is None:
            from . import jax_side as side_module
        side_class = side_module.JaxSide
    import_s = time.perf_counter() - start

    features = tuple(args.features) if args.features else wl.FEATURES
    workload = wl.Workload(args.task, args.batch, args.height, args.width, features)
    side = side_class(workload, **backbone_options)
    rss_before_setup = current_rss_bytes()
    side.setup()
    # From here on the peak covers only the timed calls: what one step needs once compiled and
    # warmed up, without compilation (drjax) or primitive creation (PyTorch).
    steady_peak_known = reset_peak_rss()
    send({"event": "ready", "import_s": import_s, "rss_before_setup_bytes": rss_before_setup,
          **side.info})
    for line in sys.stdin:
        command = line.split()
        if not command:
            continue
        if command[0] == "run":
            send({"event": "times", "times": side.run(int(command[1]))})
        elif command[0] == "stats":
            send({"event": "stats", "peak_rss_bytes": peak_rss_bytes(),
                  "steady_peak_rss_bytes":
                      peak_rss_since_reset_bytes() if steady_peak_known else None,
                  "device_peak_bytes": side.device_peak_bytes()})
        elif command[0] == "quit":
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
