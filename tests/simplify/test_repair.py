"""Tests of simplify.repair.repair_mesh on generated dirty meshes."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshes import SPOT, grid, icosphere, octahedron, tetrahedron, two_spheres

from simplify import simplify_mesh
from simplify.errors import MeshError
from simplify.mesh_io import read_mesh
from simplify.repair import repair_mesh
from simplify.validation import connected_components, validate_mesh


def check_maps(V_in, F_in, res):
    """Output positions come from vertex_map; each output face is its input face (merged)."""
    np.testing.assert_array_equal(res.V, np.asarray(V_in, float)[res.vertex_map])
    P_out = np.sort(res.V[res.F].reshape(len(res.F), -1).view(
        [("x", float), ("y", float), ("z", float)]), axis=1)
    P_in = np.sort(np.asarray(V_in, float)[np.asarray(F_in)[res.face_map]].reshape(
        len(res.F), -1).view([("x", float), ("y", float), ("z", float)]), axis=1)
    np.testing.assert_array_equal(P_out, P_in)
    validate_mesh(res.V, res.F)


def bowtie_cones():
    V, F = tetrahedron()
    V2 = -V[1:]
    F2 = np.where(F == 0, 0, F + 3)[:, ::-1]
    return np.vstack([V, V2]), np.vstack([F, F2])


def test_clean_mesh_is_unchanged():
    V, F = icosphere(2)
    res = repair_mesh(V, F)
    np.testing.assert_array_equal(res.V, V)
    np.testing.assert_array_equal(res.F, F)
    np.testing.assert_array_equal(res.vertex_map, np.arange(len(V)))
    np.testing.assert_array_equal(res.face_map, np.arange(len(F)))
    assert not res.report.changed
    assert "nothing to repair" in str(res.report)


def test_triangle_soup_is_welded_back():
    V, F = icosphere(1)
    soup_V = V[F].reshape(-1, 3)  # every face with its own three vertices (STL-like)
    soup_F = np.arange(len(soup_V)).reshape(-1, 3)
    res = repair_mesh(soup_V, soup_F)
    assert res.V.shape == V.shape and res.F.shape == F.shape
    assert res.report.duplicate_vertices_merged == len(soup_V) - len(V)
    assert res.report.faces_flipped == 0
    check_maps(soup_V, soup_F, res)


def test_bad_faces_and_vertices_are_removed_and_counted():
    V, F = icosphere(1)
    n = len(V)
    V = np.vstack([V, [[np.nan, 0, 0], [5, 5, 5], [0.5, 0.5, 0.5]], V[:1]])  # nan, isolated,
    F = np.vstack([F,
                   [[0, 1, n]],  # uses the NaN vertex
                   [[2, 2, 3]],  # repeats a vertex
                   F[[4]][:, ::-1],  # duplicate of face 4 (reversed)
                   [[F[5, 0], F[5, 1], n + 3]],  # same as face 5 once n+3 is merged into 0?
                   ])
    # n + 3 duplicates vertex 0's position: the last face becomes [F50, F51, 0].
    res = repair_mesh(V, F)
    r = res.report
    assert r.nonfinite_vertices == 1 and r.faces_with_nonfinite_vertices == 1
    assert r.collapsed_faces >= 1 and r.duplicate_faces >= 1
    assert r.duplicate_vertices_merged == 1
    assert r.unreferenced_vertices_removed >= 2  # (5,5,5), (.5,.5,.5)
    assert res.V.shape[0] == n
    check_maps(V, F, res)


def test_zero_area_faces_are_removed():
    V, F = grid(4)
    V = np.vstack([V, [[0.5, 0.0, 0.0]]])  # on the boundary edge (0,0)-(1,0)
    F = np.vstack([F, [[0, len(V) - 1, 4]]])  # collinear: (0,0), (.5,0), (1,0)
    res = repair_mesh(V, F)
    assert res.report.degenerate_faces == 1
    assert res.F.shape == (len(F) - 1, 3)
    check_maps(V, F, res)


def test_bowtie_vertex_is_split():
    V, F = bowtie_cones()
    with pytest.raises(MeshError, match="non-manifold vertices"):
        validate_mesh(V, F)
    res = repair_mesh(V, F)
    assert res.report.nonmanifold_vertices_split == 1 and res.report.vertex_copies_added == 1
    assert res.V.shape[0] == len(V) + 1
    assert len(np.unique(connected_components(res.F, len(res.V)))) == 2
    assert (res.vertex_map == 0).sum() == 2
    check_maps(V, F, res)


def fin_mesh():
    """A closed octahedron with a dangling triangle (fin) on edge F[0, :2]."""
    V, F = octahedron()
    a, b = F[0, 0], F[0, 1]
    V = np.vstack([V, 0.5 * (V[a] + V[b]) * 2.0])
    F = np.vstack([F, [[a, b, len(V) - 1]]])
    return V, F


def test_nonmanifold_edge_remove_drops_the_fin():
    V, F = fin_mesh()
    with pytest.raises(MeshError, match="non-manifold edges"):
        validate_mesh(V, F)
    res = repair_mesh(V, F, nonmanifold_edges="remove")
    assert res.report.nonmanifold_edges == 1
    assert res.report.faces_removed_at_nonmanifold_edges == 1
    np.testing.assert_array_equal(res.face_map, np.arange(8))  # the 8 octahedron faces stay
    check_maps(V, F, res)


def test_nonmanifold_edge_cut_separates_the_sheets():
    V, F = fin_mesh()
    res = repair_mesh(V, F, nonmanifold_edges="cut", min_component_vertices=0)
    assert res.report.nonmanifold_edges_cut == 1
    assert res.F.shape[0] == len(F)  # no face lost
    assert len(np.unique(connected_components(res.F, len(res.V)))) == 2
    check_maps(V, F, res)
    # With the default component filter the 3-vertex fin goes.
    res = repair_mesh(V, F, nonmanifold_edges="cut")
    assert res.report.components_dropped == 1 and res.F.shape[0] == 8


def test_flipped_patch_is_reoriented_to_the_majority():
    V, F = octahedron()
    G = F.copy()
    G[[6, 7]] = G[[6, 7]][:, ::-1]
    res = repair_mesh(V, G)
    assert res.report.faces_flipped == 2
    np.testing.assert_array_equal(res.F, F)


def test_orient_false_cuts_instead_of_flipping():
    V, F = octahedron()
    G = F.copy()
    G[7] = G[7][::-1]
    res = repair_mesh(V, G, orient=False, min_component_vertices=0)
    assert res.report.faces_flipped == 0 and res.report.nonorientable_edges_cut == 3
    check_maps(V, G, res)


def mobius(n=8):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    V = []
    for s in (-0.3, 0.3):
        V.append(np.stack([(1 + s * np.cos(t / 2)) * np.cos(t),
                           (1 + s * np.cos(t / 2)) * np.sin(t), s * np.sin(t / 2)], axis=1))
    V = np.vstack(V)  # 0..n-1 inner edge, n..2n-1 outer edge
    F = []
    for i in range(n):
        j = (i + 1) % n
        a, b, c, d = i, j, n + i, n + j
        if j == 0:  # the half twist swaps the two edges
            b, d = d, b
        F += [[a, b, d], [a, d, c]]
    return V, np.array(F)


def test_mobius_strip_is_cut_open():
    V, F = mobius()
    with pytest.raises(MeshError, match="orientation"):
        validate_mesh(V, F)
    res = repair_mesh(V, F)
    assert res.report.nonorientable_edges_cut >= 1
    assert res.F.shape[0] == len(F)
    check_maps(V, F, res)


def test_component_selection():
    V, F = two_spheres(1)  # two spheres of 42 vertices
    Vt, Ft = tetrahedron()
    V = np.vstack([V, Vt + 10, Vt[:3] + 20])
    F = np.vstack([F, Ft + 84, [[88, 89, 90]]])  # + a tetrahedron and a lone triangle
    res = repair_mesh(V, F)  # min_component_vertices=4 drops the lone triangle
    assert res.report.components_in == 4 and res.report.components_dropped == 1
    assert res.report.components_out == 3
    res = repair_mesh(V, F, keep_components="largest")
    assert res.V.shape[0] == 42 and res.vertex_map.max() < 42  # the first sphere (tie: first)
    res = repair_mesh(V, F, keep_components=2)
    assert res.V.shape[0] == 84
    res = repair_mesh(V, F, min_component_vertices=5)
    assert res.V.shape[0] == 84
    res = repair_mesh(V, F, min_component_vertices=0)
    assert res.V.shape[0] == len(V)
    with pytest.raises(MeshError, match="no component left"):
        repair_mesh(V, F, min_component_vertices=100)


@pytest.mark.parametrize("kwargs, match", [
    ({"keep_components": 0}, "keep_components must be 'all', 'largest' or a positive integer, "
                             "got 0"),
    ({"keep_components": "big"}, "keep_components must be .*, got 'big'"),
    ({"nonmanifold_edges": "glue"}, r"nonmanifold_edges must be one of \('cut', 'remove'\), "
                                    "got 'glue'"),
    ({"min_component_vertices": -1}, "min_component_vertices must be an integer >= 0, got -1"),
    ({"max_rounds": 0}, "max_rounds must be a positive integer, got 0")])
def test_bad_options(kwargs, match):
    V, F = tetrahedron()
    with pytest.raises(MeshError, match=match):
        repair_mesh(V, F, **kwargs)


def test_unrepairable_inputs_raise():
    V, F = tetrahedron()
    with pytest.raises(MeshError, match="outside"):
        repair_mesh(V, F + 1)
    with pytest.raises(MeshError, match="empty"):
        repair_mesh(V, np.zeros((0, 3), int))
    with pytest.raises(MeshError, match="no valid face"):
        repair_mesh(np.zeros((3, 3)), [[0, 1, 2]])


def dirty_sphere():
    """A level-3 icosphere with every kind of damage at once."""
    V, F = icosphere(3)
    n = len(V)
    F = F.copy()
    F[10:40] = F[10:40][:, ::-1]  # a flipped patch
    F = np.vstack([F, F[:5], [[0, 0, 1]]])  # duplicate and collapsed faces
    Vt, Ft = tetrahedron()
    V = np.vstack([V, V[F[100, 0]] + 0.3 * Vt[1:], [[np.nan, 1, 1]], V[:20] * 1.0])
    F = np.vstack([F, np.where(Ft == 0, F[100, 0], Ft + n - 1)[:, ::-1],  # bowtie cone
                   [[F[200, 0], F[200, 1], n + 3]],  # fin on an edge
                   [[n + 4, n + 5, n + 6]]])  # a triangle on welded copies of 0, 1, 2
    return V, F


def test_dirty_sphere_repairs_and_simplifies():
    V, F = dirty_sphere()
    with pytest.raises(MeshError, match=r"NaN or infinite coordinates in 1 of \d+ vertices"):
        validate_mesh(V, F)
    res = repair_mesh(V, F)
    check_maps(V, F, res)
    r = res.report
    assert r.faces_flipped == 30 and r.duplicate_faces >= 5 and r.collapsed_faces >= 1
    assert r.nonfinite_vertices == 1 and r.nonmanifold_vertices_split >= 1
    s = simplify_mesh(res.V, res.F, 100, k=10)
    validate_mesh(s.vertices, s.faces)


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(3, 9), faces=st.lists(st.tuples(st.integers(0, 8), st.integers(0, 8),
                                                      st.integers(0, 8)), min_size=1,
                                            max_size=14),
       seed=st.integers(0, 1000), mode=st.sampled_from(["remove", "cut"]),
       orient=st.booleans(), weld=st.booleans())
def test_random_soups_end_valid_or_in_mesh_error(n, faces, seed, mode, orient, weld):
    rng = np.random.default_rng(seed)
    V = rng.integers(0, 3, size=(n, 3)).astype(float)  # coarse grid: duplicates, collinear
    F = np.asarray(faces) % n
    try:
        res = repair_mesh(V, F, nonmanifold_edges=mode, orient=orient,
                          merge_duplicate_vertices=weld, min_component_vertices=0)
    except MeshError as e:
        assert str(e)
        return
    check_maps(V, F, res)


def independent_manifold_check(V: np.ndarray, F: np.ndarray) -> tuple[int, int]:
    """An oriented 2-manifold with boundary, checked in plain numpy (not with validate_mesh):
    finite positions, every vertex used, no repeated vertex in a face, no duplicate face, every
    directed edge once (consistent orientation, at most two faces per edge), one fan per vertex
    (a vertex's boundary edges: at most one in and one out). Returns (Euler characteristic,
    number of boundary loops)."""
    n = len(V)
    assert np.isfinite(V).all()
    assert np.array_equal(np.unique(F), np.arange(n))  # every vertex used, nothing else
    assert (F[:, 0] != F[:, 1]).all() and (F[:, 1] != F[:, 2]).all() and (F[:, 2] != F[:, 0]).all()
    assert len(np.unique(np.sort(F, axis=1), axis=0)) == len(F)
    directed = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    assert len(np.unique(directed, axis=0)) == len(directed)  # oriented, ≤ 2 faces per edge
    undirected, count = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    # Boundary edges (one face), kept in their face's direction.
    twin = {tuple(e) for e in directed.tolist()}
    boundary = np.array([e for e in directed.tolist() if (e[1], e[0]) not in twin],
                        dtype=np.int64).reshape(-1, 2)
    assert len(boundary) == (count == 1).sum()
    assert (np.bincount(boundary[:, 0], minlength=n) <= 1).all()  # no bowtie on the boundary
    assert (np.bincount(boundary[:, 0], minlength=n)
            == np.bincount(boundary[:, 1], minlength=n)).all()
    # One fan around every interior vertex: its faces are connected through its edges.
    for v in np.unique(F):
        ring = F[(F == v).any(axis=1)]
        spokes = [tuple(sorted(set(f.tolist()) - {v})) for f in ring]
        parent = list(range(len(spokes)))

        def find(i, parent=parent):
            while parent[i] != i:
                i = parent[i]
            return i

        for i, a in enumerate(spokes):
            for j in range(i):
                if set(a) & set(spokes[j]):
                    parent[find(i)] = find(j)
        assert len({find(i) for i in range(len(spokes))}) == 1, f"vertex {v}: several fans"
    nxt = dict(boundary.tolist())
    loops, seen = 0, set()
    for start in nxt:
        if start not in seen:
            loops += 1
            v = start
            while v not in seen:
                seen.add(v)
                v = nxt[v]
    return n - len(undirected) + len(F), loops


def dirty_scan(n_holes: int = 12, n_flaps: int = 40, seed: int = 0):
    """The bundled Spot (genus 0) damaged like a raw scan: ``n_holes`` holes (a vertex star
    removed; its centre then unreferenced) and ``n_flaps`` folded flaps (a face [a, b, c] over two
    edges a-b, b-c of the surface: two non-manifold edges each, like the 66 flaps on 132 edges of
    the pymeshfix Stanford bunny). Sites are at least four edges apart. Returns V, F, the indices of
    the flap faces in F and the number of surface faces."""
    V, F = read_mesh(SPOT)
    n = len(V)
    A = sp.coo_matrix((np.ones(3 * len(F)), (F.ravel(), np.roll(F, -1, axis=1).ravel())),
                      shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(int)
    two_ring = ((A + sp.eye(n)) @ (A + sp.eye(n)) > 0).tocsr()
    taken = np.zeros(n, bool)
    holes, flaps = [], []
    for v in np.random.default_rng(seed).permutation(n):
        if len(holes) == n_holes and len(flaps) == n_flaps:
            break
        near = two_ring[v].indices
        if taken[near].any():
            continue
        if len(holes) < n_holes:
            holes.append(v)
        else:
            ring = A[v].indices
            a, c = next((a, c) for a in ring for c in ring if a < c and not A[a, c])
            flaps.append([a, v, c])
        taken[A[v].indices] = taken[v] = True
    assert len(holes) == n_holes and len(flaps) == n_flaps
    F = F[~np.isin(F, holes).any(axis=1)]
    return V, np.vstack([F, flaps]), np.arange(len(F), len(F) + n_flaps), len(F)


def test_dirty_scan_is_repaired_to_a_valid_surface():
    """Replaces a test on the pymeshfix bunny (pymeshfix is no dependency, so it never ran in
    CI): the same kind of damage on the bundled mesh, the result checked independently."""
    V, F, flaps, n_surface = dirty_scan()
    with pytest.raises(MeshError, match=r"non-manifold edges.*: 80 "):
        validate_mesh(V, F, drop_unreferenced=True)
    res = repair_mesh(V, F)
    check_maps(V, F, res)  # includes validate_mesh
    r = res.report
    assert r.nonmanifold_edges == 2 * len(flaps)
    assert r.faces_removed_at_nonmanifold_edges == len(flaps)
    # Exactly the flaps go (remove mode keeps the two faces best attached to the surface).
    np.testing.assert_array_equal(res.face_map, np.arange(n_surface))
    assert r.unreferenced_vertices_removed == 12  # the hole centres
    assert r.faces_flipped == 0 and r.vertex_copies_added == 0 and r.components_out == 1
    euler, loops = independent_manifold_check(res.V, res.F)
    assert loops == 12 and euler == 2 - loops  # a sphere with 12 holes
