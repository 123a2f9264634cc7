"""Shared pieces of the ``fmap-hier`` subcommands: argument types, formatting, paths."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from fmap_hier.demo import example_mesh_path

__all__ = ["PROG", "HelpFormatter", "example_mesh_path", "fmt_seconds", "int_at_least",
           "non_negative_float", "non_negative_int", "open_ratio", "positive_int"]

PROG = "fmap-hier"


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
