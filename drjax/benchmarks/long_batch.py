"""Memory over a long batch (`drjax bench --only long_batch`): `drjax infer` as a user runs it,
over >= 1000 synthetic pairs of mixed sizes, with its peak resident memory read after 100 pairs
and at the end, so that a leak or a per-shape cache that grows shows as a difference.

The pairs are textured random images with a known shift, written to a temporary folder; the
command is `drjax infer` with its defaults (the shipped refiner on the backbone it was trained
on) and `--format npy`. Peak RSS is the child's VmHWM (/proc/PID/status, Linux), sampled as the
outputs appear; the target is growth under 5 % from pair 100 to the last pair.
"""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

GROWTH_TARGET_PERCENT = 5.0
# Three sizes a little apart, so several buckets compile and alternate as a real folder would.
SIZES = {
    "small": ((96, 160), (112, 184), (128, 208)),
    "real": ((375, 450), (370, 463), (388, 434)),  # about the sizes the issue measured
}
CHECKPOINTS_AT = (100,)


@dataclasses.dataclass(frozen=True)
class LongBatchConfig:
    pairs: int = 1000
    sizes: str = "small"
    checkpoint: str = "shipped"
    shift: int = 6
    poll_seconds: float = 0.05


def write_pairs(folder: pathlib.Path, config: LongBatchConfig) -> list[tuple[int, int]]:
    """`config.pairs` textured pairs (left shifted `shift` px from right) cycling through the
    sizes; returns the (H, W) of each."""
    import cv2

    from drjax.data import formats

    rng = np.random.default_rng(0)
    shapes = []
    sizes = SIZES[config.sizes]
    for i in range(config.pairs):
        height, width = sizes[i % len(sizes)]
        texture = rng.integers(0, 255, (height, width + config.shift, 3), dtype=np.uint8)
        texture = cv2.GaussianBlur(texture, (5, 5), 0)
        formats.write_png(folder / f"pair{i:05d}_left.png", texture[:, config.shift:])
        formats.write_png(folder / f"pair{i:05d}_right.png", texture[:, :width])
        shapes.append((height, width))
    return shapes


def _peak_rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def run_long_batch(config: LongBatchConfig, *, progress: bool = True) -> dict:
    """Runs `drjax infer` over the pairs; the JSON-ready section (no machine paths in it)."""
    marks = [n for n in CHECKPOINTS_AT if n < config.pairs] + [config.pairs]
    with tempfile.TemporaryDirectory(prefix="drjax-long-batch-") as root:
        root = pathlib.Path(root)
        pairs, out = root / "pairs", root / "out"
        pairs.mkdir()
        started = time.perf_counter()
        write_pairs(pairs, config)
        generate_seconds = time.perf_counter() - started
        arguments = ["infer", "--checkpoint", config.checkpoint, "--left", "pairs/*_left.png",
                     "--right", "pairs/*_right.png", "--focal", "100", "--baseline", "0.5",
                     "--format", "npy", "--out", "out"]
        process = subprocess.Popen([sys.executable, "-m", "drjax", *arguments], cwd=root,
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        rss_at, seconds_at, peak = {}, {}, None
        started = time.perf_counter()
        first_output = None
        while True:
            running = process.poll() is None
            peak = _peak_rss_mb(process.pid) or peak
            done = sum(1 for _ in out.glob("*.npy")) if out.is_dir() else 0
            if done and first_output is None:
                first_output = time.perf_counter() - started
            for mark in marks:
                if mark not in rss_at and (done >= mark or not running) and peak is not None:
                    rss_at[mark] = round(peak, 1)
                    seconds_at[mark] = round(time.perf_counter() - started, 1)
                    if progress:
                        print(f"long_batch: {done} pairs, peak RSS {peak:.0f} MB",
                              file=sys.stderr)
            if not running:
                break
            time.sleep(config.poll_seconds)
        stdout, stderr = process.communicate()
        written = sum(1 for _ in out.glob("*.npy")) if out.is_dir() else 0
    if process.returncode != 0:
        raise RuntimeError(f"drjax infer failed (exit {process.returncode}): "
                           f"{stderr.strip().splitlines()[-1:] or stdout}")
    first, last = rss_at[marks[0]], rss_at[marks[-1]]
    growth = 100.0 * (last - first) / first
    steady = seconds_at[marks[-1]] - seconds_at[marks[0]]
    return {
        "command": "drjax " + " ".join(arguments),
        "pairs": config.pairs, "written": written,
        "sizes": [list(s) for s in SIZES[config.sizes]], "size_set": config.sizes,
        "peak_rss_mb_at": {str(k): v for k, v in rss_at.items()},
        "seconds_at": {str(k): v for k, v in seconds_at.items()},
        "growth_percent": round(growth, 2),
        "seconds_per_pair_after_first_mark": (round(steady / (marks[-1] - marks[0]), 4)
                                              if len(marks) > 1 else None),
        "seconds_to_first_output": None if first_output is None else round(first_output, 1),
        "generate_seconds": round(generate_seconds, 1),
        "target_growth_percent": GROWTH_TARGET_PERCENT,
        "meets_target": bool(growth <= GROWTH_TARGET_PERCENT),
    }


def format_long_batch_table(section: dict) -> str:
    marks = list(section["peak_rss_mb_at"])
    lines = [f"long batch: `{section['command']}` over {section['pairs']} pairs of "
             f"{', '.join(f'{h}x{w}' for h, w in section['sizes'])}",
             "| after pairs | peak RSS (MB) | seconds |", "|---:|---:|---:|"]
    for mark in marks:
        lines.append(f"| {mark} | {section['peak_rss_mb_at'][mark]:.1f} | "
                     f"{section['seconds_at'][mark]:.1f} |")
    verdict = "meets" if section["meets_target"] else "MISSES"
    lines.append(f"growth {section['growth_percent']:+.2f} % from pair {marks[0]} to "
                 f"{marks[-1]} ({verdict} the {section['target_growth_percent']:g} % target); "
                 f"{section['seconds_per_pair_after_first_mark']} s a pair")
    return "\n".join(lines)


def run_long_batch_only(config: LongBatchConfig, *, progress: bool = True) -> dict:
    from drjax.benchmarks.harness import _environment

    return {**_environment(), "config": dataclasses.asdict(config),
            "long_batch": run_long_batch(config, progress=progress)}

