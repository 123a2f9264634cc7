"""Tests of simplify.report.spectral_report."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simplify.errors import FmapHierError, SimplificationError
from simplify.report import SpectralReport, spectral_report


def test_identity_map_with_equal_eigenvalues_is_perfect() -> None:
    lam = np.array([0.0, 1.5, 3.0, 7.25])
    rep = spectral_report(np.eye(4), lam, lam.copy())
    assert isinstance(rep, SpectralReport)
    assert rep.laplacian_norm == 0.0
    assert rep.laplacian_norm_sq == 0.0
    assert rep.orthogonality_norm == 0.0
    assert rep.orthogonality_norm_sq == 0.0
    assert rep.eigenvalue_error_mean == 0.0
    assert rep.eigenvalue_error_max == 0.0
    assert rep.n_compared == 3  # the constant mode is skipped
    assert (rep.k_coarse, rep.k_fine) == (4, 4)


def test_hand_computed_rectangular_example() -> None:
    # K̃ = 2, K = 3.
    C = np.array([[1.0, 0.0, 0.0],
                  [0.0, 2.0, 1.0]])
    lam = np.array([0.0, 1.0, 4.0])
    lam_c = np.array([0.0, 2.0])
    rep = spectral_report(C, lam, lam_c)
    # CΛ = [[0,0,0],[0,2,4]], Λ̃C = [[0,0,0],[0,4,2]]  → difference [[0,0,0],[0,-2,2]].
    assert rep.laplacian_norm_sq == pytest.approx(8.0)
    assert rep.laplacian_norm == pytest.approx(2.0 * math.sqrt(2.0))
    # CᵀC − I = [[0,0,0],[0,3,2],[0,2,0]].
    assert rep.orthogonality_norm_sq == pytest.approx(17.0)
    assert rep.orthogonality_norm == pytest.approx(math.sqrt(17.0))
    # Only pair i = 1 is compared (λ_0 = 0 is the constant mode): |2 − 1| / 1.
    assert rep.n_compared == 1
    assert rep.eigenvalue_error_mean == pytest.approx(1.0)
    assert rep.eigenvalue_error_max == pytest.approx(1.0)
    assert (rep.k_coarse, rep.k_fine) == (2, 3)


def test_eigenvalue_error_skips_near_zero_modes() -> None:
    lam = np.array([-1e-13, 1.0, 2.0])
    lam_c = np.array([1e-12, 1.1, 1.6])
    rep = spectral_report(np.eye(3), lam, lam_c)
    assert rep.n_compared == 2
    assert rep.eigenvalue_error_mean == pytest.approx(0.15)
    assert rep.eigenvalue_error_max == pytest.approx(0.2)


def test_eigenvalue_error_uses_first_k_coarse_pairs_only() -> None:
    lam = np.array([0.0, 1.0, 2.0, 100.0])
    lam_c = np.array([0.0, 1.5])
    C = np.zeros((2, 4))
    rep = spectral_report(C, lam, lam_c)
    assert rep.n_compared == 1
    assert rep.eigenvalue_error_max == pytest.approx(0.5)


def test_no_positive_eigenvalue_gives_nan_error() -> None:
    rep = spectral_report(np.eye(1), np.array([0.0]), np.array([0.0]))
    assert rep.n_compared == 0
    assert math.isnan(rep.eigenvalue_error_mean)
    assert math.isnan(rep.eigenvalue_error_max)


@pytest.mark.parametrize("shape", [(5, 8), (8, 8)])
def test_norms_are_invariant_to_eigenvector_sign_flips(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(0)
    kc, kf = shape
    C = rng.standard_normal(shape)
    lam = np.sort(rng.uniform(0.0, 50.0, kf))
    lam[0] = 0.0
    lam_c = np.sort(lam[:kc] * rng.uniform(0.9, 1.1, kc))
    ref = spectral_report(C, lam, lam_c)
    assert ref.laplacian_norm > 0 and ref.orthogonality_norm > 0
    for _ in range(5):
        s_fine = rng.choice([-1.0, 1.0], kf)
        s_coarse = rng.choice([-1.0, 1.0], kc)
        flipped = s_coarse[:, None] * C * s_fine[None, :]
        rep = spectral_report(flipped, lam, lam_c)
        assert rep.laplacian_norm == pytest.approx(ref.laplacian_norm, rel=1e-12)
        assert rep.orthogonality_norm == pytest.approx(ref.orthogonality_norm, rel=1e-12)
        assert rep.eigenvalue_error_mean == ref.eigenvalue_error_mean


def test_matches_direct_matrix_formulas() -> None:
    rng = np.random.default_rng(1)
    C = rng.standard_normal((4, 6))
    lam = np.sort(rng.uniform(0, 10, 6))
    lam_c = np.sort(rng.uniform(0, 10, 4))
    rep = spectral_report(C, lam, lam_c)
    lap = np.linalg.norm(C @ np.diag(lam) - np.diag(lam_c) @ C, "fro")
    orth = np.linalg.norm(C.T @ C - np.eye(6), "fro")
    assert rep.laplacian_norm == pytest.approx(lap, rel=1e-12)
    assert rep.laplacian_norm_sq == pytest.approx(lap**2, rel=1e-12)
    assert rep.orthogonality_norm == pytest.approx(orth, rel=1e-12)
    assert rep.orthogonality_norm_sq == pytest.approx(orth**2, rel=1e-12)


def test_report_is_frozen() -> None:
    rep = spectral_report(np.eye(2), np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    with pytest.raises(AttributeError, match="cannot assign to field 'laplacian_norm'"):
        rep.laplacian_norm = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("fmap", "fine", "coarse", "match"),
    [
        (np.eye(3), np.arange(3.0), np.arange(2.0), "shape"),  # C rows ≠ K̃
        (np.eye(2, 3), np.arange(2.0), np.arange(2.0), "shape"),  # C cols ≠ K
        (np.eye(3), np.arange(2.0), np.arange(3.0), "more coarse"),  # K̃ > K
        (np.arange(3.0), np.arange(3.0), np.arange(3.0), "2-dimensional"),
        (np.eye(3), np.eye(3), np.arange(3.0), "1-dimensional"),
        (np.full((2, 2), np.nan), np.arange(2.0), np.arange(2.0), "NaN"),
        ([["a", "b"]], np.arange(2.0), np.arange(1.0), "numeric"),
    ],
)
def test_bad_shapes_raise(fmap: object, fine: object, coarse: object, match: str) -> None:
    with pytest.raises(SimplificationError, match=match) as info:
        spectral_report(fmap, fine, coarse)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, FmapHierError)
