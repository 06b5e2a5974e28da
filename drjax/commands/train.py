"""`drjax train --config configs/X.py --workdir DIR [--config.a.b=value ...]`."""

ACCEPTS_CONFIG_OVERRIDES = True


def configure(parser):
    parser.add_argument("--config", required=True, metavar="FILE",
                        help="a config file with get_config(), e.g. configs/smoke.py")
    parser.add_argument("--workdir", required=True, metavar="DIR",
                        help="checkpoints, config.json, metrics.jsonl and TensorBoard events go "
                             "here; an existing run in DIR is resumed")
    group = parser.add_argument_group(
        "multi-process", "only needed where the launcher does not set the environment "
        "(DRJAX_COORDINATOR_ADDRESS, DRJAX_NUM_PROCESSES, DRJAX_PROCESS_ID; SLURM; TPU VM)")
    group.add_argument("--distributed", action="store_true",
                       help="call jax.distributed.initialize() even if nothing asks for it")
    group.add_argument("--coordinator_address", metavar="HOST:PORT")
    group.add_argument("--num_processes", type=int)
    group.add_argument("--process_id", type=int)
    parser.epilog = ("Any config key can be overridden: --config.train.steps=100 "
                     "--config.data.dir=DIR --config.model.extra_inputs=backbone_valid")


def run(args) -> int:
    from drjax import configuration, distributed

    overrides, rest = configuration.split_overrides(getattr(args, "config_overrides", []))
    if rest:
        raise ValueError(f"unrecognized arguments: {' '.join(rest)}")
    config = configuration.load_config(args.config, overrides)
    several = distributed.maybe_initialize(
        coordinator_address=args.coordinator_address, num_processes=args.num_processes,
        process_id=args.process_id, force=args.distributed,
    )
    from drjax import folder_lock

    chief = True
    if several:
        import jax

        chief = jax.process_index() == 0
    # Taken before the heavy imports so that a second run on a busy workdir is refused in
    # about a second; train_and_evaluate holds the same lock again (re-entrant).
    with folder_lock.hold(args.workdir, "drjax train", enabled=chief):
        import jax

        from drjax.train import train_and_evaluate

        result = train_and_evaluate(config, args.workdir)
    if jax.process_index() == 0:
        shown = {k: v for k, v in result.items() if k.startswith("heldout/") or k == "step"}
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in shown.items()))
    return 0
