"""Speed of the synthetic world: pairs per second at 256x512, rendering alone and with SGBM.

    python -m drjax.benchmarks.render_speed [--pairs 40] [--height 256 --width 512] [--json F]

Measures one process and a pool of all cores (the way `drjax prepare` runs), prints a table and
writes the numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import time

import cv2

from drjax.backbones.sgbm import SGBMBackbone
from drjax.data.synthetic import SyntheticConfig, render_scene

_STATE = {}


def _init(height, width, with_sgbm):
    cv2.setNumThreads(1)
    _STATE["config"] = SyntheticConfig(height=height, width=width)
    _STATE["sgbm"] = SGBMBackbone() if with_sgbm else None


def _one(index):
    scene = render_scene((0, index), config=_STATE["config"])
    if _STATE["sgbm"] is not None:
        _STATE["sgbm"](scene.left, scene.right)
    return index


def measure(pairs, height, width, with_sgbm, processes) -> float:
    if processes == 1:
        _init(height, width, with_sgbm)
        _one(10_000)  # warm-up
        start = time.perf_counter()
        for i in range(pairs):
            _one(i)
        return pairs / (time.perf_counter() - start)
    with multiprocessing.get_context("fork").Pool(
        processes, _init, (height, width, with_sgbm)
    ) as pool:
        pool.map(_one, range(10_000, 10_000 + processes))  # warm-up
        start = time.perf_counter()
        pool.map(_one, range(pairs), chunksize=1)
        return pairs / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=40)
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--width", type=int, default=512)
    parser.add_argument("--json", default="render_speed.json")
    args = parser.parse_args(argv)
    cores = os.cpu_count() or 1
    rows = []
    for with_sgbm in (False, True):
        for processes in sorted({1, cores}):
            rate = measure(args.pairs, args.height, args.width, with_sgbm, processes)
            rows.append(
                {
                    "what": "render + SGBM-128" if with_sgbm else "render",
                    "processes": processes,
                    "pairs_per_s": round(rate, 2),
                }
            )
    print(
        f"synthetic pairs at {args.height}x{args.width} ({args.pairs} pairs per row, {cores} cores)"
    )
    print(f"{'what':<20}{'processes':>10}{'pairs/s':>10}")
    for row in rows:
        print(f"{row['what']:<20}{row['processes']:>10}{row['pairs_per_s']:>10.2f}")
    result = {
        "height": args.height,
        "width": args.width,
        "pairs": args.pairs,
        "cores": cores,
        "machine": platform.processor() or platform.machine(),
        "rows": rows,
    }
    with open(args.json, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
