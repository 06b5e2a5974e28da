"""`drjax bench [--quick] --out FILE.json`: drjax against its PyTorch twin, same run, alternating."""

from __future__ import annotations

from pathlib import Path


def configure(parser):
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write")
    parser.add_argument("--quick", action="store_true",
                        help="smaller train batch and fewer rounds (about 1-3 minutes on 2 cores)")
    parser.add_argument("--figure", type=Path, default=None,
                        help="roofline PNG (default: next to --out, FILE.roofline.png)")
    parser.add_argument("--rounds", type=int, default=None, help="alternating rounds per workload")
    parser.add_argument("--no-torch", action="store_true",
                        help="measure drjax only (speedups are then null)")


def run(args) -> int:
    from drjax.errors import ConfigError

    if args.out.suffix != ".json":
        raise ConfigError(f"--out must name a .json file, got {args.out}")
    if args.rounds is not None and args.rounds < 1:
        raise ConfigError(f"--rounds must be at least 1, got {args.rounds}")
    torch_wanted = not args.no_torch
    if torch_wanted:
        import importlib.util

        if importlib.util.find_spec("torch") is None:
            raise ConfigError("the PyTorch twin needs torch: pip install 'drjax[bench]' "
                              "(or pass --no-torch)")
    from drjax.benchmarks import harness
    from drjax.benchmarks.roofline import plot_roofline

    overrides = {"torch": torch_wanted}
    if args.rounds is not None:
        overrides["rounds"] = args.rounds
    config = (harness.BenchConfig.quick(**overrides) if args.quick
              else harness.BenchConfig(**overrides))
    result = harness.run_benchmark(config)
    figure = args.figure or args.out.with_suffix(".roofline.png")
    result["roofline"]["figure"] = str(plot_roofline(result, figure))
    harness.write_json(result, args.out)
    print(harness.format_table(result))
    print(f"wrote {args.out} and {figure}")
    return 0
