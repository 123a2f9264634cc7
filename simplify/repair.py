"""Opt-in repair of dirty triangle meshes (scans, exports): make them pass :func:`validate_mesh`.

:func:`repair_mesh` turns an arbitrary triangle soup with in-range indices into an oriented
2-manifold (possibly with boundary) and reports every change. The steps, in order:

1. **Non-finite vertices** (NaN / inf coordinates) and the faces using them are removed.
2. **Duplicate vertices** (bit-identical positions, ``-0.0 == 0.0``) are merged into the first
   one (optional, ``merge_duplicate_vertices``).
3. **Collapsed faces** (a vertex repeated, e.g. ``[4, 4, 7]``), **duplicate faces** (same three
   vertices in any order or orientation; the first is kept) and **degenerate faces**
   (``area <= DEGENERATE_AREA_RTOL * diag**2``, the test of :func:`validate_mesh`) are removed.
4. Topology, repeated until the mesh validates (``max_rounds`` − 1 rounds in the chosen mode, then
   up to ``max_rounds`` more in "remove" mode, which always terminates):

   * **non-manifold edges** (three or more faces): ``"remove"`` (default) keeps the two
     faces of the edge best attached to the rest of the surface (most edges shared with exactly
     one other face; ties: lowest face number) and deletes the others, so dangling flaps and
     fins go; ``"cut"`` treats the edge as a boundary of each of its faces, so the sheets
     meeting there are separated (their end vertices are then split by the vertex step; no
     face is lost, a dangling flap becomes a small piece the component filter drops). Where a
     cut cannot separate the faces (a sheet whose faces stay connected around both end
     vertices), the later rounds fall back to ``"remove"``;
   * **orientation**: faces are flipped so that every pair of faces sharing a manifold edge
     traverses it in opposite directions, choosing per connected piece the orientation of the
     majority of its faces. Where this is impossible (a Möbius-like piece) the offending edges
     are cut (they become boundary edges);
   * **non-manifold vertices** (several fans of faces around a vertex, e.g. a bowtie, or the
     end points of a cut edge) are split: one copy of the vertex per fan.
5. **Components**: connected pieces with fewer than ``min_component_vertices`` vertices are
   dropped, and ``keep_components`` keeps all pieces, the largest, or the N largest (by vertex
   count; ties: the piece with the lowest vertex index first).
6. **Unreferenced vertices** (also those whose faces the earlier steps removed) are removed;
   the remaining ones keep their input order (copies made by a split follow their original),
   so a mesh that needs no repair comes back unchanged.

Every step is vectorised (sorted keys, ``np.unique``, ``scipy.sparse.csgraph``); the only loop is
the breadth-first orientation pass, compiled with numba. The result's ``vertex_map`` gives the
input vertex of every output vertex and ``face_map`` the input face of every output face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse import csgraph

from simplify.errors import Fix, MeshError
from simplify.operators import face_areas
from simplify.validation import DEGENERATE_AREA_RTOL, _coerce_arrays, is_count, validate_mesh

__all__ = ["NONMANIFOLD_EDGE_MODES", "RepairOptions", "RepairReport", "RepairResult", "repair_mesh"]

#: Ways of resolving an edge shared by three or more faces (see :func:`repair_mesh`).
NONMANIFOLD_EDGE_MODES = ("cut", "remove")


@dataclass
class RepairReport:
    """What :func:`repair_mesh` changed; every count refers to the step that made the change."""

    n_vertices_in: int = 0
    n_faces_in: int = 0
    nonfinite_vertices: int = 0  # vertices with NaN/inf coordinates (removed)
    faces_with_nonfinite_vertices: int = 0  # faces removed because they used such a vertex
    duplicate_vertices_merged: int = 0  # vertices merged into an identical earlier one
    collapsed_faces: int = 0  # faces repeating a vertex (after merging), removed
    duplicate_faces: int = 0  # faces with the same three vertices as an earlier one, removed
    degenerate_faces: int = 0  # zero-area faces, removed
    nonmanifold_edges: int = 0  # distinct edges found with three or more faces (all rounds)
    nonmanifold_edge_mode: str = "remove"
    nonmanifold_edges_cut: int = 0  # ... separated into boundary edges of each sheet
    faces_removed_at_nonmanifold_edges: int = 0  # ... faces deleted ("remove" mode / fallback)
    faces_flipped: int = 0  # faces reversed to make the orientation consistent
    nonorientable_edges_cut: int = 0  # edges cut because no consistent orientation exists
    nonmanifold_vertices_split: int = 0  # vertices with several fans
    vertex_copies_added: int = 0  # extra vertices created by splitting them
    components_in: int = 0  # connected pieces before the component filter
    components_dropped: int = 0
    vertices_in_dropped_components: int = 0
    faces_in_dropped_components: int = 0
    unreferenced_vertices_removed: int = 0  # input vertices used by no face (after step 3)
    orphaned_vertices_removed: int = 0  # vertices whose every face the later steps removed
    rounds: int = 0  # topology rounds run
    n_vertices_out: int = 0
    n_faces_out: int = 0
    components_out: int = 0

    @property
    def changed(self) -> bool:
        """True when the output differs from the input (other than by dtype)."""
        return (self.n_vertices_out != self.n_vertices_in or self.n_faces_out != self.n_faces_in
                or self.faces_flipped > 0 or self.duplicate_vertices_merged > 0
                or self.vertex_copies_added > 0)

    def lines(self) -> list[str]:
        """Human-readable summary: one line per step that changed something."""
        out = [f"input:  {self.n_vertices_in} vertices, {self.n_faces_in} faces"]

        def add(count: int, text: str) -> None:
            if count:
                out.append(f"  {text}")

        add(self.nonfinite_vertices,
            f"removed {self.nonfinite_vertices} vertices with NaN/inf coordinates and "
            f"{self.faces_with_nonfinite_vertices} faces using them")
        add(self.duplicate_vertices_merged,
            f"merged {self.duplicate_vertices_merged} duplicate vertices (identical positions)")
        add(self.collapsed_faces, f"removed {self.collapsed_faces} faces repeating a vertex")
        add(self.duplicate_faces, f"removed {self.duplicate_faces} duplicate faces")
        add(self.degenerate_faces, f"removed {self.degenerate_faces} zero-area faces")
        if self.nonmanifold_edges:
            how = []
            if self.nonmanifold_edges_cut:
                how.append(f"{self.nonmanifold_edges_cut} cut into boundary edges of each sheet")
            if self.faces_removed_at_nonmanifold_edges:
                how.append(f"{self.faces_removed_at_nonmanifold_edges} extra faces removed")
            out.append(f"  resolved {self.nonmanifold_edges} non-manifold edges "
                       f"(mode {self.nonmanifold_edge_mode!r}: {'; '.join(how)})")
        add(self.faces_flipped, f"flipped {self.faces_flipped} faces to a consistent orientation")
        add(self.nonorientable_edges_cut,
            f"cut {self.nonorientable_edges_cut} edges where no consistent orientation exists")
        add(self.nonmanifold_vertices_split,
            f"split {self.nonmanifold_vertices_split} non-manifold vertices "
            f"({self.vertex_copies_added} copies added, one per extra fan)")
        add(self.components_dropped,
            f"dropped {self.components_dropped} of {self.components_in} components "
            f"({self.vertices_in_dropped_components} vertices, "
            f"{self.faces_in_dropped_components} faces)")
        add(self.unreferenced_vertices_removed,
            f"removed {self.unreferenced_vertices_removed} unreferenced vertices")
        add(self.orphaned_vertices_removed,
            f"removed {self.orphaned_vertices_removed} vertices used only by removed faces")
        if len(out) == 1:
            out.append("  nothing to repair")
        out.append(f"output: {self.n_vertices_out} vertices, {self.n_faces_out} faces, "
                   f"{self.components_out} components")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclass
class RepairResult:
    """Output of :func:`repair_mesh`.

    Attributes:
        V: (n', 3) float64 repaired positions (a subset of the input's, possibly repeated).
        F: (f', 3) int64 triangles; ``validate_mesh(V, F)`` passes.
        vertex_map: (n',) int64, the input vertex of each output vertex.
        face_map: (f',) int64, the input face of each output face (possibly flipped).
        report: what changed (:class:`RepairReport`).
    """

    V: np.ndarray
    F: np.ndarray
    vertex_map: np.ndarray
    face_map: np.ndarray
    report: RepairReport = field(default_factory=RepairReport)


@dataclass(frozen=True)
class RepairOptions:
    """The options of :func:`repair_mesh` (its docstring says what each does), validated.

    Callers that repair on request (``prepare_shape(repair=...)``, the ``--repair`` option of
    the command line) take one of these; :meth:`as_dict` is its JSON form, which is recorded
    with the results and enters the shape cache key.
    """

    merge_duplicate_vertices: bool = True
    nonmanifold_edges: str = "remove"
    orient: bool = True
    min_component_vertices: int = 4
    keep_components: str | int = "all"
    max_rounds: int = 4

    def __post_init__(self) -> None:
        if self.nonmanifold_edges not in NONMANIFOLD_EDGE_MODES:
            raise MeshError(f"nonmanifold_edges must be one of {NONMANIFOLD_EDGE_MODES}, "
                            f"got {self.nonmanifold_edges!r}")
        keep = self.keep_components
        if keep != "all" and keep != "largest" and not is_count(keep):
            raise MeshError(f"keep_components must be 'all', 'largest' or a positive integer, "
                            f"got {keep!r}")
        if not is_count(self.min_component_vertices, 0):
            raise MeshError(f"min_component_vertices must be an integer >= 0, got "
                            f"{self.min_component_vertices!r}")
        if not is_count(self.max_rounds, 1):
            raise MeshError(f"max_rounds must be a positive integer, got {self.max_rounds!r}")
        for name in ("merge_duplicate_vertices", "orient"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise MeshError(f"{name} must be True or False, got {getattr(self, name)!r}")

    @classmethod
    def coerce(cls, value: Any) -> RepairOptions | None:
        """The options a ``repair=`` argument asks for: None for ``None`` / ``False`` (no
        repair), the defaults for ``True``, ``value`` itself for options, and options from a
        dict (:meth:`as_dict`'s form, e.g. read back from a result file)."""
        if value is None or value is False:
            return None
        if value is True:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            try:
                return cls(**value)
            except TypeError as exc:
                raise MeshError(f"unknown repair option in {value!r} ({exc})") from None
        raise MeshError(f"repair must be True, False, None or RepairOptions, got {value!r}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready ``{option: value}`` (the keyword arguments of :func:`repair_mesh`)."""
        keep = self.keep_components
        return {"merge_duplicate_vertices": bool(self.merge_duplicate_vertices),
                "nonmanifold_edges": str(self.nonmanifold_edges), "orient": bool(self.orient),
                "min_component_vertices": int(self.min_component_vertices),
                "keep_components": keep if isinstance(keep, str) else int(keep),
                "max_rounds": int(self.max_rounds)}


def repair_mesh(
    V,
    F,
    *,
    merge_duplicate_vertices: bool = True,
    nonmanifold_edges: str = "remove",
    orient: bool = True,
    min_component_vertices: int = 4,
    keep_components: str | int = "all",
    max_rounds: int = 4,
) -> RepairResult:
    """Repair a triangle mesh so that :func:`~simplify.validation.validate_mesh` accepts it.

    Args:
        V: (n, 3) vertex positions.
        F: (f, 3) triangles, 0-based indices in [0, n) (out-of-range indices are not guessed
            at: they raise).
        merge_duplicate_vertices: merge vertices with bit-identical positions first (scans and
            STL-like exports often store a vertex once per face).
        nonmanifold_edges: ``"remove"`` (keep the two faces best attached to the surface,
            delete the others) or ``"cut"`` (separate the sheets along the edge; no face lost,
            but the main sheet gets a boundary there). On the pymeshfix bunny (66 dangling
            flaps on 132 non-manifold edges) "remove" deletes exactly the 66 flaps; "cut"
            also opens the surface along the 132 edges.
        orient: make the orientation consistent (flip faces). With ``False`` inconsistently
            oriented edges are cut instead, which keeps every face as given.
        min_component_vertices: drop connected pieces with fewer vertices (the simplifier needs
            at least 4 per piece; 0 keeps everything).
        keep_components: ``"all"``, ``"largest"``, or an int N ≥ 1: keep the N pieces with the
            most vertices (after the ``min_component_vertices`` filter).
        max_rounds: topology rounds (non-manifold edges, orientation, vertex splits) before
            giving up; one or two suffice in practice.

    The options are validated as :class:`RepairOptions` (``repair_mesh(V, F,
    **options.as_dict())`` runs a given one).

    Returns:
        :class:`RepairResult` with the repaired ``V``, ``F``, the output→input vertex and face
        maps and a :class:`RepairReport`.

    Raises:
        MeshError: bad options, shapes or dtypes, out-of-range indices, nothing left after the
            repair, or a mesh the rounds could not make valid (the message says which check
            failed; the error's fixes say which option would help).
    """
    RepairOptions(merge_duplicate_vertices=merge_duplicate_vertices,
                  nonmanifold_edges=nonmanifold_edges, orient=orient,
                  min_component_vertices=min_component_vertices,
                  keep_components=keep_components, max_rounds=max_rounds)  # validates them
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

    # 1. Non-finite vertices.
    finite = np.isfinite(V).all(axis=1)
    if not finite.all():
        rep.nonfinite_vertices = int((~finite).sum())
        ok = finite[F].all(axis=1)
        rep.faces_with_nonfinite_vertices = int((~ok).sum())
        F, face_id = F[ok], face_id[ok]

    # 2. Duplicate vertices: map each to the first vertex with the same bits (+0.0 folds -0.0).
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

    # 3. Collapsed, duplicate and degenerate faces.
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

    # Unreferenced: finite input vertices, not merged into another, used by no face now.
    candidates = int(finite.sum()) - rep.duplicate_vertices_merged
    rep.unreferenced_vertices_removed = candidates - int(np.unique(F).size)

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

    # 5. Components.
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

    # 6. Drop unreferenced vertices; keep the input order (a split's copies follow their
    # original, in fan order).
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
    return RepairResult(V=V_out, F=F, vertex_map=vmap, face_map=np.ascontiguousarray(face_id),
                        report=rep)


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
            # Keep, per such edge, the two faces best attached to the rest of the surface (most
            # edges shared with exactly one other face; ties: lowest face number) and delete the
            # others: dangling flaps and fins go, the main sheet stays.
            group_of = np.empty(sk.size, dtype=np.int64)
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

    # Fans: corners (3f + c) linked through the linked pairs, matched by vertex.
    s1, s2 = h1[linked], h2[linked]
    e1 = s1 - s1 % 3 + (s1 % 3 + 1) % 3
    e2 = s2 - s2 % 3 + (s2 % 3 + 1) % 3
    sd = same_dir[linked]
    a = np.concatenate([s1, e1])
    b = np.concatenate([np.where(sd, s2, e2), np.where(sd, e2, s2)])
    m = 3 * nf
    graph = sp.coo_matrix((np.ones(a.size, dtype=np.int8), (a, b)), shape=(m, m))
    n_fan, fan = csgraph.connected_components(graph, directed=False)
    fan_vertex = np.empty(n_fan, dtype=np.int64)
    fan_vertex[fan] = start
    fans_per_vertex = np.bincount(fan_vertex, minlength=n)
    split = fans_per_vertex > 1
    n_flip = int(flip.sum())
    if not big.any() and not split.any() and n_flip == 0 and linked.all():
        return F, face_id, vmap, True

    rep.faces_flipped += n_flip
    rep.nonmanifold_vertices_split += int(split.sum())
    rep.vertex_copies_added += int((fans_per_vertex[split] - 1).sum())
    # New vertex per fan, numbered by (current vertex, first corner) so unsplit vertices keep
    # their relative order.
    first_corner = np.full(n_fan, m, dtype=np.int64)
    np.minimum.at(first_corner, fan, np.arange(m))
    fan_order = np.lexsort((first_corner, fan_vertex))
    new_id = np.empty(n_fan, dtype=np.int64)
    new_id[fan_order] = np.arange(n_fan)
    F_new = new_id[fan].reshape(nf, 3)
    vmap_new = vmap[fan_vertex[fan_order]]
    if n_flip:
        F_new[flip] = F_new[flip][:, ::-1]
    return F_new, face_id, vmap_new, False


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
