"""Spectral quality measures of a reduced functional map (Lescoat et al., CGF 2020, §6).

Given the reduced functional map ``C = Φ̃ᵀ M̃ P Φ`` of shape (K̃, K) between a fine mesh with
eigenvalues ``λ`` (K,) and its coarse proxy with eigenvalues ``λ̃`` (K̃,), K̃ ≤ K:

* Laplacian commutativity ``‖C‖_L = ‖CΛ − Λ̃C‖_F`` with Λ = diag(λ), Λ̃ = diag(λ̃);
* orthogonality ``‖C‖_D = ‖CᵀC − I_K‖_F``. When K̃ < K, CᵀC has rank at most K̃, so this is at
  least sqrt(K − K̃) however good the map is;
* relative eigenvalue error ``|λ̃_i − λ_i| / λ_i`` over the first K̃ pairs, skipping the constant
  mode(s), i.e. keeping only the ``i`` with ``λ_i > 1e-8 · max(λ)``.

Both norms are invariant to sign flips of individual eigenvectors (which multiply rows or columns
of C by −1), so they do not depend on the arbitrary signs returned by the eigensolver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simplify.errors import SimplificationError

#: Eigenvalues with λ_i ≤ ZERO_EIGENVALUE_RTOL · max(λ) are treated as constant modes.
ZERO_EIGENVALUE_RTOL = 1e-8


@dataclass(frozen=True)
class SpectralReport:
    """Spectral quality of a reduced functional map (see the module docstring).

    Attributes:
        laplacian_norm: ‖CΛ − Λ̃C‖_F.
        laplacian_norm_sq: its square.
        orthogonality_norm: ‖CᵀC − I‖_F.
        orthogonality_norm_sq: its square.
        eigenvalue_error_mean: mean of |λ̃_i − λ_i| / λ_i over the compared pairs (NaN if none).
        eigenvalue_error_max: max of the same (NaN if none).
        n_compared: number of eigenvalue pairs that entered the relative error.
        k_fine: K, the number of fine eigenpairs (columns of C).
        k_coarse: K̃, the number of coarse eigenpairs (rows of C).
    """

    laplacian_norm: float
    laplacian_norm_sq: float
    orthogonality_norm: float
    orthogonality_norm_sq: float
    eigenvalue_error_mean: float
    eigenvalue_error_max: float
    n_compared: int
    k_fine: int
    k_coarse: int


def _as_finite_array(name: str, a: object, ndim: int) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SimplificationError(f"{name} must be a numeric array: {exc}") from exc
    if arr.ndim != ndim:
        raise SimplificationError(
            f"{name} must be {ndim}-dimensional, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise SimplificationError(f"{name} contains NaN or infinite values")
    return arr


def spectral_report(
    fmap: np.ndarray,
    fine_eigenvalues: np.ndarray,
    coarse_eigenvalues: np.ndarray,
) -> SpectralReport:
    """Compute the spectral quality measures of a reduced functional map.

    Args:
        fmap: C, (K̃, K) reduced functional map from the fine to the coarse spectral basis.
        fine_eigenvalues: λ, (K,) fine eigenvalues, ascending.
        coarse_eigenvalues: λ̃, (K̃,) coarse eigenvalues, ascending, K̃ ≤ K.

    Returns:
        A :class:`SpectralReport`.

    Raises:
        SimplificationError: (a ``ValueError``) on inconsistent shapes or non-finite values.
    """
    C = _as_finite_array("fmap", fmap, 2)
    lam = _as_finite_array("fine_eigenvalues", fine_eigenvalues, 1)
    lam_c = _as_finite_array("coarse_eigenvalues", coarse_eigenvalues, 1)
    k_fine, k_coarse = lam.shape[0], lam_c.shape[0]
    if k_coarse > k_fine:
        raise SimplificationError(
            f"more coarse eigenvalues ({k_coarse}) than fine ones ({k_fine}); expected K̃ ≤ K"
        )
    if C.shape != (k_coarse, k_fine):
        raise SimplificationError(
            f"fmap must have shape (K̃, K) = ({k_coarse}, {k_fine}) to match the eigenvalues, "
            f"got {C.shape}"
        )

    # CΛ − Λ̃C: column j scaled by λ_j minus row i scaled by λ̃_i.
    commutator = C * lam[None, :] - lam_c[:, None] * C
    lap_sq = float(np.sum(commutator * commutator))
    gram = C.T @ C
    gram[np.diag_indices_from(gram)] -= 1.0
    orth_sq = float(np.sum(gram * gram))

    lam_head = lam[:k_coarse]
    if k_fine > 0 and k_coarse > 0:
        threshold = ZERO_EIGENVALUE_RTOL * float(np.max(lam))
        keep = lam_head > threshold
    else:
        keep = np.zeros(k_coarse, dtype=bool)
    n_compared = int(np.count_nonzero(keep))
    if n_compared:
        rel = np.abs(lam_c[keep] - lam_head[keep]) / lam_head[keep]
        err_mean, err_max = float(rel.mean()), float(rel.max())
    else:
        err_mean = err_max = float("nan")

    return SpectralReport(
        laplacian_norm=float(np.sqrt(lap_sq)),
        laplacian_norm_sq=lap_sq,
        orthogonality_norm=float(np.sqrt(orth_sq)),
        orthogonality_norm_sq=orth_sq,
        eigenvalue_error_mean=err_mean,
        eigenvalue_error_max=err_max,
        n_compared=n_compared,
        k_fine=k_fine,
        k_coarse=k_coarse,
    )
