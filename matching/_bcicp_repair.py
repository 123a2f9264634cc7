r"""The spatial repairs of BCICP (step 3 of :mod:`matching.bcicp`), one direction at a time.

A direction is a point map ``p2p`` (n_s,) from a source to a target mesh, with the other
direction ``p2p_back`` (n_t,) as its inverse, on the per-mesh data of :class:`_Side` (dense
geodesic matrices D_s (n_s × n_s), D_t (n_t × n_t), mean edge lengths h_s, h_t), and
s = sqrt(area_t / area_s). :func:`_bad_vertices` marks the vertices to re-map: those cut off by
discontinuous edges (an edge whose image is longer than ``continuity_threshold`` ·
max(s · |ab|, h_t)) in small pieces, those most of whose edges are discontinuous and, with
``orientation``, those whose triangles are mapped with a locally flipped orientation;
:func:`_remap_from_boundary` re-maps them layer by layer from the trusted vertices, sending b to
the target vertex y that minimises the stress Σ_j (D_t(y, T(j)) − s D_s(b, j))² / (|J| h_t²)
over b's trusted 2-ring neighbours j (plus the coverage, orientation and inverse-map terms);
:func:`_repair_coverage` then moves shared-image vertices onto nearby uncovered target vertices.
Everything is vectorised: the stress cost of r vertices against all n_t candidates is a sparse
(r × n_t) @ dense (n_t × n_t) product, the orientation test two (· × 3) @ (3 × n_t) products,
the coverage candidates a gather over the sparse pairs of target vertices within the move radius
and the conflicts of a coverage round three ``np.unique`` calls; the Python loops run over
boundary layers and coverage rounds, never over vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from matching.errors import MatchingError
from matching.orientation import image_orientation, vertex_normals
from matching.validation import check_count, check_nonnegative
from simplify.operators import edge_adjacency, mesh_edges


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
    fraction, dominant sign).

    *Continuity*: a mesh edge (a, b) of the source is discontinuous when its image is farther
    than ``threshold · max(s · |ab|, h_target)`` on the target (s = ``scale``, the sqrt of the
    area ratio, h = mean edge length). Removing those edges splits the source into connected
    pieces; vertices outside the largest piece, in pieces of at most
    ``max_component_fraction · n`` vertices (*outlier components*, e.g. a patch mapped to the
    symmetric side), and vertices most of whose edges are discontinuous, are "bad".
    *Orientation* (``orientation=True``): a source triangle (a, b, c) whose image
    (T(a), T(b), T(c)) is oriented against the target's vertex normals — relative to the
    dominant orientation of the whole map, so that a globally reversed convention is tolerated —
    is flipped; vertices with at least two flipped triangles, making at least a third of their
    non-degenerate ones, are "bad" too (an image swap of two adjacent vertices flips two of each
    one's triangles and breaks no edge).
    """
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
    """Re-map the ``bad`` vertices layer by layer from the trusted ones.

    The bad vertices are re-mapped from the boundary inwards, those with the most trusted
    neighbours first. A vertex b is sent to the target vertex y minimising the
    distance-preservation (stress) residual with respect to its trusted 2-ring neighbours j,
    Σ_j (D_t(y, T(j)) − s D_s(b, j))² / (|J| h_t²) (:func:`_stress_cost`), plus
    ``coverage_weight`` when y is already the image of a trusted vertex (which breaks the mirror
    ambiguity of a one-sided stencil in favour of the hole) and, with ``orientation``,
    ``orientation_weight`` × the fraction of b's triangles that y would flip, minus
    ``inverse_weight`` when the other direction maps y back to b. Unlike the geodesic median
    (sum of distances), the stress extrapolates the neighbours' displacement into a hole instead
    of collapsing it onto its rim.
    """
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

    While target vertices are not hit, a source vertex x that shares its image with another
    source vertex is moved to an uncovered target vertex y at most ``radius`` away from its
    image (``coverage_radius · h_target``), choosing per y the x whose stress increases least (a
    bonus favours x = the inverse map's partner of y), and accepting the move when the stress
    increase is at most ``slack``. Each round moves at most one preimage away from any shared
    image, so no covered vertex becomes uncovered: this step only ever raises the coverage.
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


def _repair_both(p2p_21: np.ndarray, p2p_12: np.ndarray, S1: _Side, S2: _Side,
                 opts: dict) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]]:
    """One repair pass of both directions (1 → 2 first, then 2 → 1 against the repaired one)."""
    scale_12 = np.sqrt(S2.area / S1.area)           # multiplies shape-1 lengths onto shape 2
    p2p_12, a1, b1, c1 = _repair_direction(p2p_12, p2p_21, S1, S2, scale_12, opts)
    p2p_21, a2, b2, c2 = _repair_direction(p2p_21, p2p_12, S2, S1, 1.0 / scale_12, opts)
    return p2p_21, p2p_12, (a1 + a2, b1 + b2, c1 + c2)

