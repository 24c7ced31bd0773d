"""One module per `robotd` subcommand: ``add_arguments(parser)`` and ``run(args) -> int``."""
