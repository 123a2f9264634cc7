"""simplify.prereduce: fast-simplification and the engine, the cluster-mean restriction, the
check of the library's output and the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import icosphere, two_spheres, wavy_grid

from simplify import prereduce, simplify_mesh
from simplify.errors import SimplificationError, SimplificationWarning
from simplify.operators import vertex_masses
from simplify.prereduce import (
    cluster_mean_restriction,
    qem_prereduce,
    target_faces,
    triangle_quality,
)
from simplify.validation import connected_components, validate_mesh

MESHES = {"sphere": lambda: icosphere(3), "grid": lambda: wavy_grid(30),
          "two spheres": lambda: two_spheres(3)}


@pytest.mark.parametrize("method", ["fast", "engine"])
@pytest.mark.parametrize("mesh", sorted(MESHES))
def test_prereduction_is_a_valid_restriction(mesh, method):
    V, F = MESHES[mesh]()
    n = V.shape[0]
    w = n // 3
    r = qem_prereduce(V, F, w, method=method)
    assert r.method == method and r.note == ""
    m = r.vertices.shape[0]
    assert 0.9 * w <= m < n
    validate_mesh(r.vertices, r.faces)  # a valid oriented manifold
    assert (np.unique(connected_components(r.faces, m)).size
            == np.unique(connected_components(F, n)).size)
    P = r.restriction.tocoo()
    assert P.shape == (m, n) and (P.data > 0).all()
    np.testing.assert_allclose(r.restriction.sum(axis=1).A.ravel(), 1.0, atol=1e-14)
    # Every input vertex is in exactly one cluster, the row of its working vertex.
    assert np.bincount(P.col, minlength=n).max() == 1
    np.testing.assert_array_equal(r.assignment[P.col], P.row)
    assert np.bincount(r.assignment, minlength=m).min() >= 1


def test_fast_restriction_is_the_mass_weighted_cluster_mean():
    V, F = icosphere(3)
    r = qem_prereduce(V, F, 200, method="fast")
    mass = vertex_masses(V, F)
    x = np.random.default_rng(1).standard_normal(V.shape[0])
    y = r.restriction @ x
    # (P x)_k = Σ_{i→k} M_i x_i / Σ_{i→k} M_i: integrals over the clusters are kept.
    cluster_mass = np.bincount(r.assignment, weights=mass)
    np.testing.assert_allclose(y * cluster_mass, np.bincount(r.assignment, weights=mass * x),
                               rtol=1e-12, atol=1e-14)
    # P is the M-orthogonal projection onto cluster indicators: P (indicator of k) = e_k.
    np.testing.assert_allclose(r.restriction @ (r.assignment == 7), np.arange(len(y)) == 7,
                               atol=1e-14)


def test_cluster_mean_restriction_small():
    P = cluster_mean_restriction(np.array([0, 0, 1]), np.array([1.0, 3.0, 2.0]), 2)
    np.testing.assert_allclose(P.toarray(), [[0.25, 0.75, 0.0], [0.0, 0.0, 1.0]])


def test_fast_is_deterministic_and_closed_meshes_hit_the_size():
    V, F = icosphere(4)
    a = qem_prereduce(V, F, 700, method="fast")
    b = qem_prereduce(V, F, 700, method="fast")
    assert a.vertices.shape[0] == 700  # closed genus 0: f = 2(w − 2) exactly
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.assignment, b.assignment)


def test_target_faces():
    V, F = icosphere(3)
    assert target_faces(F, V.shape[0], 100) == 2 * (100 - 2)  # χ = 2, no boundary
    V, F = wavy_grid(10)  # a disc: χ = 1, 36 boundary edges
    assert target_faces(F, V.shape[0], 25) == round(2 * (25 - 1) - 36 * 0.5)


def test_triangle_quality():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [2, 0, 0.0]])
    q = triangle_quality(V, np.array([[0, 1, 2], [0, 1, 3]]))
    np.testing.assert_allclose(q, [1.0, 0.0], atol=1e-12)


def _working(V, F, w):
    r = qem_prereduce(V, F, w, method="engine")
    return r.vertices, r.faces, r.assignment


def test_check_accepts_a_good_working_mesh_and_names_each_defect():
    V, F = icosphere(3)
    Vw, Fw, a = _working(V, F, 200)
    assert prereduce._check_working(V, F, Vw, Fw, a, 200) == ""
    assert "stopped at" in prereduce._check_working(V, F, Vw, Fw, a, 400)
    bad = a.copy()
    bad[bad == 5] = 6
    assert "no input vertex" in prereduce._check_working(V, F, Vw, Fw, bad, 200)
    assert "not a valid manifold" in prereduce._check_working(
        V, F, Vw, np.vstack([Fw, Fw[:1]]), a, 200)
    sliver = Vw.copy()
    f = Fw[0]
    sliver[f[2]] = 0.5 * (sliver[f[0]] + sliver[f[1]]) + 1e-9  # a nearly flat triangle
    assert "quality below" in prereduce._check_working(V, F, sliver, Fw, a, 200)
    V2, F2 = two_spheres(3)  # two components, a working mesh of one
    Vw2, Fw2 = icosphere(2)
    a2 = np.arange(V2.shape[0]) % Vw2.shape[0]
    assert "1 connected components, the input 2" in prereduce._check_working(
        V2, F2, Vw2, Fw2, a2, Vw2.shape[0])


def test_auto_falls_back_to_the_engine_and_fast_raises(monkeypatch):
    V, F = icosphere(3)
    monkeypatch.setattr(prereduce, "_check_working", lambda *args: "a made-up defect")
    r = qem_prereduce(V, F, 200)
    assert r.method == "engine" and r.note == "a made-up defect"
    assert r.vertices.shape[0] == 200
    with pytest.raises(SimplificationError, match="a made-up defect"):
        qem_prereduce(V, F, 200, method="fast")
    with pytest.warns(SimplificationWarning, match="a made-up defect"):
        s = simplify_mesh(V, F, 60, k=8, prereduce=200)
    assert s.prereducer == "engine"


def test_unknown_method():
    V, F = icosphere(2)
    with pytest.raises(ValueError, match="prereducer must be one of"):
        qem_prereduce(V, F, 50, method="qslim")
