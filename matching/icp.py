"""Spectral ICP refinement of a functional map (Ovsjanikov et al. 2012, Sec. 6.1).

ICP alternates two exact minimisations of one energy over square (k × k) maps C = C_12 and
point maps p2p_21 (length n2), with Φ1 (n1 × k), Φ2 (n2 × k) the first k columns of the
M-orthonormal eigenbases (Φᵀ M Φ = I) and w (n2,) per-vertex weights (1 by default, the
2012 paper; ``mass2`` for the area-weighted variant pyFM uses):

    E(C, p2p) = Σ_i w_i ‖Φ2[i] − Φ1[p2p[i]] Cᵀ‖²        (rows as row vectors)

* point step, C fixed: each term depends on p2p[i] alone, so the minimiser is the nearest
  neighbour of the row Φ2[i] among the rows of Φ1 Cᵀ (:func:`matching.knn.nearest_neighbors`);
* map step, p2p fixed, C orthogonal: ‖Φ1[p2p[i]] Cᵀ‖ no longer depends on C, so minimising E
  means maximising ⟨C, A⟩ with the cross-covariance A = Φ2ᵀ W Φ1[p2p] (k × k); with
  A = U S Vᵀ the maximiser is C = U Vᵀ (orthogonal Procrustes).

Hence E(C_t, p2p_t), recorded after each map step, never increases. For orthogonal C,
‖Φ2[i] C − Φ1[j]‖ = ‖Φ2[i] − Φ1[j] Cᵀ‖, so the ``adjoint`` nearest-neighbour query minimises
the same energy; it only differs on the first step, from a non-orthogonal initial map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from matching.conversions import fmap_to_p2p
from matching.validation import (
    check_basis,
    check_count,
    check_fmap,
    check_nonnegative,
    check_weights,
)


@dataclass(frozen=True)
class RefineResult:
    """Outcome of an iterative functional-map refinement.

    Attributes:
        fmap_12: (k2, k1) refined functional map C_12 (shape 1 → shape 2).
        p2p_21: (n2,) int64 point map it induces: vertex i of shape 2 ↔ vertex p2p_21[i] of
            shape 1 (nearest neighbours of the final map at full resolution).
        energies: (n_iterations,) the refinement's energy after each iteration; the defining
            function's docstring says which quantity.
        n_iterations: iterations actually performed.
    """

    fmap_12: np.ndarray
    p2p_21: np.ndarray
    energies: np.ndarray
    n_iterations: int


def procrustes_fmap(p2p_21: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray,
                    weights2: np.ndarray | None = None) -> np.ndarray:
    """Orthogonal C (k × k) maximising ⟨C, Φ2ᵀ W Φ1[p2p_21]⟩, i.e. minimising E(·, p2p_21).

    ``evecs1`` (n1, k) and ``evecs2`` (n2, k) are already truncated; ``weights2`` (n2,) or
    None (uniform).
    """
    pulled = evecs1[p2p_21]
    if weights2 is not None:
        pulled = weights2[:, None] * pulled
    U, _, Vt = np.linalg.svd(evecs2.T @ pulled)
    return U @ Vt


def icp_energy(fmap_12: np.ndarray, p2p_21: np.ndarray, evecs1: np.ndarray,
               evecs2: np.ndarray, weights2: np.ndarray | None = None) -> float:
    """E(C, p2p) = Σ_i w_i ‖Φ2[i] − Φ1[p2p[i]] Cᵀ‖² (w = 1 when ``weights2`` is None)."""
    residual = evecs2 - evecs1[p2p_21] @ fmap_12.T
    sq = np.einsum("ij,ij->i", residual, residual)
    return float(sq.sum() if weights2 is None else sq @ weights2)


def icp_refine(fmap_12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray, *,
               n_iter: int = 10, tol: float = 1e-10, adjoint: bool = False,
               mass2: np.ndarray | None = None) -> RefineResult:
    """Refine a square functional map by spectral ICP (Ovsjanikov et al. 2012).

    Iteration t: p2p_t = nearest neighbours under C_{t-1} (``fmap_to_p2p``), then
    C_t = U Vᵀ from the SVD of Φ2ᵀ W Φ1[p2p_t]. ``energies[t]`` = E(C_t, p2p_t) with
    E(C, p2p) = Σ_i w_i ‖Φ2[i] − Φ1[p2p[i]] Cᵀ‖² (module docstring), which never increases.

    Args:
        fmap_12: (k, k) initial map C_12; need not be orthogonal.
        evecs1: (n1, ≥k) M1-orthonormal eigenvectors of shape 1; the first k are used.
        evecs2: (n2, ≥k) M2-orthonormal eigenvectors of shape 2; the first k are used.
        n_iter: maximum number of iterations (≥ 1).
        tol: stop when the relative energy decrease (E_{t-1} − E_t) / E_{t-1} is ≤ tol, or
            earlier when the point map stops changing (a fixed point).
        adjoint: nearest neighbours of rows of Φ2 C among rows of Φ1 instead of rows of Φ2
            among rows of Φ1 Cᵀ (same energy once C is orthogonal; differs on the first step).
        mass2: optional (n2,) positive weights w (lumped masses of shape 2: area-weighted
            energy); default uniform, as in the 2012 paper.

    Returns:
        :class:`RefineResult` with the final orthogonal C_T, the point map it induces
        (whose energy E(C_T, p2p) ≤ energies[-1]), the energies and the iteration count.

    Raises:
        MatchingError: non-square, non-finite or oversized map, bases with too few columns or
            NaNs, bad weights or options.
    """
    fmap_12 = check_fmap(fmap_12, square=True)
    k = fmap_12.shape[0]
    evecs1 = check_basis("evecs1", evecs1, k)
    evecs2 = check_basis("evecs2", evecs2, k)
    weights = None if mass2 is None else check_weights("mass2", mass2, evecs2.shape[0])
    n_iter = check_count("n_iter", n_iter, 1)
    tol = check_nonnegative("tol", tol)

    p2p = fmap_to_p2p(fmap_12, evecs1, evecs2, adjoint=adjoint)
    energies: list[float] = []
    C = fmap_12
    for _ in range(n_iter):
        C = procrustes_fmap(p2p, evecs1, evecs2, weights)
        energies.append(icp_energy(C, p2p, evecs1, evecs2, weights))
        p2p_next = fmap_to_p2p(C, evecs1, evecs2, adjoint=adjoint)
        converged = np.array_equal(p2p_next, p2p) or (
            len(energies) > 1 and energies[-2] - energies[-1] <= tol * energies[-2])
        p2p = p2p_next
        if converged:
            break
    return RefineResult(fmap_12=C, p2p_21=p2p, energies=np.asarray(energies),
                        n_iterations=len(energies))
