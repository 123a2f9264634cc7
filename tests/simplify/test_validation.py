"""Tests of simplify.validation: every rejected input, and the topology helpers."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import grid, icosphere, octahedron, tetrahedron, two_tetrahedra

from simplify.errors import FmapHierError, MeshError
from simplify.validation import (
    DEGENERATE_AREA_RTOL,
    boundary_edges,
    boundary_vertices,
    connected_components,
    validate_mesh,
)

# --------------------------------------------------------------------------------------------
# Small meshes
# --------------------------------------------------------------------------------------------


def bowtie_cones() -> tuple[np.ndarray, np.ndarray]:
    """Two tetrahedra glued at one vertex (two closed fans around vertex 0)."""
    V, F = tetrahedron()
    V2 = -V[1:]  # mirror image through vertex 0 (the origin)
    F2 = np.where(F == 0, 0, F + 3)[:, ::-1]  # mirrored, so flip to stay outward
    return np.vstack([V, V2]), np.vstack([F, F2])


# --------------------------------------------------------------------------------------------
# Valid meshes
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mesh", [tetrahedron, octahedron, icosphere, grid, two_tetrahedra])
def test_valid_meshes_pass(mesh):
    V, F = mesh()
    V2, F2 = validate_mesh(V, F)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert V2.flags.c_contiguous and F2.flags.c_contiguous


def test_returns_copies_and_converts_types():
    V, F = icosphere(1)
    Vf = np.asfortranarray(V.astype(np.float32))
    Fi = np.asfortranarray(F.astype(np.int32))
    V_before, F_before = Vf.copy(), Fi.copy()
    V2, F2 = validate_mesh(Vf, Fi)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert V2.flags.c_contiguous and F2.flags.c_contiguous
    assert not np.shares_memory(V2, Vf) and not np.shares_memory(F2, Fi)
    V2[:] = 0
    F2[:] = 0
    np.testing.assert_array_equal(Vf, V_before)
    np.testing.assert_array_equal(Fi, F_before)
    # Already-canonical inputs are copied too.
    V3, F3 = validate_mesh(V, F)
    assert not np.shares_memory(V3, V) and not np.shares_memory(F3, F)


def test_accepts_lists_and_integer_coordinates():
    V, F = tetrahedron()
    V2, F2 = validate_mesh(V.astype(int).tolist(), F.tolist())
    assert V2.dtype == np.float64 and F2.dtype == np.int64


def test_unsigned_face_indices_accepted():
    V, F = octahedron()
    _, F2 = validate_mesh(V, F.astype(np.uint32))
    assert F2.dtype == np.int64


def test_small_scale_mesh_is_not_degenerate():
    # The degenerate-area tolerance is relative to the bounding box: units must not matter.
    V, F = icosphere(2)
    for scale in (1e-9, 1e9):
        V2, F2 = validate_mesh(V * scale, F)
        np.testing.assert_array_equal(V2, V * scale)
        np.testing.assert_array_equal(F2, F)


def test_boundary_and_components_are_valid():
    V, F = grid(5)
    V2, F2 = two_tetrahedra()
    V, F = np.vstack([V, V2 + 10]), np.vstack([F, F2 + len(V)])
    V3, F3 = validate_mesh(V, F)
    np.testing.assert_array_equal(V3, V)
    np.testing.assert_array_equal(F3, F)
    assert len(np.unique(connected_components(F3, len(V3)))) == 3  # the grid, two tetrahedra
    assert boundary_vertices(F3, len(V3)).sum() == 16  # the grid's rim only


def test_mesh_error_is_project_and_value_error():
    with pytest.raises(FmapHierError, match=r"mesh is empty \(0 vertices, 0 faces\)"):
        validate_mesh(np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(ValueError, match=r"mesh is empty \(0 vertices, 0 faces\)"):
        validate_mesh(np.zeros((0, 3)), np.zeros((0, 3), int))


# --------------------------------------------------------------------------------------------
# Invalid meshes: one test per check
# --------------------------------------------------------------------------------------------


def test_bad_vertex_shape():
    _, F = tetrahedron()
    with pytest.raises(MeshError, match=r"V must have shape \(n, 3\).*\(4, 2\)"):
        validate_mesh(np.zeros((4, 2)), F)
    with pytest.raises(MeshError, match="V must have shape"):
        validate_mesh(np.zeros(12), F)


def test_bad_vertex_dtype():
    V, F = tetrahedron()
    with pytest.raises(MeshError, match="numeric"):
        validate_mesh(V.astype(str), F)
    with pytest.raises(MeshError, match="numeric"):
        validate_mesh(V.astype(complex), F)


def test_ragged_input():
    with pytest.raises(MeshError, match="V cannot be converted"):
        validate_mesh([[0, 0, 0], [1, 0]], [[0, 1, 2]])


def test_bad_face_shape():
    V, F = tetrahedron()
    with pytest.raises(MeshError, match=r"F must have shape \(f, 3\)"):
        validate_mesh(V, F.ravel())


def test_polygon_faces_rejected():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    with pytest.raises(MeshError, match="polygons of size 4.*only triangle meshes.*triangulate"):
        validate_mesh(V, np.array([[0, 1, 2, 3]]))


def test_float_faces_rejected():
    V, F = tetrahedron()
    with pytest.raises(MeshError, match=r"F must be an integer array.*astype"):
        validate_mesh(V, F.astype(float))


def test_empty_mesh():
    with pytest.raises(MeshError, match=r"empty \(0 vertices, 0 faces\)"):
        validate_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(MeshError, match="empty"):
        validate_mesh([], [])


def test_no_faces_point_cloud():
    V, _ = tetrahedron()
    with pytest.raises(MeshError, match="empty.*0 faces.*point cloud"):
        validate_mesh(V, np.zeros((0, 3), dtype=int))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates(bad):
    V, F = octahedron()
    V[4, 1] = bad
    with pytest.raises(MeshError, match=r"NaN or infinite coordinates in 1 of 6 vertices \(vert"
                                        r"ices 4\)"):
        validate_mesh(V, F)


def test_negative_index():
    V, F = tetrahedron()
    F[2, 1] = -1
    with pytest.raises(MeshError, match=r"outside \[0, 3\] in 1 of 4 faces \(faces 2: "
                                        r"\[0, -1, 2\]\)"):
        validate_mesh(V, F)


def test_out_of_range_index():
    V, F = tetrahedron()
    F[1, 0] = 4
    with pytest.raises(MeshError, match=r"outside \[0, 3\] in 1 of 4 faces.*0-based"):
        validate_mesh(V, F)


def test_face_repeating_vertex():
    V, F = tetrahedron()
    F = np.vstack([F, [[1, 1, 2]]])
    with pytest.raises(MeshError, match=r"same vertex twice: 1 of 5 \(faces 4: \[1, 1, 2\]\)"):
        validate_mesh(V, F)


def test_duplicate_faces():
    V, F = tetrahedron()
    with pytest.raises(MeshError, match=r"duplicate faces: 1 .*\[1, 4\]"):
        validate_mesh(V, np.vstack([F, F[1]]))
    # The same triangle with the opposite orientation is a duplicate too.
    with pytest.raises(MeshError, match=r"duplicate face.*\[0, 4\]"):
        validate_mesh(V, np.vstack([F, F[0, ::-1]]))


def test_degenerate_face():
    V, F = grid(3)
    V = np.vstack([V, [[0.5, 0.0, 0.0]]])  # on the segment between vertices 0 and 3
    F = np.vstack([F, [[0, 9, 3]]])
    with pytest.raises(MeshError, match=r"degenerate \(zero-area\) faces: 1 of 9.*faces 8\)"):
        validate_mesh(V, F)


def test_degenerate_tolerance_is_relative():
    V, F = grid(3)
    diag2 = np.ptp(V, axis=0) @ np.ptp(V, axis=0)
    # A sliver of area ~ 0.1 * tol * diag^2 is degenerate, one of 10 * tol * diag^2 is not.
    for height, bad in [(0.1, True), (10.0, False)]:
        apex = [[1.0, -2 * height * DEGENERATE_AREA_RTOL * diag2, 0.0]]  # base (0,0)-(2,0)
        V2 = np.vstack([V, apex])
        F2 = np.vstack([F, [[0, 9, 6]]])  # vertices 0=(0,0), 6=(2,0)
        # The sliver's base edge (0, 6) is not an edge of the grid, so only area matters.
        if bad:
            with pytest.raises(MeshError, match="degenerate"):
                validate_mesh(V2, F2)
        else:
            # Passes the area check; fails later, at the sliver's bowtie corners 0 and 6.
            with pytest.raises(MeshError, match=r"non-manifold vertices.*\(vertices 0, 6 with "
                                                r"2, 2 fans\)") as info:
                validate_mesh(V2, F2)
            assert "degenerate" not in str(info.value)


def test_unreferenced_vertices():
    V, F = tetrahedron()
    V = np.vstack([V, [[5, 5, 5]], [[6, 6, 6]]])
    with pytest.raises(MeshError, match=r"not used by any face: 2 of 6 \(vertices 4, 5\)"
                                        r".*drop_unreferenced=True"):
        validate_mesh(V, F)


def test_drop_unreferenced_reindexes():
    V, F = tetrahedron()
    V_big = np.vstack([[[9, 9, 9]], V[:2], [[8, 8, 8]], V[2:]])  # insert at 0 and 3
    F_big = np.where(F >= 2, F + 2, F + 1)
    V2, F2 = validate_mesh(V_big, F_big, drop_unreferenced=True)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    assert V_big.shape == (6, 3)  # caller's array untouched


def test_non_manifold_edge():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(MeshError, match=r"non-manifold edges.*: 1 \(edges \[0, 1\] with 3 faces\)"):
        validate_mesh(V, F)


def test_non_manifold_vertex_two_cones():
    V, F = bowtie_cones()
    with pytest.raises(MeshError, match=r"non-manifold vertices.*bowtie.*: 1 \(vertices 0 "
                                        r"with 2 fans\)"):
        validate_mesh(V, F)


def test_non_manifold_vertex_two_triangles():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0]], float)
    F = np.array([[0, 1, 2], [0, 3, 4]])
    with pytest.raises(MeshError, match="non-manifold vertices.*vertices 0 with 2 fans"):
        validate_mesh(V, F)


def _brute_force_fans(F: np.ndarray, n: int) -> np.ndarray:
    """Per-vertex number of face fans, by a plain union-find around every vertex."""
    fans = np.zeros(n, dtype=int)
    for v in range(n):
        faces = [f for f in range(len(F)) if v in F[f]]
        parent = {f: f for f in faces}

        def find(f, parent=parent):
            while parent[f] != f:
                f = parent[f]
            return f

        for i in faces:
            for j in faces:
                if i < j and len(set(F[i]) & set(F[j])) == 2:  # share an edge (through v)
                    parent[find(i)] = find(j)
        fans[v] = len({find(f) for f in faces})
    return fans


@pytest.mark.parametrize("fraction", [0.6, 0.9, 0.97])
@pytest.mark.parametrize("seed", range(2))
def test_non_manifold_vertices_match_brute_force(seed, fraction):
    # Random face subsets of a sphere: boundaries everywhere and bowtie vertices where two
    # holes touch at a corner.
    V, F = icosphere(2)
    validate_mesh(V, F[1:])  # one hole: a valid disc-like boundary
    keep = np.random.default_rng(seed).random(len(F)) < fraction
    F = F[keep]
    fans = _brute_force_fans(F, len(V))
    bad = np.flatnonzero(fans > 1)
    if len(bad) == 0:
        V2, F2 = validate_mesh(V, F, drop_unreferenced=True)
        assert len(F2) == len(F) and len(V2) == len(np.unique(F))
    else:
        with pytest.raises(MeshError, match=r"non-manifold vertices") as info:
            validate_mesh(V, F, drop_unreferenced=True)
        # Counts agree (vertex numbering changes when unreferenced vertices are dropped).
        assert f"): {len(bad)} (vertices" in str(info.value)


def test_inconsistent_orientation():
    V, F = octahedron()
    F[3] = F[3, ::-1]
    with pytest.raises(MeshError, match=r"inconsistent face orientation: 3 interior edge.*"
                                        r"bfs_orient"):
        validate_mesh(V, F)


def test_mobius_strip_is_non_orientable():
    k = 8
    theta = 2 * np.pi * np.arange(k) / k

    def p(w):  # Möbius band of width 1 around a circle of radius 2
        r = 2 + 0.5 * w * np.cos(theta / 2)
        return np.stack([r * np.cos(theta), r * np.sin(theta), 0.5 * w * np.sin(theta / 2)], 1)

    V = np.vstack([p(-1.0), p(1.0)])  # L_i = i, R_i = k + i
    L, R = np.arange(k), k + np.arange(k)
    L1, R1 = np.roll(L, -1), np.roll(R, -1)
    L1[-1], R1[-1] = R[0], L[0]  # the half twist swaps the sides
    F = np.concatenate([np.stack([L, L1, R1], 1), np.stack([L, R1, R], 1)])
    with pytest.raises(MeshError, match="inconsistent face orientation.*non-orientable"):
        validate_mesh(V, F)


def test_checks_in_documented_order():
    # A mesh with both an out-of-range index and a repeated vertex reports the index first.
    V, F = tetrahedron()
    F = np.vstack([F, [[1, 1, 2]], [[0, 1, 9]]])
    with pytest.raises(MeshError, match="outside"):
        validate_mesh(V, F)


def test_error_lists_a_few_offenders():
    V, F = icosphere(2)
    V[:40] = np.nan
    with pytest.raises(MeshError, match=r"40 of 162 vertices \(vertices 0, 1, 2, 3, 4, "
                                        r"\.\.\. \(35 more\)\)"):
        validate_mesh(V, F)


def test_large_mesh_validates():
    # Its speed is measured by scripts/bench_io.py, not asserted here.
    V, F = icosphere(6)  # 40962 vertices, 81920 faces
    V2, F2 = validate_mesh(V, F)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


# --------------------------------------------------------------------------------------------
# Topology helpers
# --------------------------------------------------------------------------------------------


def test_connected_components():
    V, F = two_tetrahedra()
    labels = connected_components(F, len(V) + 1)  # one extra isolated vertex
    assert labels.dtype == np.int64 and labels.shape == (9,)
    assert len(np.unique(labels[:4])) == 1 and len(np.unique(labels[4:8])) == 1
    assert len(np.unique(labels)) == 3


def test_connected_components_checks_indices():
    _, F = tetrahedron()
    with pytest.raises(MeshError, match=r"F has vertex indices outside \[0, 2\]"):
        connected_components(F, 3)


def test_boundary_edges_grid():
    m = 4
    V, F = grid(m)
    E = boundary_edges(F)
    assert E.shape == (4 * (m - 1), 2) and E.dtype == np.int64
    # Every boundary edge is oriented as in its face.
    directed = {tuple(e) for f in F for e in zip(f, np.roll(f, -1), strict=True)}
    assert all(tuple(e) in directed for e in E)
    # Boundary loop: each boundary vertex starts exactly one and ends exactly one edge.
    assert sorted(E[:, 0]) == sorted(E[:, 1])
    mask = boundary_vertices(F, len(V))
    ij = np.stack(np.unravel_index(np.arange(m * m), (m, m)), 1)
    expected = ((ij == 0) | (ij == m - 1)).any(axis=1)
    np.testing.assert_array_equal(mask, expected)


def test_boundary_of_closed_mesh_is_empty():
    V, F = icosphere(1)
    assert boundary_edges(F).shape == (0, 2)
    assert not boundary_vertices(F, len(V)).any()
