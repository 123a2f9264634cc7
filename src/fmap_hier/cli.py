"""The ``fmap-hier`` command line (also ``python -m fmap_hier``).

Each subcommand lives in its own module of :mod:`fmap_hier.commands` with a ``register(sub)``
function that adds its parser and sets ``func(args, out, err) -> exit code``; the list of
subcommands is :data:`fmap_hier.commands.COMMANDS`.

Exit codes: 0 on success, 2 on a usage error or on any error raised on purpose by the project
(:class:`~simplify.errors.FmapHierError`, or an ``OSError`` while reading or writing files); the
message goes to stderr as ``fmap-hier: error: ...`` with no traceback. 130 when interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from fmap_hier.commands import COMMANDS
from fmap_hier.commands._common import PROG, HelpFormatter, example_mesh_path
from simplify.errors import FmapHierError

__all__ = ["PROG", "build_parser", "example_mesh_path", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``fmap-hier`` command."""
    from fmap_hier import __version__

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Functional maps on spectrum-preserving coarse proxies of triangle meshes.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"fmap_hier.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line with ``argv`` (default: ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (argparse exits 2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args, sys.stdout, sys.stderr))
    except (FmapHierError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
