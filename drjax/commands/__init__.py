"""One module per `drjax` subcommand: `configure(parser)` and `run(args) -> int`."""
