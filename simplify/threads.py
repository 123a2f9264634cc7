"""BLAS thread limits: the one helper every layer uses.

Why a helper: on the project's shared 2-core machines the heavy GEMM/eigsh work was 3–10×
faster with one BLAS thread under load (README, "Matching": a sampled ZoomOut 12.0 s with two
OpenBLAS threads against 1.5 s with one), so the matching and pipeline stages run with an
explicit thread count. A cached :class:`threadpoolctl.ThreadpoolController` makes entering the
limit ~0.05 ms instead of ~0.5 ms for a fresh ``threadpool_limits`` (which rescans the loaded
libraries each time); it is created on first use, after numpy's and scipy's BLAS libraries
(imported here) are loaded, so both are limited.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy  # noqa: F401  (loads numpy's BLAS before the controller scans the libraries)
import scipy.linalg  # noqa: F401  (loads scipy's BLAS, a separate library in the wheels)
from threadpoolctl import ThreadpoolController

__all__ = ["blas_threads"]

_controller: ThreadpoolController | None = None


@contextmanager
def blas_threads(threads: int | None) -> Iterator[None]:
    """Limit every loaded BLAS library to ``threads`` threads inside the block; None leaves the
    current setting. ``threads`` must already be validated (a positive int) by the caller."""
    global _controller
    if threads is None:
        yield
        return
    if _controller is None:
        _controller = ThreadpoolController()
    with _controller.limit(limits=int(threads), user_api="blas"):
        yield
