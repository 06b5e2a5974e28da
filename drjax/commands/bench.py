"""`drjax bench [--quick] --out FILE.json`: drjax against its PyTorch twin, same run, alternating;
then SGBM beside the learned backbone (`--only backbone`: that section alone, under a minute)."""

from __future__ import annotations

from pathlib import Path

SECTIONS = ("backbone", "long_batch")


def configure(parser):
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write")
    parser.add_argument("--quick", action="store_true",
                        help="smaller train batch and fewer rounds (about 1-3 minutes on 2 cores)")
    parser.add_argument("--figure", type=Path, default=None,
                        help="roofline PNG (default: next to --out, FILE.roofline.png)")
    parser.add_argument("--rounds", type=int, default=None, help="alternating rounds per workload")
    parser.add_argument("--no-torch", action="store_true",
                        help="measure drjax only (speedups are then null)")
    parser.add_argument("--only", choices=SECTIONS, default=None,
                        help="run one section alone: 'backbone' times SGBM and the learned "
                             "backbone at 192x384 and 375x1242 and the learned backbone's "
                             "peak memory (no PyTorch, no roofline); 'long_batch' runs "
                             "`drjax infer` over --pairs synthetic pairs and reports its peak "
                             "resident memory after 100 pairs and at the end")
    parser.add_argument("--pairs", type=int, default=1000,
                        help="--only long_batch: pairs of mixed sizes (default 1000)")
    parser.add_argument("--pair-sizes", choices=("small", "real"), default="small",
                        help="--only long_batch: about 100x180 px (default) or 375x450 px")
    parser.add_argument("--no-backbone", action="store_true",
                        help="skip the backbone section of the full benchmark")
    parser.add_argument("--backbone-checkpoint", default=None, metavar="DIR",
                        help="learned backbone weights folder or training workdir (default: the "
                             "shipped weights; a random-init DrStereo if they are missing)")


def run(args) -> int:
    from drjax.errors import ConfigError

    if args.out.suffix != ".json":
        raise ConfigError(f"--out must name a .json file, got {args.out}")
    if args.rounds is not None and args.rounds < 1:
        raise ConfigError(f"--rounds must be at least 1, got {args.rounds}")
    if args.only == "backbone" and args.no_backbone:
        raise ConfigError("--only backbone and --no-backbone contradict each other")
    if args.backbone_checkpoint is not None:
        checkpoint = Path(args.backbone_checkpoint).expanduser()
        if not checkpoint.exists():
            raise ConfigError(f"--backbone-checkpoint {checkpoint} does not exist")
    torch_wanted = not args.no_torch and args.only is None
    if torch_wanted:
        import importlib.util

        if importlib.util.find_spec("torch") is None:
            raise ConfigError("the PyTorch twin needs torch: pip install 'drjax[bench]' "
                              "(or pass --no-torch)")
    from drjax.benchmarks import harness

    if args.only == "long_batch":
        from drjax.benchmarks import long_batch

        if args.pairs < 1:
            raise ConfigError(f"--pairs must be at least 1, got {args.pairs}")
        result = long_batch.run_long_batch_only(
            long_batch.LongBatchConfig(pairs=args.pairs, sizes=args.pair_sizes))
        harness.write_json(result, args.out)
        print(long_batch.format_long_batch_table(result["long_batch"]))
        print(f"wrote {args.out}")
        return 0
    overrides = {"torch": torch_wanted, "backbone": not args.no_backbone,
                 "backbone_checkpoint": args.backbone_checkpoint}
    if args.rounds is not None:
        overrides.update(rounds=args.rounds, backbone_rounds=args.rounds)
    config = (harness.BenchConfig.quick(**overrides) if args.quick
              else harness.BenchConfig(**overrides))
    if args.only == "backbone":
        result = harness.run_backbone_only(config)
        harness.write_json(result, args.out)
        print(harness.format_backbone_table(result["backbone"]))
        print(f"wrote {args.out}")
        return 0
    from drjax.benchmarks.roofline import plot_roofline

    result = harness.run_benchmark(config)
    figure = args.figure or args.out.with_suffix(".roofline.png")
    result["roofline"]["figure"] = str(plot_roofline(result, figure))
    harness.write_json(result, args.out)
    print(harness.format_table(result))
    print(f"wrote {args.out} and {figure}")
    return 0
