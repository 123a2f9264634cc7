"""Input validation (meshes, and the integer-count arguments of every package) and basic
topology queries for triangle meshes.

Every mesh entering the project goes through :func:`validate_mesh`, which either returns clean
``(V, F)`` arrays (float64 (n, 3) and int64 (f, 3), C-contiguous copies) or raises
:class:`~simplify.errors.MeshError` naming what is wrong, how many elements are affected, a few
offending indices and how to fix it.

The accepted meshes are *oriented 2-manifolds, possibly with boundary*: every edge has one or
two faces, the faces around every vertex form a single fan (disc or half-disc), and the two faces
of every interior edge traverse it in opposite directions. Several connected components are fine.

All checks are vectorised (sorted edge keys, ``np.unique`` / ``np.bincount`` and
``scipy.sparse.csgraph``), so validating a 100K-face mesh takes milliseconds. The topological
checks (repeated vertices, duplicate faces, manifold edges and vertices, orientation) are in
:mod:`simplify._validation_checks`.
"""

from __future__ import annotations

from numbers import Integral
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from simplify._validation_checks import (
    _REPAIR_HINT,
    _check_duplicate_faces,
    _check_manifold,
    _check_repeated_vertices,
    _examples,
    _half_edges,
    _undirected_keys,
)
from simplify.errors import Fix, MeshError, SimplificationError
from simplify.operators import face_areas

__all__ = [
    "DEGENERATE_AREA_RTOL",
    "DROP_UNREFERENCED",
    "boundary_edges",
    "boundary_vertices",
    "check_count",
    "connected_components",
    "is_count",
    "options_or_default",
    "validate_mesh",
]

#: A face is degenerate when ``area <= DEGENERATE_AREA_RTOL * diag**2``, ``diag`` being the
#: length of the bounding-box diagonal of the referenced vertices. The tolerance is relative so
#: that the verdict does not depend on the units the mesh was modelled in; 1e-14 only flags
#: faces that are zero-area up to float64 rounding (slivers of a well-scaled mesh are ~1e-8+).
DEGENERATE_AREA_RTOL = 1e-14

#: Accepted range of the bounding-box diagonal of the referenced vertices (in the input's units):
#: squared lengths and triangle areas must stay far from float64 over- and underflow.
MIN_EXTENT = 1e-100
MAX_EXTENT = 1e100

#: The fix of the "unreferenced vertices" error (a keyword of :func:`validate_mesh` and of every
#: reader that validates).
DROP_UNREFERENCED = Fix("drop_unreferenced", True, "remove them and reindex the faces")


# --------------------------------------------------------------------------------------------
# Counts: the one integer-argument check of every package
# --------------------------------------------------------------------------------------------


def is_count(value: Any, minimum: int | None = 1, maximum: int | None = None) -> bool:
    """Whether ``value`` is an integer (Python or NumPy, not a bool) in [minimum, maximum]
    (None: no bound on that side)."""
    return (isinstance(value, Integral) and not isinstance(value, bool)
            and (minimum is None or value >= minimum)
            and (maximum is None or value <= maximum))


def check_count(name: str, value: Any, minimum: int = 1, maximum: int | None = None, *,
                error: type[Exception] = SimplificationError) -> int:
    """``value`` as an int when :func:`is_count`, else ``error`` (the caller's package error)
    saying "NAME must be an integer >= MINIMUM" (or "in [MINIMUM, MAXIMUM]")."""
    if not is_count(value, minimum, maximum):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise error(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)


def options_or_default(value: Any, cls: type, name: str, *,
                       error: type[Exception] = SimplificationError) -> Any:
    """An options object taken whole: ``value`` when it is a ``cls``, ``cls()`` (the defaults)
    for None, else ``error`` naming the argument."""
    if value is None:
        return cls()
    if not isinstance(value, cls):
        raise error(f"{name} must be a {cls.__name__} (or None for the defaults), got "
                    f"{type(value).__name__}")
    return value


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------


