"""Kernels of the spectral collapse cost (numba): the local ΔE of E = ‖PZ − M̃⁻¹L̃PF‖²_M̃.

:func:`_spectral_base` takes the faces of a candidate collapse out of the L̃PF rows and masses
of its closed 1-ring, :func:`_spectral_delta` adds the new faces back for one placement and
returns ΔE (with the optional mass term :func:`_mass_term`), and :func:`_recompute_vertex` /
:func:`init_spectral` / :func:`refresh_spectral` compute the per-vertex quantities from
scratch. Notation: :mod:`simplify._kernel_state`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simplify._geometry import face_area, face_cot_weights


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
def refresh_spectral(S):
    """L̃PF rows, masses and E_v of every live vertex from the current mesh, keeping PF and PZ.

    For a switch to the spectral cost after collapses made with another one (the QEM phase of
    :mod:`simplify.schedule`): PF and PZ were merged through those collapses like through
    spectral ones, so E = Σ E_v is then the true energy of the current P (no longer 0).
    """
    for v in range(S.X.shape[0] - 1):
        if S.v_alive[v]:
            _recompute_vertex(v, S.X, S.F, S.vf, S.vfc, S.PF, S.PZ, S.LPF, S.mass, S.Ev)
