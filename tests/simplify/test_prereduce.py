"""QEM pre-reduction in simplify_mesh: composed restriction, assignment and functional map."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import icosphere, two_spheres, wavy_grid

from simplify import api, simplify_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.errors import SimplificationError
from simplify.operators import laplacian_operators, normalize_area


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3)  # 642 vertices


@pytest.fixture(scope="module")
def composed(sphere):
    V, F = sphere
    return simplify_mesh(V, F, 60, k=12, prereduce=250, fine_spectrum=True)


def test_composed_restriction_is_row_stochastic(sphere, composed):
    V, _ = sphere
    P = composed.restriction.tocsr()
    assert composed.prereduced_vertices == 250
    assert P.shape == (60, len(V))
    assert (P.data > 0).all()
    np.testing.assert_allclose(P.sum(axis=1).A.ravel(), 1.0, atol=1e-14)  # rows sum to 1
    np.testing.assert_allclose(P @ np.ones(len(V)), 1.0, atol=1e-14)  # P·1 = 1
    # Constants are exactly reproduced, and so (rows are convex weights) are bounds.
    x = np.random.default_rng(0).random(len(V))
    y = P @ x
    assert y.min() >= x.min() - 1e-15 and y.max() <= x.max() + 1e-15


def test_composed_assignment_is_consistent_with_P(sphere, composed):
    V, _ = sphere
    a = composed.assignment
    assert a.shape == (len(V),) and a.min() >= 0 and a.max() < composed.n_coarse
    assert np.bincount(a, minlength=composed.n_coarse).min() >= 1
    # A fine vertex only contributes to the coarse vertex it was merged into (through both
    # stages): every non-zero P[j, i] has a[i] == j.
    P = composed.restriction.tocoo()
    np.testing.assert_array_equal(a[P.col], P.row)


def test_composed_fmap_is_against_the_fine_eigenpairs(sphere, composed):
    V, F = sphere
    assert composed.spectrum_of == "input"
    Vu, _ = normalize_area(V, F)
    L, mass = laplacian_operators(Vu, F)
    evals, evecs = laplacian_eigenpairs(L, mass, 12)
    np.testing.assert_array_equal(composed.fine_eigenvalues, evals)
    Vc = composed.vertices * composed.scale
    Lc, mass_c = laplacian_operators(Vc, composed.faces)
    C = composed.coarse_eigenvectors.T @ (mass_c[:, None] * (composed.restriction @ evecs))
    np.testing.assert_allclose(composed.fmap, C, atol=1e-10)
    assert composed.fmap.shape == (12, 12)
    # P·1 = 1, so the constant goes to the constant: C[0, 0] = sqrt(coarse area) (fine area 1).
    np.testing.assert_allclose(composed.fmap[0, 0], np.sqrt(mass_c.sum()), rtol=1e-12)
    np.testing.assert_allclose(composed.fmap[1:, 0], 0.0, atol=1e-10)


def test_working_mesh_spectrum_option(sphere):
    V, F = sphere
    r = simplify_mesh(V, F, 60, k=12, prereduce=250, fine_spectrum=False)
    assert r.spectrum_of == "prereduced"
    assert r.fine_eigenvectors.shape == (250, 12)
    assert r.restriction.shape == (60, len(V))
    assert "eigensolve" not in r.timings and "prereduce" in r.timings


def test_without_prereduction_results_are_unchanged(sphere):
    V, F = sphere
    base = simplify_mesh(V, F, 60, k=12, prereduce=None)
    for kwargs in ({}, {"prereduce": "auto"}, {"prereduce": len(V)},
                   {"prereduce": 10**6, "fine_spectrum": False}):
        r = simplify_mesh(V, F, 60, k=12, **kwargs)
        assert r.prereduced_vertices == 0 and r.spectrum_of == "input"
        np.testing.assert_array_equal(r.vertices, base.vertices)
        np.testing.assert_array_equal(r.fmap, base.fmap)
        assert (r.restriction != base.restriction).nnz == 0


def test_auto_threshold(monkeypatch):
    V, F = wavy_grid(20)  # 400 vertices, with boundary
    monkeypatch.setattr(api, "AUTO_PREREDUCE_THRESHOLD", 300)
    monkeypatch.setattr(api, "AUTO_PREREDUCE_SIZE", 150)
    r = simplify_mesh(V, F, 40, k=8, prereducer="engine")
    assert r.prereduced_vertices == 150 and r.prereducer == "engine"
    r = simplify_mesh(V, F, 100, k=8, prereducer="engine")  # max(150, 2·100) = 200
    assert r.prereduced_vertices == 200
    assert r.n_coarse == 100
    # The default: fast-simplification, which aims at a face count (approximate here, with
    # a boundary).
    r = simplify_mesh(V, F, 40, k=8)
    assert r.prereducer == "fast" and 0.9 * 150 <= r.prereduced_vertices < 400


def test_components_survive_prereduction():
    V, F = two_spheres(2)  # 2 × 162 vertices
    r = simplify_mesh(V, F, 40, k=8, prereduce=120, cost="qem")
    P = r.restriction.tocoo()
    np.testing.assert_array_equal(r.assignment[P.col], P.row)
    # No coarse vertex mixes the two spheres.
    half = len(V) // 2
    owner = np.zeros(r.n_coarse, dtype=int) - 1
    side = (np.arange(len(V)) >= half).astype(int)
    for j, s in zip(r.assignment, side, strict=True):
        assert owner[j] in (-1, s)
        owner[j] = s


@pytest.mark.parametrize("kwargs, match", [
    ({"prereduce": 50}, "larger than the target"),
    ({"prereduce": 0}, "prereduce must be"),
    ({"prereduce": "yes"}, "prereduce must be"),
    ({"prereduce": 200, "fine_spectrum": "no"}, "fine_spectrum must be"),
    ({"prereduce": 100, "k": 100}, "larger than k"),
    ({"prereduce": 200, "prereducer": "qslim"}, "prereducer must be one of"),
])
def test_bad_prereduce_options(sphere, kwargs, match):
    V, F = sphere
    kwargs = {"k": 8, **kwargs}
    with pytest.raises(SimplificationError, match=match):
        simplify_mesh(V, F, 60, **kwargs)
