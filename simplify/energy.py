"""The spectral simplification energy, assembled globally (see docs/METHOD.md §3)."""

from __future__ import annotations

import numpy as np

from simplify.operators import cotangent_stiffness, vertex_masses


def spectral_energy(V: np.ndarray, F: np.ndarray, PF: np.ndarray,
                    PZ: np.ndarray) -> tuple[float, np.ndarray]:
    """E = ‖PZ − M̃⁻¹ L̃ PF‖²_M̃ on the mesh (V, F).

    Args:
        V: (m, 3) coarse positions (unit-area scale of the fine mesh).
        F: (g, 3) coarse triangles.
        PF: (m, K) restricted fine eigenvectors P Φ.
        PZ: (m, K) restricted P Z with Z = M⁻¹ L Φ on the fine mesh.

    Returns:
        ``(E, E_v)``: the total and the (m,) per-vertex terms
        E_v = M̃_vv ‖row_v(PZ) − row_v(L̃ PF) / M̃_vv‖².
    """
    L = cotangent_stiffness(V, F)
    m = vertex_masses(V, F)
    R = PZ - (L @ PF) / m[:, None]
    Ev = m * np.einsum("ij,ij->i", R, R)
    return float(Ev.sum()), Ev
