"""Subcommand modules of ``opws``.

Each module defines ``add_arguments(parser)`` and ``run(args) -> int`` and imports its heavy
dependencies inside ``run`` so that ``opws --help`` stays fast.
"""
