r"""BCICP on full-resolution meshes with mesh-graph distances: the original scheme's repairs.

:mod:`matching.bcicp` is a BCICP-*style* refinement for proxies of a few hundred vertices, with
dense geodesic matrices and a stress-based re-mapping of bad vertices. On non-isometric pairs
it does not reach the original BCICP (Ren et al. 2018): measured from the original's own
initial maps, the original's repair rules work at full resolution and not on 600-vertex proxies
(docs/benchmarks.md, "Non-isometric pairs"). This module is those rules, implemented from the
study of the authors' public code (not copied), on the fine meshes and without any n × n
matrix: every distance is a shortest path along mesh edges (a compiled Dijkstra from each
vertex asked about) or a Euclidean one.

Conventions as in :mod:`matching.bcicp`: ``p2p_21`` (n2,) sends vertex i of shape 2 to vertex
``p2p_21[i]`` of shape 1, ``p2p_12`` (n1,) the other way; Φ1 (n1 × k), Φ2 (n2 × k) the first k
Laplacian eigenvectors. A map from a to b is "T_ab", its other direction "T_ba".

Scheme
------
1. **Spectral smoothing**, 5 rounds: C_12 = Φ2⁺ Φ1[T_21] and C_21 = Φ1⁺ Φ2[T_12] by unweighted
   least squares, then both maps re-read by nearest neighbours (T_21 from C_12, T_12 from C_21).
2. **Repair** (below), then ``n_iter`` iterations of
   a. *bidirectional step*: the least-squares maps coupled as C_12 ← C_12 · Q(C_21 C_12),
      C_21 ← C_21 · Q(C_12 C_21) (Q(M) = U Vᵀ, the orthogonal factor of M), then both point maps
      from one joint cost (:func:`matching.bcicp.joint_nearest_neighbors`); repair;
   b. *bijective step*: the round trips' self-maps C_1 = Q(Φ1⁺ Φ1[T_21 ∘ T_12]) and
      C_2 = Q(Φ2⁺ Φ2[T_12 ∘ T_21]), and both maps from the cost
      ‖C_1 φ1(T_21(j)) − φ1(i)‖² + ‖φ2(j) − C_2 φ2(T_12(i))‖², which favours pairs on which the
      two directions agree; repair.

Repair (``n_repair`` rounds; each direction T_ab in turn, using T_ba)
    * *coverage*: while the coverage grows (relative gain > 1e-4, at most ``coverage_rounds``
      passes): (i) an uncovered vertex v of b whose preimage s = T_ba(v) shares its image with
      another vertex of a takes s (T_ab(s) = v); (ii) otherwise the vertex w of a nearest along
      the mesh to s among those whose image is shared ("safe" to move: no vertex becomes
      uncovered) takes v, when its distance to s is below 1.02 × (first pass) or below (second
      pass) its current round-trip error ‖T_ba(T_ab(w)) − w‖; one v per w, the closest.
    * *local smoothing* (``smoothing``), after the first fills and after each coverage loop,
      when the map covers at least 60 % of its target: every discontinuous vertex (an end of
      an edge whose images lie farther apart than L, below) takes, among the images of its
      1-ring and their neighbours on b — the largest piece of them connected along b's edges,
      if it has more than two vertices — the one nearest the mean position of its ring's
      images (all read from the map before the pass). The original adds the vertex's offset
      from its ring's centroid, measured on a, to that mean, which assumes the two shapes in
      one frame; this mean of the ring's images alone needs no frame.
    * *outliers*, once both coverages exceed ½: edges (u, v) of a whose images lie farther apart
      than the longest edge L of either mesh are cut, with their end vertices; the largest
      remaining piece is trusted, and every vertex in a piece smaller than
      ``outlier_fraction`` × n_a copies the image of its nearest trusted vertex within L (along
      the mesh). A wrongly mapped patch is thus overwritten from its border inwards, and the
      next spectral step spreads the copied images out again.

The original's spreading of many-to-one images (a target vertex with more than four
preimages has them re-placed by the shape of their cluster on the source, translated onto it)
compares positions across the two shapes and is left out. The local smoothing matters most from
a noisy point map — the nearest neighbours of a descriptor fit (docs/benchmarks.md, "Non-isometric
pairs"): there it is the original's main repair of isolated wrong images.

Cost: every step is a sparse graph search or a nearest-neighbour search in 2k dimensions over
the fine vertices, (n1 · n2 · 2k) per search: 5 per direction for the smoothing, then 2 per
iteration for both directions at once (their costs are one distance matrix's rows and
columns, :func:`matching.knn.mutual_nearest_neighbors`). Meant for
meshes of a few thousand vertices (at 5K, k = 50: seconds to tens of seconds).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import connected_components

from matching.errors import MatchingError
from matching.knn import mutual_nearest_neighbors, nearest_neighbors
from matching.validation import check_count, check_mesh, check_point_map
from simplify.operators import mesh_edges

__all__ = ["FineBCICPResult", "bcicp_fine_refine"]

#: The coverage-fill acceptance of the first pass: the candidate's distance may exceed its
#: current round-trip error by 2 % (the original's rule; the second pass is strict).
_LENIENT = 1.02
#: Relative coverage gain below which the coverage passes stop.
_COVERAGE_TOL = 1e-4
#: The local smoothing runs on a map covering at least this share of its target (the
#: original's gate: below it the images of a vertex's ring are too sparse to average).
_SMOOTHING_COVERAGE = 0.6


@dataclass(frozen=True)
class FineBCICPResult:
    """Output of :func:`bcicp_fine_refine`.

    Attributes:
        p2p_21: (n2,) refined map shape 2 → shape 1.
        p2p_12: (n1,) refined map shape 1 → shape 2.
        coverage: (n_iter + 1, 2) coverage of [shape 1 by p2p_21, shape 2 by p2p_12] after the
            first repair and after each iteration.
        seconds: wall time.
    """

    p2p_21: np.ndarray
    p2p_12: np.ndarray
    coverage: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    seconds: float = 0.0


@dataclass(frozen=True)
class _Graph:
    """A mesh as a weighted edge graph (internal)."""

    V: np.ndarray            # (n, 3)
    edges: np.ndarray        # (e, 2) unique undirected edges
    lengths: sp.csr_matrix   # (n, n) symmetric edge lengths

    @property
    def n(self) -> int:
        return self.V.shape[0]


def _graph(V: np.ndarray, F: np.ndarray) -> _Graph:
    n = V.shape[0]
    E = mesh_edges(F)
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    # Zero-length edges would vanish from the sparse matrix; keep them connected.
    w = np.maximum(w, 1e-12 * max(float(w.max()), 1e-300))
    G = sp.coo_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsr()
    return _Graph(V, E, G)


def _coverage(p2p: np.ndarray, n_target: int) -> float:
    return float(np.count_nonzero(np.bincount(p2p, minlength=n_target))) / n_target


def _nearest_source(g: _Graph, marked: np.ndarray, queries: np.ndarray,
                    limit: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """For each vertex of ``queries`` (m,), the distance along the mesh to the nearest vertex
    where ``marked`` (n,) bool is set, and that vertex (inf and −1 beyond ``limit`` or
    unreachable): (m,) float64 and (m,) int64."""
    G = g.lengths
    return _nearest_marked(G.indptr.astype(np.int64), G.indices.astype(np.int64),
                           G.data.astype(np.float64), np.ascontiguousarray(marked, dtype=bool),
                           np.ascontiguousarray(queries, dtype=np.int64), float(limit))


@njit(cache=True)
def _nearest_marked(indptr, indices, weights, marked, queries, limit):
    """:func:`_nearest_source`'s search (compiled; ``queries`` are vertex indices checked by
    the callers' maps, the rest the graph's own CSR arrays): one Dijkstra from all marked
    vertices at once, stopped as soon as every query vertex is settled (or the distance
    exceeds ``limit``). The repairs ask this ~1,000–3,000 times per 5K pair, mostly for
    vertices near a marked one, where the whole-mesh search cost 1.4 ms a call."""
    n = marked.size
    dist = np.full(n, np.inf)
    source = np.full(n, -1, dtype=np.int64)
    settled = np.zeros(n, dtype=np.bool_)
    wanted = np.zeros(n, dtype=np.bool_)
    for s in queries:
        wanted[s] = True
    remaining = 0
    for u in range(n):
        if wanted[u]:
            remaining += 1
    heap_d = np.empty(indices.size + n + 1)
    heap_v = np.empty(indices.size + n + 1, dtype=np.int64)
    size = 0
    for u in range(n):       # all at distance 0: a valid heap as it stands
        if marked[u]:
            dist[u] = 0.0
            source[u] = u
            heap_d[size] = 0.0
            heap_v[size] = u
            size += 1
    while size > 0 and remaining > 0:
        d, u = heap_d[0], heap_v[0]
        size -= 1            # pop: the last entry sifts down from the root
        if size > 0:
            ld, lv = heap_d[size], heap_v[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and heap_d[c + 1] < heap_d[c]:
                    c += 1
                if heap_d[c] >= ld:
                    break
                heap_d[i], heap_v[i] = heap_d[c], heap_v[c]
                i = c
            heap_d[i], heap_v[i] = ld, lv
        if settled[u] or d > dist[u]:
            continue         # a stale entry
        if d > limit:
            break
        settled[u] = True
        if wanted[u]:
            remaining -= 1
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            nd = d + weights[e]
            if nd < dist[v]:
                dist[v] = nd
                source[v] = source[u]
                i = size     # push: sift up
                size += 1
                while i > 0:
                    p = (i - 1) // 2
                    if heap_d[p] <= nd:
                        break
                    heap_d[i], heap_v[i] = heap_d[p], heap_v[p]
                    i = p
                heap_d[i], heap_v[i] = nd, v
    out_d = np.full(queries.size, np.inf)
    out_v = np.full(queries.size, -1, dtype=np.int64)
    for qi in range(queries.size):
        s = queries[qi]
        if settled[s]:
            out_d[qi] = dist[s]
            out_v[qi] = source[s]
    return out_d, out_v


def _inverse_fill(t_ab: np.ndarray, t_ba: np.ndarray, n_b: int) -> np.ndarray:
    """An uncovered v of b takes its preimage T_ba(v) when that one's image is shared."""
    freq = np.bincount(t_ab, minlength=n_b)
    uncovered = np.flatnonzero(freq == 0)
    s = t_ba[uncovered]
    ok = freq[t_ab[s]] >= 2
    s, v = s[ok], uncovered[ok]
    # several uncovered vertices may name the same s: the first one wins
    s, first = np.unique(s, return_index=True)
    t_ab = t_ab.copy()
    t_ab[s] = v[first]
    return t_ab


