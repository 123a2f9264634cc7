"""Geometry and neighbourhood kernels of an edge collapse (numba): validity, the closed 1-ring.

:func:`_geometry_valid` rejects collapses that flip a face normal or create a degenerate
triangle; :func:`_gather` / :func:`_release` collect the closed 1-ring H, the changed faces O and
the new faces of a candidate edge; :func:`_lerp`, :func:`_segment_parameter` and
:func:`_copy3` place the candidate position. Hot helpers take plain arrays: reading a field of
a numba namedtuple costs a reference-count round trip, which dominated the evaluation time
when done per vertex. Notation: :mod:`simplify._kernel_state`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simplify._geometry import face_area

# A collapse may not create a triangle whose quality q = 4√3 A / (ℓ1² + ℓ2² + ℓ3²) (1 for an
# equilateral triangle) is below this, unless it does not lower an already worse quality.
# Below ~1e-3 the cotangent weights exceed ~10³ and the Laplacian becomes ill-conditioned.
MIN_TRIANGLE_QUALITY = 1e-3
# Rotating a face normal by more than 90° is a flip.
MIN_NORMAL_COSINE = 0.0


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
