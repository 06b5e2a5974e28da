"""`drjax version`."""


def configure(parser):
    parser.add_argument("--devices", action="store_true", help="also list the JAX devices")


def run(args) -> int:
    import drjax

    print(f"drjax {drjax.__version__}")
    if args.devices:
        import jax

        print(f"jax {jax.__version__}: {', '.join(str(d) for d in jax.devices())}")
    return 0
