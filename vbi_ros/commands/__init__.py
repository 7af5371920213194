"""Sub-commands of the ``vbi-ros`` CLI: each module defines ``add_arguments(parser)`` and ``run(args) -> int``."""
