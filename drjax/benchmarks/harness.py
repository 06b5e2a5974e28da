"""Runs drjax and its PyTorch twin alternately and reports one table and one JSON document.

Each (framework, workload) gets its own worker process (so peak resident memory is that
framework's alone). The two workers of a comparison are set up one after the other (compile
times do not overlap) and then timed in alternating rounds, A B, B A, A B ..., so a change of
machine load during the run hits both. Reported times are medians over all timed calls.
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

    def __init__(self, framework: str, workload: wl.Workload, env: dict | None = None):
        self.framework, self.workload = framework, workload
        self._stderr = tempfile.TemporaryFile(mode="w+")
        command = [sys.executable, str(WORKER), "--framework", framework,
                   "--task", workload.task, "--batch", str(workload.batch),
                   "--height", str(workload.height), "--width", str(workload.width),
                   "--features", *map(str, workload.features)]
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
    return result


def compare(workload: wl.Workload, frameworks, rounds: int, calls: int, bar=None) -> dict:
    """Time `workload` in each framework in alternating rounds; dict framework -> summary.

    With two frameworks, "ratio_per_round" holds second / first median time of each round.
    """
    workers: dict[str, Worker] = {}
    try:
        for framework in frameworks:  # one after the other: compile times do not overlap
            workers[framework] = Worker(framework, workload)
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


def run_benchmark(config: BenchConfig, *, progress: bool = True) -> dict:
    """Measure everything in `config`; the JSON-ready result (see docs/PERFORMANCE.md)."""
    frameworks = FRAMEWORKS if config.torch else ("drjax",)
    n_scaling = len(config.scaling_shapes)
    total = 2 + 3 * config.rounds + n_scaling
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
    bar.close()

    # The roof is the best matmul rate seen (fastest call), not the median: on a shared machine
    # a median roof can fall below what a busy model workload reaches.
    peak_gflops = {f: peak[f]["flops"] / peak[f]["min_s"] / 1e9 for f in frameworks}
    result = {
        "speedup_train": _speedup(train),
        "speedup_infer": _speedup(infer),
        "device": {f: train[f]["device"] for f in frameworks},
        "devices_lent": "none" if train["drjax"]["device"].startswith("cpu") else "accelerator",
        "cpu": wl.cpu_name(), "cpu_count": os.cpu_count(),
        "timestamp": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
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
    return "\n".join(lines)


def write_json(result: dict, path: Path) -> None:
    """Write atomically: a temp file in the same folder, then os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".tmp", delete=False) as tmp:
        json.dump(result, tmp, indent=2)
    os.chmod(tmp.name, 0o644)  # NamedTemporaryFile creates 0600
    os.replace(tmp.name, path)
