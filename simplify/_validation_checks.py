"""The topological checks of :func:`simplify.validation.validate_mesh` (private to it) and the
helpers they share with :mod:`simplify.validation`.

Checks 5 (faces repeating a vertex), 6 (duplicate faces) and 9–11 (non-manifold edges,
non-manifold vertices, inconsistent orientation) of ``validate_mesh``, each raising the
:class:`~simplify.errors.MeshError` of its check; the mesh is V (n, 3) float64 and F (f, 3)
int64, already checked for shapes, dtypes, finite coordinates and index range. All vectorised:
sorted edge keys, ``np.bincount`` and ``scipy.sparse.csgraph`` components of face corners.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from simplify.errors import MeshError

# How many offending indices an error message lists.
_N_EXAMPLES = 5

# The Python callers' way out of every repairable check (MeshError.repairable).
_REPAIR_HINT = "simplify.repair.repair_mesh(V, F) repairs it"


def _examples(items: np.ndarray, k: int = _N_EXAMPLES) -> str:
    """Format the first ``k`` entries of ``items`` (indices or rows) for an error message."""
    items = np.asarray(items)
    shown = ", ".join(str(x.tolist() if isinstance(x, np.ndarray) else x) for x in items[:k])
    more = f", ... ({len(items) - k} more)" if len(items) > k else ""
    return shown + more


def _group_sorted(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group equal entries of ``keys`` (m,) int64.

    Returns ``(order, starts, sizes)``: ``keys[order]`` is sorted, and group ``g`` is
    ``order[starts[g] : starts[g] + sizes[g]]``.
    """
    order = np.argsort(keys)
    sk = keys[order]
    is_start = np.empty(len(sk), dtype=bool)
    is_start[:1] = True
    np.not_equal(sk[1:], sk[:-1], out=is_start[1:])
    starts = np.flatnonzero(is_start)
    sizes = np.diff(np.append(starts, len(sk)))
    return order, starts, sizes


def _half_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directed half-edges of the faces.

    Half-edge ``h = 3 * f + c`` goes from corner ``c`` of face ``f`` to corner ``(c + 1) % 3``.
    Returns ``(start, end)`` vertex indices, each (3f,) int64.
    """
    return F.ravel(), np.roll(F, -1, axis=1).ravel()


def _undirected_keys(start: np.ndarray, end: np.ndarray, n: int) -> np.ndarray:
    """One int64 key per undirected edge: ``min * n + max`` (exact for n < 3e9)."""
    return np.minimum(start, end) * np.int64(n) + np.maximum(start, end)


def _check_repeated_vertices(F: np.ndarray) -> None:
    """Check 5: no face repeats a vertex."""
    nf = F.shape[0]
    repeats = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    if repeats.any():
        bad = np.flatnonzero(repeats)
        raise MeshError(
            f"faces using the same vertex twice: {len(bad)} of {nf} "
            f"(faces {_examples(bad)}: {_examples(F[bad])}); remove these collapsed faces",
            repairable=True, api_hint=_REPAIR_HINT,
        )


def _check_duplicate_faces(F: np.ndarray, n: int) -> None:
    """Check 6: no two faces have the same three vertices (in any order or orientation)."""
    # 6. Duplicate faces: same vertex set regardless of order, so sort each row first.
    Fs = np.sort(F, axis=1)
    if n < 2**21:  # one int64 key per face, n**3 < 2**63
        key = (Fs[:, 0] * n + Fs[:, 1]) * n + Fs[:, 2]
        order = np.argsort(key)
        ko = key[order]
        same_as_prev = ko[1:] == ko[:-1]
    else:  # lexicographic sort of the rows
        order = np.lexsort((Fs[:, 2], Fs[:, 1], Fs[:, 0]))
        Fo = Fs[order]
        same_as_prev = (Fo[1:] == Fo[:-1]).all(axis=1)
    if same_as_prev.any():
        # Pairs (first occurrence, duplicate) in original face numbering.
        dup_pos = np.flatnonzero(same_as_prev)
        pairs = np.stack([order[dup_pos], order[dup_pos + 1]], axis=1)
        pairs = np.sort(pairs, axis=1)
        pairs = pairs[np.argsort(pairs[:, 1], kind="stable")]
        raise MeshError(
            f"duplicate faces: {len(pairs)} (pairs of faces with the same three vertices: "
            f"{_examples(pairs)}); remove the duplicates",
            repairable=True,
            api_hint="e.g. keep the faces np.unique(np.sort(F, axis=1), axis=0, "
                     f"return_index=True)[1]; {_REPAIR_HINT}",
        )


def _check_manifold(F: np.ndarray, n: int) -> None:
    """Checks 9–11 on a mesh whose n vertices are all referenced: manifold edges, manifold
    vertices, consistent orientation."""
    start, end = _half_edges(F)
    order, starts, sizes = _check_nonmanifold_edges(n, start, end)
    same_dir, h1, h2 = _check_fans(F, n, start, order, starts, sizes)
    _check_orientation(start, end, same_dir, h1, h2)


def _check_nonmanifold_edges(n: int, start: np.ndarray, end: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check 9: no edge has more than two faces; returns the half-edges grouped by undirected
    edge (:func:`_group_sorted`)."""
    # 9. Non-manifold edges.
    order, starts, sizes = _group_sorted(_undirected_keys(start, end, n))
    big = sizes > 2
    if big.any():
        first = order[starts[big]]
        edges = np.sort(np.stack([start[first], end[first]], axis=1), axis=1)
        raise MeshError(
            f"non-manifold edges (shared by more than two faces): {int(big.sum())} "
            f"(edges {_examples(edges)} with {_examples(sizes[big])} faces); "
            "the mesh must be a 2-manifold — split or remove the extra faces",
            repairable=True, api_hint=_REPAIR_HINT,
        )
    return order, starts, sizes


