"""Compiled per-triangle formulas shared by the global operators and the collapse engine.

Keeping one implementation of the cotangent weights and areas is what makes the engine's local
energy updates agree with the globally assembled operators to rounding error. The functions
take the (n, 3) position array and three row indices rather than row views: in numba a view
costs a reference-count round trip, which dominated the engine's inner loops.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always", error_model="numpy")
def face_area(X: np.ndarray, i: int, j: int, k: int) -> float:
    """Area of the triangle (X[i], X[j], X[k])."""
    ux = X[j, 0] - X[i, 0]
    uy = X[j, 1] - X[i, 1]
    uz = X[j, 2] - X[i, 2]
    vx = X[k, 0] - X[i, 0]
    vy = X[k, 1] - X[i, 1]
    vz = X[k, 2] - X[i, 2]
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


@njit(cache=True, inline="always", error_model="numpy")
def _half_cot(X, o, p, q):
    """Half the cotangent of the angle at X[o] in triangle (X[o], X[p], X[q])."""
    ux = X[p, 0] - X[o, 0]
    uy = X[p, 1] - X[o, 1]
    uz = X[p, 2] - X[o, 2]
    vx = X[q, 0] - X[o, 0]
    vy = X[q, 1] - X[o, 1]
    vz = X[q, 2] - X[o, 2]
    dot = ux * vx + uy * vy + uz * vz
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    return 0.5 * dot / np.sqrt(cx * cx + cy * cy + cz * cz)


@njit(cache=True, inline="always", error_model="numpy")
def face_cot_weights(X: np.ndarray, i: int, j: int, k: int):
    """Cotangent weights of triangle (i, j, k)'s edges.

    Returns ``(w_jk, w_ki, w_ij)``: the weight of the edge opposite corner i, j and k, each ½ cot
    of the angle at that corner. Summed over a mesh's triangles these give the off-diagonal
    magnitudes of the stiffness matrix L = −cotmatrix: L_ij = −½(cot α_ij + cot β_ij).
    """
    return _half_cot(X, i, j, k), _half_cot(X, j, k, i), _half_cot(X, k, i, j)
