"""The steps of :func:`simplify.repair.repair_mesh` (private to it), in the order it runs them.

The mesh is V (n, 3) float64 and F (f, 3) int64 with ``face_id`` (f,) the input face of each
current face and, from step 4 on, ``vmap`` (n',) the input vertex of each current vertex; every
step records what it changed in the :class:`~simplify.repair_types.RepairReport`. Steps 1–3
remove non-finite vertices, merge bit-identical duplicate vertices and remove collapsed,
duplicate and zero-area faces (sorted keys and ``np.unique``); step 4, the topology rounds
(:func:`_topology_round`), resolves edges of three or more faces by removal or by a cut, makes
the orientation consistent per connected piece (a breadth-first flip-bit pass over the face
graph, compiled with numba, :func:`_bfs_flip_bits`) and splits vertices with several fans of
faces, one copy per fan (``scipy.sparse.csgraph`` components of the corners linked through
shared edges); step 5 filters the connected components and step 6 drops the unreferenced
vertices, keeping the input order, and validates the result.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse import csgraph

from simplify.errors import Fix, MeshError
from simplify.operators import face_areas
from simplify.repair_types import RepairReport
from simplify.validation import DEGENERATE_AREA_RTOL, _coerce_arrays, validate_mesh


def _coerce_input(V, F, nonmanifold_edges: str
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, RepairReport]:
    """The input as C-ordered float64 / int64 copies, the input face ids (f,) and a new report;
    raises on an empty mesh or out-of-range indices."""
    V, F = _coerce_arrays(V, F)
    n0, f0 = V.shape[0], F.shape[0]
    rep = RepairReport(n_vertices_in=n0, n_faces_in=f0, nonmanifold_edge_mode=nonmanifold_edges)
    if n0 == 0 or f0 == 0:
        raise MeshError(f"mesh is empty ({n0} vertices, {f0} faces); nothing to repair")
    if F.min() < 0 or F.max() >= n0:
        bad = int(((F < 0) | (F >= n0)).any(axis=1).sum())
        raise MeshError(f"{bad} faces have vertex indices outside [0, {n0 - 1}]; the file is "
                        "corrupt (repair does not guess indices) — re-export it")
    V = np.array(V, dtype=np.float64, order="C")
    F = np.array(F, dtype=np.int64, order="C")
    face_id = np.arange(f0, dtype=np.int64)
    return V, F, face_id, rep


def _remove_nonfinite(V: np.ndarray, F: np.ndarray, face_id: np.ndarray, rep: RepairReport
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 1: the faces using non-finite vertices removed; returns (F, face_id, finite mask
    (n,))."""
    finite = np.isfinite(V).all(axis=1)
    if not finite.all():
        rep.nonfinite_vertices = int((~finite).sum())
        ok = finite[F].all(axis=1)
        rep.faces_with_nonfinite_vertices = int((~ok).sum())
        F, face_id = F[ok], face_id[ok]
    return F, face_id, finite


def _merge_vertices(V: np.ndarray, F: np.ndarray, n0: int, rep: RepairReport,
                    merge_duplicate_vertices: bool) -> np.ndarray:
    """Step 2 (when ``merge_duplicate_vertices``): F with every vertex replaced by the first
    vertex with the same bits (+0.0 folds -0.0)."""
    if merge_duplicate_vertices and F.shape[0]:
        used = np.zeros(n0, dtype=bool)
        used[F.ravel()] = True
        ids = np.flatnonzero(used)
        _, first, inverse = np.unique(V[ids] + 0.0, axis=0, return_index=True,
                                      return_inverse=True)
        rep_of = ids[first][inverse.ravel()]  # representative of each used vertex
        rep.duplicate_vertices_merged = int(ids.size - first.size)
        if rep.duplicate_vertices_merged:
            remap = np.arange(n0, dtype=np.int64)
            remap[ids] = rep_of
            F = remap[F]
    return F


