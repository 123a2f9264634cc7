"""Subcommands of the ``fmap-hier`` command line, one module each (see :mod:`fmap_hier.cli`)."""

#: Module names under ``fmap_hier.commands``, in the order ``fmap-hier --help`` lists them.
COMMANDS: tuple[str, ...] = ("simplify", "repair", "match", "demo", "distances", "plot", "run",
                             "eval")
