"""Conversions between functional maps and point-to-point maps (pyFM's conventions).

A functional map ``C_12`` is (k2 × k1): it maps coefficients of a function on shape 1 (in the
M1-orthonormal basis Φ1, n1 × k1) to coefficients on shape 2 (Φ2, n2 × k2). A point map
``p2p_21`` has length n2: vertex i of shape 2 corresponds to vertex ``p2p_21[i]`` of shape 1;
it pulls functions back, f2 = f1[p2p_21], so its functional map is C_12 = Φ2ᵀ M2 Φ1[p2p_21].
"""

from __future__ import annotations

import numpy as np

from matching.knn import MatchingError, nearest_neighbors


def _check_basis(name: str, basis: np.ndarray, k: int | None = None) -> np.ndarray:
    basis = np.asarray(basis, dtype=np.float64)
    if basis.ndim != 2:
        raise MatchingError(f"{name} must be an (n, k) array, got shape {basis.shape}")
    if k is not None and basis.shape[1] < k:
        raise MatchingError(f"{name} has {basis.shape[1]} eigenvectors, {k} are needed")
    if not np.isfinite(basis).all():
        raise MatchingError(f"{name} contains NaN or inf")
    return basis


def p2p_to_fmap(p2p_21: np.ndarray, basis1: np.ndarray, basis2: np.ndarray,
                mass2: np.ndarray) -> np.ndarray:
    """Functional map C_12 = Φ2ᵀ M2 Φ1[p2p_21] (k2 × k1) of a point map p2p_21 (n2,).

    Args:
        p2p_21: (n2,) indices into shape 1.
        basis1: (n1, k1) Φ1, M1-orthonormal.
        basis2: (n2, k2) Φ2, M2-orthonormal.
        mass2: (n2,) lumped mass of shape 2.
    """
    basis1 = _check_basis("basis1", basis1)
    basis2 = _check_basis("basis2", basis2)
    p2p_21 = check_point_map(p2p_21, basis2.shape[0], basis1.shape[0])
    mass2 = np.asarray(mass2, dtype=np.float64)
    if mass2.shape != (basis2.shape[0],):
        raise MatchingError(f"mass2 must have shape ({basis2.shape[0]},), got {mass2.shape}")
    return basis2.T @ (mass2[:, None] * basis1[p2p_21])


def fmap_to_p2p(fmap_12: np.ndarray, basis1: np.ndarray, basis2: np.ndarray, *,
                adjoint: bool = False) -> np.ndarray:
    """Point map p2p_21 (n2,) from a functional map C_12 (k2 × k1).

    Default (pyFM's): each vertex of shape 2, embedded as its row of Φ2, is matched to the
    nearest row of Φ1 C_12ᵀ. ``adjoint=True`` matches rows of Φ2 C_12 to rows of Φ1 instead
    (the adjoint map; equivalent when C_12 is orthogonal, more robust when it is not).
    """
    fmap_12 = np.asarray(fmap_12, dtype=np.float64)
    if fmap_12.ndim != 2:
        raise MatchingError(f"fmap_12 must be a (k2, k1) array, got shape {fmap_12.shape}")
    k2, k1 = fmap_12.shape
    basis1 = _check_basis("basis1", basis1, k1)[:, :k1]
    basis2 = _check_basis("basis2", basis2, k2)[:, :k2]
    if adjoint:
        return nearest_neighbors(basis2 @ fmap_12, basis1)
    return nearest_neighbors(basis2, basis1 @ fmap_12.T)


def check_point_map(p2p: np.ndarray, n_target: int, n_source: int) -> np.ndarray:
    """Validate a point map of length ``n_target`` with values in [0, n_source)."""
    p2p = np.asarray(p2p)
    if p2p.shape != (n_target,):
        raise MatchingError(f"point map must have shape ({n_target},), got {p2p.shape}")
    if not np.issubdtype(p2p.dtype, np.integer):
        raise MatchingError(f"point map must hold integers, got dtype {p2p.dtype}")
    if p2p.size and (p2p.min() < 0 or p2p.max() >= n_source):
        raise MatchingError(f"point map values must lie in [0, {n_source}), found "
                            f"[{p2p.min()}, {p2p.max()}]")
    return p2p.astype(np.int64, copy=False)
