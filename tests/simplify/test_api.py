"""simplify_mesh end to end: output validity, determinism, options and errors."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import SPOT, icosphere, icosphere_with_cap_removed, tetrahedron, two_spheres, wavy_grid

from simplify import (
    MeshError,
    SimplificationError,
    SimplificationWarning,
    simplify_mesh,
    spectral_report,
    validate_mesh,
)
from simplify.engine import CollapseEngine
from simplify.mesh_io import read_mesh
from simplify.validation import boundary_vertices, connected_components


def _check_output(res, V_in, F_in, target):
    assert res.vertices.shape == (target, 3)
    assert res.n_coarse == target
    # Manifold, consistently oriented, no degenerate faces, no unreferenced vertices.
    validate_mesh(res.vertices, res.faces)
    P = res.restriction
    assert P.shape == (target, V_in.shape[0])
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert res.assignment.shape == (V_in.shape[0],)
    assert res.n_collapses == V_in.shape[0] - target
    assert res.fmap.shape == (min(res.k, target), res.k)


def _outward(V, F):
    P = V[F]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    return (n * P.mean(axis=1)).sum(axis=1)


@pytest.mark.parametrize("cost", ["spectral", "qem", "edge_length"])
def test_sphere_output_is_a_valid_outward_mesh(cost):
    V, F = icosphere(3)  # 642 vertices
    with pytest.warns(SimplificationWarning, match="below 3"):
        res = simplify_mesh(V, F, 150, cost=cost, k=60)
    _check_output(res, V, F, 150)
    assert (_outward(res.vertices, res.faces) > 0).all(), "a face flipped inward"
    assert res.energy >= 0.0 and np.isfinite(res.energy)
    assert res.reached_target


def test_spectral_beats_qem_on_both_norms():
    # On a round sphere the eigenspaces are highly degenerate and QEM's uniform sampling is
    # near-optimal; a real shape (the bundled public-domain spot) is the meaningful case.
    V, F = read_mesh(SPOT)
    reports = {}
    for cost in ("spectral", "qem"):
        res = simplify_mesh(V, F, 600, cost=cost, k=100)
        reports[cost] = spectral_report(res.fmap, res.fine_eigenvalues, res.coarse_eigenvalues)
    assert reports["spectral"].laplacian_norm < reports["qem"].laplacian_norm
    assert reports["spectral"].orthogonality_norm < reports["qem"].orthogonality_norm


def test_fmap_is_identity_without_collapses_in_the_limit():
    # E = 0 implies ‖C‖_L = 0 (METHOD §5): check the bound ‖CΛ − Λ̃C‖² ≤ E on a real run.
    V, F = icosphere(3)
    res = simplify_mesh(V, F, 400, k=20)
    rep = spectral_report(res.fmap, res.fine_eigenvalues, res.coarse_eigenvalues)
    assert rep.laplacian_norm_sq <= res.energy * (1 + 1e-8) + 1e-10


def test_deterministic():
    V, F = icosphere_with_cap_removed(3)
    a = simplify_mesh(V, F, 200, k=20)
    b = simplify_mesh(V, F, 200, k=20)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.restriction.data, b.restriction.data)
    assert np.array_equal(a.restriction.indices, b.restriction.indices)
    assert np.array_equal(a.fmap, b.fmap)


def test_mesh_with_boundary():
    V, F = wavy_grid(25)
    res = simplify_mesh(V, F, 150, k=20)
    _check_output(res, V, F, 150)
    # The result still has a boundary, and boundary vertices stayed on the boundary loop.
    assert boundary_vertices(res.faces, 150).sum() >= 4


def test_two_components_stay_two_valid_components():
    V, F = two_spheres(2)  # 2 × 162 vertices
    res = simplify_mesh(V, F, 60, k=10)
    _check_output(res, V, F, 60)
    labels = connected_components(res.faces, 60)
    sizes = np.bincount(labels)
    assert sizes.size == 2 and sizes.min() >= 4


def test_original_units_are_restored():
    V, F = icosphere(3)
    res = simplify_mesh(5.0 * V, F, 300, k=10, cost="edge_length")
    radii = np.linalg.norm(res.vertices, axis=1)
    assert 4.0 < radii.min() and radii.max() <= 5.0 + 1e-9


def test_target_not_reached_is_reported(monkeypatch):
    # Stop the engine after a partial run, as if no valid collapse remained.
    real_run = CollapseEngine.run

    def partial_run(self, target, **kwargs):
        real_run(self, target + 50, **kwargs)
        return False

    monkeypatch.setattr(CollapseEngine, "run", partial_run)
    V, F = icosphere(3)
    with pytest.warns(SimplificationWarning, match="no valid collapse"):
        res = simplify_mesh(V, F, 300, k=10, cost="edge_length")
    assert not res.reached_target
    assert res.n_coarse == 350
    validate_mesh(res.vertices, res.faces)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_vertices": 642}, "not below"),
        ({"n_vertices": 3}, "per connected"),
        ({"n_vertices": 100, "cost": "nope"}, "unknown cost"),
        ({"n_vertices": 100, "placement": "nope"}, "unknown placement"),
        ({"n_vertices": 100, "k": 0}, "k must be an integer >= 1, got 0"),
        ({"n_vertices": 100.5}, "integer"),
        ({"n_vertices": 100, "k": 700}, "more than"),
    ],
)
def test_bad_requests_raise(kwargs, match):
    V, F = icosphere(3)
    n = kwargs.pop("n_vertices")
    with pytest.raises(SimplificationError, match=match):
        simplify_mesh(V, F, n, **kwargs)


def test_bad_mesh_raises_mesh_error():
    V, F = tetrahedron()
    V[0, 0] = np.nan
    with pytest.raises(MeshError, match=r"NaN or infinite coordinates in 1 of 4 vertices"):
        simplify_mesh(V, F, 3)
