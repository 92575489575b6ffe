"""One module per `slipd` subcommand; each exposes register(subparsers)."""
