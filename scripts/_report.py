"""Helpers the benchmark scripts share: pairs files and plain or Markdown tables."""

from __future__ import annotations

import re
from pathlib import Path


def read_pairs(path: Path) -> list[list[str]]:
    """The pairs of a pairs file: one ``SOURCE TARGET`` per line (whitespace-separated);
    blank lines and ``#`` comments skipped."""
    return [line.split() for line in Path(path).read_text().splitlines()
            if line.strip() and not line.startswith("#")]


def shape_class(name: str) -> str:
    """A shape's class: its name without the trailing digits ("cat10" → "cat")."""
    return re.sub(r"\d+$", "", name)


def table(rows: list[list[str]], header: list[str], markdown: bool) -> str:
    """``rows`` under ``header`` as a Markdown table, or as aligned plain columns."""
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join(fmt.format(*r) for r in [header, *rows])