def _nearest_safe_fill(t_ab: np.ndarray, t_ba: np.ndarray, g_a: _Graph, n_b: int,
                       factor: float) -> np.ndarray:
    """An uncovered v of b is taken by the safe vertex of a nearest to T_ba(v) (module
    docstring) when that is closer than ``factor`` × its round-trip error."""
    freq = np.bincount(t_ab, minlength=n_b)
    uncovered = np.flatnonzero(freq == 0)
    safe = np.flatnonzero(freq[t_ab] >= 2)
    if uncovered.size == 0 or safe.size == 0:
        return t_ab
    s = t_ba[uncovered]
    marked = np.zeros(g_a.n, dtype=bool)
    marked[safe] = True
    err_new, w = _nearest_source(g_a, marked, s)
    reach = w >= 0
    v, s, w, err_new = uncovered[reach], s[reach], w[reach], err_new[reach]
    err_old = np.linalg.norm(g_a.V[t_ba[t_ab[w]]] - g_a.V[w], axis=1)
    ok = (err_old > 0) & (err_new < factor * err_old)
    v, w, err_new = v[ok], w[ok], err_new[ok]
    if w.size == 0:
        return t_ab
    order = np.lexsort((err_new, w))  # per w, the closest v first
    w, v = w[order], v[order]
    first = np.r_[True, w[1:] != w[:-1]]
    t_ab = t_ab.copy()
    t_ab[w[first]] = v[first]
    return t_ab


