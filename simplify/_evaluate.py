"""Evaluation of one candidate collapse (numba): topological checks, cost and placement.

:func:`_evaluate` checks the link condition, the boundary and component rules, then computes
the cost of collapsing b into a with the engine's cost (spectral, QEM or edge length) and its
best placement; :func:`evaluate_edge` / :func:`evaluate_all` store the result on the edges and
count rejections; :func:`delta_at` gives the spectral ΔE at a given placement (tests,
diagnostics). Notation: :mod:`simplify._kernel_state`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simplify._geometry_kernels import (
    _copy3,
    _gather,
    _geometry_valid,
    _lerp,
    _release,
    _segment_parameter,
)
from simplify._kernel_state import (
    C_REJECT,
    C_REJECT_BOUNDARY,
    C_REJECT_COMPONENT,
    C_REJECT_GEOMETRY,
    C_REJECT_LINK,
    C_TIME,
    COST_QEM,
    COST_SPECTRAL,
    PLACEMENT_MIDPOINT,
    PLACEMENT_OPTIMAL,
    PLACEMENT_QUADRIC,
    REASON_BOUNDARY,
    REASON_COMPONENT,
    REASON_LINK,
)
from simplify._qem import _qem_cost, _qem_optimum
from simplify._spectral_cost import _spectral_base, _spectral_delta

# Parabola vertex accepted only strictly inside (lo, hi) and this far from 1/2.
ALPHA_LO = 0.005
ALPHA_HI = 0.995
ALPHA_MID_GAP = 1e-3


@njit(cache=True, error_model="numpy")
def _evaluate(S, W, a, b, out_x):
    """Cost and placement of collapsing b into a: returns (cost, α, reason) and writes the
    position to out_x. cost is inf and reason < 1 (0 for geometry) when invalid."""
    X = S.X
    F = S.F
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
        best, best_alpha = _spectral_placement(S, W, a, b, cand, nh, nO, nNF, placement, out_x)
    elif reason == 1 and cost_kind == COST_QEM:
        best, best_alpha = _qem_placement(S, W, a, b, cand, nO, placement, out_x)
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


@njit(cache=True, error_model="numpy", inline="always")
def _spectral_placement(S, W, a, b, cand, nh, nO, nNF, placement, out_x):
    """Spectral cost of a topologically valid collapse: ΔE at α = 0, 1/2, 1 and at the vertex of
    the parabola through them (the midpoint alone with the midpoint placement) and, with the
    quadric placement, at the QEM minimiser. Returns the best (cost, α) and writes its position
    to out_x (cost inf, α = 1/2 when no placement is geometrically valid)."""
    X = S.X
    F = S.F
    PF = S.PF
    PZ = S.PZ
    loc = W.loc
    H = W.H
    O = W.O
    NF = W.NF
    tmp = W.tmp
    best = np.inf
    best_alpha = 0.5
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
                    _copy3(X, cand, out_x)
                    return c, alpha
    return best, best_alpha


@njit(cache=True, error_model="numpy", inline="always")
def _qem_placement(S, W, a, b, cand, nO, placement, out_x):
    """QEM cost of a topologically valid collapse: at the quadric minimiser (optimal
    placement, when it exists and is geometrically valid) else at the midpoint; α is the
    minimiser's parameter projected on the segment (1/2 at the midpoint). Returns (cost, α)
    and writes the position to out_x."""
    X = S.X
    tmp = W.tmp
    best = np.inf
    best_alpha = 0.5
    q = W.q
    for j in range(10):
        q[j] = S.Q[a, j] + S.Q[b, j]
    used_optimum = False
    if placement == PLACEMENT_OPTIMAL and _qem_optimum(q, tmp[0]):
        for d in range(3):
            X[cand, d] = tmp[0, d]
        if _geometry_valid(a, b, X, S.F, W.O, nO, W.NF, tmp):
            best = _qem_cost(q, X[cand])
            _copy3(X, cand, out_x)
            used_optimum = True
    if not used_optimum:
        _lerp(X, a, b, 0.5, cand)
        if _geometry_valid(a, b, X, S.F, W.O, nO, W.NF, tmp):
            best = _qem_cost(q, X[cand])
            _copy3(X, cand, out_x)
    if used_optimum:
        # P uses the optimum's parameter projected on the segment.
        for d in range(3):
            X[cand, d] = out_x[d]
        best_alpha = _segment_parameter(X, a, b, cand)
    return best, best_alpha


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


@njit(cache=True)
def evaluate_all(S, W):
    for e in range(S.e_uv.shape[0]):
        if S.e_alive[e]:
            evaluate_edge(S, W, e)