def _remove_bad_faces(V: np.ndarray, F: np.ndarray, face_id: np.ndarray, rep: RepairReport
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: collapsed, duplicate and degenerate faces removed; raises when no face is left."""
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
    rep.collapsed_faces = int((~keep).sum())
    F, face_id = F[keep], face_id[keep]
    if F.shape[0]:
        _, first = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
        keep = np.zeros(F.shape[0], dtype=bool)
        keep[first] = True
        rep.duplicate_faces = int((~keep).sum())
        F, face_id = F[keep], face_id[keep]
    if F.shape[0]:
        Vu = V[np.unique(F)]
        lo, hi = Vu.min(axis=0), Vu.max(axis=0)
        s = float(np.abs(Vu).max()) or 1.0  # scale first: the test must not overflow
        diag = float(np.linalg.norm((hi - lo) / s))
        keep = face_areas(V / s, F) > DEGENERATE_AREA_RTOL * diag * diag
        rep.degenerate_faces = int((~keep).sum())
        F, face_id = F[keep], face_id[keep]
    if F.shape[0] == 0:
        raise MeshError(f"no valid face left after removing non-finite, collapsed, duplicate and "
                        f"zero-area faces ({rep.lines()[1:]}); the input has no usable surface")
    return F, face_id


def _topology_rounds(V: np.ndarray, F: np.ndarray, face_id: np.ndarray, rep: RepairReport,
                     n0: int, nonmanifold_edges: str, orient: bool, max_rounds: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 4: :func:`_topology_round` until the mesh is an oriented manifold, the last rounds in
    "remove" mode; returns (F, face_id, vmap)."""
    # 4. Topology rounds. vmap: vertex index of the current mesh → input vertex. The last
    # rounds resolve non-manifold edges by removal, which always terminates.
    vmap = np.arange(n0, dtype=np.int64)
    seen_nm_edges: set[int] = set()
    done = False
    for r in range(2 * max_rounds):
        mode = "remove" if r >= max_rounds - 1 else nonmanifold_edges
        F, face_id, vmap, done = _topology_round(V, F, face_id, vmap, rep, mode, orient,
                                                 seen_nm_edges, n0)
        rep.rounds = r + 1
        if done:
            break
    rep.nonmanifold_edges = len(seen_nm_edges)
    return F, face_id, vmap


def _filter_components(F: np.ndarray, face_id: np.ndarray, vmap: np.ndarray,
                       rep: RepairReport, min_component_vertices: int,
                       keep_components: str | int) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: the faces of the components kept; raises when none is left."""
    n = vmap.size
    labels = _vertex_components(F, n)
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    comp_ids, comp_size = np.unique(labels[used], return_counts=True)
    rep.components_in = int(comp_ids.size)
    keep_comp = comp_size >= min_component_vertices
    if keep_components != "all":
        want = 1 if keep_components == "largest" else int(keep_components)
        # Largest first; ties by the component's lowest vertex (np.unique's label order).
        order = np.lexsort((comp_ids, -comp_size))
        order = order[keep_comp[order]][:want]
        keep_comp = np.zeros_like(keep_comp)
        keep_comp[order] = True
    if not keep_comp.all():
        good = np.zeros(int(labels.max()) + 1, dtype=bool)
        good[comp_ids[keep_comp]] = True
        fkeep = good[labels[F[:, 0]]]
        rep.components_dropped = int((~keep_comp).sum())
        rep.vertices_in_dropped_components = int(comp_size[~keep_comp].sum())
        rep.faces_in_dropped_components = int((~fkeep).sum())
        F, face_id = F[fkeep], face_id[fkeep]
    if F.shape[0] == 0:
        largest = int(comp_size.max())
        raise MeshError(
            f"no component left: the largest piece has {largest} vertices, fewer than the "
            f"minimum of {min_component_vertices} per piece",
            fixes=[Fix("min_component_vertices", largest, "keep pieces of that size")])
    rep.components_out = int(keep_comp.sum())
    return F, face_id


def _drop_unreferenced(V: np.ndarray, F: np.ndarray, vmap: np.ndarray, rep: RepairReport,
                       nonmanifold_edges: str, max_rounds: int
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 6: the referenced vertices in input order (a split's copies follow their original),
    validated; returns (V, F, vmap) of the output."""
    n = vmap.size
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    ids = np.flatnonzero(used)
    rep.orphaned_vertices_removed = (n - ids.size) - (
        rep.nonfinite_vertices + rep.duplicate_vertices_merged
        + rep.unreferenced_vertices_removed + rep.vertices_in_dropped_components)
    ids = ids[np.argsort(vmap[ids], kind="stable")]
    new_index = np.full(n, -1, dtype=np.int64)
    new_index[ids] = np.arange(ids.size)
    F = new_index[F]
    vmap = vmap[ids]
    V_out = np.ascontiguousarray(V[vmap])
    F = np.ascontiguousarray(F)
    rep.n_vertices_out, rep.n_faces_out = int(V_out.shape[0]), int(F.shape[0])
    try:
        validate_mesh(V_out, F)
    except MeshError as e:
        fixes = [Fix("max_rounds", 2 * max_rounds, "more repair rounds")]
        if nonmanifold_edges != "remove":
            fixes.insert(0, Fix("nonmanifold_edges", "remove",
                                "delete the extra faces at non-manifold edges"))
        raise MeshError(f"repair could not make the mesh valid in {rep.rounds} rounds: "
                        f"{e.message}", fixes=fixes) from e
    return V_out, F, vmap


def _vertex_components(F: np.ndarray, n: int) -> np.ndarray:
    a = np.concatenate([F[:, 0], F[:, 1]])
    b = np.concatenate([F[:, 1], F[:, 2]])
    adj = sp.coo_matrix((np.ones(a.size, dtype=np.int8), (a, b)), shape=(n, n))
    return csgraph.connected_components(adj, directed=False)[1]


def _topology_round(V, F, face_id, vmap, rep: RepairReport, mode: str, orient: bool,
                    seen_nm_edges: set[int], n_input: int):
    """One round: resolve non-manifold edges, orient, split vertices by fan.

    Returns ``(F, face_id, vmap, done)`` with ``done`` True when the input of the round already
    was a valid oriented manifold (then nothing was changed).
    """
    nf = F.shape[0]
    start = F.ravel()
    end = np.roll(F, -1, axis=1).ravel()
    n = vmap.size
    key = np.minimum(start, end) * np.int64(n) + np.maximum(start, end)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    is_start = np.ones(sk.size, dtype=bool)
    is_start[1:] = sk[1:] != sk[:-1]
    gstart = np.flatnonzero(is_start)
    gsize = np.diff(np.append(gstart, sk.size))

    big = gsize > 2
    if big.any():
        # Edges are identified across rounds by their input end points.
        ek = np.unique(sk[gstart[big]])
        a_in, b_in = vmap[ek // n], vmap[ek % n]
        for k in np.minimum(a_in, b_in) * np.int64(n_input) + np.maximum(a_in, b_in):
            seen_nm_edges.add(int(k))
        if mode == "remove":
            drop = _extra_faces(nf, order, gstart, gsize, big)
            rep.faces_removed_at_nonmanifold_edges += int(drop.sum())
            keep = ~drop
            return F[keep], face_id[keep], vmap, False
        rep.nonmanifold_edges_cut += int(big.sum())

    pair = gsize == 2
    h1 = order[gstart[pair]]
    h2 = order[gstart[pair] + 1]
    same_dir = start[h1] == start[h2]
    f1, f2 = h1 // 3, h2 // 3

    linked = np.ones(h1.size, dtype=bool)
    flip = np.zeros(nf, dtype=bool)
    if orient:
        flip, conflict = _orientation(nf, f1, f2, same_dir)
        linked &= ~conflict
        rep.nonorientable_edges_cut += int(conflict.sum())
    else:
        linked &= ~same_dir
        rep.nonorientable_edges_cut += int(same_dir.sum())

    n_fan, fan, fan_vertex = _corner_fans(start, h1, h2, same_dir, linked)
    fans_per_vertex = np.bincount(fan_vertex, minlength=n)
    split = fans_per_vertex > 1
    n_flip = int(flip.sum())
    if not big.any() and not split.any() and n_flip == 0 and linked.all():
        return F, face_id, vmap, True

    rep.faces_flipped += n_flip
    rep.nonmanifold_vertices_split += int(split.sum())
    rep.vertex_copies_added += int((fans_per_vertex[split] - 1).sum())
    F_new, vmap_new = _vertex_per_fan(n_fan, fan, fan_vertex, vmap)
    if n_flip:
        F_new[flip] = F_new[flip][:, ::-1]
    return F_new, face_id, vmap_new, False


def _extra_faces(nf: int, order: np.ndarray, gstart: np.ndarray, gsize: np.ndarray,
                 big: np.ndarray) -> np.ndarray:
    """The faces (mask (nf,)) to delete at the edges of more than two faces (``big`` groups of
    the half-edges sorted by ``order``, starting at ``gstart``, of ``gsize`` half-edges)."""
    # Keep, per such edge, the two faces best attached to the rest of the surface (most
    # edges shared with exactly one other face; ties: lowest face number) and delete the
    # others: dangling flaps and fins go, the main sheet stays.
    group_of = np.empty(order.size, dtype=np.int64)
    group_of[order] = np.repeat(np.arange(gstart.size), gsize)
    attached = (gsize[group_of] == 2).reshape(nf, 3).sum(axis=1)
    members = order[np.repeat(gstart[big], gsize[big]) + _ranges(gsize[big])]
    grp = np.repeat(np.arange(int(big.sum())), gsize[big])
    faces = members // 3
    ranked = np.lexsort((faces, -attached[faces], grp))
    rank = np.empty(ranked.size, dtype=np.int64)
    rank[ranked] = _ranges(gsize[big])
    drop = np.zeros(nf, dtype=bool)
    drop[faces[rank >= 2]] = True
    return drop


def _corner_fans(start: np.ndarray, h1: np.ndarray, h2: np.ndarray, same_dir: np.ndarray,
                 linked: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """The fans of faces: components of the corners (3f + c) linked through the ``linked``
    half-edge pairs (h1, h2); returns (number of fans, fan of each corner, vertex of each
    fan)."""
    m = start.size
    # Fans: corners (3f + c) linked through the linked pairs, matched by vertex.
    s1, s2 = h1[linked], h2[linked]
    e1 = s1 - s1 % 3 + (s1 % 3 + 1) % 3
    e2 = s2 - s2 % 3 + (s2 % 3 + 1) % 3
    sd = same_dir[linked]
    a = np.concatenate([s1, e1])
    b = np.concatenate([np.where(sd, s2, e2), np.where(sd, e2, s2)])
    graph = sp.coo_matrix((np.ones(a.size, dtype=np.int8), (a, b)), shape=(m, m))
    n_fan, fan = csgraph.connected_components(graph, directed=False)
    fan_vertex = np.empty(n_fan, dtype=np.int64)
    fan_vertex[fan] = start
    return n_fan, fan, fan_vertex


def _vertex_per_fan(n_fan: int, fan: np.ndarray, fan_vertex: np.ndarray, vmap: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The faces (f, 3) on one new vertex per fan, and the new vertices' input vertices."""
    m = fan.size
    # New vertex per fan, numbered by (current vertex, first corner) so unsplit vertices keep
    # their relative order.
    first_corner = np.full(n_fan, m, dtype=np.int64)
    np.minimum.at(first_corner, fan, np.arange(m))
    fan_order = np.lexsort((first_corner, fan_vertex))
    new_id = np.empty(n_fan, dtype=np.int64)
    new_id[fan_order] = np.arange(n_fan)
    F_new = new_id[fan].reshape(m // 3, 3)
    vmap_new = vmap[fan_vertex[fan_order]]
    return F_new, vmap_new


def _ranges(sizes: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s) for s in sizes])``, vectorised."""
    total = int(sizes.sum())
    starts = np.cumsum(sizes) - sizes
    return np.arange(total, dtype=np.int64) - np.repeat(starts, sizes)


def _orientation(nf: int, f1: np.ndarray, f2: np.ndarray,
                 same_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces to flip for a consistent orientation, and the pairs that conflict with it.

    Faces f1[i], f2[i] share a manifold edge; ``same_dir[i]`` means they traverse it in the same
    direction (so exactly one of them must flip). A breadth-first pass over the face graph fixes
    a flip bit per face; per connected piece the majority orientation is kept. Pairs whose bits
    contradict their constraint (only in non-orientable pieces) are returned as conflicts.
    """
    a = np.concatenate([f1, f2])
    b = np.concatenate([f2, f1])
    w = np.concatenate([same_dir, same_dir]).astype(np.int8)
    order = np.lexsort((b, a))  # CSR by face, neighbours in increasing order: deterministic
    a, b, w = a[order], b[order], w[order]
    indptr = np.zeros(nf + 1, dtype=np.int64)
    np.cumsum(np.bincount(a, minlength=nf), out=indptr[1:])
    bits, comp = _bfs_flip_bits(indptr, b, w, nf)
    flipped = np.bincount(comp, weights=bits)
    size = np.bincount(comp)
    invert = flipped * 2 > size  # keep the orientation most faces already have
    bits = bits ^ invert[comp].astype(np.int8)
    conflict = (bits[f1] ^ bits[f2]) != same_dir.astype(np.int8)
    return bits.astype(bool), conflict


@njit(cache=True)
def _bfs_flip_bits(indptr, nbr, need_flip, nf):
    """Breadth-first flip bits (0/1) and piece label of each face over a CSR face graph."""
    bits = np.full(nf, -1, dtype=np.int8)
    comp = np.empty(nf, dtype=np.int64)
    queue = np.empty(nf, dtype=np.int64)
    c = 0
    for root in range(nf):
        if bits[root] >= 0:
            continue
        bits[root] = 0
        comp[root] = c
        head, tail = 0, 1
        queue[0] = root
        while head < tail:
            f = queue[head]
            head += 1
            for j in range(indptr[f], indptr[f + 1]):
                g = nbr[j]
                if bits[g] < 0:
                    bits[g] = bits[f] ^ need_flip[j]
                    comp[g] = c
                    queue[tail] = g
                    tail += 1
        c += 1
    return bits, comp

