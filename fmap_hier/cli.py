"""The ``fmap-hier`` command line (also ``python -m fmap_hier``).

Each subcommand lives in its own module of :mod:`fmap_hier.commands` with a ``register(sub)``
function that adds its parser and sets ``func(args, out, err) -> exit code``; the list of
subcommands is :data:`fmap_hier.commands.COMMANDS`.

Exit codes: 0 on success, 2 on a usage error or on any error raised on purpose by the project
(:class:`~simplify.errors.FmapHierError`, or an ``OSError`` while reading or writing files); the
message goes to stderr as ``fmap-hier: error: ...`` with no traceback. 130 when interrupted.

Errors speak the command line: the fixes an error carries (:class:`simplify.errors.Fix`, a
keyword and a value) are spelled as the options of the subcommand that ran, found by their
argparse ``dest`` (:class:`fmap_hier.commands._common.OptionSpelling`), never as Python
keywords; the error's Python-only hint is left out. A command that reports failures without
raising (``run``, ``eval``) spells them with ``args.option_spelling``, set here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from fmap_hier import __version__
from fmap_hier.commands import COMMANDS
from fmap_hier.commands._common import PROG, HelpFormatter, OptionSpelling, example_mesh_path
from simplify.errors import FmapHierError

__all__ = ["PROG", "build_parser", "command_parser", "example_mesh_path", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``fmap-hier`` command."""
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


def command_parser(parser: argparse.ArgumentParser, args: argparse.Namespace
                   ) -> tuple[argparse.ArgumentParser, str]:
    """The parser of the (sub-sub...)command that ``args`` runs, and its name ("plot fmap"):
    the innermost parser whose choice ``args`` records."""
    names = []
    while True:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)),
                   None)
        choice = None if sub is None else getattr(args, sub.dest, None)
        if choice not in getattr(sub, "choices", {}):
            return parser, " ".join(names)
        parser = sub.choices[choice]
        names.append(choice)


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
    args.option_spelling = OptionSpelling(*command_parser(parser, args))
    try:
        return int(args.func(args, sys.stdout, sys.stderr))
    except (FmapHierError, OSError) as exc:
        print(f"{PROG}: error: {args.option_spelling.error_text(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
