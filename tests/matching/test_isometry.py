"""matching.isometry: the spectral distortion of a pair tells isometric from non-isometric."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import icosphere

from matching.errors import MatchingError
from matching.isometry import (
    NONISOMETRIC_DISTORTION,
    is_near_isometric,
    spectral_distortion,
)
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import laplacian_operators, normalize_area


def _spectrum(V, F, k=12):
    V = normalize_area(V, F)[0]
    L, M = laplacian_operators(V, F)
    return laplacian_eigenpairs(L, M, k)[0]


def test_the_distortion_is_the_mean_absolute_log_ratio():
    e = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    assert spectral_distortion(e, e, n=4) == 0.0
    assert spectral_distortion(e, 2 * e, n=4) == pytest.approx(np.log(2))
    # symmetric, and only the first n non-zero eigenvalues count
    other = np.array([0.0, 1.5, 2.0, 3.0, 50.0])
    assert spectral_distortion(e, other, n=3) == pytest.approx(np.log(1.5) / 3)
    assert spectral_distortion(other, e, n=3) == spectral_distortion(e, other, n=3)


def test_rigid_copies_are_isometric_and_a_stretch_is_not():
    V, F = icosphere(3)
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    perm = rng.permutation(V.shape[0])
    sphere = _spectrum(V, F)
    # rotated, scaled ×3 (unit area undoes it) and renumbered: the same spectrum
    copy = _spectrum(3 * V[perm] @ Q.T, np.argsort(perm)[F])
    assert spectral_distortion(sphere, copy) < 1e-6
    assert is_near_isometric(sphere, copy)
    # an ellipsoid 1 : 1 : 2.5 is far from any isometry of the sphere (measured 0.31)
    ellipsoid = _spectrum(V * [1.0, 1.0, 2.5], F)
    assert spectral_distortion(sphere, ellipsoid) > 1.5 * NONISOMETRIC_DISTORTION
    assert not is_near_isometric(sphere, ellipsoid)


def test_bad_spectra_are_refused():
    e = np.array([0.0, 1.0, 2.0])
    with pytest.raises(MatchingError, match="compares 10 non-zero"):
        spectral_distortion(e, e)
    with pytest.raises(MatchingError, match="must be positive"):
        spectral_distortion(np.array([0.0, 0.0, 1.0]), e, n=2)
    with pytest.raises(MatchingError, match="NaN"):
        spectral_distortion(np.array([0.0, np.nan, 1.0]), e, n=2)
    with pytest.raises(MatchingError, match="n"):
        spectral_distortion(e, e, n=0)
