"""Discrete Laplace–Beltrami operators on triangle meshes.

Conventions (used everywhere in the project):

* ``V`` is an (n, 3) float64 array of vertex positions, ``F`` an (f, 3) int64 array of triangles.
* Stiffness ``L = −cotmatrix``: symmetric positive semi-definite (n, n) CSR with
  L_ij = −½(cot α_ij + cot β_ij) for an edge (i, j) and L_ii = −Σ_j L_ij.
* Mass ``M``: barycentric lumped, diagonal, M_ii = ⅓ Σ areas of the triangles at i.
* Spectra are computed at **unit total area** (see :func:`normalize_area`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from simplify._geometry import face_area, face_cot_weights


@njit(cache=True, error_model="numpy")
def _face_quantities(V, F):
    nf = F.shape[0]
    weights = np.empty((nf, 3))
    areas = np.empty(nf)
    for f in range(nf):
        i, j, k = F[f, 0], F[f, 1], F[f, 2]
        w_jk, w_ki, w_ij = face_cot_weights(V, i, j, k)
        weights[f, 0] = w_jk
        weights[f, 1] = w_ki
        weights[f, 2] = w_ij
        areas[f] = face_area(V, i, j, k)
    return weights, areas


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Triangle areas, shape (f,). Zero-area triangles give 0 (their cotangents are inf/nan,
    which only :func:`cotangent_stiffness` would use)."""
    return _face_quantities(np.ascontiguousarray(V, dtype=np.float64),
                            np.ascontiguousarray(F, dtype=np.int64))[1]


def surface_area(V: np.ndarray, F: np.ndarray) -> float:
    """Total area of the mesh."""
    return float(face_areas(V, F).sum())


def normalize_area(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale positions to unit total area.

    Returns ``(V_unit, scale)`` with ``V_unit = V * scale`` and ``scale = 1 / sqrt(area)``;
    divide by ``scale`` to go back to the original units.
    """
    scale = 1.0 / np.sqrt(surface_area(V, F))
    return np.asarray(V, dtype=np.float64) * scale, float(scale)


def cotangent_stiffness(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Stiffness matrix L = −cotmatrix, (n, n) symmetric PSD CSR (see module docstring)."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    n = V.shape[0]
    w, _ = _face_quantities(V, F)
    # Edge opposite corner c of face f joins F[f, c+1] and F[f, c+2].
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    wij = np.concatenate([w[:, 0], w[:, 1], w[:, 2]])
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    vals = np.concatenate([-wij, -wij, wij, wij])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def lumped_mass(V: np.ndarray, F: np.ndarray) -> sp.dia_matrix:
    """Barycentric lumped mass matrix M, (n, n) diagonal: M_ii = ⅓ Σ areas of faces at i."""
    return sp.diags(vertex_masses(V, F))


def vertex_masses(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Diagonal of the barycentric lumped mass matrix, shape (n,)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    a = face_areas(V, F) / 3.0
    return np.bincount(F.ravel(), weights=np.repeat(a, 3), minlength=V.shape[0])


def mesh_edges(F: np.ndarray, *, return_counts: bool = False):
    """(e, 2) int64 undirected edges of a triangle mesh, each once as (i, j) with i < j, rows
    sorted; with ``return_counts`` also (e,) the number of faces on each edge (1 on the
    boundary, 2 inside a manifold mesh).

    The rows are found through one int64 key i·n + j per half edge (a 1-D ``np.unique``):
    ``np.unique(..., axis=0)`` sorts rows as void records, 20× slower (7 s of the 9 s spent
    setting up the collapse engine on an 892K-vertex mesh).
    """
    F = np.asarray(F, dtype=np.int64)
    half = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo = half.min(axis=1)
    hi = half.max(axis=1)
    n = int(hi.max()) + 1 if hi.size else 1
    keys, counts = np.unique(lo * n + hi, return_counts=True)
    edges = np.stack([keys // n, keys % n], axis=1)
    if return_counts:
        return edges, counts.astype(np.int64)
    return edges


def edge_adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) 0/1 CSR adjacency of the mesh's edges: symmetric, sorted indices, no diagonal.

    ``F`` (f, 3) is trusted to index ``range(n)`` (callers validate).
    """
    F = np.asarray(F)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2], F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0], F[:, 0], F[:, 1], F[:, 2]])
    A = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    A.sum_duplicates()
    A.setdiag(0)
    A.eliminate_zeros()
    A.sort_indices()
    A.data[:] = 1.0
    return A


def laplacian_operators(V: np.ndarray, F: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Stiffness ``L`` (n, n) CSR and the lumped mass diagonal ``m`` (n,) in one call."""
    return cotangent_stiffness(V, F), vertex_masses(V, F)
