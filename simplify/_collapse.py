"""Committing edge collapses and the greedy loop (numba), and the restriction weights of P.

:func:`commit` merges b into a (faces, edges, heap, merge tree, per-vertex quantities);
:func:`collapse` commits and eagerly re-evaluates the edges around a; :func:`run` pops the
queue until the target, a chunk size or no valid collapse is left (re-evaluating stale
candidates); :func:`replay` commits another decimator's recorded collapses in their order,
where the engine's checks accept them (no queue); :func:`capacity_ok` tells
the driver (:mod:`simplify.engine`) when the adjacency lists must grow;
:func:`restriction_weights` turns the merge tree into the weights of P. Notation:
:mod:`simplify._kernel_state`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simplify._evaluate import _count_rejection, _evaluate, evaluate_edge
from simplify._heap import _heap_fix, _heap_remove, heap_build_from
from simplify._kernel_state import (
    C_ALIVE,
    C_HEAP,
    C_REEVAL,
    C_TIME,
    COST_SPECTRAL,
    REASON_COMPONENT,
    STATUS_CHUNK_DONE,
    STATUS_NEED_CAPACITY,
    STATUS_NO_VALID_COLLAPSE,
    STATUS_TARGET_REACHED,
)
from simplify._spectral_cost import _recompute_vertex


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
    """Collapse edge e = (a, b) into a at position x with restriction weight α on b, then
    re-evaluate the queued edges around a (the engine's eager radius)."""
    t = commit(S, e, alpha, x)
    a = S.e_uv[e, 0]
    e_uv = S.e_uv
    ve = S.ve
    vec = S.vec
    # Eagerly re-evaluate the edges at the merged vertex (radius 1), or every edge with an
    # endpoint in the closed 1-ring (2) or 2-ring (3: the exact greedy order) of a.
    radius = S.params[3]
    for i in range(vec[a]):
        g = ve[a, i]
        _refresh(S, W, g, t)
        v = _other(e_uv, g, a)
        for j in range(vec[v]):
            g2 = ve[v, j]
            # Radius 1: only the 1-ring's rejected edges (inf), which this collapse may have
            # made valid: they are never popped while valid ones remain (finite stale keys are
            # re-evaluated when popped). Radius 4: only the link edges (both ends stamped now).
            if radius == 1 and np.isfinite(S.e_cost[g2]):
                continue
            if radius == 4 and S.rev[_other(e_uv, g2, v)] != t:
                continue
            _refresh(S, W, g2, t)
            if radius == 3:
                w = _other(e_uv, g2, v)
                for l in range(vec[w]):
                    _refresh(S, W, ve[w, l], t)


@njit(cache=True, inline="always")
def _merge_faces(S, a, b):
    """Faces of collapsing b into a: delete the edge's faces, re-point b's other faces to a."""
    F = S.F
    vf = S.vf
    vfc = S.vfc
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


@njit(cache=True, inline="always")
def _merge_edges(S, e, a, b):
    """Edges of collapsing e = (a, b): drop e and the duplicates (b, c) of common neighbours
    (from the heap too), re-point the rest to a."""
    e_uv = S.e_uv
    ve = S.ve
    vec = S.vec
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


@njit(cache=True)
def commit(S, e, alpha, x):
    """Merge b into a for edge e = (a, b) at position x with restriction weight α on b:
    faces, edges, heap entries, merge tree, per-vertex quantities and revision stamps; no
    re-evaluation. Returns the collapse's time stamp t (a's closed 1-ring is stamped t)."""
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
    _merge_faces(S, a, b)
    _merge_edges(S, e, a, b)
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
    return t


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
def _edge_between(e_uv, ve, vec, a, b):
    for i in range(vec[a]):
        g = ve[a, i]
        if _other(e_uv, g, a) == b:
            return g
    return -1


@njit(cache=True)
def replay(S, W, collapses, start, target):
    """Commit the recorded collapses collapses[i] = (a, b) ("b into a", input vertex ids) from
    i = start on, in their order, each one only where this engine accepts it: both ends
    alive and adjacent, the link, boundary and component rules, the placement valid
    (:func:`simplify._evaluate._evaluate` with the engine's cost: placement and α as in
    :func:`run`). Rejected records are skipped and counted. No queue is used or kept.

    Returns (next record index, status): STATUS_TARGET_REACHED at ``target`` live vertices,
    STATUS_NEED_CAPACITY when a's adjacency lists must grow first (call again from the
    returned index), STATUS_CHUNK_DONE when every record was read.
    """
    counters = S.counters
    e_uv = S.e_uv
    v_alive = S.v_alive
    n = v_alive.shape[0]
    i = start
    while i < collapses.shape[0]:
        if counters[C_ALIVE] <= target:
            return i, STATUS_TARGET_REACHED
        a = collapses[i, 0]
        b = collapses[i, 1]
        if 0 <= a < n and 0 <= b < n and a != b and v_alive[a] and v_alive[b]:
            g = _edge_between(e_uv, S.ve, S.vec, a, b)
            if g >= 0:
                if not capacity_ok(S, a, b):
                    return i, STATUS_NEED_CAPACITY
                cost, alpha, reason = _evaluate(S, W, a, b, S.e_pos[g])
                if reason == 1:
                    e_uv[g, 0] = a
                    e_uv[g, 1] = b
                    commit(S, g, alpha, S.e_pos[g].copy())
                else:
                    _count_rejection(counters, reason)
        i += 1
    return i, STATUS_CHUNK_DONE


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
