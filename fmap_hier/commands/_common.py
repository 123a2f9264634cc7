"""Shared pieces of the ``fmap-hier`` subcommands: argument types, formatting, paths."""

from __future__ import annotations

import argparse
import textwrap
from collections.abc import Callable, Iterable
from pathlib import Path

from fmap_hier.demo import example_mesh_path
from fmap_hier.pair_options import FINE_REFINES, INITS, LIFTS, PAIR_KINDS, PairOptions
from fmap_hier.shape import ShapeOptions
from fmap_hier.storage import write_text_atomic
from matching.api import REFINEMENTS
from simplify.engine import COST_NAMES
from simplify.errors import (
    Fix,
    FmapHierError,
    SimplificationError,
    StorageError,
    describe_fixes,
)
from simplify.repair import NONMANIFOLD_EDGE_MODES, RepairOptions
from simplify.schedule import SCHEDULES

__all__ = ["COSTS", "PROG", "HelpFormatter", "OptionSpelling", "add_cache_arguments",
           "add_repair_arguments", "add_shape_pair_arguments", "check_output",
           "components_arg", "example_mesh_path", "paragraphs",
           "fmt_seconds", "int_at_least", "non_negative_float", "non_negative_int", "open_ratio",
           "positive_int", "repair_options", "write_vts"]

PROG = "fmap-hier"
#: The simplifier's collapse costs (``simplify.simplify_mesh(cost=...)``).
COSTS = COST_NAMES  # the simplifier's registry


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keep the description's line breaks; wrap option help as usual."""


def int_at_least(minimum: int, description: str | None = None) -> Callable[[str], int]:
    """An argparse type: an integer ≥ ``minimum``; ``description`` names it in the error
    message (default "an integer >= MINIMUM")."""
    what = description or f"an integer >= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    parse.__name__ = f"int_at_least_{minimum}"
    return parse


non_negative_int = int_at_least(0)
positive_int = int_at_least(1, "a positive integer")


