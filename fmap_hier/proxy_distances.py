r"""Spectral distances and signatures computed on a coarse proxy and returned on the fine mesh.

The quantities of :mod:`simplify.spectral_distances` are evaluated with the proxy's own
eigenpairs (λ̃, Φ̃) (the paper's recipe) and moved between the meshes by one of three (n × m)
transfers, chosen separately for the query and for the result. A
:class:`~simplify.result.Simplification` relates the fine mesh (n vertices) to its proxy
(m vertices) by the binary restriction ``assignment`` (fine vertex → the coarse vertex it was
merged into) and the restriction P (m × n, rows sum to 1):

* ``"assignment"``: fine vertex y ↔ coarse vertex ``assignment[y]`` (lifted fields are constant
  on the coarse cells);
* ``"weights"``: W = diag(Pᵀ1)⁻¹ Pᵀ (rows sum to 1) spreads y over the coarse vertices whose rows
  of P hold it, with the weights P gave it; a fine vertex in no row of P gets its assignment.
  With the collapse engine's P every column has at most one entry, at the assigned coarse
  vertex, so W equals the assignment and gives the same numbers (measured in
  ``scripts/bench_spectral.py``); it matters for restrictions that share fine vertices;
* ``"barycentric"``: B[y, ·] = barycentric coordinates of the point of the proxy surface closest
  to y (3 entries per row; closest points by :func:`igl.point_mesh_squared_distance` at unit
  area), so lifted fields are piecewise linear on the proxy's triangles. Needs the fine
  positions once, when the proxy is built.

Scale (``proxy_spectrum(..., unit_area=True)``, the default): the proxy is rescaled to its *own*
unit area before its eigenpairs are used, λ̃ ← Ã λ̃ and Φ̃ ← √Ã Φ̃, Ã the proxy's area at the fine
mesh's unit-area scale — the project's convention for every mesh, and what the quantities are
defined for. Spectral placements on the collapsed edges cut convex regions inward, so spectral
proxies lose ≈ 5–10 % of the area (QEM proxies ≈ 0.3 %); at the fine scale that deficit raises
the low proxy eigenvalues by the same factor and biases diffusion and biharmonic distances and
the HKS, which the rescaling removes (the commute-time distance is scale-invariant; measured
in docs/benchmarks.md, "Scale of the proxy"). ``unit_area=False`` keeps the fine scale (the
scale of the stored C_{X,X̃}).

Query (``source_map``): the distances are measured from the coarse vertex ``assignment[x]``, or
from the interpolated embedding point Σ_j T[x, j] ψ̃(j) (T = W or B, ψ̃ the proxy's spectral
embedding). Result (``lift``): fine vertex y gets d̃(assignment[y]) or Σ_j T[y, j] d̃(j).

The query-time work is O(s·m·K̃ + n·s): independent of the fine eigenvectors, which are not
needed at all. The fine spectrum is only needed to compare (see ``scripts/bench_spectral.py``).

Local extrema (:func:`local_extrema`, :func:`spurious_extrema`): the paper judges proxies by
the spurious local optima of these fields (its Figure 13). A field computed on the proxy is
compared with the fine field restricted by P on the same proxy, so both live on one graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from simplify.eigen import laplacian_eigenpairs
from simplify.errors import FmapHierError
from simplify.operators import edge_adjacency, laplacian_operators, surface_area
from simplify.result import Simplification
from simplify.spectral_distances import (
    DISTANCE_KINDS,
    distance_weights,
    embedded_distances,
    heat_kernel_signature,
)

__all__ = [
    "LIFTS",
    "ProxySpectrum",
    "barycentric_transfer",
    "lift_to_fine",
    "local_extrema",
    "proxy_distances",
    "proxy_hks",
    "proxy_spectrum",
    "spurious_extrema",
]

#: Ways to move queries to the proxy and values back to the fine mesh.
LIFTS: tuple[str, ...] = ("assignment", "weights", "barycentric")


@dataclass(frozen=True)
class ProxySpectrum:
    """What evaluating spectral quantities on a proxy needs (n fine, m coarse, K̃ eigenpairs).

    Attributes:
        evals: (K̃,) proxy eigenvalues λ̃ (at the proxy's own unit area by default; see the
            module docstring, "Scale").
        evecs: (m, K̃) proxy eigenvectors Φ̃, M̃-orthonormal at that scale.
        assignment: (n,) int64 coarse vertex of each fine vertex.
        weights: W, (n, m) CSR, rows sum to 1 (module docstring).
        barycentric: B, (n, m) CSR, rows sum to 1, or None when the fine positions were not
            given to :func:`proxy_spectrum`.
    """

    evals: np.ndarray
    evecs: np.ndarray
    assignment: np.ndarray
    weights: sp.csr_matrix
    barycentric: sp.csr_matrix | None = None

    def transfer(self, how: str) -> sp.csr_matrix:
        """The (n, m) transfer matrix of ``how`` = "weights" or "barycentric"."""
        if how == "weights":
            return self.weights
        if self.barycentric is None:
            raise FmapHierError('the "barycentric" transfer needs the fine vertex positions',
                                api_hint="build the proxy with proxy_spectrum(..., "
                                         "fine_vertices=V)")
        return self.barycentric

    @property
    def n_fine(self) -> int:
        return int(self.assignment.shape[0])

    @property
    def n_coarse(self) -> int:
        return int(self.evecs.shape[0])


def _lift_weights(P: sp.spmatrix, assignment: np.ndarray) -> sp.csr_matrix:
    """W = diag(Pᵀ1)⁻¹ Pᵀ; a fine vertex P does not reach at all gets its assignment."""
    W = sp.csr_matrix(P.T, dtype=np.float64)
    W.eliminate_zeros()
    sums = np.asarray(W.sum(axis=1)).ravel()
    empty = sums <= 0
    if empty.any():
        n, m = W.shape
        fix = sp.csr_matrix((np.ones(int(empty.sum())), (np.flatnonzero(empty),
                             assignment[empty])), shape=(n, m))
        W = (W + fix).tocsr()
        sums = np.asarray(W.sum(axis=1)).ravel()
    return sp.csr_matrix(sp.diags(1.0 / sums) @ W)


def barycentric_transfer(fine_vertices: np.ndarray, coarse_vertices: np.ndarray,
                         coarse_faces: np.ndarray) -> sp.csr_matrix:
    """B (n × m): barycentric coordinates of the closest point of the coarse surface to each
    fine vertex (3 non-negative entries per row, summing to 1)."""
    import igl

    X = np.ascontiguousarray(fine_vertices, dtype=np.float64)
    Vc = np.ascontiguousarray(coarse_vertices, dtype=np.float64)
    Fc = np.ascontiguousarray(coarse_faces, dtype=np.int64)
    _, face, closest = igl.point_mesh_squared_distance(X, Vc, Fc)
    tri = Fc[face]
    a, b, c = Vc[tri[:, 0]], Vc[tri[:, 1]], Vc[tri[:, 2]]
    v0, v1, v2 = b - a, c - a, closest - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = den > 0
    den = np.where(ok, den, 1.0)
    wb = np.where(ok, (d11 * d20 - d01 * d21) / den, 0.0)
    wc = np.where(ok, (d00 * d21 - d01 * d20) / den, 0.0)
    bary = np.clip(np.column_stack([1.0 - wb - wc, wb, wc]), 0.0, None)
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), np.finfo(float).tiny)
    n = X.shape[0]
    B = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(n), 3), tri.ravel())),
                      shape=(n, Vc.shape[0]))
    B.sum_duplicates()
    return B


def proxy_spectrum(simplification: Simplification, *, k: int | None = None,
                   fine_vertices: np.ndarray | None = None,
                   unit_area: bool = True) -> ProxySpectrum:
    """The proxy's spectrum and the fine ↔ coarse transfer of a simplification.

    Uses the stored coarse eigenpairs (truncated to ``k``) when there are enough of them;
    otherwise (e.g. a file saved without coarse eigenvectors, or ``k`` larger than stored)
    solves for them on the coarse mesh at the fine mesh's unit-area scale. Then, with
    ``unit_area``, rescales them to the proxy's own unit area: λ̃ ← Ã λ̃, Φ̃ ← √Ã Φ̃ (Ã = the
    proxy's area at the fine scale; module docstring, "Scale").

    Args:
        simplification: result of :func:`simplify.simplify_mesh` or
            :func:`fmap_hier.storage.load_simplification`.
        k: number of proxy eigenpairs K̃ (default: all stored, else min(100, m)).
        fine_vertices: (n, 3) fine positions in the input's units; enables the "barycentric"
            transfer (one closest-point query per fine vertex, done here once).
        unit_area: rescale the proxy to its own unit area (default) or keep the fine scale.
    """
    s = simplification
    m = s.n_coarse
    stored = s.coarse_eigenvectors
    if k is not None and (int(k) < 2 or int(k) > m):
        raise FmapHierError(f"k = {k} proxy eigenpairs: need 2 <= k <= {m} (coarse vertices)")
    if stored is not None and (k is None or int(k) <= stored.shape[1]):
        kk = stored.shape[1] if k is None else int(k)
        evals = np.asarray(s.coarse_eigenvalues[:kk], dtype=np.float64)
        evecs = np.ascontiguousarray(stored[:, :kk], dtype=np.float64)
    else:
        kk = min(100, m) if k is None else int(k)
        L, mass = laplacian_operators(np.asarray(s.vertices) * s.scale, s.faces)
        evals, evecs = laplacian_eigenpairs(L, mass, kk)
    if unit_area:
        # Eigenpairs of the proxy scaled by 1/√Ã in length: λ scales by Ã, and Φ by √Ã to
        # stay orthonormal for the mass matrix, which scales by 1/Ã.
        area = surface_area(np.asarray(s.vertices, dtype=np.float64) * s.scale, s.faces)
        evals = evals * area
        evecs = evecs * np.sqrt(area)
    assignment = np.asarray(s.assignment, dtype=np.int64)
    if assignment.min() < 0 or assignment.max() >= m:
        raise FmapHierError("simplification assignment has coarse indices out of range")
    bary = None
    if fine_vertices is not None:
        X = np.asarray(fine_vertices, dtype=np.float64)
        if X.shape != (s.n_fine, 3):
            raise FmapHierError(f"fine_vertices must have shape ({s.n_fine}, 3) to match the "
                                f"simplification, got {X.shape}")
        bary = barycentric_transfer(X * s.scale, np.asarray(s.vertices) * s.scale, s.faces)
    return ProxySpectrum(evals=evals, evecs=evecs, assignment=assignment,
                         weights=_lift_weights(s.restriction, assignment), barycentric=bary)


def _as_proxy(proxy: ProxySpectrum | Simplification) -> ProxySpectrum:
    return proxy if isinstance(proxy, ProxySpectrum) else proxy_spectrum(proxy)


def _check_lift(name: str, value: str) -> None:
    if value not in LIFTS:
        raise FmapHierError(f"{name} must be one of {', '.join(LIFTS)}; got {value!r}")


def _fine_indices(name: str, idx, n: int) -> tuple[np.ndarray, bool]:
    scalar = np.ndim(idx) == 0
    arr = np.atleast_1d(np.asarray(idx))
    if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
        raise FmapHierError(f"{name} must be a fine vertex index or a non-empty 1-D array of "
                            "them (integers)")
    arr = arr.astype(np.int64)
    if arr.min() < 0 or arr.max() >= n:
        bad = int(arr[(arr < 0) | (arr >= n)][0])
        raise FmapHierError(f"{name} vertex {bad} is out of range: the fine mesh has {n} "
                            f"vertices (valid indices 0..{n - 1})")
    return arr, scalar


def lift_to_fine(values: np.ndarray, proxy: ProxySpectrum, *,
                 lift: str = "assignment") -> np.ndarray:
    """Move coarse per-vertex values to the fine mesh.

    Args:
        values: (m,) or (s, m) values on the proxy's vertices (rows = fields).
        lift: "assignment" (value of the coarse vertex each fine vertex was merged into),
            "weights" (W @ values, W the row-normalised Pᵀ) or "barycentric" (B @ values).

    Returns:
        (n,) or (s, n) values on the fine mesh.
    """
    _check_lift("lift", lift)
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1] != proxy.n_coarse or values.ndim not in (1, 2):
        raise FmapHierError(f"values must have shape (m,) or (s, m) with m = {proxy.n_coarse}, "
                            f"got {values.shape}")
    if lift == "assignment":
        return values[..., proxy.assignment]
    T = proxy.transfer(lift)
    if values.ndim == 1:
        return T @ values
    return np.ascontiguousarray((T @ values.T).T)


def proxy_distances(proxy: ProxySpectrum | Simplification, sources, *, kind: str,
                    t: float | None = None, source_map: str = "assignment",
                    lift: str = "assignment", squared: bool = False) -> np.ndarray:
    """Spectral distances from fine source vertices to every fine vertex, computed on the proxy.

    Args:
        proxy: a :class:`ProxySpectrum` (build it once with :func:`proxy_spectrum` when querying
            repeatedly) or a :class:`~simplify.result.Simplification`.
        sources: a fine vertex index or (s,) fine vertex indices.
        kind: "diffusion", "commute" or "biharmonic".
        t: diffusion time; default from the proxy's eigenvalues
            (:func:`simplify.spectral_distances.default_diffusion_time`). Pass the same t as the
            fine computation when comparing the two.
        source_map, lift: "assignment", "weights" or "barycentric" (module docstring).
        squared: return d² instead of d.

    Returns:
        (n,) for a scalar source, else (s, n) float64.
    """
    p = _as_proxy(proxy)
    _check_lift("source_map", source_map)
    _check_lift("lift", lift)
    if kind not in DISTANCE_KINDS:
        raise FmapHierError(f"unknown distance kind {kind!r}; choose one of "
                            f"{', '.join(DISTANCE_KINDS)}")
    src, scalar = _fine_indices("source", sources, p.n_fine)
    E = p.evecs * np.sqrt(distance_weights(p.evals, kind, t=t))
    if source_map == "assignment":
        points = E[p.assignment[src]]
    else:
        points = p.transfer(source_map)[src] @ E
    D = lift_to_fine(embedded_distances(E, points, squared=True), p, lift=lift)
    # The fine source itself is at distance 0 (its coarse cell need not be, with "weights").
    D[np.arange(src.size), src] = 0.0
    if not squared:
        np.sqrt(D, out=D)
    return D[0] if scalar else D


def proxy_hks(proxy: ProxySpectrum | Simplification, *, times=None, n_times: int = 100,
              vertices=None, lift: str = "assignment") -> np.ndarray:
    """Heat kernel signature on the fine mesh, computed on the proxy.

    Args:
        proxy: as in :func:`proxy_distances`.
        times: (T,) positive times (default: automatic times of the proxy's eigenvalues,
            :func:`simplify.spectral_distances.hks_times`); pass the fine times to compare.
        n_times: number of automatic times.
        vertices: None (every fine vertex) or (s,) fine vertex indices.
        lift: "assignment", "weights" or "barycentric".

    Returns:
        (n, T) or (s, T) float64.
    """
    p = _as_proxy(proxy)
    _check_lift("lift", lift)
    hks_c = heat_kernel_signature(p.evals, p.evecs, times=times, n_times=n_times)  # (m, T)
    if vertices is None:
        return lift_to_fine(hks_c.T, p, lift=lift).T.copy()
    idx, _ = _fine_indices("vertices", vertices, p.n_fine)
    if lift == "assignment":
        return hks_c[p.assignment[idx]]
    return p.transfer(lift)[idx] @ hks_c


# ---------------------------------------------------------------------------------------------
# local extrema (the paper's "spurious local optima", Figure 13)
# ---------------------------------------------------------------------------------------------


def _ring_adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) 0/1 CSR adjacency of the mesh's edges, sorted indices, no diagonal."""
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise FmapHierError(f"faces must be an (f, 3) integer array, got {F.dtype} {F.shape}")
    if F.size and F.min() < 0:
        raise FmapHierError(f"faces hold a negative vertex index ({F.min()})")
    if F.size and F.max() >= n:
        raise FmapHierError(f"faces index vertex {F.max()} but the fields have {n} values each "
                            "(their last axis); pass one field per row, shape (s, n)")
    return edge_adjacency(F, n)