def _check_fans(F: np.ndarray, n: int, start: np.ndarray, order: np.ndarray,
                starts: np.ndarray, sizes: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check 10: the faces around every vertex form one fan; returns (same_dir, h1, h2): the
    two half-edges h1, h2 of every interior edge and whether they run the same way."""
    # 10. Non-manifold vertices. Nodes are face corners (3f + c). Two faces sharing an edge
    # (a, b) link their a-corners and their b-corners. The components of this graph are the
    # fans of faces around each vertex; a manifold vertex has exactly one fan.
    nf = F.shape[0]
    pair = sizes == 2
    h1 = order[starts[pair]]
    h2 = order[starts[pair] + 1]
    s1, s2 = h1, h2
    e1 = h1 - h1 % 3 + (h1 % 3 + 1) % 3
    e2 = h2 - h2 % 3 + (h2 % 3 + 1) % 3
    same_dir = start[h1] == start[h2]
    # Match corners by vertex: same direction → start-start / end-end, else start-end crosswise.
    a = np.concatenate([s1, e1])
    b = np.concatenate([np.where(same_dir, s2, e2), np.where(same_dir, e2, s2)])
    m = 3 * nf
    graph = sp.coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(m, m))
    n_comp, labels = csgraph.connected_components(graph, directed=False)
    comp_vertex = np.empty(n_comp, dtype=np.int64)
    comp_vertex[labels] = F.ravel()
    fans = np.bincount(comp_vertex, minlength=n)
    if (fans > 1).any():
        bad = np.flatnonzero(fans > 1)
        raise MeshError(
            f"non-manifold vertices (the faces around the vertex form several separate fans, "
            f"e.g. two cones touching at their tips, a 'bowtie'): {len(bad)} (vertices "
            f"{_examples(bad)} with {_examples(fans[bad])} fans); duplicate such a vertex once "
            "per fan to make the mesh manifold",
            repairable=True, api_hint=_REPAIR_HINT,
        )
    return same_dir, h1, h2


def _check_orientation(start: np.ndarray, end: np.ndarray, same_dir: np.ndarray,
                       h1: np.ndarray, h2: np.ndarray) -> None:
    """Check 11: both faces of every interior edge traverse it in opposite directions."""
    # 11. Orientation: an interior edge must be traversed once in each direction.
    if same_dir.any():
        hb = h1[same_dir]
        edges = np.stack([start[hb], end[hb]], axis=1)
        faces = np.stack([hb // 3, h2[same_dir] // 3], axis=1)
        raise MeshError(
            f"inconsistent face orientation: {len(hb)} interior edge(s) "
            f"traversed in the same direction by both adjacent faces (directed edges "
            f"{_examples(edges)} in faces {_examples(faces)}); orient the faces consistently "
            "— if that is impossible the surface is non-orientable (Möbius strip) and is not "
            "supported",
            repairable=True, api_hint=f"e.g. igl.bfs_orient; {_REPAIR_HINT}",
        )
