"""The collapse schedule (simplify.schedule) and the engine's phase switches."""

from __future__ import annotations

import numpy as np
import pytest
from engines import global_energy, spectral_engine
from meshes import SPOT, icosphere

from simplify import read_mesh, simplify_mesh
from simplify.engine import CollapseEngine
from simplify.errors import SimplificationError
from simplify.operators import laplacian_operators
from simplify.schedule import (
    LAZY_VERTICES_PER_EIGENVECTOR,
    QEM_VERTICES_PER_EIGENVECTOR,
    TARGET_MARGIN,
    CollapsePhase,
    collapse_schedule,
)


@pytest.mark.parametrize("n, target, k", [(30_000, 600, 100), (5_000, 600, 100),
                                          (2_000, 600, 100), (30_000, 6_000, 100),
                                          (3_000, 100, 10), (700, 600, 100)])
def test_auto_schedule_phases(n, target, k):
    phases = collapse_schedule(n, target, k)
    assert phases[-1] == CollapsePhase("spectral", 2, target)
    untils = [p.until for p in phases]
    assert untils == sorted(untils, reverse=True) and len(set(untils)) == len(untils)
    assert untils[0] < n
    for p in phases[:-1]:
        # Every earlier phase stops well above the target, and QEM only while the mesh holds
        # many vertices per eigenvector.
        assert p.until >= TARGET_MARGIN * target
        if p.cost == "qem":
            assert p.until >= QEM_VERTICES_PER_EIGENVECTOR * k and p.eager_radius == 1
        else:
            assert p == CollapsePhase("spectral", 1, p.until)
            assert p.until >= LAZY_VERTICES_PER_EIGENVECTOR * k
    assert [p.cost for p in phases].count("qem") == (
        n > max(QEM_VERTICES_PER_EIGENVECTOR * k, TARGET_MARGIN * target))


def test_single_schedule_and_other_costs_have_one_phase():
    assert collapse_schedule(30_000, 600, 100, schedule="single") == (
        CollapsePhase("spectral", 2, 600),)
    assert collapse_schedule(30_000, 600, 100, cost="qem") == (CollapsePhase("qem", 1, 600),)
    assert collapse_schedule(30_000, 600, 100, cost="edge_length") == (
        CollapsePhase("edge_length", 1, 600),)
    with pytest.raises(SimplificationError, match="unknown schedule"):
        collapse_schedule(30_000, 600, 100, schedule="fast")
    with pytest.raises(SimplificationError, match="unknown schedule"):
        simplify_mesh(*icosphere(2), 40, k=6, schedule="fast")




def test_qem_phase_carries_the_basis_and_the_spectral_phase_sees_the_true_energy():
    engine, phi = spectral_engine(*icosphere(3), k=12)  # 642 vertices
    engine.set_phase("qem", eager_radius=1)
    assert engine.run(300)
    # Through QEM collapses PF is still P Φ for the P built so far.
    out = engine.output(True)
    np.testing.assert_allclose(out.restriction @ phi, out.restricted_basis, atol=1e-12)
    engine.set_phase("spectral", eager_radius=1)
    e0 = global_energy(engine)
    assert e0 > 0.0  # QEM's collapses did not keep the spectrum exactly
    assert engine.energy == pytest.approx(e0, rel=1e-9)
    # Spectral collapses after the switch: local ΔE = global ΔE, tracked E = global E.
    S = engine.state
    for _ in range(10):
        e = int(S.heap[0])
        a, b = (int(v) for v in S.e_uv[e])
        delta = engine.delta_energy(a, b, float(S.e_alpha[e]))
        assert np.isfinite(delta)
        before = global_energy(engine)
        engine.collapse_edge(a, b, float(S.e_alpha[e]))
        after = global_energy(engine)
        assert delta == pytest.approx(after - before, rel=1e-8, abs=1e-9 * max(1.0, after))
        assert engine.energy == pytest.approx(after, rel=1e-9, abs=1e-12)
    engine.set_phase("spectral", eager_radius=2)
    assert engine.run(150)
    out = engine.output(True)
    np.testing.assert_allclose(np.asarray(out.restriction.sum(axis=1)).ravel(), 1.0,
                               atol=1e-12)
    np.testing.assert_allclose(out.restriction @ phi, out.restricted_basis, atol=1e-12)


def test_set_phase_rejects_what_it_cannot_run():
    V, F = icosphere(2)
    qem = CollapseEngine(V, F, cost="qem")
    with pytest.raises(ValueError, match="built for it"):
        qem.set_phase("spectral", eager_radius=2)
    with pytest.raises(ValueError, match="unknown cost"):
        qem.set_phase("area", eager_radius=1)
    with pytest.raises(ValueError, match="eager_radius"):
        qem.set_phase("qem", eager_radius=0)


def test_auto_schedule_result_is_a_valid_proxy_of_the_input():
    V, F = read_mesh(SPOT)[:2]  # 2,930 vertices; K = 10 puts the QEM phase above 800 vertices
    k, target = 10, 150
    assert len(collapse_schedule(V.shape[0], target, k)) == 3
    auto = simplify_mesh(V, F, target, k=k)
    single = simplify_mesh(V, F, target, k=k, schedule="single")
    assert (auto.schedule, single.schedule) == ("auto", "single")
    for s in (auto, single):
        assert s.n_coarse == target and s.reached_target
        P = s.restriction
        np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
        assert (P.data >= 0).all()
        # C = Φ̃ᵀ M̃ P Φ, against the input's own eigenpairs.
        Vc = s.vertices * s.scale
        _, mc = laplacian_operators(Vc, s.faces)
        np.testing.assert_allclose(
            s.fmap, s.coarse_eigenvectors.T @ (mc[:, None] * (P @ s.fine_eigenvectors)),
            atol=1e-10)
    assert not np.array_equal(auto.restriction.toarray(), single.restriction.toarray())
    assert simplify_mesh(V, F, target, k=k, cost="qem").schedule == "single"
