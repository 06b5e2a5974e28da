"""Roofline: achieved FLOP/s of each workload against the machine's measured f32 matmul peak.

FLOPs per call come from XLA's cost analysis of drjax's compiled function; the PyTorch twin
computes the same model, so the same count is used for it. The roof is the best f32 matmul
rate either framework reached on the same cores in the same run.
"""

from __future__ import annotations

from pathlib import Path

WORKLOADS = ("train", "infer", "refiner_infer")


def roofline_points(result: dict) -> dict:
    """{"peak_gflops_per_s", "points": [{workload, framework, gflop, gflops_per_s, ...}]}."""
    peak = max(result["matmul_peak"]["gflops_per_s"].values())
    points = []
    for key in WORKLOADS:
        section = result[key]
        flops = section["drjax"].get("flops")
        bytes_accessed = section["drjax"].get("bytes_accessed")
        for framework in ("drjax", "pytorch"):
            if framework not in section or not flops:
                continue
            rate = flops / section[framework]["median_s"] / 1e9
            points.append({
                "workload": key, "framework": framework, "gflop": flops / 1e9,
                "gflops_per_s": rate, "fraction_of_peak": rate / peak,
                "arithmetic_intensity": flops / bytes_accessed if bytes_accessed else None,
            })
    return {"peak_gflops_per_s": peak, "points": points}


def plot_roofline(result: dict, path: Path) -> Path:
    """Bar chart of achieved GFLOP/s per workload and framework under the matmul roof (PNG)."""
    import matplotlib  # about a second to import: only when a chart is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    roof = result["roofline"]
    points = roof["points"]
    labels = sorted({p["workload"] for p in points}, key=WORKLOADS.index)
    colours = {"drjax": "tab:blue", "pytorch": "tab:orange"}
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.38
    for offset, framework in ((-width / 2, "drjax"), (width / 2, "pytorch")):
        for index, label in enumerate(labels):
            match = [p for p in points if p["workload"] == label and p["framework"] == framework]
            if not match:
                continue
            point = match[0]
            ax.bar(index + offset, point["gflops_per_s"], width, color=colours[framework],
                   label=framework if index == 0 else None)
            ax.text(index + offset, point["gflops_per_s"],
                    f"{100 * point['fraction_of_peak']:.0f}%", ha="center", va="bottom")
    ax.axhline(roof["peak_gflops_per_s"], color="k", linestyle="--",
               label=f"f32 matmul peak {roof['peak_gflops_per_s']:.0f} GFLOP/s")
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels([f"{lab}\n{next(p['gflop'] for p in points if p['workload'] == lab):.0f}"
                        " GFLOP/call" for lab in labels])
    ax.set_ylabel("achieved GFLOP/s (XLA FLOP count / median time)")
    ax.set_title(f"Roofline on {result.get('cpu', '')} ({result.get('cpu_count')} cores)",
                 fontsize=9)
    ax.set_ylim(0, 1.35 * roof["peak_gflops_per_s"])
    ax.legend(loc="upper right", fontsize=8, ncol=3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
