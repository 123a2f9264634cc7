"""Compiled kernels of the greedy edge-collapse engine (see ``docs/METHOD.md`` §2–§4).

All state lives in the arrays of a :class:`State` namedtuple so that the Python driver
(:mod:`simplify.engine`) can run the reduction in chunks (for a progress bar) and grow the
adjacency capacity between chunks. Every index that reaches these kernels has been validated by
:func:`simplify.validation.validate_mesh` and by the driver; the kernels do not re-check bounds.

Notation: edge (a, b), a kept and b removed; α ∈ [0, 1] the placement on the segment,
x = (1−α) x_a + α x_b; H = {a, b} ∪ N(a) ∪ N(b) the closed 1-ring of the edge; O the faces
touching a or b (the only faces a collapse changes).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from simplify._geometry import face_area, face_cot_weights

COST_SPECTRAL = 0
COST_QEM = 1
COST_EDGE_LENGTH = 2

PLACEMENT_OPTIMAL = 0
PLACEMENT_MIDPOINT = 1
PLACEMENT_QUADRIC = 2  # spectral cost only: the parabola samples plus the QEM minimiser (ours)

STATUS_CHUNK_DONE = 0
STATUS_TARGET_REACHED = 1
STATUS_NO_VALID_COLLAPSE = 2
STATUS_NEED_CAPACITY = 3

# Counter slots (State.counters).
C_TIME = 0  # collapse clock: number of collapses so far
C_ALIVE = 1  # number of live vertices
C_HEAP = 2  # heap size
C_REEVAL = 3  # stale candidates re-evaluated on pop
C_REJECT = 4  # evaluations that found no valid placement
C_REJECT_LINK = 5
C_REJECT_BOUNDARY = 6
C_REJECT_GEOMETRY = 7
C_REJECT_COMPONENT = 8
N_COUNTERS = 9

# A collapse may not create a triangle whose quality q = 4√3 A / (ℓ1² + ℓ2² + ℓ3²) (1 for an
# equilateral triangle) is below this, unless it does not lower an already worse quality.
# Below ~1e-3 the cotangent weights exceed ~10³ and the Laplacian becomes ill-conditioned.
MIN_TRIANGLE_QUALITY = 1e-3
# Rotating a face normal by more than 90° is a flip.
MIN_NORMAL_COSINE = 0.0
# Parabola vertex accepted only strictly inside (lo, hi) and this far from 1/2.
ALPHA_LO = 0.005
ALPHA_HI = 0.995
ALPHA_MID_GAP = 1e-3
# Weight of the QEM boundary-constraint planes, relative to the squared boundary edge length.
QEM_BOUNDARY_WEIGHT = 10.0

State = namedtuple(
    "State",
    [
        "X",  # (n + 1, 3) positions (unit area); row n holds the candidate position
        "F",  # (f, 3) faces; b is replaced by a in place on collapse
        "face_alive",  # (f,) bool
        "vf",  # (n, capf) incident faces of each vertex
        "vfc",  # (n,) number of incident faces
        "ve",  # (n, cape) incident edges
        "vec",  # (n,)
        "e_uv",  # (E, 2) edge endpoints
        "e_alive",  # (E,) bool
        "e_cost",  # (E,) queue key (inf: invalid)
        "e_alpha",  # (E,) placement on the segment, used for P
        "e_pos",  # (E, 3) placement position
        "e_time",  # (E,) collapse clock when evaluated
        "heap",  # (E,) edge ids, binary min-heap on e_cost
        "hpos",  # (E,) position in heap or -1
        "rev",  # (n,) collapse clock of the last change in the vertex's neighbourhood
        "v_alive",  # (n,) bool
        "boundary",  # (n,) bool
        "comp",  # (n,) connected component label
        "comp_size",  # (c,) live vertices per component
        "PF",  # (n + 1, K) restricted eigenvectors P F; row n: the candidate merged row
        "PZ",  # (n + 1, K) restricted P Z, Z = M⁻¹ L F; row n: the candidate merged row
        "LPF",  # (n, K) current L̃ (P F)
        "mass",  # (n,) current M̃ diagonal
        "Ev",  # (n,) current per-vertex energy E_v
        "rho",  # (n,) fine mass represented by each coarse vertex (Σ M over its cluster)
        "mass_weight",  # (1,) μ of the optional mass-preservation term (0: the paper's cost)
        "Q",  # (n, 10) quadrics (QEM cost)
        "group",  # (n,) merge-tree node of each live vertex
        "tree_child",  # (n, 2) children of internal merge-tree node n + t
        "tree_weight",  # (n, 2) weights (1−α, α) of those children
        "counters",  # (N_COUNTERS,) int64
        "params",  # (4,) int64: cost, placement, min component size, eager radius
    ],
)

Scratch = namedtuple(
    "Scratch",
    [
        "loc",  # (n,) local index in H, or -1 (kept all -1 between calls)
        "H",  # (h,) closed 1-ring vertex ids
        "flag",  # (h,) bit 1: neighbour of a, bit 2: neighbour of b
        "O",  # (o,) faces touching a or b
        "NF",  # (o, 3) new faces (b replaced by a)
        "base",  # (h, K) L̃PF rows with the contributions of O removed
        "bmass",  # (h,)
        "cur",  # (h, K)
        "cmass",  # (h,)
        "acc",  # (K,)
        "prep",  # (4,) int64: nH, nO, nNF, number of faces on the edge
        "tmp",  # (5, 3) geometry work array
        "costs",  # (3,) ΔE at α = 0, ½, 1
        "q",  # (10,) summed quadric
    ],
)

REASON_LINK = -1
REASON_BOUNDARY = -2
REASON_COMPONENT = -3


def make_scratch(n: int, capf: int, k: int) -> Scratch:
    """Work arrays for a mesh of n vertices (plus the candidate row) and K columns."""
    hmax = 2 * capf + 8
    omax = 2 * capf
    return Scratch(
        loc=np.full(n + 1, -1, dtype=np.int64),
        H=np.empty(hmax, dtype=np.int64),
        flag=np.empty(hmax, dtype=np.int64),
        O=np.empty(omax, dtype=np.int64),
        NF=np.empty((omax, 3), dtype=np.int64),
        base=np.empty((hmax, k)),
        bmass=np.empty(hmax),
        cur=np.empty((hmax, k)),
        cmass=np.empty(hmax),
        acc=np.empty(k),
        prep=np.zeros(4, dtype=np.int64),
        tmp=np.zeros((5, 3)),
        costs=np.zeros(3),
        q=np.zeros(10),
    )


# ----------------------------------------------------------------------------------------------
# Indexed binary min-heap over edge ids, keyed by e_cost (ties broken by edge id).


@njit(cache=True, inline="always")
def _less(key, e1, e2):
    k1 = key[e1]
    k2 = key[e2]
    return k1 < k2 or (k1 == k2 and e1 < e2)


@njit(cache=True)
def _sift_up(heap, hpos, key, i):
    e = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        q = heap[p]
        if _less(key, e, q):
            heap[i] = q
            hpos[q] = i
            i = p
        else:
            break
    heap[i] = e
    hpos[e] = i


@njit(cache=True)
def _sift_down(heap, hpos, key, size, i):
    e = heap[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _less(key, heap[c + 1], heap[c]):
            c += 1
        q = heap[c]
        if _less(key, q, e):
            heap[i] = q
            hpos[q] = i
            i = c
        else:
            break
    heap[i] = e
    hpos[e] = i


@njit(cache=True)
def heap_build(heap, hpos, key, size):
    """Heap of the edges 0..size-1 keyed by ``key``."""
    for i in range(size):
        heap[i] = i
        hpos[i] = i
    heap_build_from(heap, hpos, key, size)


@njit(cache=True)
def _heap_fix(heap, hpos, key, size, e):
    i = hpos[e]
    _sift_up(heap, hpos, key, i)
    _sift_down(heap, hpos, key, size, hpos[e])


@njit(cache=True)
def _heap_remove(heap, hpos, key, size, e):
    """Remove edge e from the heap; returns the new size."""
    i = hpos[e]
    if i < 0:
        return size
    last = heap[size - 1]
    size -= 1
    hpos[e] = -1
    if i < size:
        heap[i] = last
        hpos[last] = i
        _sift_up(heap, hpos, key, i)
        _sift_down(heap, hpos, key, size, hpos[last])
    return size


# ----------------------------------------------------------------------------------------------
# Geometry helpers. Hot helpers take plain arrays: reading a field of a numba namedtuple costs a
# reference-count round trip, which dominated the evaluation time when done per vertex.


@njit(cache=True, inline="always")
def _normal(X, i, j, k, out):
    ux = X[j, 0] - X[i, 0]
    uy = X[j, 1] - X[i, 1]
    uz = X[j, 2] - X[i, 2]
    vx = X[k, 0] - X[i, 0]
    vy = X[k, 1] - X[i, 1]
    vz = X[k, 2] - X[i, 2]
    out[0] = uy * vz - uz * vy
    out[1] = uz * vx - ux * vz
    out[2] = ux * vy - uy * vx


@njit(cache=True, inline="always", error_model="numpy")
def _quality(X, i, j, k):
    """4√3 A / Σℓ²: 1 for equilateral, 0 for degenerate."""
    l2 = 0.0
    for d in range(3):
        l2 += (X[j, d] - X[i, d]) ** 2 + (X[k, d] - X[j, d]) ** 2 + (X[i, d] - X[k, d]) ** 2
    if l2 <= 0.0:
        return 0.0
    return 4.0 * np.sqrt(3.0) * face_area(X, i, j, k) / l2


@njit(cache=True, error_model="numpy")
def _geometry_valid(a, b, X, F, O, nO, NF, tmp):
    """No face of the collapse (a, b) → X[cand] flips its normal or becomes degenerate.

    NF holds the new faces with a and b replaced by the candidate row; ``tmp`` is (5, 3) work.
    """
    n_old = tmp[0]
    n_new = tmp[1]
    fi = 0
    for o in range(nO):
        f = O[o]
        f0 = F[f, 0]
        f1 = F[f, 1]
        f2 = F[f, 2]
        has_a = f0 == a or f1 == a or f2 == a
        has_b = f0 == b or f1 == b or f2 == b
        if has_a and has_b:
            continue
        g0 = NF[fi, 0]
        g1 = NF[fi, 1]
        g2 = NF[fi, 2]
        fi += 1
        _normal(X, f0, f1, f2, n_old)
        _normal(X, g0, g1, g2, n_new)
        dot = n_old[0] * n_new[0] + n_old[1] * n_new[1] + n_old[2] * n_new[2]
        no = np.sqrt(n_old[0] ** 2 + n_old[1] ** 2 + n_old[2] ** 2)
        nn = np.sqrt(n_new[0] ** 2 + n_new[1] ** 2 + n_new[2] ** 2)
        if nn <= 0.0 or dot <= MIN_NORMAL_COSINE * no * nn:
            return False
        q_new = _quality(X, g0, g1, g2)
        if q_new < MIN_TRIANGLE_QUALITY and q_new < _quality(X, f0, f1, f2):
            return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _add_face_contributions(PF, X, i0, i1, i2, OUT, MASS, l0, l1, l2, sign):
    """Add sign × (face (i0, i1, i2)'s part of L̃·PF) to OUT rows l0..l2 and sign × area/3
    to MASS[l0..l2]."""
    w12, w20, w01 = face_cot_weights(X, i0, i1, i2)
    sw12 = sign * w12
    sw20 = sign * w20
    sw01 = sign * w01
    for k in range(PF.shape[1]):
        r0 = PF[i0, k]
        r1 = PF[i1, k]
        r2 = PF[i2, k]
        d12 = sw12 * (r1 - r2)
        d20 = sw20 * (r2 - r0)
        d01 = sw01 * (r0 - r1)
        OUT[l0, k] += d01 - d20
        OUT[l1, k] += d12 - d01
        OUT[l2, k] += d20 - d12
    dm = sign * face_area(X, i0, i1, i2) / 3.0
    MASS[l0] += dm
    MASS[l1] += dm
    MASS[l2] += dm


@njit(cache=True, inline="always")
def _add_vertex(loc, H, flag, nh, v, bit):
    h = loc[v]
    if h < 0:
        h = nh
        H[h] = v
        flag[h] = 0
        loc[v] = h
        nh += 1
    flag[h] |= bit
    return nh


@njit(cache=True)
def _gather(a, b, cand, F, vf, vfc, loc, H, flag, O, NF, prep):
    """Gather H, O and the new faces of collapsing (a, b), with a and b replaced by ``cand``
    (the scratch row of X, PF and PZ that holds the candidate position and merged rows).

    Marks ``loc`` for H (release with :func:`_release`). Sets prep = (nH, nO, nNF, n_edge_faces)
    and returns the number of common neighbours of a and b.
    """
    nh = 0
    nh = _add_vertex(loc, H, flag, nh, a, 0)
    nh = _add_vertex(loc, H, flag, nh, b, 0)
    nO = 0
    n_edge_faces = 0
    for i in range(vfc[a]):
        f = vf[a, i]
        O[nO] = f
        nO += 1
        for c in range(3):
            v = F[f, c]
            if v == b:
                n_edge_faces += 1
            elif v != a:
                nh = _add_vertex(loc, H, flag, nh, v, 1)
    for i in range(vfc[b]):
        f = vf[b, i]
        has_a = False
        for c in range(3):
            v = F[f, c]
            if v == a:
                has_a = True
            elif v != b:
                nh = _add_vertex(loc, H, flag, nh, v, 2)
        if not has_a:
            O[nO] = f
            nO += 1
    nNF = 0
    for o in range(nO):
        f = O[o]
        f0 = F[f, 0]
        f1 = F[f, 1]
        f2 = F[f, 2]
        if (f0 == a or f1 == a or f2 == a) and (f0 == b or f1 == b or f2 == b):
            continue
        NF[nNF, 0] = cand if (f0 == a or f0 == b) else f0
        NF[nNF, 1] = cand if (f1 == a or f1 == b) else f1
        NF[nNF, 2] = cand if (f2 == a or f2 == b) else f2
        nNF += 1
    common = 0
    for h in range(2, nh):
        if flag[h] == 3:
            common += 1
    loc[cand] = 0  # the candidate row stands for a
    prep[0] = nh
    prep[1] = nO
    prep[2] = nNF
    prep[3] = n_edge_faces
    return common


@njit(cache=True, inline="always")
def _release(loc, H, nh, cand):
    for h in range(nh):
        loc[H[h]] = -1
    loc[cand] = -1


@njit(cache=True, error_model="numpy")
def _spectral_base(X, F, PF, LPF, mass, Ev, rho, mu, loc, H, nh, O, nO, base, bmass):
    """L̃PF rows and masses of H with every face of O taken out; returns Σ_{v∈H} E_v
    (+ μ Σ_{v∈H} T_v with the mass term T_v of :func:`_mass_term`).

    All faces of a (H[0]) are in O, so its row is exactly zero (set so, not left as rounding
    residue).
    """
    K = PF.shape[1]
    eold = 0.0
    for h in range(nh):
        v = H[h]
        for k in range(K):
            base[h, k] = LPF[v, k]
        bmass[h] = mass[v]
        eold += Ev[v]
        if mu > 0.0:
            eold += mu * _mass_term(mass[v], rho[v], PF, v)
    for o in range(nO):
        f = O[o]
        i0 = F[f, 0]
        i1 = F[f, 1]
        i2 = F[f, 2]
        _add_face_contributions(PF, X, i0, i1, i2, base, bmass, loc[i0], loc[i1], loc[i2], -1.0)
    for k in range(K):
        base[0, k] = 0.0
    bmass[0] = 0.0
    return eold


@njit(cache=True, inline="always")
def _sq_norm(A, v):
    """‖A[v]‖² with four partial sums (see :func:`_row_energy`)."""
    K = A.shape[1]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    k = 0
    while k + 4 <= K:
        s0 += A[v, k] * A[v, k]
        s1 += A[v, k + 1] * A[v, k + 1]
        s2 += A[v, k + 2] * A[v, k + 2]
        s3 += A[v, k + 3] * A[v, k + 3]
        k += 4
    while k < K:
        s0 += A[v, k] * A[v, k]
        k += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, error_model="numpy", inline="always")
def _mass_term(m, r, PF, v):
    """T_v = (M̃_v − ρ_v)² ‖PF_v‖⁴ (ours, optional).

    With C = Φ̃ᵀM̃PΦ and PΦ ≈ in the span of Φ̃, CᵀC − I ≈ Σ_v (M̃_v − ρ_v) p_v p_vᵀ, where ρ_v is
    the fine mass merged into v (the quadrature that makes (PΦ)ᵀ diag(ρ) (PΦ) ≈ I). Dropping
    the cross terms between vertices (the rows p_v are nearly orthogonal), ‖CᵀC − I‖²_F ≈ Σ_v T_v:
    a local surrogate of the orthogonality norm ‖C‖_D² that the paper's E does not see (E only
    bounds ‖C‖_L).
    """
    s = _sq_norm(PF, v)
    d = m - r
    return d * d * s * s


@njit(cache=True, error_model="numpy", inline="always")
def _row_energy(m, PZ, v, OUT, h):
    """m ‖PZ[v] − OUT[h]/m‖²."""
    # Four partial sums in a fixed order: vectorisable without fastmath, so the result does
    # not depend on how the compiler inlined or vectorised the caller (bit-reproducibility).
    inv = 1.0 / m
    K = PZ.shape[1]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    k = 0
    while k + 4 <= K:
        r0 = PZ[v, k] - OUT[h, k] * inv
        r1 = PZ[v, k + 1] - OUT[h, k + 1] * inv
        r2 = PZ[v, k + 2] - OUT[h, k + 2] * inv
        r3 = PZ[v, k + 3] - OUT[h, k + 3] * inv
        s0 += r0 * r0
        s1 += r1 * r1
        s2 += r2 * r2
        s3 += r3 * r3
        k += 4
    while k < K:
        r0 = PZ[v, k] - OUT[h, k] * inv
        s0 += r0 * r0
        k += 1
    return m * ((s0 + s1) + (s2 + s3))


@njit(cache=True, error_model="numpy")
def _spectral_delta(a, b, alpha, X, PF, PZ, rho, mu, H, nh, loc, NF, nNF, base, bmass, cur,
                    cmass, eold):
    """ΔE of collapsing (a, b) with placement α at the position in X[cand] (after _gather
    and _spectral_base)."""
    K = PF.shape[1]
    cand = PF.shape[0] - 1
    for k in range(K):
        PF[cand, k] = (1.0 - alpha) * PF[a, k] + alpha * PF[b, k]
        PZ[cand, k] = (1.0 - alpha) * PZ[a, k] + alpha * PZ[b, k]
    for h in range(nh):
        for k in range(K):
            cur[h, k] = base[h, k]
        cmass[h] = bmass[h]
    for j in range(nNF):
        i0 = NF[j, 0]
        i1 = NF[j, 1]
        i2 = NF[j, 2]
        _add_face_contributions(PF, X, i0, i1, i2, cur, cmass, loc[i0], loc[i1], loc[i2], 1.0)
    enew = 0.0
    for h in range(nh):
        if h == 1:  # b disappears
            continue
        m = cmass[h]
        if m <= 0.0:
            return np.inf
        v = cand if h == 0 else H[h]
        enew += _row_energy(m, PZ, v, cur, h)
        if mu > 0.0:
            r = rho[a] + rho[b] if h == 0 else rho[v]
            enew += mu * _mass_term(m, r, PF, v)
    return enew - eold


@njit(cache=True, inline="always")
def _qem_cost(q, x):
    X0 = x[0]
    X1 = x[1]
    X2 = x[2]
    c = (q[0] * X0 * X0 + 2.0 * q[1] * X0 * X1 + 2.0 * q[2] * X0 * X2 + 2.0 * q[3] * X0
         + q[4] * X1 * X1 + 2.0 * q[5] * X1 * X2 + 2.0 * q[6] * X1
         + q[7] * X2 * X2 + 2.0 * q[8] * X2 + q[9])
    return max(c, 0.0)


@njit(cache=True, inline="always")
def _qem_optimum(q, out):
    """Minimiser of the quadric into out; False if the 3×3 system is near-singular."""
    a00 = q[0]
    a01 = q[1]
    a02 = q[2]
    a11 = q[4]
    a12 = q[5]
    a22 = q[7]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    tr = a00 + a11 + a22
    if tr <= 0.0 or abs(det) <= 1e-10 * tr * tr * tr:
        return False
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    b0 = -q[3]
    b1 = -q[6]
    b2 = -q[8]
    out[0] = (c00 * b0 + c01 * b1 + c02 * b2) / det
    out[1] = (c01 * b0 + c11 * b1 + c12 * b2) / det
    out[2] = (c02 * b0 + c12 * b1 + c22 * b2) / det
    return True


@njit(cache=True, inline="always")
def _lerp(X, a, b, alpha, c):
    """X[c] = (1−α) X[a] + α X[b]."""
    for d in range(3):
        X[c, d] = (1.0 - alpha) * X[a, d] + alpha * X[b, d]


@njit(cache=True, inline="always", error_model="numpy")
def _segment_parameter(X, a, b, c):
    """Parameter of X[c] projected on the segment [X[a], X[b]], clamped to [0, 1]."""
    num = 0.0
    den = 0.0
    for d in range(3):
        seg = X[b, d] - X[a, d]
        num += (X[c, d] - X[a, d]) * seg
        den += seg * seg
    return min(max(num / den, 0.0), 1.0) if den > 0.0 else 0.5


@njit(cache=True, inline="always")
def _copy3(X, src, out):
    out[0] = X[src, 0]
    out[1] = X[src, 1]
    out[2] = X[src, 2]


@njit(cache=True, error_model="numpy")
def _evaluate(S, W, a, b, out_x):
    """Cost and placement of collapsing b into a: returns (cost, α, reason) and writes the
    position to out_x. cost is inf and reason < 1 (0 for geometry) when invalid."""
    X = S.X
    F = S.F
    PF = S.PF
    PZ = S.PZ
    loc = W.loc
    H = W.H
    O = W.O
    NF = W.NF
    prep = W.prep
    tmp = W.tmp
    params = S.params
    cand = X.shape[0] - 1
    common = _gather(a, b, cand, F, S.vf, S.vfc, loc, H, W.flag, O, NF, prep)
    nh = prep[0]
    nO = prep[1]
    nNF = prep[2]
    n_edge_faces = prep[3]
    reason = 1
    if n_edge_faces == 0 or common != n_edge_faces or nNF == 0:
        reason = REASON_LINK
    elif S.boundary[a] and S.boundary[b] and n_edge_faces == 2:
        reason = REASON_BOUNDARY
    elif S.comp_size[S.comp[a]] <= params[2]:
        reason = REASON_COMPONENT
    best = np.inf
    best_alpha = 0.5
    _lerp(X, a, b, 0.5, cand)
    _copy3(X, cand, out_x)
    cost_kind = params[0]
    placement = params[1]
    if reason == 1 and cost_kind == COST_SPECTRAL:
        mu = S.mass_weight[0]
        rho = S.rho
        eold = _spectral_base(X, F, PF, S.LPF, S.mass, S.Ev, rho, mu, loc, H, nh, O, nO,
                              W.base, W.bmass)
        costs = W.costs
        n_alpha = 1 if placement == PLACEMENT_MIDPOINT else 3
        for i in range(3):
            costs[i] = np.inf
        for i in range(n_alpha + 1):
            if i < n_alpha:
                alpha = 0.5 if n_alpha == 1 else 0.5 * i
            else:
                # Vertex of the parabola through the three samples, when it is a minimum
                # strictly inside the segment and distinct from the midpoint.
                if n_alpha != 3 or not np.isfinite(costs[0] + costs[1] + costs[2]):
                    break
                denom = 4.0 * (costs[0] - 2.0 * costs[1] + costs[2])
                if denom <= 0.0:
                    break
                alpha = (3.0 * costs[0] - 4.0 * costs[1] + costs[2]) / denom
                if not (ALPHA_LO < alpha < ALPHA_HI and abs(alpha - 0.5) > ALPHA_MID_GAP):
                    break
            _lerp(X, a, b, alpha, cand)
            if _geometry_valid(a, b, X, F, O, nO, NF, tmp):
                c = _spectral_delta(a, b, alpha, X, PF, PZ, rho, mu, H, nh, loc, NF, nNF,
                                    W.base, W.bmass, W.cur, W.cmass, eold)
                if i < 3:
                    costs[i] = c
                if c < best:
                    best = c
                    best_alpha = alpha
                    _copy3(X, cand, out_x)
        if placement == PLACEMENT_QUADRIC:
            # Off-segment candidate: the quadric minimiser keeps the surface where segment
            # placements cut convex regions inward (area loss); P uses its projection on the
            # segment, as for the QEM cost.
            q = W.q
            for j in range(10):
                q[j] = S.Q[a, j] + S.Q[b, j]
            if _qem_optimum(q, tmp[0]):
                for d in range(3):
                    X[cand, d] = tmp[0, d]
                alpha = _segment_parameter(X, a, b, cand)
                if _geometry_valid(a, b, X, F, O, nO, NF, tmp):
                    c = _spectral_delta(a, b, alpha, X, PF, PZ, rho, mu, H, nh, loc, NF, nNF,
                                        W.base, W.bmass, W.cur, W.cmass, eold)
                    if c < best:
                        best = c
                        best_alpha = alpha
                        _copy3(X, cand, out_x)
    elif reason == 1 and cost_kind == COST_QEM:
        q = W.q
        for j in range(10):
            q[j] = S.Q[a, j] + S.Q[b, j]
        used_optimum = False
        if placement == PLACEMENT_OPTIMAL and _qem_optimum(q, tmp[0]):
            for d in range(3):
                X[cand, d] = tmp[0, d]
            if _geometry_valid(a, b, X, F, O, nO, NF, tmp):
                best = _qem_cost(q, X[cand])
                _copy3(X, cand, out_x)
                used_optimum = True
        if not used_optimum:
            _lerp(X, a, b, 0.5, cand)
            if _geometry_valid(a, b, X, F, O, nO, NF, tmp):
                best = _qem_cost(q, X[cand])
                _copy3(X, cand, out_x)
        if used_optimum:
            # P uses the optimum's parameter projected on the segment.
            for d in range(3):
                X[cand, d] = out_x[d]
            best_alpha = _segment_parameter(X, a, b, cand)
    elif reason == 1:
        if _geometry_valid(a, b, X, F, O, nO, NF, tmp):
            s = 0.0
            for d in range(3):
                s += (X[a, d] - X[b, d]) ** 2
            best = np.sqrt(s)
    _release(loc, H, nh, cand)
    if reason == 1 and not np.isfinite(best):
        reason = 0
    return best, best_alpha, reason


@njit(cache=True)
def _count_rejection(counters, reason):
    counters[C_REJECT] += 1
    if reason == REASON_LINK:
        counters[C_REJECT_LINK] += 1
    elif reason == REASON_BOUNDARY:
        counters[C_REJECT_BOUNDARY] += 1
    elif reason == REASON_COMPONENT:
        counters[C_REJECT_COMPONENT] += 1
    else:
        counters[C_REJECT_GEOMETRY] += 1


@njit(cache=True)
def evaluate_edge(S, W, e):
    """Evaluate candidate edge e: set e_cost (inf if invalid), e_alpha, e_pos, e_time."""
    cost, alpha, reason = _evaluate(S, W, S.e_uv[e, 0], S.e_uv[e, 1], S.e_pos[e])
    if reason != 1:
        _count_rejection(S.counters, reason)
    S.e_cost[e] = cost
    S.e_alpha[e] = alpha
    S.e_time[e] = S.counters[C_TIME]


@njit(cache=True, error_model="numpy")
def delta_at(S, W, a, b, alpha):
    """Spectral ΔE of collapsing (a, b) at placement α (inf if topologically or geometrically
    invalid). For tests and diagnostics."""
    X = S.X
    cand = X.shape[0] - 1
    common = _gather(a, b, cand, S.F, S.vf, S.vfc, W.loc, W.H, W.flag, W.O, W.NF, W.prep)
    nh = W.prep[0]
    _lerp(X, a, b, alpha, cand)
    out = np.inf
    ok = W.prep[3] > 0 and common == W.prep[3] and W.prep[2] > 0
    ok = ok and not (S.boundary[a] and S.boundary[b] and W.prep[3] == 2)
    if ok and _geometry_valid(a, b, X, S.F, W.O, W.prep[1], W.NF, W.tmp):
        mu = S.mass_weight[0]
        eold = _spectral_base(X, S.F, S.PF, S.LPF, S.mass, S.Ev, S.rho, mu, W.loc, W.H, nh,
                              W.O, W.prep[1], W.base, W.bmass)
        out = _spectral_delta(a, b, alpha, X, S.PF, S.PZ, S.rho, mu, W.H, nh, W.loc, W.NF,
                              W.prep[2], W.base, W.bmass, W.cur, W.cmass, eold)
    _release(W.loc, W.H, nh, cand)
    return out


# ----------------------------------------------------------------------------------------------
# Per-vertex quantities recomputed from scratch.


@njit(cache=True, error_model="numpy")
def _recompute_vertex(v, X, F, vf, vfc, PF, PZ, LPF, mass, Ev):
    """Exact L̃PF row, mass and E_v of vertex v from its incident faces."""
    K = PF.shape[1]
    for k in range(K):
        LPF[v, k] = 0.0
    m = 0.0
    for i in range(vfc[v]):
        f = vf[v, i]
        c = 0
        if F[f, 1] == v:
            c = 1
        elif F[f, 2] == v:
            c = 2
        i1 = F[f, (c + 1) % 3]
        i2 = F[f, (c + 2) % 3]
        # Corner v: its edges (v, i1), (v, i2) carry the half-cots at i2 and i1.
        w12, w20, w01 = face_cot_weights(X, v, i1, i2)
        for k in range(K):
            LPF[v, k] += w01 * (PF[v, k] - PF[i1, k]) + w20 * (PF[v, k] - PF[i2, k])
        m += face_area(X, v, i1, i2) / 3.0
    mass[v] = m
    Ev[v] = _row_energy(m, PZ, v, LPF, v) if m > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def init_spectral(S):
    """L̃PF, mass and Z = M⁻¹LF from the same per-vertex formula, so that E = 0 exactly."""
    K = S.PF.shape[1]
    for v in range(S.X.shape[0] - 1):
        _recompute_vertex(v, S.X, S.F, S.vf, S.vfc, S.PF, S.PZ, S.LPF, S.mass, S.Ev)
        for k in range(K):
            S.PZ[v, k] = S.LPF[v, k] / S.mass[v]
        S.Ev[v] = 0.0


@njit(cache=True, error_model="numpy")
def init_quadrics(S):
    """Area-weighted Garland–Heckbert face quadrics plus boundary-constraint planes."""
    F = S.F
    X = S.X
    Q = S.Q
    nrm = np.empty(3)
    for f in range(F.shape[0]):
        i0 = F[f, 0]
        _normal(X, i0, F[f, 1], F[f, 2], nrm)
        ln = np.sqrt(nrm[0] ** 2 + nrm[1] ** 2 + nrm[2] ** 2)
        if ln <= 0.0:
            continue
        nx = nrm[0] / ln
        ny = nrm[1] / ln
        nz = nrm[2] / ln
        d = -(nx * X[i0, 0] + ny * X[i0, 1] + nz * X[i0, 2])
        for c in range(3):
            _add_plane(Q, F[f, c], nx, ny, nz, d, 0.5 * ln)
    # Boundary edges: a plane through the edge, perpendicular to its face.
    for f in range(F.shape[0]):
        _normal(X, F[f, 0], F[f, 1], F[f, 2], nrm)
        for c in range(3):
            i = F[f, c]
            j = F[f, (c + 1) % 3]
            if not _is_boundary_edge(F, S.vf, S.vfc, i, j):
                continue
            ex = X[j, 0] - X[i, 0]
            ey = X[j, 1] - X[i, 1]
            ez = X[j, 2] - X[i, 2]
            mx = ey * nrm[2] - ez * nrm[1]
            my = ez * nrm[0] - ex * nrm[2]
            mz = ex * nrm[1] - ey * nrm[0]
            lm = np.sqrt(mx * mx + my * my + mz * mz)
            if lm <= 0.0:
                continue
            mx /= lm
            my /= lm
            mz /= lm
            d = -(mx * X[i, 0] + my * X[i, 1] + mz * X[i, 2])
            w = QEM_BOUNDARY_WEIGHT * (ex * ex + ey * ey + ez * ez)
            _add_plane(Q, i, mx, my, mz, d, w)
            _add_plane(Q, j, mx, my, mz, d, w)


@njit(cache=True, inline="always")
def _add_plane(Q, v, a, b, c, d, w):
    Q[v, 0] += w * a * a
    Q[v, 1] += w * a * b
    Q[v, 2] += w * a * c
    Q[v, 3] += w * a * d
    Q[v, 4] += w * b * b
    Q[v, 5] += w * b * c
    Q[v, 6] += w * b * d
    Q[v, 7] += w * c * c
    Q[v, 8] += w * c * d
    Q[v, 9] += w * d * d


@njit(cache=True, inline="always")
def _is_boundary_edge(F, vf, vfc, i, j):
    """True if the edge (i, j) has one face (counted among i's faces)."""
    count = 0
    for t in range(vfc[i]):
        f = vf[i, t]
        if F[f, 0] == j or F[f, 1] == j or F[f, 2] == j:
            count += 1
    return count == 1


# ----------------------------------------------------------------------------------------------
# Committing a collapse.


@njit(cache=True, inline="always")
def _list_remove(lst, cnt, v, x):
    n = cnt[v]
    for i in range(n):
        if lst[v, i] == x:
            lst[v, i] = lst[v, n - 1]
            cnt[v] = n - 1
            return


@njit(cache=True)
def capacity_ok(S, a, b):
    return (S.vfc[a] + S.vfc[b] <= S.vf.shape[1]) and (S.vec[a] + S.vec[b] <= S.ve.shape[1])


@njit(cache=True, inline="always")
def _other(e_uv, g, v):
    return e_uv[g, 1] if e_uv[g, 0] == v else e_uv[g, 0]


@njit(cache=True)
def _refresh(S, W, g, t):
    if S.e_time[g] < t:
        evaluate_edge(S, W, g)
        _heap_fix(S.heap, S.hpos, S.e_cost, S.counters[C_HEAP], g)


@njit(cache=True)
def collapse(S, W, e, alpha, x):
    """Collapse edge e = (a, b) into a at position x with restriction weight α on b."""
    e_uv = S.e_uv
    a = e_uv[e, 0]
    b = e_uv[e, 1]
    F = S.F
    vf = S.vf
    vfc = S.vfc
    ve = S.ve
    vec = S.vec
    PF = S.PF
    PZ = S.PZ
    t = S.counters[C_TIME] + 1
    S.counters[C_TIME] = t
    # Merge tree for P: node n + t - 1 has children group(a) (weight 1−α) and group(b) (α).
    n = S.vfc.shape[0]
    node = t - 1
    S.tree_child[node, 0] = S.group[a]
    S.tree_child[node, 1] = S.group[b]
    S.tree_weight[node, 0] = 1.0 - alpha
    S.tree_weight[node, 1] = alpha
    S.group[a] = n + node
    S.X[a, 0] = x[0]
    S.X[a, 1] = x[1]
    S.X[a, 2] = x[2]
    for k in range(PF.shape[1]):
        PF[a, k] = (1.0 - alpha) * PF[a, k] + alpha * PF[b, k]
        PZ[a, k] = (1.0 - alpha) * PZ[a, k] + alpha * PZ[b, k]
    for j in range(10):
        S.Q[a, j] += S.Q[b, j]
    S.rho[a] += S.rho[b]
    S.rho[b] = 0.0
    # Faces: delete the edge's faces, re-point b's other faces to a.
    for i in range(vfc[b]):
        f = vf[b, i]
        if F[f, 0] == a or F[f, 1] == a or F[f, 2] == a:
            S.face_alive[f] = False
            for c in range(3):
                v = F[f, c]
                if v != b:
                    _list_remove(vf, vfc, v, f)
        else:
            for c in range(3):
                if F[f, c] == b:
                    F[f, c] = a
            vf[a, vfc[a]] = f
            vfc[a] += 1
    vfc[b] = 0
    # Edges: drop (a, b) and the duplicates (b, c) of common neighbours; re-point the rest.
    size = _heap_remove(S.heap, S.hpos, S.e_cost, S.counters[C_HEAP], e)
    S.e_alive[e] = False
    _list_remove(ve, vec, a, e)
    n_a = vec[a]
    for i in range(vec[b]):
        g = ve[b, i]
        if g == e:
            continue
        other = _other(e_uv, g, b)
        duplicate = False
        for j in range(n_a):
            if _other(e_uv, ve[a, j], a) == other:
                duplicate = True
                break
        if duplicate:
            size = _heap_remove(S.heap, S.hpos, S.e_cost, size, g)
            S.e_alive[g] = False
            _list_remove(ve, vec, other, g)
        else:
            if e_uv[g, 0] == b:
                e_uv[g, 0] = a
            else:
                e_uv[g, 1] = a
            ve[a, vec[a]] = g
            vec[a] += 1
    vec[b] = 0
    S.counters[C_HEAP] = size
    S.v_alive[b] = False
    S.boundary[a] = S.boundary[a] or S.boundary[b]
    S.comp_size[S.comp[a]] -= 1
    S.counters[C_ALIVE] -= 1
    for k in range(PF.shape[1]):
        PF[b, k] = 0.0
        PZ[b, k] = 0.0
        S.LPF[b, k] = 0.0
    S.Ev[b] = 0.0
    S.mass[b] = 0.0
    # Stamp the closed 1-ring of a: exactly the vertices whose E_v, L̃ row, mass, position or
    # PF row changed, so a queued edge is stale iff its closed 1-ring meets a stamped vertex.
    spectral = S.params[0] == COST_SPECTRAL
    S.rev[a] = t
    if spectral:
        _recompute_vertex(a, S.X, F, vf, vfc, PF, PZ, S.LPF, S.mass, S.Ev)
    for i in range(vec[a]):
        v = _other(e_uv, ve[a, i], a)
        S.rev[v] = t
        if spectral:
            _recompute_vertex(v, S.X, F, vf, vfc, PF, PZ, S.LPF, S.mass, S.Ev)
    # Eagerly re-evaluate the edges at the merged vertex (radius 1), or every edge with an
    # endpoint in the closed 1-ring (2) or 2-ring (3: the exact greedy order) of a.
    radius = S.params[3]
    for i in range(vec[a]):
        g = ve[a, i]
        _refresh(S, W, g, t)
        if radius >= 2:
            v = _other(e_uv, g, a)
            for j in range(vec[v]):
                g2 = ve[v, j]
                # Radius 4: only the link edges (both ends stamped just now).
                if radius == 4 and S.rev[_other(e_uv, g2, v)] != t:
                    continue
                _refresh(S, W, g2, t)
                if radius == 3:
                    w = _other(e_uv, g2, v)
                    for l in range(vec[w]):
                        _refresh(S, W, ve[w, l], t)


@njit(cache=True)
def _is_stale(rev, e_uv, ve, vec, e, te):
    a = e_uv[e, 0]
    b = e_uv[e, 1]
    if rev[a] > te or rev[b] > te:
        return True
    for i in range(vec[a]):
        if rev[_other(e_uv, ve[a, i], a)] > te:
            return True
    for i in range(vec[b]):
        if rev[_other(e_uv, ve[b, i], b)] > te:
            return True
    return False


@njit(cache=True)
def evaluate_all(S, W):
    for e in range(S.e_uv.shape[0]):
        if S.e_alive[e]:
            evaluate_edge(S, W, e)


@njit(cache=True)
def run(S, W, target, max_steps):
    """Collapse greedily until `target` live vertices, `max_steps` collapses, or no valid one."""
    steps = 0
    counters = S.counters
    heap = S.heap
    hpos = S.hpos
    key = S.e_cost
    rev = S.rev
    e_uv = S.e_uv
    ve = S.ve
    vec = S.vec
    e_time = S.e_time
    while True:
        if counters[C_ALIVE] <= target:
            return STATUS_TARGET_REACHED
        if steps >= max_steps:
            return STATUS_CHUNK_DONE
        size = counters[C_HEAP]
        if size == 0:
            return STATUS_NO_VALID_COLLAPSE
        e = heap[0]
        if _is_stale(rev, e_uv, ve, vec, e, e_time[e]):
            evaluate_edge(S, W, e)
            _heap_fix(heap, hpos, key, size, e)
            counters[C_REEVAL] += 1
            continue
        if not np.isfinite(key[e]):
            # Every fresh candidate is invalid; stale ones may have become valid.
            changed = False
            for i in range(size):
                g = heap[i]
                if _is_stale(rev, e_uv, ve, vec, g, e_time[g]):
                    evaluate_edge(S, W, g)
                    counters[C_REEVAL] += 1
                    if np.isfinite(key[g]):
                        changed = True
            if not changed:
                return STATUS_NO_VALID_COLLAPSE
            heap_build_from(heap, hpos, key, size)
            continue
        a = e_uv[e, 0]
        b = e_uv[e, 1]
        # Component sizes shrink without stamping; re-check before committing.
        if S.comp_size[S.comp[a]] <= S.params[2]:
            key[e] = np.inf
            _count_rejection(counters, REASON_COMPONENT)
            _heap_fix(heap, hpos, key, size, e)
            continue
        if not capacity_ok(S, a, b):
            return STATUS_NEED_CAPACITY
        collapse(S, W, e, S.e_alpha[e], S.e_pos[e].copy())
        steps += 1


@njit(cache=True)
def heap_build_from(heap, hpos, key, size):
    """Restore the heap property of heap[:size] after keys changed in place."""
    for i in range(size // 2 - 1, -1, -1):
        _sift_down(heap, hpos, key, size, i)


@njit(cache=True)
def restriction_weights(tree_child, tree_weight, n, n_collapses, group_of_coarse):
    """Leaf weights of the merge tree: for each fine vertex, its weight in its coarse row.

    Internal node n + t has children (tree_child[t]) weighted (tree_weight[t]); a coarse
    vertex's row of P is the product of weights along the path from its root to each leaf.
    Returns (weight (n,), root (n,)): root[i] is the merge-tree root that fine vertex i reaches.
    """
    total = n + n_collapses
    w = np.zeros(total)
    root = np.full(total, -1, dtype=np.int64)
    for r in group_of_coarse:
        w[r] = 1.0
        root[r] = r
    for t in range(n_collapses - 1, -1, -1):
        node = n + t
        if root[node] < 0:
            continue
        for c in range(2):
            child = tree_child[t, c]
            w[child] = w[node] * tree_weight[t, c]
            root[child] = root[node]
    return w[:n], root[:n]