def non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def open_ratio(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number strictly between 0 and 1, got {text}")
    return value


def paragraphs(*texts: str, width: int = 88) -> str:
    """``texts`` as paragraphs wrapped at ``width`` columns (never inside an option name), for
    the raw descriptions of :class:`HelpFormatter`."""
    return "\n\n".join(textwrap.fill(t, width, break_on_hyphens=False) for t in texts)


def components_arg(text: str) -> str | int:
    """An argparse type: 'all', 'largest' or a positive integer (``keep_components``)."""
    if text in ("all", "largest"):
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(
            f"expected 'all', 'largest' or a positive integer, got {text!r}")
    return value


def fmt_seconds(seconds: float) -> str:
    """Seconds right-aligned in 9 columns (3 decimals; exponent form past 1e5)."""
    return f"{seconds:9.3f}" if seconds < 1e5 else f"{seconds:9.3g}"


def add_shape_pair_arguments(p: argparse.ArgumentParser) -> None:
    """The per-shape and per-pair options that ``match``, ``demo`` and ``run`` share, with the
    defaults of :class:`fmap_hier.shape.ShapeOptions` and
    :class:`fmap_hier.pipeline.PairOptions`."""
    shape, pair = ShapeOptions(), PairOptions()
    p.add_argument("--coarse", type=non_negative_int, default=shape.coarse, metavar="N",
                   help="proxy size in vertices; 0 matches the fine meshes directly (the "
                        "baseline) (default: %(default)s)")
    p.add_argument("--k", type=positive_int, default=shape.k, metavar="K",
                   help="Laplace-Beltrami eigenpairs per shape (default: %(default)s)")
    p.add_argument("--cost", choices=COSTS, default=shape.cost,
                   help="the simplifier's collapse cost for the proxies (default: %(default)s)")
    p.add_argument("--schedule", choices=SCHEDULES, default=shape.schedule,
                   help="the simplifier's collapse schedule: 'auto' collapses with QEM while a "
                        "mesh has more than 80 K vertices, then with the spectral cost; "
                        "'single' uses the spectral cost throughout (slower) (default: "
                        "%(default)s)")
    p.add_argument("--refine", choices=REFINEMENTS, default=pair.refine,
                   help="refinement of the proxy map (default: bcicp with proxies, zoomout "
                        "with --coarse 0)")
    p.add_argument("--fine-refine", choices=FINE_REFINES, default=pair.fine_refine,
                   help="polish of the lifted map on the fine meshes (default: %(default)s; "
                        "see the README for the measured trade-off)")
    p.add_argument("--init", choices=INITS, default=pair.init,
                   help="fit the initial map (descriptors + orientation term) on the fine "
                        "meshes and restrict it to the proxies, or on the proxies (default: "
                        "%(default)s; see the README)")
    p.add_argument("--lift", choices=LIFTS, default=pair.lift,
                   help="lift the proxy map as a functional map by least squares ('fmap') or "
                        "as a point map through the assignments ('p2p') (default: %(default)s)")
    p.add_argument("--k-lift", type=positive_int, default=pair.k_lift, metavar="K",
                   help="size of the proxy map that is lifted (default: %(default)s)")
    p.add_argument("--zoomout-final-iterations", type=non_negative_int,
                   default=pair.zoomout_final_iterations, metavar="N",
                   help="full-resolution ZoomOut iterations at the final size after the last "
                        "step, searching only nearby proxy cells (default: %(default)s; see "
                        "the README)")
    p.add_argument("--pair-kind", choices=PAIR_KINDS, default=pair.pair_kind,
                   help="'auto' tells near-isometric pairs (one shape in two poses) from "
                        "non-isometric ones (shapes of different build) by their spectra; a "
                        "non-isometric pair gets wide-band descriptors and a fine-level BCICP "
                        "polish instead of ZoomOut (default: %(default)s)")
    p.add_argument("--fine-bcicp-iterations", type=non_negative_int,
                   default=pair.fine_bcicp_iterations, metavar="N",
                   help="iterations of the fine-level BCICP that polishes a non-isometric "
                        "pair (default: %(default)s)")
    p.add_argument("--no-symmetry", dest="symmetry", action="store_false",
                   help="skip the orientation search: by default the initial map and its "
                        "compositions with the source's left/right self-symmetry are refined "
                        "and a mirrored one is replaced by a direct one (against mirror flips); "
                        "a non-isometric pair's refined map is checked against its mirror "
                        "image instead")


def check_output(path: Path, *inputs: Path) -> None:
    """Refuse an output ``path`` whose folder is missing, that is a folder, or that is one of
    the ``inputs``, before any work is done.

    Raises:
        StorageError: saying which.
    """
    if not path.parent.is_dir():
        raise StorageError(f"output directory does not exist: {str(path.parent)!r}")
    if path.is_dir():
        raise StorageError(f"output is a directory: {str(path)!r}")
    for src in inputs:
        if path.exists() and src.exists() and path.resolve() == src.resolve():
            raise StorageError(f"output would overwrite the input {str(src)!r}")


def write_vts(path: Path, indices: Iterable[int]) -> None:
    """Write a ``.vts`` file atomically: the 0-based ``indices`` (n,), one 1-based index per
    line (the ground-truth convention of :func:`matching.evaluation.read_vts`)."""
    write_text_atomic(path, "".join(f"{int(i) + 1}\n" for i in indices))


def add_cache_arguments(p: argparse.ArgumentParser, *, default: str, none: str) -> None:
    """``--cache-dir DIR`` or ``--no-cache`` (dest ``cache``, False: the keyword of
    :func:`fmap_hier.pipeline.match` and :func:`fmap_hier.dataset.run_dataset`); ``default``
    and ``none`` say where the cache goes by default and what ``--no-cache`` does."""
    cache = p.add_mutually_exclusive_group()
    cache.add_argument("--cache-dir", metavar="DIR",
                       help=f"shape cache folder (default: {default})")
    cache.add_argument("--no-cache", dest="cache", action="store_false", help=none)


#: What ``--repair`` does (:func:`simplify.repair.repair_mesh`), for the help texts.
REPAIR_STEPS = ("removes NaN/inf and unreferenced vertices, merges duplicate vertices, removes "
                "collapsed, duplicate and zero-area faces, resolves non-manifold edges, orients "
                "the faces consistently, splits non-manifold vertices and drops small "
                "components")


def add_repair_arguments(p: argparse.ArgumentParser, *, before: str | None,
                         note: str = "") -> None:
    """The options of :class:`simplify.repair.RepairOptions` the command line offers, with
    their defaults; read them back with :func:`repair_options`.

    ``before``: what the repaired mesh is used for ("simplifying it", "matching them"): the
    group is opt-in, behind a ``--repair`` switch, and ``note`` ends its description. None
    (the ``repair`` command, which always repairs): the options alone.
    """
    defaults = RepairOptions()
    if before is None:
        group = p.add_argument_group("repair options")
        when = ""
    else:
        group = p.add_argument_group(
            "repair (opt-in)", paragraphs(
                f"--repair cleans a dirty mesh before {before} instead of rejecting it: "
                f"{REPAIR_STEPS} (simplify.repair.repair_mesh){note}", width=76))
        group.add_argument("--repair", action="store_true",
                           help=f"repair the input mesh (see above) before {before}")
        when = "with --repair, "
    group.add_argument("--nonmanifold-edges", choices=NONMANIFOLD_EDGE_MODES,
                       default=defaults.nonmanifold_edges,
                       help=f"{when}an edge with 3+ faces: 'remove' keeps the two faces best "
                            "attached to the surface and deletes the others (dangling flaps); "
                            "'cut' separates all of them along the edge (default: %(default)s)")
    group.add_argument("--min-component-vertices", type=non_negative_int,
                       default=defaults.min_component_vertices, metavar="N",
                       help=f"{when}drop connected pieces with fewer than N vertices "
                            "(default: %(default)s, the simplifier's minimum)")
    group.add_argument("--keep-components", type=components_arg,
                       default=defaults.keep_components, metavar="WHICH",
                       help=f"{when}'all', 'largest', or a number K: keep the K pieces with the "
                            "most vertices (default: %(default)s)")


#: The per-shape and per-pair options of ``match``, ``demo`` and ``run``: command-line
#: attribute → option field (the same names). Options a command does not declare keep their
#: defaults.
SHAPE_ARGUMENTS = ("k", "coarse", "cost", "schedule")
PAIR_ARGUMENTS = ("refine", "fine_refine", "lift", "k_lift", "regularization", "zoomout_samples",
                  "zoomout_final_iterations", "init", "symmetry", "pair_kind",
                  "fine_bcicp_iterations")


def shape_options(args: argparse.Namespace, repair=None):
    """The :class:`fmap_hier.shape.ShapeOptions` of the command line (``repair``: the
    :func:`repair_options`)."""
    return ShapeOptions(**{name: getattr(args, name) for name in SHAPE_ARGUMENTS
                           if hasattr(args, name)}, repair=repair)


def pair_options(args: argparse.Namespace):
    """The :class:`fmap_hier.pipeline.PairOptions` of the command line."""
    return PairOptions(**{name: getattr(args, name) for name in PAIR_ARGUMENTS
                          if hasattr(args, name)})


def repair_options(args: argparse.Namespace):
    """The :class:`simplify.repair.RepairOptions` of :func:`add_repair_arguments`'s options,
    or None without ``--repair`` (a namespace without the switch always repairs).

    Raises:
        SimplificationError: a repair option given without ``--repair``.
    """
    defaults = RepairOptions()
    given = {"nonmanifold_edges": args.nonmanifold_edges,
             "min_component_vertices": args.min_component_vertices,
             "keep_components": args.keep_components}
    if not getattr(args, "repair", True):
        if any(given[name] != getattr(defaults, name) for name in given):
            raise SimplificationError("--nonmanifold-edges, --min-component-vertices and "
                                      "--keep-components only apply with --repair")
        return None
    return RepairOptions(**given)


class OptionSpelling:
    """Spells a :class:`simplify.errors.Fix` as an option of one subcommand: the option whose
    argparse ``dest`` is the fix's keyword, so the argparse declarations are the one source
    of the keyword → option mapping. Called with a fix: ``"--flag"`` (a switch that sets the
    fix's value), ``"--flag VALUE"``, or None when the subcommand has no such option.

    Args:
        parser: the subcommand's parser. command: its name (for messages).
    """

    def __init__(self, parser: argparse.ArgumentParser, command: str):
        self.command = command
        self._actions: dict[str, list[argparse.Action]] = {}
        for action in parser._actions:
            if action.option_strings:
                self._actions.setdefault(action.dest, []).append(action)

    def __call__(self, fix: Fix) -> str | None:
        for action in self._actions.get(fix.keyword, ()):
            flag = max(action.option_strings, key=len)
            if action.nargs == 0:  # a switch: store_true / store_false / store_const
                if action.const == fix.value:
                    return flag
            elif (fix.value is not None and not isinstance(fix.value, bool)
                  and (action.choices is None or fix.value in action.choices)):
                return f"{flag} {fix.value}"
        return None

    def explain(self, message: str, fixes: Iterable[Fix], *, repairable: bool = False) -> str:
        """``message``, then what to do on the command line: the fixes this subcommand can
        spell ("rerun with --x (...)"); else, for a mesh the repair would fix, the ``repair``
        command; else the fixes that only the Python API offers, in words."""
        fixes = tuple(fixes)
        todo = describe_fixes(fixes, self, verb="rerun with")
        if not todo and repairable:
            todo = (f"repair the mesh first with '{PROG} repair MESH -o REPAIRED.ply' (it "
                    "reports what it changes) and use REPAIRED.ply")
        elif not todo and fixes:
            todo = (f"no option of '{PROG} {self.command}' changes this; through the Python "
                    "API: " + " or ".join(_in_words(f) for f in fixes))
        return "; ".join(part for part in (message, todo) if part)

    def error_text(self, exc: BaseException) -> str:
        """The command-line form of an error: a project error's message and fixes (never its
        Python-only hint); any other error's text."""
        if not isinstance(exc, FmapHierError):
            return str(exc)
        return self.explain(exc.message, exc.fixes, repairable=getattr(exc, "repairable", False))


def _in_words(fix: Fix) -> str:
    """``keyword VALUE (effect)``: a Python-only fix, named without Python syntax."""
    text = f"{fix.keyword} {fix.value!r}"
    return f"{text} ({fix.effect})" if fix.effect else text