def _discontinuous(t_ab: np.ndarray, g_a: _Graph, g_b: _Graph, longest: float
                   ) -> np.ndarray:
    """(n_a,) bool: the end vertices of the edges of a whose images lie farther apart than
    ``longest`` (the longest edge of either mesh)."""
    E = g_a.edges
    cut = np.linalg.norm(g_b.V[t_ab[E[:, 0]]] - g_b.V[t_ab[E[:, 1]]], axis=1) > longest
    flagged = np.zeros(g_a.n, dtype=bool)
    flagged[E[cut].ravel()] = True
    return flagged


@njit(cache=True)
def _smooth_vertices(t_ab, vertices, indptr_a, indices_a, indptr_b, indices_b, X_b):
    """:func:`_local_smoothing`'s loop (compiled; every index comes from validated maps and
    the meshes' own adjacency). Each vertex i of ``vertices`` takes, among the images of its
    ring and their neighbours on b, the largest piece connected along b's edges (more than two
    vertices) and in it the vertex nearest the mean of the ring's images; the input map is
    read throughout (one Jacobi pass)."""
    n_b = X_b.shape[0]
    stamp = np.full(n_b, -1, dtype=np.int64)    # v is a candidate of vertex number `stamp`
    label = np.zeros(n_b, dtype=np.int64)       # its piece, valid where stamped
    out = t_ab.copy()
    cand = np.empty(n_b, dtype=np.int64)
    queue = np.empty(n_b, dtype=np.int64)
    for number in range(vertices.shape[0]):
        i = vertices[number]
        lo, hi = indptr_a[i], indptr_a[i + 1]
        if hi == lo:
            continue
        target = np.zeros(3)
        count = 0
        for r in range(lo, hi):
            w = t_ab[indices_a[r]]
            for c in range(3):
                target[c] += X_b[w, c]
            if stamp[w] != number:
                stamp[w] = number
                cand[count] = w
                count += 1
            for q in range(indptr_b[w], indptr_b[w + 1]):
                u = indices_b[q]
                if stamp[u] != number:
                    stamp[u] = number
                    cand[count] = u
                    count += 1
        for c in range(3):
            target[c] /= hi - lo
        for m in range(count):
            label[cand[m]] = -1
        best_label, best_size, n_label = -1, 0, 0
        for m in range(count):      # pieces of the candidates along b's edges
            if label[cand[m]] >= 0:
                continue
            label[cand[m]] = n_label
            queue[0] = cand[m]
            head, tail = 0, 1
            while head < tail:
                v = queue[head]
                head += 1
                for q in range(indptr_b[v], indptr_b[v + 1]):
                    u = indices_b[q]
                    if stamp[u] == number and label[u] < 0:
                        label[u] = n_label
                        queue[tail] = u
                        tail += 1
            if tail > best_size:
                best_label, best_size = n_label, tail
            n_label += 1
        if best_size <= 2:
            continue
        best, best_d = -1, np.inf
        for m in range(count):
            v = cand[m]
            if label[v] != best_label:
                continue
            d = 0.0
            for c in range(3):
                d += (X_b[v, c] - target[c]) ** 2
            if d < best_d:
                best, best_d = v, d
        out[i] = best
    return out


