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
input vertex of every output vertex and ``face_map`` the input face of every output face. The
steps are in :mod:`simplify._repair_steps`, the options, report and result types in
:mod:`simplify.repair_types` (all importable from here).
"""

from __future__ import annotations

import numpy as np

from simplify._repair_steps import (
    _coerce_input,
    _drop_unreferenced,
    _filter_components,
    _merge_vertices,
    _remove_bad_faces,
    _remove_nonfinite,
    _topology_rounds,
)
from simplify.repair_types import (
    NONMANIFOLD_EDGE_MODES,
    RepairOptions,
    RepairReport,
    RepairResult,
)

__all__ = ["NONMANIFOLD_EDGE_MODES", "RepairOptions", "RepairReport", "RepairResult", "repair_mesh"]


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
    V, F, face_id, rep = _coerce_input(V, F, nonmanifold_edges)
    n0 = V.shape[0]
    F, face_id, finite = _remove_nonfinite(V, F, face_id, rep)
    F = _merge_vertices(V, F, n0, rep, merge_duplicate_vertices)
    F, face_id = _remove_bad_faces(V, F, face_id, rep)
    # Unreferenced: finite input vertices, not merged into another, used by no face now.
    candidates = int(finite.sum()) - rep.duplicate_vertices_merged
    rep.unreferenced_vertices_removed = candidates - int(np.unique(F).size)
    F, face_id, vmap = _topology_rounds(V, F, face_id, rep, n0, nonmanifold_edges, orient,
                                        max_rounds)
    F, face_id = _filter_components(F, face_id, vmap, rep, min_component_vertices, keep_components)
    V_out, F, vmap = _drop_unreferenced(V, F, vmap, rep, nonmanifold_edges, max_rounds)
    return RepairResult(V=V_out, F=F, vertex_map=vmap, face_map=np.ascontiguousarray(face_id),
                        report=rep)
