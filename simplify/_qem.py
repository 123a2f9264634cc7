"""Kernels of the QEM collapse cost (numba): Garland–Heckbert quadrics, their cost and minimiser.

:func:`init_quadrics` sums area-weighted face quadrics and boundary-constraint planes per
vertex (10 coefficients each, :attr:`simplify._kernel_state.State.Q`); :func:`_qem_cost`
evaluates a summed quadric at a position and :func:`_qem_optimum` solves for its minimiser
(also used by the spectral cost's ``quadric`` placement).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simplify._geometry_kernels import _normal

# Weight of the QEM boundary-constraint planes, relative to the squared boundary edge length.
QEM_BOUNDARY_WEIGHT = 10.0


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


@njit(cache=True, error_model="numpy")
def init_quadrics(S):
    """Area-weighted Garland–Heckbert quadrics of the live faces plus boundary-constraint
    planes, added to S.Q (zero before the first call)."""
    F = S.F
    X = S.X
    Q = S.Q
    nrm = np.empty(3)
    for f in range(F.shape[0]):
        if not S.face_alive[f]:
            continue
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
        if not S.face_alive[f]:
            continue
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