def _fields(name: str, values, n: int | None = None) -> tuple[np.ndarray, bool]:
    """(s, n) float64 fields and whether ``values`` was one (n,) field; n defaults to the
    last axis of ``values``."""
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise FmapHierError(f"{name} must be a numeric (n,) or (s, n) array: {e}") from None
    n = v.shape[-1] if n is None and v.ndim else n
    if v.ndim not in (1, 2) or v.shape[-1] != n:
        with_n = "" if n is None else f" with n = {n}"
        raise FmapHierError(f"{name} must have shape (n,) or (s, n){with_n} (one value per "
                            f"vertex), got {v.shape}")
    if not np.isfinite(v).all():
        raise FmapHierError(f"{name} contains NaN or infinite values")
    return np.atleast_2d(v), v.ndim == 1


def local_extrema(faces: np.ndarray, values) -> tuple[np.ndarray, np.ndarray]:
    """Strict local minima and maxima of vertex fields over the mesh's 1-rings.

    Vertex v is a local minimum of f when f(v) < f(u) for every vertex u sharing an edge with v
    (maximum: >); a vertex without edges is neither.

    Args:
        faces: (f, 3) triangles of a mesh with n vertices, n = ``values.shape[-1]``.
        values: (n,) one field or (s, n) fields (rows).

    Returns:
        ``(minima, maxima)``: boolean arrays of the shape of ``values``.
    """
    f, scalar = _fields("values", values)
    minima, maxima = _extrema(_ring_adjacency(faces, f.shape[1]), f)
    return (minima[0], maxima[0]) if scalar else (minima, maxima)


