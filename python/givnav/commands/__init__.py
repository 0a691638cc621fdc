"""One module per `givnav` subcommand: `configure(parser)` and `run(args) -> exit code`."""
