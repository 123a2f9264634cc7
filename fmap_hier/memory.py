"""The shape stage's peak memory, estimated before the work starts.

Preparing a shape of n vertices with k eigenpairs peaks in its eigensolve and in the spectral
collapse: a sparse factor and a Lanczos basis of ~2k vectors, the (n, k) eigenvectors, and
the collapse engine's per-vertex state with the restricted basis. The estimate is linear,

    peak ≈ BASE_MB + n · (BYTES_PER_VERTEX + k · BYTES_PER_VERTEX_EIGENPAIR),

with constants fitted to measured peaks (docs/benchmarks.md, "Large pairs"), rounded up. A
run that prepares several shapes at once needs the sum; :func:`check_shape_memory` compares it
with the memory the machine has available and raises, naming the options that lower it,
instead of starting work that would be killed for lack of memory.
"""

from __future__ import annotations

from collections.abc import Sequence

from simplify.errors import Fix, FmapHierError
from simplify.resources import available_memory_mb

__all__ = ["BASE_MB", "BYTES_PER_VERTEX", "BYTES_PER_VERTEX_EIGENPAIR", "FEWER_EIGENPAIRS",
           "ONE_SHAPE_AT_A_TIME", "check_shape_memory", "shape_memory_mb"]

#: The interpreter and its libraries, per process.
BASE_MB = 300.0
#: Peak bytes per vertex independent of k (mesh, operators, factor, collapse state). Measured
#: above the base: 3.3 KB at 111,500 vertices (k = 50), 5.6 KB at 222,914 and 6.8 KB at
#: 891,650 (k = 50, QEM pre-reduction, fine eigenpairs): the factor's fill grows faster than
#: n, so the constant is the largest size's (an over-estimate for small meshes, which is safe).
BYTES_PER_VERTEX = 6500.0
#: Peak bytes per vertex and eigenpair: 7.1 measured at 111,500 vertices (k = 50 → 100).
BYTES_PER_VERTEX_EIGENPAIR = 8.0
#: Share of the available memory an estimate may take (the estimate is not exact).
HEADROOM = 0.9

FEWER_EIGENPAIRS = Fix("k", 50, "fewer eigenpairs per shape")
ONE_SHAPE_AT_A_TIME = Fix("jobs", 1, "prepare one shape at a time")


def shape_memory_mb(n_vertices: int, k: int) -> float:
    """Estimated peak MB of preparing one shape of ``n_vertices`` with ``k`` eigenpairs."""
    return BASE_MB + n_vertices * (BYTES_PER_VERTEX + k * BYTES_PER_VERTEX_EIGENPAIR) / 2**20


def check_shape_memory(sizes: Sequence[int], k: int, *, concurrent: int,
                       error: type[FmapHierError],
                       available_mb: float | None = None) -> float:
    """Raise ``error`` when the largest ``concurrent`` of the shapes of ``sizes`` vertices,
    prepared at once, are estimated to need more than :data:`HEADROOM` of the available
    memory (``available_mb``, default: the machine's, :func:`simplify.resources.
    available_memory_mb`); returns the estimate in MB. Nothing is checked where the platform
    does not report its available memory."""
    largest = sorted(sizes, reverse=True)[:max(1, concurrent)]
    need = sum(shape_memory_mb(n, k) for n in largest)
    available = available_memory_mb() if available_mb is None else available_mb
    if available is not None and need > HEADROOM * available:
        fixes = [FEWER_EIGENPAIRS] if k > FEWER_EIGENPAIRS.value else []
        if len(largest) > 1:
            fixes.append(ONE_SHAPE_AT_A_TIME)
        what = (f"{len(largest)} shapes of up to {largest[0]:,} vertices at once"
                if len(largest) > 1 else f"a shape of {largest[0]:,} vertices")
        raise error(f"preparing {what} with k = {k} eigenpairs needs about {need:,.0f} MB, "
                    f"more than the {available:,.0f} MB this machine has available",
                    fixes=fixes)
    return need