def _local_smoothing(t_ab: np.ndarray, g_a: _Graph, g_b: _Graph, longest: float
                     ) -> np.ndarray:
    """The discontinuous vertices of a (:func:`_discontinuous`) take the vertex of b nearest
    the mean of their ring's images, among those images and their neighbours (the largest
    piece connected on b; module docstring). Skipped below :data:`_SMOOTHING_COVERAGE`."""
    if _coverage(t_ab, g_b.n) < _SMOOTHING_COVERAGE:
        return t_ab
    vertices = np.flatnonzero(_discontinuous(t_ab, g_a, g_b, longest))
    if vertices.size == 0:
        return t_ab
    a, b = g_a.lengths, g_b.lengths
    return _smooth_vertices(np.ascontiguousarray(t_ab, dtype=np.int64), vertices.astype(np.int64),
                            a.indptr.astype(np.int64), a.indices.astype(np.int64),
                            b.indptr.astype(np.int64), b.indices.astype(np.int64),
                            np.ascontiguousarray(g_b.V, dtype=np.float64))


def _outlier_copy(t_ab: np.ndarray, g_a: _Graph, g_b: _Graph, longest: float,
                  fraction: float) -> np.ndarray:
    """Pieces cut off by discontinuous edges copy the images of the trusted piece (module
    docstring)."""
    n = g_a.n
    E = g_a.edges
    flagged = _discontinuous(t_ab, g_a, g_b, longest)
    keep = E[~(flagged[E[:, 0]] | flagged[E[:, 1]])]
    adjacency = sp.coo_matrix((np.ones(keep.shape[0]), (keep[:, 0], keep[:, 1])),
                              shape=(n, n))
    _, label = connected_components(adjacency, directed=False)
    sizes = np.bincount(label)
    trusted = label == np.argmax(sizes)
    outliers = np.flatnonzero(~trusted & (sizes[label] < fraction * n))
    if outliers.size == 0:
        return t_ab
    _, src = _nearest_source(g_a, trusted, outliers, limit=longest)
    ok = src >= 0
    t_ab = t_ab.copy()
    t_ab[outliers[ok]] = t_ab[src[ok]]
    return t_ab


