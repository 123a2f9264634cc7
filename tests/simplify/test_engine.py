"""Invariants of the collapse engine (docs/METHOD.md §2–§4)."""

from __future__ import annotations

import numpy as np
import pytest
from engines import global_energy, spectral_engine
from meshes import icosphere, octahedron, tetrahedron, wavy_grid

from simplify.eigen import laplacian_eigenpairs
from simplify.energy import spectral_energy
from simplify.engine import CollapseEngine
from simplify.operators import laplacian_operators, normalize_area


def _random_candidate(engine, rng):
    """A random live edge (a, b), a placement α and its local ΔE (inf if invalid or dead)."""
    S = engine.state
    e = int(rng.integers(S.e_uv.shape[0]))
    alpha = float(rng.choice([0.0, 0.5, 1.0, rng.uniform()]))
    if not S.e_alive[e]:
        return -1, -1, alpha, np.inf
    a, b = (int(v) for v in S.e_uv[e])
    return a, b, alpha, engine.delta_energy(a, b, alpha)


def test_energy_is_zero_before_any_collapse():
    engine, _ = spectral_engine(*icosphere(2))
    assert engine.energy == 0.0
    assert global_energy(engine) < 1e-18


def test_local_delta_equals_global_energy_difference():
    engine, _ = spectral_engine(*icosphere(3), k=20)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(200):
        a, b, alpha, delta = _random_candidate(engine, rng)
        if not np.isfinite(delta):
            continue
        before = global_energy(engine)
        engine.collapse_edge(a, b, alpha)
        after = global_energy(engine)
        assert delta == pytest.approx(after - before, rel=1e-8, abs=1e-9 * max(1.0, after))
        # The engine's tracked E stays equal to the globally assembled one.
        assert engine.energy == pytest.approx(after, rel=1e-9, abs=1e-12)
        checked += 1
        if checked == 40:
            break
    assert checked == 40


def test_restriction_rows_sum_to_one_and_match_incremental_pf():
    engine, phi = spectral_engine(*icosphere(3))
    assert engine.run(150)
    out = engine.output(True)
    P = out.restriction
    assert P.shape == (150, phi.shape[0])
    assert (P.data >= 0).all()
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    np.testing.assert_allclose(P @ phi, out.restricted_basis, atol=1e-12)
    # The binary assignment points each fine vertex to a row where it has weight (or was
    # merged with weight 0 by an endpoint placement).
    assert out.assignment.shape == (phi.shape[0],)
    assert out.assignment.min() >= 0 and out.assignment.max() < 150
    rows, cols = P.nonzero()
    assert (out.assignment[cols] == rows).all()


def test_link_condition_rejects_tetrahedron_edge():
    V, F = tetrahedron()
    engine = CollapseEngine(V, F, cost="edge_length")
    assert not np.isfinite(engine.delta_energy_or_cost(0, 1))
    assert not engine.run(3)
    assert engine.n_alive == 4
    V, F = octahedron()
    assert np.isfinite(CollapseEngine(V, F, cost="edge_length").delta_energy_or_cost(0, 2))


@pytest.mark.parametrize("cost", ["spectral", "qem", "edge_length"])
def test_every_cost_reaches_the_target(cost):
    V, F = icosphere(3)
    Vu, _ = normalize_area(V, F)
    basis = None
    if cost == "spectral":
        L, m = laplacian_operators(Vu, F)
        basis = laplacian_eigenpairs(L, m, 10)[1]
    engine = CollapseEngine(Vu, F, cost=cost, basis=basis)
    assert engine.run(100)
    assert engine.n_alive == 100


def test_qem_keeps_a_plane_flat():
    V, F = wavy_grid(20)
    V[:, 2] = 0.0
    engine = CollapseEngine(V, F, cost="qem")
    assert engine.run(60)
    Vc, _, _ = engine.current_mesh()
    np.testing.assert_allclose(Vc[:, 2], 0.0, atol=1e-12)


def test_mass_term_local_delta_equals_global_difference():
    V, F = icosphere(3)
    Vu, _ = normalize_area(V, F)
    L, m = laplacian_operators(Vu, F)
    _, phi = laplacian_eigenpairs(L, m, 12)
    mu = 1e5
    engine = CollapseEngine(Vu, F, cost="spectral", basis=phi, mass_weight=mu)

    def objective():
        S = engine.state
        Vc, Fc, alive = engine.current_mesh()
        E = spectral_energy(Vc, Fc, S.PF[alive], S.PZ[alive])[0]
        mc = laplacian_operators(Vc, Fc)[1]
        # ρ: the fine mass merged into each coarse vertex, from the binary assignment.
        rho = np.bincount(engine.output(True).assignment, weights=m, minlength=alive.size)
        p2 = (S.PF[alive] ** 2).sum(axis=1)
        return E + mu * ((mc - rho) ** 2 * p2**2).sum()

    rng = np.random.default_rng(3)
    checked = 0
    while checked < 15:
        a, b, alpha, delta = _random_candidate(engine, rng)
        if not np.isfinite(delta):
            continue
        before = objective()
        engine.collapse_edge(a, b, alpha)
        assert delta == pytest.approx(objective() - before, rel=1e-7, abs=1e-9)
        checked += 1


def test_quadric_placement_keeps_valid_mesh_and_restriction():
    V, F = icosphere(3)
    Vu, _ = normalize_area(V, F)
    L, m = laplacian_operators(Vu, F)
    _, phi = laplacian_eigenpairs(L, m, 10)
    engine = CollapseEngine(Vu, F, cost="spectral", basis=phi, placement="quadric")
    assert engine.run(120)
    out = engine.output(True)
    np.testing.assert_allclose(np.asarray(out.restriction.sum(axis=1)).ravel(), 1.0,
                               atol=1e-12)
    np.testing.assert_allclose(out.restriction @ phi, out.restricted_basis, atol=1e-12)
    # Off-segment placements keep a sphere's vertices close to the sphere (radius r = 1 in
    # the input's units; unit area shrinks it by sqrt(4π)).
    radius = 1.0 / np.sqrt(4 * np.pi)
    np.testing.assert_array_less(np.linalg.norm(out.vertices, axis=1), 1.02 * radius)
