"""The ``opws`` command line: one entry point, each subcommand a module imported lazily."""
