r"""BCICP-style refinement of a pair of point maps (Ren, Poulenard, Wonka, Ovsjanikov 2018).

"Continuous and Orientation-preserving Correspondences via Functional Maps" refines a map
between two shapes by alternating a spectral step, which keeps the two directions of the map
mutually consistent through their functional maps, with spatial repairs of the point maps that
the spectral step cannot express: holes in the coverage, discontinuities, small patches mapped to
the wrong place and local orientation flips. This module implements that scheme from the paper's
description (not from its code) on top of the project's primitives: the nearest-neighbour search
of :mod:`matching.knn`, the conversions of :mod:`matching.conversions` and the dense geodesic
matrices of :mod:`matching.geodesics`.

Conventions (pyFM's): ``C_12`` is (k2 × k1) and maps coefficients of functions on shape 1 to
shape 2 in the M-orthonormal Laplacian eigenbases Φ1 (n1 × k1, Φ1ᵀ M1 Φ1 = I) and Φ2 (n2 × k2);
``p2p_21`` has length n2 and sends vertex i of shape 2 to vertex ``p2p_21[i]`` of shape 1, so
that ``C_12 = Φ2ᵀ M2 Φ1[p2p_21]``; ``p2p_12`` (n1,) is the other direction.

Step 0: bidirectional spectral upsampling
-----------------------------------------
The initial maps come from a small (k × k, typically 20 × 20) descriptor map. Before the
iterations, both maps are upsampled k → ``k_final`` (default: all the eigenvectors given) in
steps of ``upsample_step``, ZoomOut-style (Melzi et al. 2019) but in both directions at once: at
each size k', ``C_12 = Φ2ᵀ M2 Φ1[p2p_21]`` and ``C_21 = Φ1ᵀ M1 Φ2[p2p_12]`` (k' × k') are fitted
to the current maps and both maps are read off the joint nearest neighbours of step 2 below. The
functional maps are *not* orthogonalised during the upsampling (projecting the intermediate
maps onto orthogonal matrices made the result worse), and no spatial repair runs (the repairs
need a map that is already roughly right). The BCICP iterations then run at ``k_final``.
Rationale (``scripts/bench_bcicp.py --k 80``, 20 TOSCA-5K pairs, 600-vertex spectral proxies,
one 20 × 20 init per pair): the iterations at k = 20 alone stay near ICP accuracy (mean
geodesic error 80.1 ×10⁻³, ICP 86.4), below ZoomOut 20 → 80 (63.7), because a 20-dimensional
embedding cannot place a vertex more precisely than the 20 lowest frequencies allow; after the
upsampling to 80 the same iterations reach 48.9 (symmetry-aware 34.2 against ZoomOut's 43.7),
in ~1 s per pair. The repairing iterations matter: at k_final = 50 the upsampling followed by
one non-repairing iteration gave 61.8, with the five default iterations 53.8. Orthogonalising
during the upsampling gave 65.1 instead of 53.8.

One iteration
-------------
1. **Consistent functional maps.** ``C_12 = Φ2ᵀ M2 Φ1[p2p_21]`` and ``C_21 = Φ1ᵀ M1 Φ2[p2p_12]``
   are computed from the current point maps. A bijective, area-preserving map has
   ``C_21 = C_12⁻¹ = C_12ᵀ``, so both are replaced by the orthogonal matrix nearest (Procrustes,
   ``U Vᵀ`` of the SVD) to their average ``(C_12 + C_21ᵀ) / 2``: ``C_12 ← U Vᵀ``,
   ``C_21 ← C_12ᵀ``. The two directions are then exact inverses of each other at the functional
   level.
2. **Joint nearest neighbours.** Both point maps are read off one cost matrix

   .. math:: d(i, j) = \lVert \Phi_2(i) - \Phi_1(j) C_{12}^\top \rVert^2
                     + \lVert \Phi_2(i) C_{21}^\top - \Phi_1(j) \rVert^2,

   i.e. nearest neighbours between the concatenated embeddings ``Y2 = [Φ2, Φ2 C_21ᵀ]``
   (n2 × (k2 + k1)) and ``Y1 = [Φ1 C_12ᵀ, Φ1]`` (n1 × (k2 + k1)):
   ``p2p_21 = NN(Y2 → Y1)``, ``p2p_12 = NN(Y1 → Y2)``. The first term is the usual pull-back
   conversion of ``C_12`` (a delta at i, transported by C_12, should look like a delta at j), the
   second the conversion of ``C_21`` (a delta at j transported to shape 2 should look like a
   delta at i). A pair (i, j) has small cost only if *both* directions agree on it, and because
   both maps minimise the same symmetric cost, a pair that is a mutual minimum appears in both
   (``p2p_21[i] = j`` and ``p2p_12[j] = i``): the maps agree with each other's inverse wherever the
   matching is unambiguous. (With ``C_21 = C_12ᵀ`` the second term is the adjoint conversion.)
3. **Spatial repairs**, applied to each direction (source → target) in turn, with dense geodesic
   matrices D_source and D_target:

   * *Continuity*: a mesh edge (a, b) of the source is discontinuous when its image is farther
     than ``continuity_threshold · max(s · |ab|, h_target)`` on the target (s = sqrt of the area
     ratio, h = mean edge length). Removing those edges splits the source into connected
     pieces; vertices outside the largest piece, in pieces of at most
     ``max_component_fraction · n`` vertices (*outlier components*, e.g. a patch mapped to the
     symmetric side), and vertices most of whose edges are discontinuous, are "bad".
   * *Orientation* (``orientation=True``): a source triangle (a, b, c) whose image
     (T(a), T(b), T(c)) is oriented against the target's vertex normals — relative to the
     dominant orientation of the whole map, so that a globally reversed convention is tolerated
     — is flipped; vertices with at least two flipped triangles, making at least a third of
     their non-degenerate ones, are "bad" too (an image swap of two adjacent vertices flips
     two of each one's triangles and breaks no edge).
   * *Re-mapping from the boundary*: bad vertices are re-mapped layer by layer, from those with
     the most trusted neighbours inwards. A vertex b is sent to the target vertex y minimising
     the distance-preservation (stress) residual with respect to its trusted 2-ring neighbours
     j, :math:`\sum_j (D_t(y, T(j)) - s\,D_s(b, j))^2 / (|J| h_t^2)`, plus
     ``coverage_weight`` when y is already the image of a trusted vertex (which breaks the
     mirror ambiguity of a one-sided stencil in favour of the hole) and, with ``orientation``,
     ``orientation_weight`` × the fraction of b's triangles that y would flip, minus
     ``inverse_weight`` when the other direction maps y back to b. Unlike the
     geodesic median (sum of distances), the stress extrapolates the neighbours' displacement
     into a hole instead of collapsing it onto its rim.
   * *Coverage*: while target vertices are not hit, a source vertex x that shares its image
     with another source vertex is moved to an uncovered target vertex y at most
     ``coverage_radius · h_target`` away from its image, choosing per y the x whose stress
     increases least (a bonus favours x = the inverse map's partner of y), and accepting the
     move when the stress increase is at most ``coverage_slack``. Each round moves at most one
     preimage away from any shared image, so no covered vertex becomes uncovered: this step
     only ever raises the coverage.

The returned ``fmap_12`` / ``fmap_21`` are those of the final point maps (``Φ2ᵀ M2 Φ1[p2p_21]``
and ``Φ1ᵀ M1 Φ2[p2p_12]``, of size ``k_final``, without the Procrustes projection).
:func:`repair_point_maps` runs step 3 alone.

Everything is vectorised: the stress cost of r vertices against all n_target candidates is a
sparse (r × n_target) @ dense (n_target × n_target) product, the orientation test two (· × 3) @
(3 × n_target) products, the coverage candidates a gather over the sparse pairs of target vertices
within the move radius, and the conflicts of a coverage round three ``np.unique`` calls. The
Python loops run over iterations, boundary layers and coverage rounds, never over vertices.

Size and cost: the geodesic matrices and their squares take 4 · 8 n² bytes (about 130 MB at
2,000 vertices); BCICP is meant for proxies of a few hundred to ~2,000 vertices
(:data:`matching.geodesics.MAX_DENSE_VERTICES` is the hard limit, checked before any work).
Measured on 600-vertex TOSCA cat proxies: ~0.2 s per iteration plus ~0.3 s of heat-method
geodesics for both meshes; ~1 s per iteration and ~5 s of geodesics at 2,000 vertices. The
upsampling 20 → 80 adds ~0.3 s at 600 vertices (60 steps, each two fits and two joint
nearest-neighbour searches).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.evaluation import bijectivity, coverage
from matching.geodesics import MAX_DENSE_VERTICES, geodesic_matrix
from matching.knn import nearest_neighbors
from matching.orientation import image_orientation, vertex_normals
from matching.validation import (
    check_basis,
    check_count,
    check_evals,
    check_fmap,
    check_mesh,
    check_nonnegative,
    check_point_map,
    check_weights,
)
from simplify.operators import edge_adjacency, mesh_edges
from simplify.validation import options_or_default

__all__ = [
    "BCICPIteration",
    "BCICPOptions",
    "BCICPResult",
    "RepairResult",
    "bcicp_refine",
    "consistent_fmaps",
    "joint_nearest_neighbors",
    "repair_point_maps",
]


# ----------------------------------------------------------------------------- results


@dataclass
class BCICPIteration:
    """Statistics of the point maps after one BCICP iteration (iteration 0 = the initial maps).

    Attributes:
        iteration: 0 for the initial maps, then 1..n_iter.
        coverage_12: fraction of shape-2 vertices that are the image of some vertex under p2p_12.
        coverage_21: fraction of shape-1 vertices hit by p2p_21.
        bijectivity: fraction of vertices whose round trip returns to themselves exactly
            (x = p2p_21[p2p_12[x]] on shape 1, likewise on shape 2), averaged over both shapes.
        roundtrip_error: mean geodesic distance between a vertex and its round-trip image,
            divided by sqrt(area), averaged over both shapes.
        flipped_fraction: fraction of triangles whose image has the minority orientation,
            averaged over both directions (computed even when ``orientation=False``).
        n_coverage_repaired: vertices moved by the coverage repair (both directions).
        n_continuity_repaired: vertices re-mapped because of discontinuities or outlier
            components (both directions).
        n_orientation_repaired: vertices re-mapped because of local flips only (both directions).
        seconds: wall time of the iteration.
    """

    iteration: int
    coverage_12: float
    coverage_21: float
    bijectivity: float
    roundtrip_error: float
    flipped_fraction: float
    n_coverage_repaired: int = 0
    n_continuity_repaired: int = 0
    n_orientation_repaired: int = 0
    seconds: float = 0.0


@dataclass
class BCICPResult:
    """Output of :func:`bcicp_refine`.

    Attributes:
        fmap_12: (k2, k1) C_12 = Φ2ᵀ M2 Φ1[p2p_21] of the final map.
        fmap_21: (k1, k2) C_21 = Φ1ᵀ M1 Φ2[p2p_12] of the final map.
        p2p_21: (n2,) final map shape 2 → shape 1.
        p2p_12: (n1,) final map shape 1 → shape 2.
        history: one :class:`BCICPIteration` per iteration, ``history[0]`` being the initial maps.
        timings: seconds per stage: "geodesics", "setup", "upsampling", "iterations", "total".
        upsampled: statistics of the maps after the spectral upsampling (iteration 0, its
            seconds the upsampling time), None when no upsampling ran (k_final = k).
    """

    fmap_12: np.ndarray
    fmap_21: np.ndarray
    p2p_21: np.ndarray
    p2p_12: np.ndarray
    history: list[BCICPIteration] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    upsampled: BCICPIteration | None = None

    @property
    def coverage(self) -> np.ndarray:
        """(n_iter + 1, 2) coverage of [shape 2 by p2p_12, shape 1 by p2p_21] per iteration."""
        return np.array([[h.coverage_12, h.coverage_21] for h in self.history])

    @property
    def bijectivity(self) -> np.ndarray:
        """(n_iter + 1,) exact round-trip fraction per iteration."""
        return np.array([h.bijectivity for h in self.history])

    @property
    def n_repaired(self) -> np.ndarray:
        """(n_iter,) vertices changed by the repairs (all kinds, both directions) per iteration."""
        return np.array([h.n_coverage_repaired + h.n_continuity_repaired
                         + h.n_orientation_repaired for h in self.history[1:]], dtype=np.int64)


# ----------------------------------------------------------------------------- spectral step


def consistent_fmaps(fmap_12: np.ndarray, fmap_21: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mutually inverse, orthogonal pair nearest to (C_12, C_21ᵀ).

    Returns ``(Q, Qᵀ)`` with ``Q = U Vᵀ`` from the SVD ``U Σ Vᵀ = (C_12 + C_21ᵀ) / 2``: the
    (semi-)orthogonal matrix nearest in Frobenius norm to the average of C_12 (k2 × k1) and the
    transpose of C_21 (k1 × k2), i.e. the functional map of an area-preserving bijection.
    """
    fmap_12 = check_fmap(fmap_12)
    fmap_21 = check_fmap(fmap_21, name="fmap_21", shape=fmap_12.T.shape)
    U, _, Vt = np.linalg.svd(0.5 * (fmap_12 + fmap_21.T), full_matrices=False)
    Q = U @ Vt
    return Q, np.ascontiguousarray(Q.T)


