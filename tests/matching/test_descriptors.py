"""Tests of matching.descriptors: HKS / WKS and landmark variants."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from meshes import icosphere, wavy_grid

from matching.descriptors import (
    descriptors,
    hks,
    hks_landmarks,
    hks_times,
    wks,
    wks_energies,
    wks_landmarks,
)
from matching.errors import MatchingError
from simplify import read_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import cotangent_stiffness, normalize_area, vertex_masses


def _spectrum(V, F, k):
    V, _ = normalize_area(V, F)
    m = vertex_masses(V, F)
    evals, evecs = laplacian_eigenpairs(cotangent_stiffness(V, F), m, k)
    return evals, evecs, m


@pytest.fixture(scope="module")
def grid_spectrum():
    return _spectrum(*wavy_grid(14), 30)


@pytest.fixture(scope="module")
def spot_pair():
    """Spot and a rotated, vertex-permuted copy: (spectrum 1, spectrum 2, perm) with vertex i of
    the copy = vertex perm[i] of the original."""
    with resources.as_file(resources.files("fmap_hier") / "data" / "spot.obj") as p:
        V, F = read_mesh(p)
    rng = np.random.default_rng(7)
    perm = rng.permutation(len(V))
    inv = np.argsort(perm)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V2, F2 = (V @ Q.T)[perm], inv[F]
    return _spectrum(V, F, 30), _spectrum(V2, F2, 30), perm


# ---------------------------------------------------------------------------------------------
# HKS
# ---------------------------------------------------------------------------------------------


def test_hks_decays_in_time_and_matches_heat_trace(grid_spectrum):
    evals, evecs, m = grid_spectrum
    H = hks(evals, evecs, n_times=50)
    t = hks_times(evals, 50)
    assert H.shape == (evecs.shape[0], 50)
    # Each term e^{-tλ} φ² is non-increasing in t, hence so is the sum, at every vertex.
    assert (np.diff(H, axis=1) <= 1e-12).all()
    # Small times are much larger than large times (short-time heat concentrates at x).
    assert (H[:, 0] > 2.0 * H[:, -1]).all()
    # M-orthonormality: Σ_x m_x HKS(x, t) = Σ_i e^{-tλ_i}, the heat trace.
    np.testing.assert_allclose(m @ H, np.exp(-np.outer(t, evals)).sum(axis=1), rtol=1e-10)
    # As t → ∞ only the constant eigenvector survives: HKS → φ_0² = 1 / area = 1.
    np.testing.assert_allclose(hks(evals, evecs, times=[1e6])[:, 0], 1.0, rtol=1e-8)


def test_hks_automatic_time_range(grid_spectrum):
    evals, _, _ = grid_spectrum
    t = hks_times(evals, 20)
    assert evals[0] < 1e-8 < evals[1]  # the constant eigenpair is there and skipped
    np.testing.assert_allclose(t[[0, -1]], 4 * np.log(10) / evals[[-1, 1]], rtol=1e-12)
    np.testing.assert_allclose(np.diff(np.log(t)), np.log(t[1] / t[0]), rtol=1e-10)


def test_signatures_invariant_to_eigenvector_signs(grid_spectrum):
    evals, evecs, m = grid_spectrum
    signs = np.where(np.random.default_rng(0).random(evecs.shape[1]) < 0.5, -1.0, 1.0)
    flipped = evecs * signs
    lm = np.array([3, 50, 101])
    for f in (lambda E: hks(evals, E, n_times=20), lambda E: wks(evals, E, n_energies=20),
              lambda E: hks_landmarks(evals, E, lm, n_times=10),
              lambda E: wks_landmarks(evals, E, lm, n_energies=10),
              lambda E: descriptors(evals, E, m, landmarks=lm, subsample=3)):
        np.testing.assert_allclose(f(flipped), f(evecs), rtol=1e-12, atol=1e-14)
    assert signs.min() < 0 < signs.max()


def test_signatures_invariant_to_rotation_inside_an_eigenspace():
    # The sphere's λ = 2 eigenspace (3 functions) and λ = 6 (5): any orthogonal change of basis
    # inside them leaves Σ φ_i(x)² unchanged.
    evals, evecs, _ = _spectrum(*icosphere(2), 9)
    Q = np.eye(9)
    rng = np.random.default_rng(1)
    Q[1:4, 1:4] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Q[4:9, 4:9] = np.linalg.qr(rng.normal(size=(5, 5)))[0]
    rotated = evecs @ Q
    assert np.abs(rotated - evecs).max() > 0.1
    np.testing.assert_allclose(hks(evals, rotated, n_times=10), hks(evals, evecs, n_times=10),
                               rtol=1e-10)
    np.testing.assert_allclose(wks(evals, rotated, n_energies=10), wks(evals, evecs,
                               n_energies=10), rtol=1e-8, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# WKS
# ---------------------------------------------------------------------------------------------


def test_wks_columns_have_unit_mass_and_skip_zero_eigenvalues(grid_spectrum):
    evals, evecs, m = grid_spectrum
    W = wks(evals, evecs, n_energies=40)
    assert W.shape == (evecs.shape[0], 40) and (W >= 0).all()
    # Weights normalised per energy + M-orthonormal basis: Σ_x m_x WKS(x, e) = 1.
    np.testing.assert_allclose(m @ W, 1.0, rtol=1e-10)
    # The zero eigenvalue is skipped: dropping the constant eigenpair changes nothing.
    np.testing.assert_allclose(wks(evals[1:], evecs[:, 1:], n_energies=40), W, rtol=1e-12)


def test_wks_automatic_energies(grid_spectrum):
    evals, _, _ = grid_spectrum
    e, sigma = wks_energies(evals, 25)
    lo, hi = np.log(evals[1]), np.log(evals[-1])
    assert sigma == pytest.approx(7 * (hi - lo) / 25)
    np.testing.assert_allclose(e[[0, -1]], [lo + 2 * sigma, hi - 2 * sigma])
    np.testing.assert_allclose(np.diff(e), e[1] - e[0])


def test_wks_explicit_energy_matches_formula(grid_spectrum):
    evals, evecs, _ = grid_spectrum
    e, sigma = 2.5, 0.3
    w = np.exp(-(e - np.log(evals[1:])) ** 2 / (2 * sigma**2))
    expected = (evecs[:, 1:] ** 2 @ w) / w.sum()
    np.testing.assert_allclose(wks(evals, evecs, energies=[e], sigma=sigma)[:, 0], expected,
                               rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# landmarks
# ---------------------------------------------------------------------------------------------


def test_landmark_kernels_layout_and_symmetry(grid_spectrum):
    evals, evecs, _ = grid_spectrum
    lm = np.array([5, 77, 150])
    T = 12
    for full, diag in ((hks_landmarks(evals, evecs, lm, n_times=T), hks(evals, evecs, n_times=T)),
                       (wks_landmarks(evals, evecs, lm, n_energies=T),
                        wks(evals, evecs, n_energies=T))):
        assert full.shape == (evecs.shape[0], T * lm.size)
        blocks = full.reshape(-1, lm.size, T)  # column j * T + s
        for j, l in enumerate(lm):
            # k(l, l) is the signature at l.
            np.testing.assert_allclose(blocks[l, j], diag[l], rtol=1e-10)
        # The kernel is symmetric: k(l_a, l_b) = k(l_b, l_a).
        np.testing.assert_allclose(blocks[lm[1], 0], blocks[lm[0], 1], rtol=1e-10)


def test_heat_kernel_to_landmark_formula(grid_spectrum):
    evals, evecs, _ = grid_spectrum
    t = 0.01
    expected = evecs @ (np.exp(-t * evals) * evecs[42])
    np.testing.assert_allclose(hks_landmarks(evals, evecs, [42], times=[t])[:, 0], expected,
                               rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------------------------------------
# isometry invariance on a real (non-symmetric) mesh
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["wks", "hks"])
def test_descriptors_of_isometric_copy_are_permuted(spot_pair, kind):
    (ev1, ph1, m1), (ev2, ph2, m2), perm = spot_pair
    np.testing.assert_allclose(ev2, ev1, rtol=1e-8, atol=1e-10)
    lm1 = np.array([0, 1000, 2500])
    lm2 = np.argsort(perm)[lm1]  # the same vertices, indexed in the copy
    D1 = descriptors(ev1, ph1, m1, kind=kind, n_descr=50, subsample=2, landmarks=lm1)
    D2 = descriptors(ev2, ph2, m2, kind=kind, n_descr=50, subsample=2, landmarks=lm2)
    assert D1.shape == D2.shape == (len(perm), 100)
    np.testing.assert_allclose(D2, D1[perm], rtol=1e-6, atol=1e-8 * np.abs(D1).max())
    # and the comparison is not vacuous: unpermuted rows differ
    assert np.abs(D2 - D1).max() > 0.1 * np.abs(D1).max()


# ---------------------------------------------------------------------------------------------
# descriptors(): subsampling and M-normalisation
# ---------------------------------------------------------------------------------------------


def test_descriptors_m_normalised_and_subsampled(grid_spectrum):
    evals, evecs, m = grid_spectrum
    D = descriptors(evals, evecs, m, kind="wks", n_descr=30, subsample=4)
    assert D.shape == (evecs.shape[0], 8)  # columns 0, 4, ..., 28
    np.testing.assert_allclose(m @ D**2, 1.0, rtol=1e-12)  # ‖d‖_M = 1
    raw = descriptors(evals, evecs, m, kind="wks", n_descr=30, subsample=4, normalize=False)
    np.testing.assert_allclose(raw, wks(evals, evecs, n_energies=30)[:, ::4], rtol=1e-14)
    # normalisation is a per-column rescaling of the raw descriptors
    np.testing.assert_allclose(D * np.sqrt(m @ raw**2), raw, rtol=1e-12)

    H = descriptors(evals, evecs, m, kind="hks", n_descr=10, landmarks=[1, 2, 3], subsample=3)
    assert H.shape == (evecs.shape[0], 14)  # ceil(40 / 3): global then landmark columns
    np.testing.assert_allclose(m @ H**2, 1.0, rtol=1e-12)
    full = np.hstack([hks(evals, evecs, n_times=10), hks_landmarks(evals, evecs, [1, 2, 3],
                                                                   n_times=10)])
    np.testing.assert_allclose(H, full[:, ::3] / np.sqrt(m @ full[:, ::3] ** 2), rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------


def test_bad_inputs_raise_matching_error(grid_spectrum):
    evals, evecs, m = grid_spectrum
    nan_vecs = evecs.copy()
    nan_vecs[3, 4] = np.nan
    nan_vals = evals.copy()
    nan_vals[2] = np.nan
    n, k = evecs.shape
    bad = [
        (lambda: hks(evals[:-1], evecs),                     # k mismatch
         rf"evals has {k - 1} values but evecs has {k} columns"),
        (lambda: hks(evals, evecs[:, 0]),                    # 1-D evecs
         rf"evecs must be an \(n, k\) array, got shape \({n},\)"),
        (lambda: wks(evals, nan_vecs), "evecs contains NaN or inf"),
        (lambda: wks(nan_vals, evecs), "evals contains NaN or inf"),
        (lambda: hks(evals - 1.0, evecs),                    # negative eigenvalues
         r"evals must be >= 0 \(Laplacian eigenvalues\), found -1"),
        (lambda: hks(np.zeros_like(evals), evecs),           # no non-zero eigenvalue
         "all eigenvalues are zero"),
        (lambda: hks(evals, evecs, times=[0.1, -1.0]), "times must be > 0, found -1"),
        (lambda: hks(evals, evecs, n_times=0), "n_times must be an integer >= 1, got 0"),
        (lambda: wks(evals, evecs, energies=[1.0], sigma=0.0),
         "sigma must be finite and > 0, got 0.0"),
        (lambda: wks(evals, evecs, energies=[1e4], sigma=0.01),  # all weights underflow
         "all their weights underflow"),
        (lambda: hks_landmarks(evals, evecs, [0, n]),
         rf"landmarks values must lie in \[0, {n}\), found \[0, {n}\]"),
        (lambda: wks_landmarks(evals, evecs, [0.5]),
         "landmarks must hold integers, got dtype float64"),
        (lambda: descriptors(evals, evecs, m, kind="sihks"), "unknown descriptor kind 'sihks'"),
        (lambda: descriptors(evals, evecs, m[:-1]),
         rf"mass must have shape \({n},\), got \({n - 1},\)"),
        (lambda: descriptors(evals, evecs, -m), "mass must be finite and positive"),
        (lambda: descriptors(evals, evecs, m, subsample=0),
         "subsample must be an integer >= 1, got 0"),
    ]
    for call, match in bad:
        with pytest.raises(MatchingError, match=match):
            call()
