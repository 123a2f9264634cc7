"""Progress display for long stages that have no finer count (an eigensolve, a fit).

:func:`stage` shows a one-step tqdm bar on stderr, "DESC [elapsed]", while its block runs, so
a user of a long run sees which stage the time goes to; loops with a count (the collapses, the
BCICP iterations, a dataset run's pairs) have their own bars.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["stage"]


@contextmanager
def stage(desc: str, enabled: bool) -> Iterator[None]:
    """A bar "DESC [elapsed]" shown while the block runs (nothing when not ``enabled``)."""
    if not enabled:
        yield
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=1, desc=desc, leave=False, bar_format="{desc} [{elapsed}]")
    try:
        yield
    finally:
        bar.update()
        bar.close()
