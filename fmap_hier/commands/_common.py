"""Shared pieces of the ``fmap-hier`` subcommands: argument types, formatting, paths."""

from __future__ import annotations

import argparse

from fmap_hier.demo import example_mesh_path

__all__ = ["PROG", "HelpFormatter", "example_mesh_path", "fmt_seconds", "non_negative_float",
           "non_negative_int", "open_ratio", "positive_int"]

PROG = "fmap-hier"


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keep the description's line breaks; wrap option help as usual."""


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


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