def _coerce_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Check shapes and dtypes of ``(V, F)``; return them as arrays (F keeps its integer dtype).

    Empty 1-D inputs (``[]``) are accepted here and reshaped to (0, 3), so that the caller gets
    the more helpful "empty mesh" message instead of a shape complaint.
    """
    try:
        V = np.asarray(V)
    except (ValueError, TypeError) as e:  # ragged nested lists
        raise MeshError(f"V cannot be converted to an array ({e}); expected shape (n, 3)") from e
    try:
        F = np.asarray(F)
    except (ValueError, TypeError) as e:
        raise MeshError(f"F cannot be converted to an array ({e}); expected shape (f, 3)") from e

    if V.ndim == 1 and V.size == 0:
        V = V.reshape(0, 3)
    if F.ndim == 1 and F.size == 0:
        F = F.reshape(0, 3)

    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(
            f"V must have shape (n, 3) (one row of x, y, z per vertex), got shape {V.shape}"
        )
    if V.dtype.kind not in "iuf" and V.size:  # an empty list has dtype float64 anyway
        raise MeshError(
            f"V must be a numeric (float or integer) array, got dtype {V.dtype}",
            api_hint="convert it with np.asarray(V, dtype=np.float64)",
        )
    if F.ndim != 2:
        raise MeshError(
            f"F must have shape (f, 3) (one row of vertex indices per triangle), "
            f"got shape {F.shape}"
        )
    if F.shape[1] != 3:
        raise MeshError(
            f"F has {F.shape[1]} columns: the mesh has polygons of size {F.shape[1]}, but only "
            "triangle meshes are supported; triangulate the mesh first "
            "(e.g. trimesh, MeshLab 'Turn into Pure-Triangular mesh', Blender 'Triangulate')"
        )
    if F.dtype.kind not in "iu" and F.size:  # np.asarray([]) is float64: let "empty" win
        raise MeshError(
            f"F must be an integer array of vertex indices, got dtype {F.dtype}; "
            "if the values are whole numbers, convert with F.astype(np.int64)"
        )
    return V, F


def _check_finite_and_indices(V: np.ndarray, F: np.ndarray) -> None:
    """Raise if a coordinate is NaN/inf or a face index is negative / >= n."""
    n = V.shape[0]
    finite = np.isfinite(V).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise MeshError(
            f"NaN or infinite coordinates in {len(bad)} of {n} vertices "
            f"(vertices {_examples(bad)}); remove them and the faces using them",
            repairable=True, api_hint=_REPAIR_HINT,
        )
    bad_rows = ((F < 0) | (F >= n)).any(axis=1)
    if bad_rows.any():
        bad = np.flatnonzero(bad_rows)
        raise MeshError(
            f"vertex indices outside [0, {n - 1}] in {len(bad)} of {F.shape[0]} faces "
            f"(faces {_examples(bad)}: {_examples(F[bad])}); "
            "indices must be 0-based and smaller than the number of vertices"
        )


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def validate_mesh(
    V, F, *, drop_unreferenced: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Check that ``(V, F)`` is a valid oriented manifold triangle mesh; return clean copies.

    Parameters
    ----------
    V : (n, 3) array_like of float or int
        Vertex positions.
    F : (f, 3) array_like of int
        Triangles as 0-based vertex indices.
    drop_unreferenced : bool
        If True, vertices used by no face are removed (and ``F`` reindexed) instead of being
        reported as an error.

    Returns
    -------
    V : (n', 3) float64, C-contiguous (a new array; the input is never modified)
    F : (f, 3) int64, C-contiguous (a new array)

    Raises
    ------
    MeshError
        On the first failing check, in this order:

        1. ``V`` is not a numeric (n, 3) array, ``F`` not an integer (f, 3) array
           (in particular, polygon meshes are rejected);
        2. the mesh is empty (no vertices or no faces);
        3. NaN / infinite coordinates;
        4. negative or out-of-range face indices;
        5. faces repeating a vertex, e.g. ``[4, 4, 7]``;
        6. duplicate faces (same three vertices, in any order or orientation);
        7. a bounding-box diagonal ``diag`` of the referenced vertices outside
           [:data:`MIN_EXTENT`, :data:`MAX_EXTENT`] = [1e-100, 1e100] (float64 areas would
           over- or underflow); degenerate faces: ``area <= 1e-14 * diag**2`` (see
           :data:`DEGENERATE_AREA_RTOL`);
        8. unreferenced vertices (unless ``drop_unreferenced``);
        9. non-manifold edges (an edge shared by more than two faces);
        10. non-manifold vertices (the faces around a vertex form several fans, e.g. two
            cones touching at their apex — a "bowtie");
        11. inconsistent orientation (both faces of an interior edge traverse it in the same
            direction, i.e. a directed edge appears twice).

        Boundaries and multiple connected components are valid. The errors of checks 3, 5, 6,
        7 (degenerate faces) and 8–11 are ``repairable`` (:func:`simplify.repair.repair_mesh`);
        check 8's carries the fix :data:`DROP_UNREFERENCED`.
    """
    V, F = _coerce_arrays(V, F)
    n, nf = V.shape[0], F.shape[0]
    if n == 0 or nf == 0:
        raise MeshError(
            f"mesh is empty ({n} vertices, {nf} faces); "
            "a triangle mesh needs at least 3 vertices and 1 face"
            + (" (the input looks like a point cloud)" if n > 0 else "")
        )
    _check_finite_and_indices(V, F)

    # Copies in the canonical dtypes; from here on nothing aliases the caller's arrays.
    V = np.array(V, dtype=np.float64, order="C", copy=True)
    F = np.array(F, dtype=np.int64, order="C", copy=True)
    _check_repeated_vertices(F)  # 5.
    _check_duplicate_faces(F, n)  # 6.
    used = _check_extent_and_areas(V, F)  # 7.
    V, F = _unreferenced(V, F, used, drop_unreferenced)  # 8.
    _check_manifold(F, V.shape[0])  # 9.-11.
    return V, F


