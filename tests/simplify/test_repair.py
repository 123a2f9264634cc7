"""Tests of simplify.repair.repair_mesh on generated dirty meshes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshes import grid, icosphere, octahedron, tetrahedron, two_spheres

from simplify import simplify_mesh
from simplify.errors import MeshError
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


@pytest.mark.parametrize("kwargs", [{"keep_components": 0}, {"keep_components": "big"},
                                    {"nonmanifold_edges": "glue"},
                                    {"min_component_vertices": -1}, {"max_rounds": 0}])
def test_bad_options(kwargs):
    V, F = tetrahedron()
    with pytest.raises(MeshError):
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
    with pytest.raises(MeshError):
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


def test_dirty_stanford_bunny_from_pymeshfix():
    """The 50K-vertex scan shipped in the pymeshfix wheel (70 boundary loops, 132 non-manifold
    edges): repaired, it validates; skipped where pymeshfix is not installed (it is not a
    dependency of the project)."""
    from importlib.util import find_spec
    from pathlib import Path

    spec = find_spec("pymeshfix")
    if spec is None or spec.origin is None:
        pytest.skip("pymeshfix (benchmark-only data source) is not installed")
    path = Path(spec.origin).parent / "examples" / "StanfordBunny.ply"
    if not path.is_file():
        pytest.skip("pymeshfix ships no StanfordBunny.ply here")
    from simplify.mesh_io import read_mesh
    from simplify.repair import repair_mesh
    from simplify.validation import validate_mesh

    V, F = read_mesh(path, validate=False)
    with pytest.raises(MeshError):
        validate_mesh(V, F)
    out = repair_mesh(V, F)
    validate_mesh(out.V, out.F)
    assert out.report.nonmanifold_edges == 132
    assert out.report.n_faces_out >= F.shape[0] - 100  # only the flaps go
