"""One module per `drjax` subcommand: `configure(parser)` and `run(args) -> int`.

`drjax --help` imports every module here, so each imports the library (flax, optax, orbax,
tensorflow_datasets: seconds) inside `run`, not at its top; that is why their imports sit in
functions, and the only place in drjax where library imports do.
"""
