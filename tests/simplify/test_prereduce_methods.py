"""simplify.prereduce: fast-simplification, its collapses replayed by the engine, the engine,
the cluster-mean restriction, the check of the library's output and the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import icosphere, two_spheres, wavy_grid

from simplify import prereduce, simplify_mesh
from simplify.errors import SimplificationError, SimplificationWarning
from simplify.operators import mesh_edges, vertex_masses
from simplify.prereduce import (
    cluster_mean_restriction,
    qem_prereduce,
    target_faces,
    triangle_quality,
)
from simplify.validation import connected_components, validate_mesh

MESHES = {"sphere": lambda: icosphere(3), "grid": lambda: wavy_grid(30),
          "two spheres": lambda: two_spheres(3)}


@pytest.mark.parametrize("method", ["fast", "replay", "engine"])
@pytest.mark.parametrize("mesh", sorted(MESHES))
def test_prereduction_is_a_valid_restriction(mesh, method):
    V, F = MESHES[mesh]()
    n = V.shape[0]
    w = n // 3
    r = qem_prereduce(V, F, w, method=method)
    assert r.method == method and r.note == ""
    m = r.vertices.shape[0]
    assert 0.9 * w <= m < n
    if method != "fast":
        assert m == w  # the engine's queue finishes at the exact size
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


def test_auto_falls_back_to_the_replay_and_fast_raises(monkeypatch):
    V, F = icosphere(3)
    monkeypatch.setattr(prereduce, "_check_working", lambda *args: "a made-up defect")
    r = qem_prereduce(V, F, 200)
    assert r.method == "replay" and r.note == "a made-up defect" and r.n_replayed > 0
    assert r.vertices.shape[0] == 200
    with pytest.raises(SimplificationError, match="a made-up defect"):
        qem_prereduce(V, F, 200, method="fast")
    with pytest.warns(SimplificationWarning, match="a made-up defect"):
        s = simplify_mesh(V, F, 60, k=8, prereduce=200)
    assert s.prereducer == "replay"


def _noisy_sphere():
    """An icosphere with Gaussian noise of one mean edge length: fast-simplification's output
    at 640 vertices has duplicate faces (it skips the link condition)."""
    V, F = icosphere(4)
    E = mesh_edges(F)
    h = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()
    return V + np.random.default_rng(0).normal(size=V.shape) * h, F


def test_replay_repairs_the_libraries_folded_output():
    V, F = _noisy_sphere()
    n, w = V.shape[0], 640
    collapses, result, why = prereduce._fast(V, F, w)
    assert result is None and "duplicate faces" in why  # the library alone fails here
    with pytest.warns(SimplificationWarning, match="duplicate faces"):
        s = simplify_mesh(V, F, 100, k=8, prereduce=w)
    assert s.prereducer == "replay"
    r = qem_prereduce(V, F, w)
    assert r.method == "replay" and "duplicate faces" in r.note
    assert r.vertices.shape[0] == w and r.reached_target
    validate_mesh(r.vertices, r.faces)
    # Most of the collapses are the library's, the rest the engine's queue.
    assert 0.8 * (n - w) < r.n_replayed < n - w == r.n_collapses
    P = r.restriction.tocoo()
    np.testing.assert_allclose(r.restriction.sum(axis=1).A.ravel(), 1.0, atol=1e-14)
    np.testing.assert_array_equal(r.assignment[P.col], P.row)


def test_replay_of_an_accepted_sequence_gives_the_libraries_clusters():
    V, F = icosphere(4)  # smooth: the engine accepts every one of the library's records
    fast = qem_prereduce(V, F, 640, method="fast")
    replay = qem_prereduce(V, F, 640, method="replay")
    assert replay.n_replayed == replay.n_collapses == V.shape[0] - 640
    # Same merges in the same order: the same partition of the input vertices.
    pairs = np.unique(np.stack([fast.assignment, replay.assignment]), axis=1)
    assert pairs.shape[1] == 640


def test_engine_replay_skips_records_it_cannot_commit():
    from simplify.engine import CollapseEngine

    V, F = icosphere(2)
    n = V.shape[0]
    E = mesh_edges(F)
    far = np.flatnonzero(np.linalg.norm(V - V[0], axis=1) > 1.5)[0]
    records = np.array([[0, 0], [-1, 3], [0, n + 5], [0, far],  # self, out of range, no edge
                        *E[:40], *E[:40]])  # the repeats name dead vertices or non-edges
    engine = CollapseEngine(V, F, cost="qem", placement="optimal")
    skipped = engine.replay(records, 20)
    assert skipped >= 4 and engine.n_alive == n - (len(records) - skipped)
    assert engine.run(20) and engine.n_alive == 20
    out = engine.output(True)
    validate_mesh(out.vertices, out.faces)
    np.testing.assert_allclose(out.restriction.sum(axis=1).A.ravel(), 1.0, atol=1e-14)
    with pytest.raises(ValueError, match="before run"):
        engine.replay(records, 10)
    with pytest.raises(ValueError, match=r"\(c, 2\)"):
        CollapseEngine(V, F, cost="qem").replay(records[:, :1], 10)


def test_unknown_method():
    V, F = icosphere(2)
    with pytest.raises(ValueError, match="prereducer must be one of"):
        qem_prereduce(V, F, 50, method="qslim")
