"""Collapse-engine helpers shared by the engine and schedule tests."""

from __future__ import annotations

from simplify.eigen import laplacian_eigenpairs
from simplify.energy import spectral_energy
from simplify.engine import CollapseEngine
from simplify.operators import laplacian_operators, normalize_area


def spectral_engine(V, F, k=12):
    """A spectral-cost engine on (V, F) at unit area with its K = k eigenvectors, and those."""
    Vu, _ = normalize_area(V, F)
    L, m = laplacian_operators(Vu, F)
    _, phi = laplacian_eigenpairs(L, m, k)
    return CollapseEngine(Vu, F, cost="spectral", basis=phi), phi


def global_energy(engine):
    """E = ‖PZ − M̃⁻¹L̃PF‖²_M̃ assembled from scratch on the engine's current mesh."""
    S = engine.state
    V, F, alive = engine.current_mesh()
    return spectral_energy(V, F, S.PF[alive], S.PZ[alive])[0]
