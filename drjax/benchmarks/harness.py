"""Runs drjax and its PyTorch twin alternately and reports one table and one JSON document.

Each (framework, workload) gets its own worker process (so peak resident memory is that
framework's alone). The two workers of a comparison are set up one after the other (compile
times do not overlap) and then timed in alternating rounds, A B, B A, A B ..., so a change of
machine load during the run hits both. Reported times are medians over all timed calls.

The backbone section (`run_backbone_benchmark`, `drjax bench --only backbone`) times SGBM and
the learned backbone the same way, one pair per call at each size, and reports the learned
backbone's peak resident memory at the largest size from its own worker.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from tqdm import tqdm

from drjax.benchmarks import workload as wl
from drjax.benchmarks.roofline import roofline_points

WORKER = Path(__file__).with_name("worker.py")
FRAMEWORKS = ("drjax", "pytorch")
BACKBONES = ("sgbm", "learned")
BACKBONE_INFO = ("weights", "model", "max_disparity", "num_disparities")
BACKBONE_SIZES = ((192, 384), wl.KITTI_SIZE)
# What the learned backbone should reach on 2 CPU cores (seconds per pair; MiB at KITTI size).
BACKBONE_TARGETS = {"192x384_s": 0.25, "375x1242_s": 2.0, "peak_rss_mib": 2048}


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """What to measure. Shapes are (batch, height, width); rounds alternate the frameworks."""

    train_shape: tuple[int, int, int] = (4, 256, 512)
    infer_shape: tuple[int, int, int] = (1, *wl.KITTI_SIZE)
    scaling_shapes: tuple[tuple[int, int, int], ...] = (
        (1, 128, 256), (2, 128, 256), (4, 128, 256), (1, 256, 512), (4, 256, 512),
        (1, 512, 1024))
    matmul_size: int = 4096
    rounds: int = 4
    calls_per_round: int = 2
    scaling_rounds: int = 2
    scaling_calls: int = 2
    features: tuple[int, ...] = wl.FEATURES
    torch: bool = True
    # The backbone section: SGBM beside the learned backbone, one (height, width) pair each.
    backbone: bool = True
    backbone_sizes: tuple[tuple[int, int], ...] = BACKBONE_SIZES
    backbone_rounds: int = 3
    backbone_calls: int = 1
    sgbm_disparities: int = 192  # DrStereo's default search range, so both search as far
    backbone_checkpoint: str | None = None  # None: the shipped weights (random init if missing)

    @classmethod
    def quick(cls, **overrides) -> BenchConfig:
        """About a minute or two on 2 cores: smaller train batch, fewer rounds, 3 scaling points."""
        settings = dict(train_shape=(1, 256, 512), rounds=3, calls_per_round=1, scaling_rounds=1,
                        scaling_shapes=((1, 64, 128), (2, 128, 256)),
                        matmul_size=2048)
        settings.update(overrides)
        return cls(**settings)


class Worker:
    """A running worker process: `ready` info, `run(n)` timings, `close()` -> stats."""

    def __init__(self, framework: str, workload: wl.Workload, env: dict | None = None,
                 extra_args=()):
        self.framework, self.workload = framework, workload
        self._stderr = tempfile.TemporaryFile(mode="w+")
        command = [sys.executable, str(WORKER), "--framework", framework,
                   "--task", workload.task, "--batch", str(workload.batch),
                   "--height", str(workload.height), "--width", str(workload.width),
                   "--features", *map(str, workload.features), *extra_args]
        self._process = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
            text=True, env=os.environ.copy() if env is None else env)
        self.info = self._receive("ready")

    def _receive(self, event: str) -> dict:
        prefix = "@@bench "
        for line in self._process.stdout:
            if line.startswith(prefix):
                message = json.loads(line[len(prefix):])
                if message.get("event") == event:
                    return message
        self._process.wait()
        self._stderr.seek(0)
        tail = self._stderr.read()[-3000:]
        raise RuntimeError(
            f"benchmark worker {self.framework} {self.workload.label()} exited with "
            f"{self._process.returncode} before '{event}':\n{tail}")

    def _send(self, command: str) -> None:
        self._process.stdin.write(command + "\n")
        self._process.stdin.flush()

    def run(self, n: int) -> list[float]:
        self._send(f"run {n}")
        return self._receive("times")["times"]

    def close(self) -> dict:
        self._send("stats")
        stats = self._receive("stats")
        self._send("quit")
        self._process.stdin.close()
        self._process.wait(timeout=60)
        self._stderr.close()
        return stats


def summarise(framework: str, workload: wl.Workload, info: dict, times: list[float],
              stats: dict) -> dict:
    """Per-framework metrics for one workload; throughput from the median call time."""
    median = statistics.median(times)
    result = {
        "framework": framework, "device": info.get("device"), "version": info.get("version"),
        "median_s": median, "min_s": min(times), "times_s": times,
        "examples_per_s": workload.batch / median,
        "megapixels_per_s": workload.megapixels / median,
        "compile_s": info.get("compile_s"), "first_call_s": info.get("first_call_s"),
        "import_s": info.get("import_s"), "parameters": info.get("parameters"),
        "peak_rss_bytes": stats["peak_rss_bytes"],
        "steady_peak_rss_bytes": stats.get("steady_peak_rss_bytes"),
        "rss_before_setup_bytes": info.get("rss_before_setup_bytes"),
        "device_peak_bytes": stats.get("device_peak_bytes"),
        "flops": info.get("flops"), "bytes_accessed": info.get("bytes_accessed"),
        "xla_temp_bytes": info.get("xla_temp_bytes"),
    }
    # What a backbone worker reports about itself (backbone_side).
    result.update({k: info[k] for k in BACKBONE_INFO if k in info})
    return result


def compare(workload: wl.Workload, frameworks, rounds: int, calls: int, bar=None,
            worker_args: dict | None = None) -> dict:
    """Time `workload` in each framework in alternating rounds; dict framework -> summary.

    With two frameworks, "ratio_per_round" holds second / first median time of each round.
    worker_args: framework -> extra command-line arguments of its worker.
    """
    workers: dict[str, Worker] = {}
    worker_args = worker_args or {}
    try:
        for framework in frameworks:  # one after the other: compile times do not overlap
            workers[framework] = Worker(framework, workload,
                                        extra_args=worker_args.get(framework, ()))
        times = {framework: [] for framework in frameworks}
        round_ratios = []
        for index in range(rounds):
            order = frameworks if index % 2 == 0 else tuple(reversed(frameworks))
            round_times = {framework: workers[framework].run(calls) for framework in order}
            for framework, values in round_times.items():
                times[framework] += values
            if len(frameworks) == 2:
                first, second = (statistics.median(round_times[f]) for f in frameworks)
                round_ratios.append(second / first)
            if bar is not None:
                bar.update(1)
        results = {}
        for framework in frameworks:
            worker = workers.pop(framework)
            results[framework] = summarise(framework, workload, worker.info, times[framework],
                                           worker.close())
        if round_ratios:
            results["ratio_per_round"] = round_ratios
        return results
    finally:
        for worker in workers.values():
            worker._process.kill()


def _speedup(results: dict) -> float | None:
    if "pytorch" not in results:
        return None
    return results["pytorch"]["median_s"] / results["drjax"]["median_s"]


def linear_fit(points: list[tuple[float, float]]) -> dict:
    """Least-squares time = a + b * megapixels, with R^2 (how linear the scaling is)."""
    xs, ys = zip(*points, strict=True)
    mean_x, mean_y = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mean_x) ** 2 for x in xs)
    slope = sum((x - mean_x) * (y - mean_y) for x, y in zip(xs, ys, strict=True)) / sxx
    intercept = mean_y - slope * mean_x
    ss_res = sum((y - intercept - slope * x) ** 2 for x, y in zip(xs, ys, strict=True))
    ss_tot = sum((y - mean_y) ** 2 for y in ys)
    return {"intercept_s": intercept, "seconds_per_megapixel": slope,
            "r_squared": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0}


def _size_key(height: int, width: int) -> str:
    return f"{height}x{width}"


def run_backbone_benchmark(config: BenchConfig, *, bar=None) -> dict:
    """SGBM beside the learned backbone: median seconds per pair at each of
    config.backbone_sizes, and the learned backbone's peak RSS (MiB) at the largest size.

    One worker per (backbone, size), so the memory is that backbone's alone at that size; the
    two backbones of a size are timed in alternating rounds after a warm-up call each.
    """
    if not config.backbone_sizes:
        raise ValueError("the backbone section needs at least one size")
    checkpoint = config.backbone_checkpoint
    worker_args = {"sgbm": ["--num-disparities", str(config.sgbm_disparities)],
                   "learned": [] if checkpoint is None else ["--checkpoint", str(checkpoint)]}
    largest = max(config.backbone_sizes, key=lambda size: size[0] * size[1])
    sgbm = {"num_disparities": config.sgbm_disparities, "times_s": {}}
    learned: dict = {"times_s": {}, "first_call_s": {}}
    ratios = {}
    for height, width in config.backbone_sizes:
        key = _size_key(height, width)
        measured = compare(wl.Workload("backbone", 1, height, width), BACKBONES,
                           config.backbone_rounds, config.backbone_calls, bar, worker_args)
        sgbm[f"{key}_s"] = measured["sgbm"]["median_s"]
        sgbm["times_s"][key] = measured["sgbm"]["times_s"]
        mine = measured["learned"]
        learned[f"{key}_s"] = mine["median_s"]
        learned["times_s"][key] = mine["times_s"]
        learned["first_call_s"][key] = mine["first_call_s"]
        ratios[key] = mine["median_s"] / measured["sgbm"]["median_s"]
        if (height, width) == tuple(largest):
            # The process's peak (import, compile, calls) and that of the timed calls alone;
            # the two counters are read one after the other, so the larger one bounds both.
            steady = mine["steady_peak_rss_bytes"]
            learned[f"peak_rss_mib_{key}"] = max(mine["peak_rss_bytes"], steady or 0) / 2**20
            learned[f"steady_peak_rss_mib_{key}"] = None if steady is None else steady / 2**20
        learned.update({k: mine[k] for k in ("weights", "model", "max_disparity",
                                              "parameters", "device", "version")})
        sgbm.update(device=measured["sgbm"]["device"], version=measured["sgbm"]["version"])
    if learned["weights"] == "random init":
        learned["note"] = ("the shipped weights are missing: timed a randomly initialised "
                           "DrStereo of the default config (time does not depend on weights)")
    largest_key = _size_key(*largest)
    met = {k: learned[k] <= v for k, v in BACKBONE_TARGETS.items() if k in learned}
    if largest_key == _size_key(*wl.KITTI_SIZE):
        met["peak_rss_mib"] = learned[f"peak_rss_mib_{largest_key}"] <= BACKBONE_TARGETS[
            "peak_rss_mib"]
    return {"sizes": [list(size) for size in config.backbone_sizes],
            "rounds": config.backbone_rounds, "calls_per_round": config.backbone_calls,
            "largest": largest_key, "sgbm": sgbm, "learned": learned,
            "learned_over_sgbm": ratios, "targets": dict(BACKBONE_TARGETS),
            "meets_targets": met}


def _environment() -> dict:
    return {"cpu": wl.cpu_name(), "cpu_count": os.cpu_count(),
            "timestamp": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}


def run_backbone_only(config: BenchConfig, *, progress: bool = True) -> dict:
    """The JSON-ready result of the backbone section alone (`drjax bench --only backbone`)."""
    bar = tqdm(total=len(config.backbone_sizes) * config.backbone_rounds,
               desc="drjax bench backbone", unit="round", disable=not progress or None,
               file=sys.stderr)
    backbone = run_backbone_benchmark(config, bar=bar)
    bar.close()
    return {**_environment(), "config": dataclasses.asdict(config), "backbone": backbone}


def run_benchmark(config: BenchConfig, *, progress: bool = True) -> dict:
    """Measure everything in `config`; the JSON-ready result (see docs/PERFORMANCE.md)."""
    frameworks = FRAMEWORKS if config.torch else ("drjax",)
    n_scaling = len(config.scaling_shapes)
    n_backbone = len(config.backbone_sizes) * config.backbone_rounds if config.backbone else 0
    total = 2 + 3 * config.rounds + n_scaling + n_backbone
    bar = tqdm(total=total, desc="drjax bench", unit="round", disable=not progress or None,
               file=sys.stderr)
    feats = tuple(config.features)
    peak = compare(wl.Workload("peak", 1, config.matmul_size, config.matmul_size, feats),
                   frameworks, 2, 4)
    bar.update(2)
    train_wl = wl.Workload("train", *config.train_shape, feats)
    train = compare(train_wl, frameworks, config.rounds, config.calls_per_round, bar)
    infer_wl = wl.Workload("infer", *config.infer_shape, feats)
    infer = compare(infer_wl, frameworks, config.rounds, config.calls_per_round, bar)
    refiner_wl = wl.Workload("refiner", *config.infer_shape, feats)
    refiner = compare(refiner_wl, ("drjax",), config.rounds, config.calls_per_round, bar)

    scaling = []
    for shape in config.scaling_shapes:
        scaling_wl = wl.Workload("train", *shape, feats)
        measured = compare(scaling_wl, frameworks, config.scaling_rounds, config.scaling_calls)
        bar.update(1)
        scaling.append({"shape": list(shape), "megapixels": scaling_wl.megapixels,
                        **{f: measured[f]["median_s"] for f in frameworks}})
    backbone = run_backbone_benchmark(config, bar=bar) if config.backbone else None
    bar.close()

    # The roof is the best matmul rate seen (fastest call), not the median: on a shared machine
    # a median roof can fall below what a busy model workload reaches.
    peak_gflops = {f: peak[f]["flops"] / peak[f]["min_s"] / 1e9 for f in frameworks}
    result = {
        "speedup_train": _speedup(train),
        "speedup_infer": _speedup(infer),
        "device": {f: train[f]["device"] for f in frameworks},
        "devices_lent": "none" if train["drjax"]["device"].startswith("cpu") else "accelerator",
        **_environment(),
        "config": dataclasses.asdict(config),
        "train": {"shape": list(config.train_shape), **train},
        "infer": {"shape": list(config.infer_shape),
                  "padded_shape": list(wl.padded_size(*config.infer_shape[1:])), **infer},
        "refiner_infer": {"shape": list(config.infer_shape), **refiner},
        "scaling": {"points": scaling,
                    "fit": {f: linear_fit([(p["megapixels"], p[f]) for p in scaling])
                            for f in frameworks} if n_scaling >= 2 else None},
        "matmul_peak": {"size": config.matmul_size, "gflops_per_s": peak_gflops,
                        **{f: peak[f] for f in frameworks}},
    }
    if backbone is not None:
        result["backbone"] = backbone
    result["roofline"] = roofline_points(result)
    return result


def _mb(value) -> str:
    return "-" if value is None else f"{value / 2**20:,.0f}"


def _num(value, fmt=".3f") -> str:
    return "-" if value is None else format(value, fmt)


def format_table(result: dict) -> str:
    """A Markdown table of the headline numbers (what `drjax bench` prints)."""
    rows = ["| workload | framework | median s | examples/s | MP/s | compile s | first call s "
            "| peak RSS MiB | step peak RSS MiB | GFLOP/s | % of matmul peak |", "|" + "---|" * 11]
    points = {(p["workload"], p["framework"]): p for p in result["roofline"]["points"]}
    for key in ("train", "infer", "refiner_infer"):
        section = result[key]
        shape = "x".join(map(str, section["shape"]))
        for framework in FRAMEWORKS:
            if framework not in section:
                continue
            m = section[framework]
            p = points.get((key, framework), {})
            rows.append(
                f"| {key} {shape} | {framework} | {m['median_s']:.3f} | "
                f"{m['examples_per_s']:.2f} | {m['megapixels_per_s']:.3f} | "
                f"{_num(m['compile_s'], '.1f')} | {_num(m['first_call_s'], '.2f')} | "
                f"{_mb(m['peak_rss_bytes'])} | {_mb(m.get('steady_peak_rss_bytes'))} | "
                f"{_num(p.get('gflops_per_s'), '.0f')} | "
                f"{_num(p.get('fraction_of_peak') and 100 * p['fraction_of_peak'], '.0f')} |")
    lines = ["\n".join(rows), ""]
    lines.append(f"speedup_train (PyTorch / drjax) = {_num(result['speedup_train'])}")
    lines.append(f"speedup_infer (PyTorch / drjax) = {_num(result['speedup_infer'])}")
    peak = ", ".join(f"{f} {v:.0f}" for f, v in result["matmul_peak"]["gflops_per_s"].items())
    lines.append(f"f32 matmul peak {result['matmul_peak']['size']}^2, GFLOP/s: {peak}")
    fit = result["scaling"]["fit"]
    if fit:
        lines.append("train-step scaling: " + "; ".join(
            f"{f} {v['seconds_per_megapixel']:.3f} s/MP + {v['intercept_s']:.3f} s "
            f"(R^2 {v['r_squared']:.4f})" for f, v in fit.items()))
    lines.append(f"device: {result['device']}")
    if "backbone" in result:
        lines += ["", format_backbone_table(result["backbone"])]
    return "\n".join(lines)


def format_backbone_table(section: dict) -> str:
    """The backbone section as a Markdown table: seconds per pair, peak RSS, the targets."""
    keys = [_size_key(*size) for size in section["sizes"]]
    largest = section["largest"]
    sgbm, learned, targets = section["sgbm"], section["learned"], section["targets"]
    rows = ["| backbone | weights | " + " | ".join(f"{k} s/pair" for k in keys)
            + f" | peak RSS MiB {largest} | timed-call peak RSS MiB |",
            "|" + "---|" * (len(keys) + 4)]
    rows.append(f"| SGBM ({sgbm['num_disparities']} disparities) | - | "
                + " | ".join(f"{sgbm[f'{k}_s']:.3f}" for k in keys) + " | - | - |")
    rows.append(f"| learned DrStereo ({learned['max_disparity']:.0f} disparities) | "
                f"{learned['weights']} | "
                + " | ".join(f"{learned[f'{k}_s']:.3f}" for k in keys)
                + f" | {_num(learned.get(f'peak_rss_mib_{largest}'), ',.0f')} | "
                f"{_num(learned.get(f'steady_peak_rss_mib_{largest}'), ',.0f')} |")
    rows.append("| target (learned, 2 CPU cores) | | "
                + " | ".join(_num(targets.get(f"{k}_s"), ".2f") for k in keys)
                + f" | {targets['peak_rss_mib'] if largest == '375x1242' else '-'} | |")
    lines = ["\n".join(rows), "",
             "learned / SGBM time: " + ", ".join(
                 f"{k} {v:.2f}x" for k, v in section["learned_over_sgbm"].items())]
    if section.get("meets_targets"):
        lines.append("learned backbone meets its targets: " + ", ".join(
            f"{k} {'yes' if v else 'NO'}" for k, v in section["meets_targets"].items()))
    if learned.get("note"):
        lines.append(f"note: {learned['note']}")
    lines.append(f"backbone device: {learned['device']}; median of "
                 f"{section['rounds'] * section['calls_per_round']} calls after a warm-up call")
    return "\n".join(lines)


def write_json(result: dict, path: Path) -> None:
    """Write atomically: a temp file in the same folder, then os.replace."""
    from drjax.atomic_files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(result, indent=2), mode=0o644)  # readable like any result
