"""Shared pieces of the ``fmap-hier`` subcommands: argument types, formatting, paths."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from fmap_hier.demo import example_mesh_path

__all__ = ["COSTS", "PROG", "HelpFormatter", "add_shape_pair_arguments", "example_mesh_path",
           "fmt_seconds", "int_at_least", "non_negative_float", "non_negative_int", "open_ratio",
           "positive_int"]

PROG = "fmap-hier"
#: The simplifier's collapse costs (``simplify.simplify_mesh(cost=...)``).
COSTS = ("spectral", "qem", "edge_length")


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



def fmt_seconds(seconds: float) -> str:
    """Seconds right-aligned in 9 columns (3 decimals; exponent form past 1e5)."""
    return f"{seconds:9.3f}" if seconds < 1e5 else f"{seconds:9.3g}"


def add_shape_pair_arguments(p: argparse.ArgumentParser) -> None:
    """The per-shape and per-pair options that ``match``, ``demo`` and ``run`` share, with the
    defaults of :class:`fmap_hier.shape.ShapeOptions` and
    :class:`fmap_hier.pipeline.PairOptions`."""
    from fmap_hier.pipeline import FINE_REFINES, INITS, LIFTS, REFINES, PairOptions
    from fmap_hier.shape import ShapeOptions

    shape, pair = ShapeOptions(), PairOptions()
    p.add_argument("--coarse", type=non_negative_int, default=shape.coarse, metavar="N",
                   help="proxy size in vertices; 0 matches the fine meshes directly (the "
                        "baseline) (default: %(default)s)")
    p.add_argument("--k", type=positive_int, default=shape.k, metavar="K",
                   help="Laplace-Beltrami eigenpairs per shape (default: %(default)s)")
    p.add_argument("--cost", choices=COSTS, default=shape.cost,
                   help="the simplifier's collapse cost for the proxies (default: %(default)s)")
    p.add_argument("--refine", choices=REFINES, default=pair.refine,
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
