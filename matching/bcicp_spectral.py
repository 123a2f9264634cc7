r"""The spectral steps of BCICP: consistent functional maps, joint nearest neighbours, upsampling.

With Φ1 (n1 × k1), Φ2 (n2 × k2) M-orthonormal and the point maps ``p2p_21`` (n2,), ``p2p_12``
(n1,), the fitted functional maps are C_12 = Φ2ᵀ M2 Φ1[p2p_21] (k2 × k1) and
C_21 = Φ1ᵀ M1 Φ2[p2p_12] (k1 × k2). :func:`consistent_fmaps` replaces both by the orthogonal
matrix nearest to their average, C_12 ← U Vᵀ from the SVD U Σ Vᵀ = (C_12 + C_21ᵀ) / 2 and
C_21 ← C_12ᵀ (steps 1 of :mod:`matching.bcicp`); :func:`joint_nearest_neighbors` reads both point
maps off one symmetric cost d(i, j) = ‖Φ2(i) − Φ1(j) C_12ᵀ‖² + ‖Φ2(i) C_21ᵀ − Φ1(j)‖², i.e. the
nearest neighbours between Y2 = [Φ2, Φ2 C_21ᵀ] (n2 × (k2 + k1)) and Y1 = [Φ1 C_12ᵀ, Φ1]
(n1 × (k2 + k1)) in both directions (step 2); :func:`_upsample` grows the maps from k to k_final
by alternating the two fits and the joint nearest neighbours (step 0).
"""

from __future__ import annotations

import numpy as np

from matching.conversions import p2p_to_fmap
from matching.knn import nearest_neighbors
from matching.validation import check_fmap

__all__ = ["consistent_fmaps", "joint_nearest_neighbors"]


def consistent_fmaps(fmap_12: np.ndarray, fmap_21: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mutually inverse, orthogonal pair nearest to (C_12, C_21ᵀ).

    Returns ``(Q, Qᵀ)`` with ``Q = U Vᵀ`` from the SVD ``U Σ Vᵀ = (C_12 + C_21ᵀ) / 2``: the
    (semi-)orthogonal matrix nearest in Frobenius norm to the average of C_12 (k2 × k1) and the
    transpose of C_21 (k1 × k2), i.e. the functional map of an area-preserving bijection.
    """
    fmap_12 = check_fmap(fmap_12)
    fmap_21 = check_fmap(fmap_21, name="fmap_21", shape=fmap_12.T.shape)
    U, _, Vt = np.linalg.svd(0.5 * (fmap_12 + fmap_21.T), full_matrices=False)
    Q = U @ Vt
    return Q, np.ascontiguousarray(Q.T)


def joint_nearest_neighbors(fmap_12: np.ndarray, fmap_21: np.ndarray, basis1: np.ndarray,
                            basis2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both point maps from one symmetric cost d(i, j) (the module docstring's; step 2).

    The first term of d is the usual pull-back conversion of ``C_12`` (a delta at i, transported
    by C_12, should look like a delta at j), the second the conversion of ``C_21`` (a delta at j
    transported to shape 2 should look like a delta at i). A pair (i, j) has small cost only if
    *both* directions agree on it, and because both maps minimise the same symmetric cost, a
    pair that is a mutual minimum appears in both (``p2p_21[i] = j`` and ``p2p_12[j] = i``): the
    maps agree with each other's inverse wherever the matching is unambiguous. (With
    ``C_21 = C_12ᵀ`` the second term is the adjoint conversion.)

    Args:
        fmap_12: (k2, k1) C_12. fmap_21: (k1, k2) C_21.
        basis1: (n1, k1) Φ1, M1-orthonormal. basis2: (n2, k2) Φ2, M2-orthonormal.

    Returns:
        ``(p2p_21 (n2,), p2p_12 (n1,))``: nearest neighbours between ``Y2 = [Φ2, Φ2 C_21ᵀ]`` and
        ``Y1 = [Φ1 C_12ᵀ, Φ1]`` in both directions.
    """
    Y1 = np.hstack([basis1 @ fmap_12.T, basis1])
    Y2 = np.hstack([basis2, basis2 @ fmap_21.T])
    return nearest_neighbors(Y2, Y1), nearest_neighbors(Y1, Y2)


def _upsample(p2p_21: np.ndarray, p2p_12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray,
              mass1: np.ndarray, mass2: np.ndarray, k: int, k_final: int, step: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """Bidirectional spectral upsampling k → k_final (step 0 of :mod:`matching.bcicp`).

    The initial maps come from a small (k × k, typically 20 × 20) descriptor map; before the
    iterations both maps are upsampled k → k_final in steps of ``step``, ZoomOut-style (Melzi et
    al. 2019) but in both directions at once: at each size k', ``C_12 = Φ2ᵀ M2 Φ1[p2p_21]`` and
    ``C_21 = Φ1ᵀ M1 Φ2[p2p_12]`` (k' × k') are fitted to the current maps and both maps are read
    off their joint nearest neighbours (:func:`joint_nearest_neighbors`). The functional maps are
    *not* orthogonalised here (projecting the intermediate maps onto orthogonal matrices made
    the result worse), and no spatial repair runs (the repairs need a map that is already
    roughly right); the reason for upsampling at all is that iterations at k = 20 cannot place a
    vertex more precisely than the 20 lowest frequencies allow (measured in docs/benchmarks.md,
    "BCICP on proxies").
    """
    while k < k_final:
        k = min(k + step, k_final)
        Phi1, Phi2 = evecs1[:, :k], evecs2[:, :k]
        C12 = p2p_to_fmap(p2p_21, Phi1, Phi2, mass2)
        C21 = p2p_to_fmap(p2p_12, Phi2, Phi1, mass1)
        p2p_21, p2p_12 = joint_nearest_neighbors(C12, C21, Phi1, Phi2)
    return p2p_21, p2p_12

