"""How the shipped refiner does on backbones it was not trained on (docs/YOUR_BACKBONE.md).

The shipped refiner (drjax/models/weights/) was trained on the learned backbone's disparities.
This script applies it, as it is, to:
  - SGBM (another error distribution altogether),
  - the learned backbone with a smooth sub-pixel bias added (a network "like" the learned one
    but calibrated slightly differently),
  - the learned backbone itself (the in-distribution reference),
on held-out synthetic pairs (seeds 90 and 91, no other run uses them) and on the Middlebury
2001/2003 scenes (evaluation only; nominal f 720 px, b 0.54 m). Then one short fine-tuning of
the shipped refiner on SGBM pairs of seed 92, scored on the same held-out pairs.

    python -m drjax.benchmarks.transfer --out runs/transfer \
        --middlebury ../shared/data/middlebury-v2

Writes transfer.json and transfer.md into --out; every step is reused when its output exists.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import subprocess
import time

import numpy as np

BIAS_AMPLITUDE = 0.5  # px: the sine's amplitude
BIAS_OFFSET = 0.25  # px: a constant on top (|bias| <= 0.75 px, sub-pixel everywhere)


def smooth_bias(shape, *, seed: int) -> np.ndarray:
    """(H, W) px: 0.25 + 0.5 sin(2 pi x / W + a) cos(pi y / H + b), phases a, b from `seed`."""
    height, width = shape
    a, b = np.random.default_rng(seed).uniform(0, 2 * np.pi, 2)
    x = np.arange(width)[None, :] / width
    y = np.arange(height)[:, None] / height
    return (BIAS_OFFSET + BIAS_AMPLITUDE * np.sin(2 * np.pi * x + a) * np.cos(np.pi * y + b)
            ).astype(np.float32)


class _Cached:
    """The learned backbone, each pair computed once (the biased variant reuses it)."""

    def __init__(self):
        from drjax.backbones import make_backbone

        self.learned = make_backbone("learned")
        self.max_disparity = self.learned.max_disparity
        self.cache = {}

    def __call__(self, left, right):
        key = (left.shape, hash(left.tobytes()), hash(right.tobytes()))
        if key not in self.cache:
            self.cache[key] = self.learned(left, right)
        return self.cache[key]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="runs/transfer")
    parser.add_argument("--middlebury", default=None, help="a middlebury-v2 folder")
    parser.add_argument("--pairs", type=int, default=48, help="held-out pairs per world")
    parser.add_argument("--finetune-pairs", type=int, default=160)
    parser.add_argument("--finetune-steps", type=int, default=120)
    args = parser.parse_args(argv)

    from drjax.backbones.custom import from_callable
    from drjax.data.prepare import prepare_dataset
    from drjax.experiments import _common

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    learned = _Cached()

    def biased(left, right):
        disparity, valid = learned(left, right)
        return np.maximum(disparity + smooth_bias(disparity.shape, seed=91), 0.5), valid

    backbones = {
        "sgbm": "sgbm",
        "learned": from_callable(lambda left, right: learned(left, right), max_disparity=192,
                                 name="learned"),
        "learned+bias": from_callable(biased, max_disparity=192, name="learned+bias"),
    }
    worlds = {"synthetic": {"sgbm": 90, "learned": 91, "learned+bias": 91}}
    timings, results = {}, {}

    def prepared(name, backbone, **options):
        target = out / "data" / name
        if not (target / "dataset_info.json").is_file():
            start = time.time()
            prepare_dataset(data_dir=target, backbone=backbone, test_fraction=0.0, workers=2,
                            **options)
            timings[f"prepare {name}"] = round(time.time() - start, 1)
        return target

    def scored(name, data_dir, checkpoint="shipped"):
        start = time.time()
        result = _common.evaluate_checkpoint(checkpoint, data_dir, split="all", progress=False)
        timings[f"eval {name}"] = round(time.time() - start, 1)
        results[name] = result.summary
        return result.summary

    for backbone_name, seed in worlds["synthetic"].items():
        data = prepared(f"synthetic-{backbone_name}-seed{seed}", backbones[backbone_name],
                        source="synthetic", num_examples=args.pairs, height=192, width=384,
                        seed=seed)
        scored(f"synthetic seed {seed}, {backbone_name}", data)
    if args.middlebury:
        for backbone_name, backbone in backbones.items():
            data = prepared(f"middlebury-{backbone_name}", backbone, source="middlebury-v2",
                            root=args.middlebury)
            scored(f"middlebury-v2, {backbone_name}", data)

    # One short fine-tuning of the shipped refiner on SGBM pairs of their own seed.
    ft_data = out / "data" / "synthetic-sgbm-seed92"
    if not (ft_data / "dataset_info.json").is_file():
        start = time.time()
        prepare_dataset("synthetic", data_dir=ft_data, backbone="sgbm",
                        num_examples=args.finetune_pairs, height=192, width=384, seed=92,
                        test_fraction=0.0, workers=2)
        timings["prepare synthetic-sgbm-seed92"] = round(time.time() - start, 1)

    config = _common.load_config("synthetic_paper_finetune")
    config.data.dir = str(ft_data)
    config.train.steps = args.finetune_steps
    config.train.warmup_steps = min(20, args.finetune_steps)
    config.train.learning_rate = 1e-4
    config.train.checkpoint_every = args.finetune_steps
    config.eval.max_examples = 0
    workdir = out / f"finetune-sgbm-{args.finetune_steps}"
    start = time.time()
    _common.train(config, workdir)
    timings[f"finetune {args.finetune_steps} steps"] = round(time.time() - start, 1)
    scored("synthetic seed 90, sgbm, after fine-tuning", out / "data" / "synthetic-sgbm-seed90",
           checkpoint=workdir)
    if args.middlebury:
        scored("middlebury-v2, sgbm, after fine-tuning", out / "data" / "middlebury-sgbm",
               checkpoint=workdir)

    machine = subprocess.run("lscpu | grep 'Model name'", shell=True, capture_output=True,
                             text=True).stdout.strip()
    report = {"results": results, "timings_s": timings, "machine": machine or platform.machine(),
              "finetune": {"pairs": args.finetune_pairs, "steps": args.finetune_steps,
                           "lr": 1e-4, "batch_size": int(config.train.batch_size),
                           "crop": list(config.data.crop_size)}}
    (out / "transfer.json").write_text(json.dumps(report, indent=2))
    lines = ["| data, backbone | n | depth err. backbone -> refined (m) | EPE (px) | D1-3px |",
             "|---|---|---|---|---|"]
    for name, s in results.items():
        b, r = s["backbone"], s["refined"]
        change = 100 * (r["depth_error"] - b["depth_error"]) / b["depth_error"]
        lines.append(f"| {name} | {s['num_images']} | {b['depth_error']:.3f} -> "
                     f"{r['depth_error']:.3f} ({change:+.1f} %) | {b['epe']:.3f} -> "
                     f"{r['epe']:.3f} | {100 * b['d1_3px']:.2f} -> {100 * r['d1_3px']:.2f} % |")
    (out / "transfer.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps(timings))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