def _extrema(A: sp.csr_matrix, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(minima, maxima) masks (s, n) of checked fields f (s, n) over the adjacency A."""
    has = np.diff(A.indptr) > 0
    starts = A.indptr[:-1][has]
    nb = f[:, A.indices]                                   # (s, nnz): neighbour values by row
    minima = np.zeros(f.shape, dtype=bool)
    maxima = np.zeros(f.shape, dtype=bool)
    if starts.size:
        minima[:, has] = f[:, has] < np.minimum.reduceat(nb, starts, axis=1)
        maxima[:, has] = f[:, has] > np.maximum.reduceat(nb, starts, axis=1)
    return minima, maxima


def spurious_extrema(faces: np.ndarray, values, reference) -> np.ndarray | int:
    """Per field, the local extrema of ``values`` that ``reference`` does not have nearby.

    Counts the strict local minima and maxima of each field of ``values``
    (:func:`local_extrema`) with no local extremum of the same kind of the matching
    ``reference`` field in their closed 1-ring (so an extremum displaced by one edge is not
    counted). Swap the arguments to count the reference's extrema that ``values`` misses.
    On a proxy, ``reference`` is typically the fine field restricted by P (P @ d, P's rows
    sum to 1) and ``values`` the field computed from the proxy's own eigenpairs.

    Args:
        faces: (f, 3) triangles over n vertices.
        values, reference: (n,) or (s, n), the same shape.

    Returns:
        (s,) int64 counts, or an int for (n,) fields.
    """
    f, scalar = _fields("values", values)
    r, _ = _fields("reference", reference)
    if r.shape != f.shape or np.ndim(reference) != np.ndim(values):
        raise FmapHierError(f"values and reference must have the same shape, got "
                            f"{np.shape(values)} and {np.shape(reference)}")
    n = f.shape[1]
    A = _ring_adjacency(faces, n)
    closed = (A + sp.identity(n, format="csr")).tocsr()
    counts = np.zeros(f.shape[0], dtype=np.int64)
    for mine, theirs in zip(_extrema(A, f), _extrema(A, r), strict=True):
        near = (closed @ theirs.T.astype(np.float64)).T > 0   # (s, n): a reference extremum
        counts += (mine & ~near).sum(axis=1)                   # in the closed 1-ring
    return int(counts[0]) if scalar else counts