def _repair(p2p_21: np.ndarray, p2p_12: np.ndarray, g1: _Graph, g2: _Graph, longest: float,
            opts: dict) -> tuple[np.ndarray, np.ndarray]:
    n1, n2 = g1.n, g2.n
    smooth = opts["smoothing"]

    def smoothed(p2p_21: np.ndarray, p2p_12: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not smooth:
            return p2p_21, p2p_12
        return (_local_smoothing(p2p_21, g2, g1, longest),
                _local_smoothing(p2p_12, g1, g2, longest))

    p2p_21 = _inverse_fill(p2p_21, p2p_12, n1)
    p2p_12 = _inverse_fill(p2p_12, p2p_21, n2)
    p2p_21, p2p_12 = smoothed(p2p_21, p2p_12)
    for _ in range(opts["n_repair"]):
        for factor in (_LENIENT, 1.0):
            for _ in range(opts["coverage_rounds"]):
                before = _coverage(p2p_12, n2) + _coverage(p2p_21, n1)
                p2p_21 = _nearest_safe_fill(p2p_21, p2p_12, g2, n1, factor)
                p2p_12 = _nearest_safe_fill(p2p_12, p2p_21, g1, n2, factor)
                p2p_21 = _inverse_fill(p2p_21, p2p_12, n1)
                p2p_12 = _inverse_fill(p2p_12, p2p_21, n2)
                after = _coverage(p2p_12, n2) + _coverage(p2p_21, n1)
                if after - before <= _COVERAGE_TOL * max(before, 1e-12):
                    break
            p2p_21, p2p_12 = smoothed(p2p_21, p2p_12)
        if _coverage(p2p_21, n1) > 0.5 and _coverage(p2p_12, n2) > 0.5:
            p2p_21 = _outlier_copy(p2p_21, g2, g1, longest, opts["outlier_fraction"])
            p2p_12 = _outlier_copy(p2p_12, g1, g2, longest, opts["outlier_fraction"])
    return p2p_21, p2p_12


def _orthogonal(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    return U @ Vt


def _lstsq_fmap(p2p: np.ndarray, basis_source: np.ndarray, basis_target: np.ndarray
                ) -> np.ndarray:
    """C = argmin ‖Φ_target C − Φ_source[p2p]‖_F (unweighted), (k × k); p2p: target → source."""
    return np.linalg.lstsq(basis_target, basis_source[p2p], rcond=None)[0]


def _repair_options(n_repair: int, coverage_rounds: int, outlier_fraction: float,
                    smoothing: bool = True) -> dict:
    """:func:`bcicp_fine_refine`'s repair options, checked, as :func:`_repair` takes them."""
    opts = {"n_repair": check_count("n_repair", n_repair, 0),
            "coverage_rounds": check_count("coverage_rounds", coverage_rounds, 1),
            "outlier_fraction": float(outlier_fraction), "smoothing": bool(smoothing)}
    if not 0 < opts["outlier_fraction"] < 1:
        raise MatchingError(f"outlier_fraction must be in (0, 1), got {outlier_fraction!r}")
    return opts


def _bidirectional_embeddings(p2p_21: np.ndarray, p2p_12: np.ndarray, Phi1: np.ndarray,
                              Phi2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bidirectional step's joint cost (module docstring, 2a): the least-squares maps
    coupled, C_12 ← C_12 Q(C_21 C_12), C_21 ← C_21 Q(C_12 C_21), and the (n2, 2k) and
    (n1, 2k) embeddings (Y2, Y1) whose nearest neighbours are the new p2p_21 and p2p_12."""
    C12 = _lstsq_fmap(p2p_21, Phi1, Phi2)
    C21 = _lstsq_fmap(p2p_12, Phi2, Phi1)
    C12 = C12 @ _orthogonal(C21 @ C12)
    C21 = C21 @ _orthogonal(C12 @ C21)
    # the joint cost of matching.bcicp.joint_nearest_neighbors, at this step's precision
    Y1 = np.hstack([Phi1 @ C12.T, Phi1])
    Y2 = np.hstack([Phi2, Phi2 @ C21.T])
    return Y2, Y1


def _bijective_embeddings(p2p_21: np.ndarray, p2p_12: np.ndarray, Phi1: np.ndarray,
                          Phi2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bijective step's cost (module docstring, 2b): the round trips' orthogonal self-maps
    C_1, C_2 (k, k) and the (n2, 2k) and (n1, 2k) embeddings (Y2, Y1) whose nearest
    neighbours are the new p2p_21 and p2p_12."""
    C1 = _orthogonal(_lstsq_fmap(p2p_21[p2p_12], Phi1, Phi1))
    C2 = _orthogonal(_lstsq_fmap(p2p_12[p2p_21], Phi2, Phi2))
    Y2 = np.hstack([Phi1[p2p_21] @ C1.T, Phi2])
    Y1 = np.hstack([Phi1, Phi2[p2p_12] @ C2.T])
    return Y2, Y1


def bcicp_fine_refine(V1: np.ndarray, F1: np.ndarray, evecs1: np.ndarray, V2: np.ndarray,
                      F2: np.ndarray, evecs2: np.ndarray, *, p2p_21: np.ndarray,
                      p2p_12: np.ndarray | None = None, k: int = 50, n_iter: int = 10,
                      n_smooth: int = 5, n_repair: int = 4, coverage_rounds: int = 10,
                      outlier_fraction: float = 0.08, smoothing: bool = True
                      ) -> FineBCICPResult:
    """Refine a pair of point maps with the original BCICP's scheme (module docstring).

    Args:
        V1, F1: shape 1, (n1, 3) and (f1, 3), at unit area (or both shapes in one unit: the
            repairs compare lengths across the shapes). V2, F2: shape 2.
        evecs1: (n1, ≥ k), evecs2: (n2, ≥ k) Laplacian eigenvectors (any normalisation; the fits
            are unweighted least squares).
        p2p_21: (n2,) initial map 2 → 1.
        p2p_12: (n1,) initial map 1 → 2; default: read off the least-squares fmap of p2p_21.
        k: basis size of the spectral steps.
        n_iter: bidirectional + bijective iterations.
        n_smooth: spectral smoothing rounds before the iterations.
        n_repair: repair rounds per repair.
        coverage_rounds: cap on the coverage passes per round.
        outlier_fraction: pieces smaller than this share of a mesh's vertices are outliers.
        smoothing: the local smoothing of the discontinuous vertices in every repair (module
            docstring).

    Returns:
        :class:`FineBCICPResult`.
    """
    t0 = time.perf_counter()
    V1, F1 = check_mesh(V1, F1, "shape 1")
    V2, F2 = check_mesh(V2, F2, "shape 2")
    n1, n2 = V1.shape[0], V2.shape[0]
    k = check_count("k", k, 1)
    for name, evecs, n in (("evecs1", evecs1, n1), ("evecs2", evecs2, n2)):
        if np.ndim(evecs) != 2 or np.shape(evecs)[0] != n or np.shape(evecs)[1] < k:
            raise MatchingError(f"{name} must be ({n}, ≥ {k}), got {np.shape(evecs)}")
    opts = _repair_options(n_repair, coverage_rounds, outlier_fraction, smoothing)
    n_iter = check_count("n_iter", n_iter, 0)
    n_smooth = check_count("n_smooth", n_smooth, 0)
    Phi1 = np.ascontiguousarray(np.asarray(evecs1, dtype=np.float64)[:, :k])
    Phi2 = np.ascontiguousarray(np.asarray(evecs2, dtype=np.float64)[:, :k])
    p2p_21 = check_point_map(p2p_21, n2, n1).copy()
    if p2p_12 is None:
        p2p_12 = nearest_neighbors(Phi1, Phi2 @ _lstsq_fmap(p2p_21, Phi1, Phi2))
    else:
        p2p_12 = check_point_map(p2p_12, n1, n2).copy()
    g1, g2 = _graph(V1, F1), _graph(V2, F2)
    longest = max(float(g1.lengths.max()), float(g2.lengths.max()))

    # Every search but the last feeds a least-squares fit: single precision there (knn's
    # "single": the same neighbour up to near-ties, ~2x faster), double for the returned maps.
    n_searches = n_smooth + 2 * n_iter

    def precision(index: int) -> str:
        return "double" if index == n_searches - 1 else "single"

    def search(query: np.ndarray, reference: np.ndarray, index: int) -> np.ndarray:
        return nearest_neighbors(query, reference, precision=precision(index))

    def both(Y2: np.ndarray, Y1: np.ndarray, index: int) -> tuple[np.ndarray, np.ndarray]:
        # p2p_21 and p2p_12 are the row and column minima of one distance matrix
        return mutual_nearest_neighbors(Y2, Y1, precision=precision(index))

    step = 0
    for _ in range(n_smooth):
        C12 = _lstsq_fmap(p2p_21, Phi1, Phi2)  # (k, k): shape-1 coefficients → shape 2
        C21 = _lstsq_fmap(p2p_12, Phi2, Phi1)
        p2p_21 = search(Phi2, Phi1 @ C12.T, step)
        p2p_12 = search(Phi1, Phi2 @ C21.T, step)
        step += 1
    p2p_21, p2p_12 = _repair(p2p_21, p2p_12, g1, g2, longest, opts)
    history = [[_coverage(p2p_21, n1), _coverage(p2p_12, n2)]]
    for _ in range(n_iter):
        Y2, Y1 = _bidirectional_embeddings(p2p_21, p2p_12, Phi1, Phi2)
        p2p_21, p2p_12 = both(Y2, Y1, step)
        step += 1
        p2p_21, p2p_12 = _repair(p2p_21, p2p_12, g1, g2, longest, opts)
        Y2, Y1 = _bijective_embeddings(p2p_21, p2p_12, Phi1, Phi2)
        p2p_21, p2p_12 = both(Y2, Y1, step)
        step += 1
        p2p_21, p2p_12 = _repair(p2p_21, p2p_12, g1, g2, longest, opts)
        history.append([_coverage(p2p_21, n1), _coverage(p2p_12, n2)])
    return FineBCICPResult(p2p_21=p2p_21, p2p_12=p2p_12, coverage=np.array(history),
                           seconds=time.perf_counter() - t0)
