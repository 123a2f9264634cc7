"""Geodesic distances on triangle meshes: the project's one implementation.

Two methods:

* ``"heat"`` — the heat method (Crane et al. 2013) through potpourri3d's prefactored solver:
  one sparse solve pair per source, fast, smooth, a few percent off the exact distance.
* ``"exact"`` — exact polyhedral geodesics (Mitchell–Mount–Papadimitriou, libigl's
  ``exact_geodesic``): slower, used where exactness matters (evaluation on small sets).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from matching.errors import MatchingError
from matching.validation import check_indices

METHODS = ("heat", "exact")
#: Largest mesh for which a dense (n × n) geodesic matrix is built (8 · n² bytes: 32 MB at 2,000).
MAX_DENSE_VERTICES = 2500


def geodesic_distances(V: np.ndarray, F: np.ndarray, sources: np.ndarray, *,
                       method: str = "heat") -> np.ndarray:
    """Distances from each source vertex to every vertex.

    Args:
        V: (n, 3) positions. F: (f, 3) triangles (a valid manifold mesh).
        sources: (s,) vertex indices.
        method: "heat" or "exact".

    Returns:
        (s, n) float64 distances, in the units of V.
    """
    sources = np.atleast_1d(sources)
    out = np.empty((sources.size, np.asarray(V).shape[0]))
    for start, D in geodesic_distance_blocks(V, F, sources, block=max(sources.size, 1),
                                             method=method):
        out[start:start + D.shape[0]] = D
    return out


def geodesic_distance_blocks(V: np.ndarray, F: np.ndarray, sources: np.ndarray, *,
                             block: int, method: str = "heat"
                             ) -> Iterator[tuple[int, np.ndarray]]:
    """:func:`geodesic_distances` of ``sources`` (s,) in blocks of at most ``block`` sources:
    yields (start, (b, n) distances of sources[start:start + b]), so that only one block is
    alive at a time. The heat method's solver (its prefactorisation, ~10 s at 1M vertices) is
    built once for all blocks."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    n = V.shape[0]
    if method not in METHODS:
        raise MatchingError(f"unknown geodesic method {method!r}; choose one of {METHODS}")
    sources = check_indices("sources", np.atleast_1d(sources), n, allow_empty=True)
    if method == "heat":
        import potpourri3d as pp3d

        solver = pp3d.MeshHeatMethodDistanceSolver(V, F) if sources.size else None

        def one(s):
            return solver.compute_distance(int(s))
    else:
        import igl

        targets = np.arange(n, dtype=np.int64)
        empty = np.zeros(0, dtype=np.int64)

        def one(s):
            return igl.exact_geodesic(V, F, np.array([s], dtype=np.int64), empty, targets,
                                      empty)
    for start in range(0, sources.size, block):
        chunk = sources[start:start + block]
        D = np.empty((chunk.size, n))
        for i, s in enumerate(chunk):
            D[i] = one(s)
        yield start, D


def geodesic_matrix(V: np.ndarray, F: np.ndarray, *, method: str = "heat",
                    symmetrize: bool = True,
                    max_vertices: int = MAX_DENSE_VERTICES) -> np.ndarray:
    """Dense (n × n) all-pairs geodesic distances, for proxies of up to ``max_vertices``
    (default MAX_DENSE_VERTICES; a caller that can afford 8 · n² bytes may pass more).

    The heat method is not exactly symmetric; ``symmetrize`` averages D and Dᵀ.
    """
    n = np.asarray(V).shape[0]
    if n > max_vertices:
        raise MatchingError(
            f"a dense geodesic matrix of a {n}-vertex mesh needs {8 * n * n / 2**30:.1f} GiB; "
            f"it is meant for proxies of at most {max_vertices} vertices — simplify the "
            f"mesh first (simplify.simplify_mesh)")
    D = geodesic_distances(V, F, np.arange(n), method=method)
    if symmetrize:
        D = 0.5 * (D + D.T)
    np.fill_diagonal(D, 0.0)
    return D