def _check_extent_and_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Check 7: the bounding-box diagonal of the referenced vertices in [MIN_EXTENT,
    MAX_EXTENT], no degenerate face; returns the mask (n,) of the referenced vertices."""
    n, nf = V.shape[0], F.shape[0]
    # 7. Degenerate (zero-area) faces, with a tolerance relative to the mesh size.
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    Vu = V[used]
    with np.errstate(over="ignore"):  # a span near the float64 limit overflows: caught below
        diag = float(np.linalg.norm(Vu.max(axis=0) - Vu.min(axis=0)))
    if not (diag == 0.0 or MIN_EXTENT <= diag <= MAX_EXTENT):
        # Outside this range squared lengths and areas over- or underflow in float64, and every
        # later stage (areas, cotangent weights, eigenpairs) would silently compute garbage.
        raise MeshError(
            f"the mesh's bounding-box diagonal is {diag:g}, outside [{MIN_EXTENT:g}, "
            f"{MAX_EXTENT:g}]: areas would over- or underflow in float64; rescale the "
            "coordinates (e.g. V / np.abs(V).max())"
        )
    areas = face_areas(V, F)
    degenerate = areas <= DEGENERATE_AREA_RTOL * diag * diag
    if degenerate.any():
        bad = np.flatnonzero(degenerate)
        raise MeshError(
            f"degenerate (zero-area) faces: {len(bad)} of {nf} "
            f"(area <= {DEGENERATE_AREA_RTOL:g} * bbox_diagonal^2; faces {_examples(bad)}); "
            "remove them or collapse their shortest edge",
            repairable=True, api_hint=f"e.g. igl.collapse_small_triangles; {_REPAIR_HINT}",
        )
    return used


def _unreferenced(V: np.ndarray, F: np.ndarray, used: np.ndarray, drop_unreferenced: bool
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Check 8: the vertices not in ``used`` dropped (F reindexed) when ``drop_unreferenced``,
    else an error if there are any; returns (V, F)."""
    n = V.shape[0]
    # 8. Unreferenced vertices.
    if not used.all():
        if drop_unreferenced:
            new_index = np.cumsum(used) - 1
            F = np.ascontiguousarray(new_index[F])
            V = np.ascontiguousarray(V[used])
        else:
            bad = np.flatnonzero(~used)
            raise MeshError(
                f"vertices not used by any face: {len(bad)} of {n} (vertices {_examples(bad)})",
                repairable=True, fixes=[DROP_UNREFERENCED],
            )
    return V, F


# --------------------------------------------------------------------------------------------
# Topology queries
# --------------------------------------------------------------------------------------------


def _check_faces(F, n: int | None = None) -> np.ndarray:
    F = np.asarray(F)
    if F.ndim == 1 and F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and F.dtype.kind not in "iu"):
        raise MeshError(f"F must be an integer array of shape (f, 3), got {F.dtype} {F.shape}")
    F = F.astype(np.int64, copy=False)
    if n is not None and F.size and (F.min() < 0 or F.max() >= n):
        raise MeshError(f"F has vertex indices outside [0, {n - 1}]")
    return F


def connected_components(F, n_vertices: int) -> np.ndarray:
    """Connected-component label of every vertex.

    Parameters
    ----------
    F : (f, 3) int array
        Triangles.
    n_vertices : int
        Number of vertices ``n`` (vertices used by no face get a component of their own).

    Returns
    -------
    labels : (n,) int64
        ``labels[i] == labels[j]`` iff vertices i and j are connected through edges of ``F``;
        labels are ``0 .. n_components - 1``.
    """
    F = _check_faces(F, n_vertices)
    start, end = _half_edges(F)
    adj = sp.coo_matrix(
        (np.ones(len(start), dtype=np.int8), (start, end)), shape=(n_vertices, n_vertices)
    )
    _, labels = csgraph.connected_components(adj, directed=False)
    return labels.astype(np.int64)


def boundary_edges(F) -> np.ndarray:
    """Directed boundary edges: edges belonging to exactly one face.

    Parameters
    ----------
    F : (f, 3) int array
        Triangles.

    Returns
    -------
    E : (b, 2) int64
        ``E[k] = (i, j)`` in the orientation of the face that owns the edge (so for an outward
        oriented mesh, boundary loops run consistently), ordered by face then corner. Edges of
        non-manifold edges (three or more faces) are not boundary edges.
    """
    F = _check_faces(F)
    if F.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.int64)
    start, end = _half_edges(F)
    n = int(F.max()) + 1
    keys = _undirected_keys(start, end, n)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    on_boundary = counts[inverse.ravel()] == 1
    return np.stack([start[on_boundary], end[on_boundary]], axis=1)


def boundary_vertices(F, n: int) -> np.ndarray:
    """Mask of the vertices lying on a boundary edge.

    Parameters
    ----------
    F : (f, 3) int array
        Triangles.
    n : int
        Number of vertices.

    Returns
    -------
    mask : (n,) bool
        True for the endpoints of :func:`boundary_edges`.
    """
    F = _check_faces(F, n)
    mask = np.zeros(n, dtype=bool)
    mask[boundary_edges(F).ravel()] = True
    return mask