def joint_nearest_neighbors(fmap_12: np.ndarray, fmap_21: np.ndarray, basis1: np.ndarray,
                            basis2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both point maps from one symmetric cost (see the module docstring, step 2).

    Args:
        fmap_12: (k2, k1) C_12. fmap_21: (k1, k2) C_21.
        basis1: (n1, k1) Φ1, M1-orthonormal. basis2: (n2, k2) Φ2, M2-orthonormal.

    Returns:
        ``(p2p_21 (n2,), p2p_12 (n1,))``: nearest neighbours between ``Y2 = [Φ2, Φ2 C_21ᵀ]`` and
        ``Y1 = [Φ1 C_12ᵀ, Φ1]`` in both directions.
    """
    Y1 = np.hstack([basis1 @ fmap_12.T, basis1])
    Y2 = np.hstack([basis2, basis2 @ fmap_21.T])
    return nearest_neighbors(Y2, Y1), nearest_neighbors(Y1, Y2)


# ----------------------------------------------------------------------------- mesh data


@dataclass
class _Side:
    """Per-mesh data the repairs need (internal)."""

    V: np.ndarray            # (n, 3)
    F: np.ndarray            # (f, 3)
    D: np.ndarray            # (n, n) geodesic distances
    Dsq: np.ndarray          # (n, n) D²
    edges: np.ndarray        # (e, 2) unique undirected edges, i < j
    edge_len: np.ndarray     # (e,)
    ring1: sp.csr_matrix     # (n, n) 0/1 adjacency
    ring2: sp.csr_matrix     # (n, n) 0/1 2-ring (no diagonal)
    normals: np.ndarray      # (n, 3) area-weighted unit vertex normals
    v_cross_n: np.ndarray    # (n, 3) V × N, for the vectorised orientation test
    h: float                 # mean edge length
    area: float              # total area (sum of the lumped masses)

    @property
    def n(self) -> int:
        return self.V.shape[0]


def _make_side(V: np.ndarray, F: np.ndarray, D: np.ndarray, mass: np.ndarray) -> _Side:
    n = V.shape[0]
    E = mesh_edges(F)
    A = edge_adjacency(F, n)
    A2 = (A + A @ A).tocsr()
    A2.setdiag(0.0)
    A2.eliminate_zeros()
    A2.data[:] = 1.0
    N = vertex_normals(V, F)
    edge_len = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    return _Side(V=V, F=F, D=D, Dsq=D * D, edges=E, edge_len=edge_len, ring1=A, ring2=A2,
                 normals=N, v_cross_n=np.cross(V, N), h=float(edge_len.mean()),
                 area=float(mass.sum()))


# ----------------------------------------------------------------------------- repairs


def _stress_cost(rows: np.ndarray, anchors: np.ndarray, p2p: np.ndarray, src: _Side,
                 tgt: _Side, scale: float, cols: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Distance-preservation residual of placing each source vertex of ``rows`` at each target
    vertex, w.r.t. its 2-ring neighbours flagged in ``anchors``.

    cost[r, y] = Σ_j (D_t(y, p2p[j]) − s D_s(rows[r], j))² / (|J_r| h_t²), expanded as
    W1 @ D_t² − 2 W2 @ D_t + Σ_j (s D_s)², where W1[r, y] counts the anchors mapped to y and
    W2[r, y] sums their source distances. Returns (cost (r, n_t), anchor counts (r,)), or only
    the candidate columns ``cols`` of the cost.
    """
    R = src.ring2[rows].multiply(anchors[None, :].astype(np.float64)).tocoo()
    i, j = R.row, R.col
    d_src = scale * src.D[rows[i], j]
    y = p2p[j]
    shape = (rows.size, tgt.n)
    W1 = sp.csr_matrix((np.ones_like(d_src), (i, y)), shape=shape)
    W2 = sp.csr_matrix((d_src, (i, y)), shape=shape)
    if cols is None:
        cost = W1 @ tgt.Dsq
        cost -= 2.0 * (W2 @ tgt.D)
    else:
        cost = W1 @ tgt.Dsq[:, cols]
        cost -= 2.0 * (W2 @ tgt.D[:, cols])
    cost += np.bincount(i, weights=d_src * d_src, minlength=rows.size)[:, None]
    count = np.bincount(i, minlength=rows.size)
    cost /= (np.maximum(count, 1) * tgt.h ** 2)[:, None]
    return cost, count


def _dominant_sign(orient: np.ndarray) -> float:
    s = np.sign(orient).sum()
    return -1.0 if s < 0 else 1.0


def _flip_penalty(rows: np.ndarray, fixed: np.ndarray, p2p: np.ndarray, src: _Side,
                  tgt: _Side, sign: float) -> np.ndarray:
    """(r, n_t) fraction of the triangles (b, j, k) of each row vertex b, with j and k fixed,
    that placing b at target vertex y would orient against ``sign``.

    The image orientation is cross(P_j − Y, P_k − Y) · N_y = (P_j × P_k) · N_y
    + (P_k − P_j) · (Y × N_y): two (t × 3) @ (3 × n_t) products for all candidates y at once.
    """
    F = src.F
    pos = np.full(src.n, -1, dtype=np.int64)
    pos[rows] = np.arange(rows.size)
    b = F.reshape(-1)                                   # corner vertex, face-major
    j = F[:, [1, 2, 0]].reshape(-1)                     # the next corner (cyclic order kept)
    k = F[:, [2, 0, 1]].reshape(-1)
    keep = (pos[b] >= 0) & fixed[j] & fixed[k]
    out = np.zeros((rows.size, tgt.n))
    if not keep.any():
        return out
    r, j, k = pos[b[keep]], p2p[j[keep]], p2p[k[keep]]
    Pj, Pk = tgt.V[j], tgt.V[k]
    o = np.cross(Pj, Pk) @ tgt.normals.T + (Pk - Pj) @ tgt.v_cross_n.T   # (t, n_t)
    flipped = (sign * o < 0).astype(np.float64)
    S = sp.csr_matrix((np.ones(r.size), (r, np.arange(r.size))), shape=(rows.size, r.size))
    out = S @ flipped
    out /= np.maximum(np.bincount(r, minlength=rows.size), 1)[:, None]
    return out


def _bad_vertices(p2p: np.ndarray, src: _Side, tgt: _Side, scale: float, threshold: float,
                  max_component_fraction: float, orientation: bool
                  ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Vertices to re-map: (continuity/outlier mask (n_s,), flip mask (n_s,), flipped
    fraction, dominant sign)."""
    n = src.n
    a, b = src.edges.T
    limit = threshold * np.maximum(scale * src.edge_len, tgt.h)
    disc = tgt.D[p2p[a], p2p[b]] > limit
    # Outlier components: pieces of the source left after cutting the discontinuous edges.
    keep = ~disc
    G = sp.csr_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(n, n))
    _, labels = connected_components(G, directed=False)
    sizes = np.bincount(labels)
    main = np.argmax(sizes)
    small = (sizes <= max_component_fraction * n)
    small[main] = False
    bad = small[labels]
    # Torn vertices: most of their edges are discontinuous although they hang on to the main
    # piece by one or two edges.
    deg = np.bincount(src.edges.ravel(), minlength=n)
    n_disc = np.bincount(src.edges[disc].ravel(), minlength=n)
    bad |= 2 * n_disc > deg
    orient = image_orientation(tgt.V, tgt.normals, src.F, p2p)
    sign = _dominant_sign(orient)
    flipped = sign * orient < 0
    flipped_fraction = float(flipped.mean())
    flip_bad = np.zeros(n, dtype=bool)
    if orientation:
        valid = orient != 0
        n_flip = np.zeros(n)
        n_valid = np.zeros(n)
        for c in range(3):
            n_flip += np.bincount(src.F[:, c], weights=flipped, minlength=n)
            n_valid += np.bincount(src.F[:, c], weights=valid, minlength=n)
        flip_bad = (3 * n_flip >= n_valid) & (n_flip >= 2) & ~bad
    return bad, flip_bad, flipped_fraction, sign


def _remap_from_boundary(p2p: np.ndarray, p2p_back: np.ndarray, bad: np.ndarray, src: _Side,
                         tgt: _Side, scale: float, sign: float, orientation: bool,
                         coverage_weight: float, orientation_weight: float,
                         inverse_weight: float) -> np.ndarray:
    """Re-map the ``bad`` vertices layer by layer from the trusted ones (see module docstring)."""
    p2p = p2p.copy()
    fixed = ~bad
    if not fixed.any():
        return p2p
    while True:
        todo = np.flatnonzero(~fixed)
        if todo.size == 0:
            break
        n_anchor = np.asarray(src.ring1[todo] @ fixed.astype(np.float64)).ravel()
        front = todo[n_anchor >= 2]
        if front.size == 0:
            front = todo[n_anchor >= 1]
        if front.size == 0:
            break                      # a component with no trusted vertex: leave it alone
        cost, _ = _stress_cost(front, fixed, p2p, src, tgt, scale)
        if coverage_weight > 0:
            covered = np.bincount(p2p[fixed], minlength=tgt.n) > 0
            cost += coverage_weight * covered[None, :]
        if orientation and orientation_weight > 0:
            cost += orientation_weight * _flip_penalty(front, fixed, p2p, src, tgt, sign)
        if inverse_weight > 0:
            # The other direction's opinion: y with p2p_back[y] == b is a mutual match.
            pos = np.full(src.n, -1, dtype=np.int64)
            pos[front] = np.arange(front.size)
            ys = np.flatnonzero(pos[p2p_back] >= 0)
            cost[pos[p2p_back[ys]], ys] -= inverse_weight
        p2p[front] = np.argmin(cost, axis=1)
        fixed[front] = True
    return p2p


def _csr_expand(A: sp.csr_matrix, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (position in ``rows``, column) pairs of the stored entries of ``A[rows]``."""
    starts = A.indptr[rows]
    lens = A.indptr[rows + 1] - starts
    pos = np.repeat(np.arange(rows.size), lens)
    offsets = np.arange(pos.size) - np.repeat(np.cumsum(lens) - lens, lens)
    return pos, A.indices[np.repeat(starts, lens) + offsets]


def _pair_stress(xs: np.ndarray, ys: np.ndarray, p2p: np.ndarray, src: _Side, tgt: _Side,
                 scale: float) -> np.ndarray:
    """Stress of placing source vertex xs[p] at target vertex ys[p] (see :func:`_stress_cost`),
    w.r.t. all its 2-ring neighbours, for a list of pairs: (p,)."""
    pos, j = _csr_expand(src.ring2, xs)
    res = tgt.D[ys[pos], p2p[j]] - scale * src.D[xs[pos], j]
    count = np.bincount(pos, minlength=xs.size)
    return np.bincount(pos, weights=res * res, minlength=xs.size) / (
        np.maximum(count, 1) * tgt.h ** 2)


def _first_occurrence(keys: np.ndarray) -> np.ndarray:
    """Mask of the first occurrence of each value of ``keys``."""
    _, first = np.unique(keys, return_index=True)
    mask = np.zeros(keys.size, dtype=bool)
    mask[first] = True
    return mask


def _repair_coverage(p2p: np.ndarray, p2p_back: np.ndarray, src: _Side, tgt: _Side,
                     scale: float, radius: float, slack: float, max_rounds: int
                     ) -> tuple[np.ndarray, int]:
    """Move shared-image source vertices onto nearby uncovered target vertices.

    ``p2p`` (n_s,) maps source → target, ``p2p_back`` (n_t,) target → source.
    Returns (new p2p, number of source vertices moved).
    """
    p2p = p2p.copy()
    moved = np.zeros(src.n, dtype=bool)
    if max_rounds == 0:
        return p2p, 0
    # Target pairs within the move radius (sparse, built once per call).
    near = sp.csr_matrix(tgt.D <= radius)
    for _ in range(max_rounds):
        count = np.bincount(p2p, minlength=tgt.n)
        X = np.flatnonzero(count[p2p] >= 2)              # sources sharing their image
        if X.size == 0 or count.min() > 0:
            break
        # Candidate moves: x → an uncovered target vertex y near its current image.
        pos, ys = _csr_expand(near, p2p[X])
        keep = count[ys] == 0
        xs, ys = X[pos[keep]], ys[keep]
        if xs.size == 0:
            break
        gain = (_pair_stress(xs, ys, p2p, src, tgt, scale)
                - _pair_stress(xs, p2p[xs], p2p, src, tgt, scale))
        # The inverse map's opinion: y's partner x = p2p_back[y] is a preferred candidate.
        gain[p2p_back[ys] == xs] -= 0.5 * slack
        ok = gain <= slack
        xs, ys, gain = xs[ok], ys[ok], gain[ok]
        order = np.argsort(gain, kind="stable")
        xs, ys = xs[order], ys[order]
        # Keep a move only if it is the best one for its target y, for its source x and for
        # the shared image it leaves: at most one preimage leaves each shared image per round
        # (its count is >= 2, so it stays covered), and no target receives two vertices.
        sel = _first_occurrence(ys) & _first_occurrence(xs) & _first_occurrence(p2p[xs])
        if not sel.any():
            break
        p2p[xs[sel]] = ys[sel]
        moved[xs[sel]] = True
    return p2p, int(moved.sum())


def _repair_direction(p2p: np.ndarray, p2p_back: np.ndarray, src: _Side, tgt: _Side,
                      scale: float, opts: dict) -> tuple[np.ndarray, int, int, int]:
    """Continuity/outlier, orientation and coverage repair of one direction source → target."""
    bad, flip_bad, _, sign = _bad_vertices(p2p, src, tgt, scale, opts["threshold"],
                                           opts["max_component_fraction"],
                                           opts["orientation"])
    new = p2p
    if bad.any() or flip_bad.any():
        new = _remap_from_boundary(p2p, p2p_back, bad | flip_bad, src, tgt, scale, sign,
                                   opts["orientation"], opts["coverage_weight"],
                                   opts["orientation_weight"], opts["inverse_weight"])
    changed = new != p2p
    n_cont = int((changed & bad).sum())
    n_orient = int((changed & flip_bad).sum())
    new, n_cov = _repair_coverage(new, p2p_back, src, tgt, scale,
                                  opts["coverage_radius"] * tgt.h, opts["coverage_slack"],
                                  opts["coverage_rounds"])
    return new, n_cont, n_orient, n_cov


# ----------------------------------------------------------------------------- validation


def _check_meshes(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                  caller: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Both meshes as arrays (:func:`matching.validation.check_mesh`), then the size guard, before
    any other work (the geodesic matrices are the expensive part)."""
    V1, F1 = check_mesh(V1, F1, "mesh 1")
    V2, F2 = check_mesh(V2, F2, "mesh 2")
    for name, n in (("1", V1.shape[0]), ("2", V2.shape[0])):
        if n > MAX_DENSE_VERTICES:
            raise MatchingError(
                f"{caller}: mesh {name} has {n} vertices; BCICP needs dense n × n geodesic "
                f"matrices and is meant for proxies of a few hundred to ~2,000 vertices (at most "
                f"{MAX_DENSE_VERTICES}) — refine on simplified proxies "
                f"(simplify.simplify_mesh) and transfer the map to the full meshes")
    return V1, F1, V2, F2


def _check_spectrum(name: str, n: int, evals: np.ndarray, evecs: np.ndarray,
                    mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    evecs = check_basis(f"evecs{name}", evecs)
    if evecs.shape[0] != n:
        raise MatchingError(f"evecs{name} must be ({n}, K), got {evecs.shape}")
    evals = check_evals(f"evals{name}", evals)
    if evals.shape != (evecs.shape[1],):
        raise MatchingError(f"evals{name} must have shape ({evecs.shape[1]},), got "
                            f"{evals.shape}")
    return evecs, check_weights(f"mass{name}", mass, n)


def _check_geodesics(name: str, D: np.ndarray | None, n: int) -> np.ndarray | None:
    if D is None:
        return None
    D = np.asarray(D, dtype=np.float64)
    if D.shape != (n, n):
        raise MatchingError(f"geodesics{name} must be ({n}, {n}), got {D.shape}")
    if not np.isfinite(D).all() or (D < 0).any():
        raise MatchingError(f"geodesics{name} must be finite and non-negative (is the mesh "
                            f"connected?)")
    return D


# ----------------------------------------------------------------------------- main entry


@dataclass
class RepairResult:
    """Output of :func:`repair_point_maps`.

    Attributes:
        p2p_21: (n2,) repaired map shape 2 → shape 1.
        p2p_12: (n1,) repaired map shape 1 → shape 2.
        n_continuity_repaired, n_orientation_repaired, n_coverage_repaired: vertices changed by
            each repair, both directions and all rounds together.
    """

    p2p_21: np.ndarray
    p2p_12: np.ndarray
    n_continuity_repaired: int = 0
    n_orientation_repaired: int = 0
    n_coverage_repaired: int = 0


def _repair_options(orientation: bool, continuity_threshold: float,
                    max_component_fraction: float, coverage_radius: float,
                    coverage_slack: float, coverage_rounds: int, coverage_weight: float,
                    orientation_weight: float, inverse_weight: float) -> dict:
    if continuity_threshold <= 1.0:
        raise MatchingError(f"continuity_threshold must exceed 1, got {continuity_threshold}")
    if not 0.0 <= max_component_fraction < 1.0:
        raise MatchingError(f"max_component_fraction must lie in [0, 1), got "
                            f"{max_component_fraction}")
    return dict(threshold=float(continuity_threshold),
                max_component_fraction=float(max_component_fraction),
                orientation=bool(orientation),
                coverage_weight=check_nonnegative("coverage_weight", coverage_weight),
                orientation_weight=check_nonnegative("orientation_weight", orientation_weight),
                inverse_weight=check_nonnegative("inverse_weight", inverse_weight),
                coverage_radius=check_nonnegative("coverage_radius", coverage_radius),
                coverage_slack=check_nonnegative("coverage_slack", coverage_slack),
                coverage_rounds=check_count("coverage_rounds", coverage_rounds, 0))


def _geodesic_sides(V1, F1, mass1, D1, V2, F2, mass2, D2, method: str
                    ) -> tuple[_Side, _Side, float]:
    """Compute missing geodesic matrices, build the per-mesh data; returns (S1, S2, seconds)."""
    t0 = time.perf_counter()
    if D1 is None:
        D1 = geodesic_matrix(V1, F1, method=method)
    if D2 is None:
        D2 = geodesic_matrix(V2, F2, method=method)
    for name, D in (("1", D1), ("2", D2)):
        if not np.isfinite(D).all():
            raise MatchingError(f"the geodesic matrix of mesh {name} is not finite (is the mesh "
                                f"connected?)")
    seconds = time.perf_counter() - t0
    return _make_side(V1, F1, D1, mass1), _make_side(V2, F2, D2, mass2), seconds


def _repair_both(p2p_21: np.ndarray, p2p_12: np.ndarray, S1: _Side, S2: _Side,
                 opts: dict) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]]:
    """One repair pass of both directions (1 → 2 first, then 2 → 1 against the repaired one)."""
    scale_12 = np.sqrt(S2.area / S1.area)           # multiplies shape-1 lengths onto shape 2
    p2p_12, a1, b1, c1 = _repair_direction(p2p_12, p2p_21, S1, S2, scale_12, opts)
    p2p_21, a2, b2, c2 = _repair_direction(p2p_21, p2p_12, S2, S1, 1.0 / scale_12, opts)
    return p2p_21, p2p_12, (a1 + a2, b1 + b2, c1 + c2)


def repair_point_maps(V1: np.ndarray, F1: np.ndarray, mass1: np.ndarray, V2: np.ndarray,
                      F2: np.ndarray, mass2: np.ndarray, *, p2p_21: np.ndarray,
                      p2p_12: np.ndarray, n_rounds: int = 1,
                      geodesics1: np.ndarray | None = None,
                      geodesics2: np.ndarray | None = None, geodesic_method: str = "heat",
                      orientation: bool = True, continuity_threshold: float = 3.0,
                      max_component_fraction: float = 0.2, coverage_radius: float = 2.0,
                      coverage_slack: float = 1.0, coverage_rounds: int = 8,
                      coverage_weight: float = 1.0, orientation_weight: float = 2.0,
                      inverse_weight: float = 0.5) -> RepairResult:
    """The spatial repairs of BCICP alone (step 3 of the module docstring), no spectral step.

    Args:
        V1, F1, mass1: shape 1, (n1, 3), (f1, 3), (n1,) lumped mass. V2, F2, mass2: shape 2.
        p2p_21: (n2,) map 2 → 1. p2p_12: (n1,) map 1 → 2.
        n_rounds: repair passes over both directions.
        Other options: as in :func:`bcicp_refine`.

    Returns:
        :class:`RepairResult`.
    """
    V1, F1, V2, F2 = _check_meshes(V1, F1, V2, F2, "repair_point_maps")
    n1, n2 = V1.shape[0], V2.shape[0]
    mass1 = check_weights("mass1", mass1, n1)
    mass2 = check_weights("mass2", mass2, n2)
    p2p_21 = check_point_map(p2p_21, n2, n1).copy()
    p2p_12 = check_point_map(p2p_12, n1, n2).copy()
    n_rounds = check_count("n_rounds", n_rounds, 0)
    opts = _repair_options(orientation, continuity_threshold, max_component_fraction,
                           coverage_radius, coverage_slack, coverage_rounds, coverage_weight,
                           orientation_weight, inverse_weight)
    D1 = _check_geodesics("1", geodesics1, n1)
    D2 = _check_geodesics("2", geodesics2, n2)
    S1, S2, _ = _geodesic_sides(V1, F1, mass1, D1, V2, F2, mass2, D2, geodesic_method)
    totals = np.zeros(3, dtype=np.int64)
    for _ in range(n_rounds):
        p2p_21, p2p_12, counts = _repair_both(p2p_21, p2p_12, S1, S2, opts)
        totals += counts
    return RepairResult(p2p_21=p2p_21, p2p_12=p2p_12, n_continuity_repaired=int(totals[0]),
                        n_orientation_repaired=int(totals[1]),
                        n_coverage_repaired=int(totals[2]))


@dataclass(frozen=True)
class BCICPOptions:
    """The options of :func:`bcicp_refine` (checked there, against the data they apply to).

    Attributes:
        n_iter: number of BCICP iterations at size ``k_final`` after the upsampling (0 returns
            the upsampled maps, or the initial maps without upsampling).
        k: basis size of the initial maps (k1 = k2 = k); default the shape of ``fmap_12``, or
            min(K1, K2) without it. Larger initial fmaps are truncated.
        k_final: basis size of the BCICP iterations; default min(K1, K2), all the eigenvectors
            given. When larger than ``k``, the maps are first upsampled k → k_final by
            bidirectional spectral upsampling (module docstring, step 0); ``k_final = k``
            refines at the initial size only (the original scheme).
        upsample_step: size increase per upsampling step.
        geodesic_method: "heat" or "exact", when the geodesics are computed here.
        orientation: detect and repair local orientation flips.
        continuity_threshold: an edge is discontinuous when its image is longer than this times
            max(scaled edge length, mean target edge length).
        max_component_fraction: the largest fraction of the vertices that a piece cut off by
            discontinuous edges may hold to be treated as an outlier component.
        coverage_radius: coverage moves go at most this many mean edge lengths.
        coverage_slack: largest increase of the (normalised) stress accepted for a coverage move.
        coverage_rounds: coverage rounds per direction and iteration.
        coverage_weight: penalty, in normalised stress units, for re-mapping a bad vertex onto a
            target vertex already used by a trusted vertex.
        orientation_weight: penalty for the fraction of a re-mapped vertex's triangles flipped.
        inverse_weight: bonus for re-mapping a bad vertex b onto a target vertex y whose image
            under the other direction is b (a mutual match).
    """

    n_iter: int = 5
    k: int | None = None
    k_final: int | None = None
    upsample_step: int = 1
    geodesic_method: str = "heat"
    orientation: bool = True
    continuity_threshold: float = 3.0
    max_component_fraction: float = 0.2
    coverage_radius: float = 2.0
    coverage_slack: float = 1.0
    coverage_rounds: int = 8
    coverage_weight: float = 1.0
    orientation_weight: float = 2.0
    inverse_weight: float = 0.5


def bcicp_refine(V1: np.ndarray, F1: np.ndarray, evals1: np.ndarray, evecs1: np.ndarray,
                 mass1: np.ndarray, V2: np.ndarray, F2: np.ndarray, evals2: np.ndarray,
                 evecs2: np.ndarray, mass2: np.ndarray, *,
                 fmap_12: np.ndarray | None = None, fmap_21: np.ndarray | None = None,
                 p2p_21: np.ndarray | None = None, p2p_12: np.ndarray | None = None,
                 geodesics1: np.ndarray | None = None, geodesics2: np.ndarray | None = None,
                 options: BCICPOptions | None = None, progress: bool = False) -> BCICPResult:
    """Refine a map between two small meshes with BCICP (see the module docstring).

    Args:
        V1, F1: shape 1, (n1, 3) and (f1, 3). V2, F2: shape 2. Consistently oriented, connected
            manifold meshes of at most :data:`~matching.geodesics.MAX_DENSE_VERTICES` vertices
            (BCICP is meant for proxies of a few hundred to ~2,000 vertices); typically at unit
            area.
        evals1, evecs1, mass1: (K1,), (n1, K1) Φ1 M1-orthonormal (Φ1ᵀ M1 Φ1 = I), (n1,) lumped
            mass; likewise for shape 2. The eigenvalues are only validated (the refinement
            works with the eigenvectors), for a signature shared with the other refiners.
        fmap_12: (k2, k1) initial C_12. Needed unless ``p2p_21`` is given.
        fmap_21: (k1, k2) initial C_21; default C_12ᵀ (the inverse of an orthogonal map).
        p2p_21: (n2,) initial map 2 → 1; default ``fmap_to_p2p(C_12)`` (pyFM's nearest
            neighbours of Φ2 among the rows of Φ1 C_12ᵀ). When given, ``fmap_12`` is optional.
        p2p_12: (n1,) initial map 1 → 2; default ``fmap_to_p2p(C_21)``, with C_21 as above or,
            without fmaps, C_12ᵀ of the fmap of ``p2p_21``.
        geodesics1, geodesics2: optional precomputed dense (n, n) geodesic matrices, in the units
            of V; computed with :func:`matching.geodesics.geodesic_matrix` otherwise.
        options: :class:`BCICPOptions` (the defaults when None).
        progress: show a tqdm progress bar over the iterations.

    Returns:
        :class:`BCICPResult`.

    Raises:
        MatchingError: malformed inputs, or a mesh above MAX_DENSE_VERTICES vertices (checked
        before any computation); also what :func:`~matching.geodesics.geodesic_matrix` raises.
    """
    t_start = time.perf_counter()
    o = options_or_default(options, BCICPOptions, "options", error=MatchingError)
    n_iter, k, k_final, upsample_step = o.n_iter, o.k, o.k_final, o.upsample_step
    geodesic_method = o.geodesic_method
    V1, F1, V2, F2 = _check_meshes(V1, F1, V2, F2, "bcicp_refine")
    n1, n2 = V1.shape[0], V2.shape[0]
    evecs1, mass1 = _check_spectrum("1", n1, evals1, evecs1, mass1)
    evecs2, mass2 = _check_spectrum("2", n2, evals2, evecs2, mass2)
    n_iter = check_count("n_iter", n_iter, 0)
    opts = _repair_options(o.orientation, o.continuity_threshold, o.max_component_fraction,
                           o.coverage_radius, o.coverage_slack, o.coverage_rounds,
                           o.coverage_weight, o.orientation_weight, o.inverse_weight)
    if fmap_12 is None and p2p_21 is None:
        raise MatchingError("bcicp_refine needs an initial fmap_12 or an initial p2p_21")

    # Basis sizes.
    if fmap_12 is not None:
        fmap_12 = check_fmap(fmap_12)
        k2, k1 = fmap_12.shape
        if fmap_21 is not None:
            fmap_21 = check_fmap(fmap_21, name="fmap_21", shape=(k1, k2))
    else:
        k2 = k1 = min(evecs1.shape[1], evecs2.shape[1])
    if k is not None:
        k = check_count("k", k, 1)
        if k > min(k1, k2):
            raise MatchingError(f"k = {k} exceeds the initial functional map's size "
                                f"({k2}, {k1}) or the number of eigenvectors")
        k1 = k2 = int(k)
    if k1 > evecs1.shape[1] or k2 > evecs2.shape[1]:
        raise MatchingError(f"the refinement needs {k1} eigenvectors on shape 1 and {k2} on "
                            f"shape 2, got {evecs1.shape[1]} and {evecs2.shape[1]}")
    upsample_step = check_count("upsample_step", upsample_step, 1)
    if k1 != k2:
        # A rectangular initial map is refined at its own size (no upsampling).
        if k_final is not None:
            raise MatchingError(f"upsampling to k_final = {k_final} needs a square initial "
                                f"map, got ({k2}, {k1}); pass k to truncate it")
        k_final = k1
    elif k_final is None:
        k_final = min(evecs1.shape[1], evecs2.shape[1])
    else:
        k_final = check_count("k_final", k_final, k1, min(evecs1.shape[1], evecs2.shape[1]))
    Phi1 = np.ascontiguousarray(evecs1[:, :k1])
    Phi2 = np.ascontiguousarray(evecs2[:, :k2])
    if p2p_21 is not None:
        p2p_21 = check_point_map(p2p_21, n2, n1).copy()
    if p2p_12 is not None:
        p2p_12 = check_point_map(p2p_12, n1, n2).copy()
    D1 = _check_geodesics("1", geodesics1, n1)
    D2 = _check_geodesics("2", geodesics2, n2)

    # Geodesics (the expensive setup), then per-mesh data and the initial maps.
    S1, S2, t_geo = _geodesic_sides(V1, F1, mass1, D1, V2, F2, mass2, D2, geodesic_method)
    if fmap_12 is not None:
        C12 = fmap_12[:k2, :k1]
        C21 = fmap_21[:k1, :k2] if fmap_21 is not None else C12.T
    else:
        C12 = p2p_to_fmap(p2p_21, Phi1, Phi2, mass2)
        C21 = C12.T
    if p2p_21 is None:
        p2p_21 = fmap_to_p2p(C12, Phi1, Phi2)
    if p2p_12 is None:
        p2p_12 = fmap_to_p2p(C21, Phi2, Phi1)
    t_setup = time.perf_counter() - t_start - t_geo

    history = [_iteration_stats(0, p2p_21, p2p_12, S1, S2, 0.0, (0, 0, 0))]
    # 0: bidirectional spectral upsampling k → k_final (no-op when k_final == k).
    t_up = time.perf_counter()
    if k_final > k1:
        p2p_21, p2p_12 = _upsample(p2p_21, p2p_12, evecs1, evecs2, mass1, mass2, k1, k_final,
                                   upsample_step)
        k1 = k2 = k_final
        Phi1 = np.ascontiguousarray(evecs1[:, :k1])
        Phi2 = np.ascontiguousarray(evecs2[:, :k2])
        upsampled = _iteration_stats(0, p2p_21, p2p_12, S1, S2, time.perf_counter() - t_up,
                                     (0, 0, 0))
    else:
        upsampled = None
    t_up = time.perf_counter() - t_up

    iterator = range(1, n_iter + 1)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="bcicp", unit="it")
    t_iter = time.perf_counter()
    for it in iterator:
        t0 = time.perf_counter()
        # 1–2: consistent functional maps, joint nearest neighbours.
        C12 = p2p_to_fmap(p2p_21, Phi1, Phi2, mass2)
        C21 = p2p_to_fmap(p2p_12, Phi2, Phi1, mass1)
        C12, C21 = consistent_fmaps(C12, C21)
        p2p_21, p2p_12 = joint_nearest_neighbors(C12, C21, Phi1, Phi2)
        # 3: spatial repairs of each direction, each using the other as its inverse.
        p2p_21, p2p_12, counts = _repair_both(p2p_21, p2p_12, S1, S2, opts)
        history.append(_iteration_stats(it, p2p_21, p2p_12, S1, S2,
                                        time.perf_counter() - t0, counts))
    t_iter = time.perf_counter() - t_iter

    timings = {"geodesics": t_geo, "setup": t_setup, "upsampling": t_up,
               "iterations": t_iter, "total": time.perf_counter() - t_start}
    return BCICPResult(fmap_12=p2p_to_fmap(p2p_21, Phi1, Phi2, mass2),
                       fmap_21=p2p_to_fmap(p2p_12, Phi2, Phi1, mass1),
                       p2p_21=p2p_21, p2p_12=p2p_12, history=history, timings=timings,
                       upsampled=upsampled)


def _upsample(p2p_21: np.ndarray, p2p_12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray,
              mass1: np.ndarray, mass2: np.ndarray, k: int, k_final: int, step: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """Bidirectional spectral upsampling k → k_final (module docstring, step 0)."""
    while k < k_final:
        k = min(k + step, k_final)
        Phi1, Phi2 = evecs1[:, :k], evecs2[:, :k]
        C12 = p2p_to_fmap(p2p_21, Phi1, Phi2, mass2)
        C21 = p2p_to_fmap(p2p_12, Phi2, Phi1, mass1)
        p2p_21, p2p_12 = joint_nearest_neighbors(C12, C21, Phi1, Phi2)
    return p2p_21, p2p_12


def _iteration_stats(it: int, p2p_21: np.ndarray, p2p_12: np.ndarray, S1: _Side, S2: _Side,
                     seconds: float, counts: tuple[int, int, int]) -> BCICPIteration:
    n1, n2 = S1.n, S2.n
    rt1 = p2p_21[p2p_12]
    rt2 = p2p_12[p2p_21]
    err = 0.5 * (S1.D[np.arange(n1), rt1].mean() / np.sqrt(S1.area)
                 + S2.D[np.arange(n2), rt2].mean() / np.sqrt(S2.area))
    flip = 0.5 * (_flip_fraction(p2p_12, S1, S2) + _flip_fraction(p2p_21, S2, S1))
    return BCICPIteration(
        iteration=it, coverage_12=coverage(p2p_12, n2), coverage_21=coverage(p2p_21, n1),
        # mean of the two one-sided round-trip fractions (shape 1's, then shape 2's)
        bijectivity=0.5 * (bijectivity(p2p_12, p2p_21) + bijectivity(p2p_21, p2p_12)),
        roundtrip_error=float(err), flipped_fraction=flip,
        n_continuity_repaired=int(counts[0]), n_orientation_repaired=int(counts[1]),
        n_coverage_repaired=int(counts[2]), seconds=seconds)


def _flip_fraction(p2p: np.ndarray, src: _Side, tgt: _Side) -> float:
    orient = image_orientation(tgt.V, tgt.normals, src.F, p2p)
    return float(np.mean(_dominant_sign(orient) * orient < 0))
