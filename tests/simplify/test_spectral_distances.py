"""Tests of simplify.spectral_distances: spectral distances and the HKS from eigenpairs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from meshes import grid, icosphere
from scipy.stats import spearmanr

from simplify.eigen import laplacian_eigenpairs
from simplify.operators import laplacian_operators, normalize_area
from simplify.spectral_distances import (
    DISTANCE_KINDS,
    SpectralDistanceError,
    default_diffusion_time,
    distance_weights,
    embedded_distances,
    heat_kernel_signature,
    hks_times,
    spectral_distances,
)


def spectrum(V, F, k):
    Vu, _ = normalize_area(V, F)
    L, mass = laplacian_operators(Vu, F)
    evals, evecs = laplacian_eigenpairs(L, mass, k)
    return Vu, L, mass, evals, evecs


@pytest.fixture(scope="module")
def sphere():
    V, F = icosphere(3)  # 642 vertices
    return spectrum(V, F, 64)


@pytest.fixture(scope="module")
def small_sphere_full():
    V, F = icosphere(1)  # 42 vertices: the complete spectrum, densely
    return spectrum(V, F, 42)


def brute_force(evals, evecs, src, w):
    return np.sqrt(((evecs - evecs[src]) ** 2 * w).sum(axis=1))


@pytest.mark.parametrize("kind", DISTANCE_KINDS)
def test_matches_the_defining_sum(sphere, kind):
    _, _, _, evals, evecs = sphere
    w = distance_weights(evals, kind)
    for src in (0, 17, 400):
        d = spectral_distances(evals, evecs, src, kind=kind)
        np.testing.assert_allclose(d, brute_force(evals, evecs, src, w), rtol=1e-7, atol=1e-9)
        assert d[src] == 0.0


def test_shapes_symmetry_and_sign_invariance(sphere):
    _, _, _, evals, evecs = sphere
    src = np.array([3, 50, 600])
    D = spectral_distances(evals, evecs, src, kind="biharmonic")
    assert D.shape == (3, evecs.shape[0])
    assert spectral_distances(evals, evecs, 50, kind="biharmonic").shape == (evecs.shape[0],)
    np.testing.assert_allclose(D[:, src], D[:, src].T, rtol=1e-10)  # d(x, y) = d(y, x)
    flipped = evecs * np.where(np.arange(evals.size) % 2, -1.0, 1.0)
    np.testing.assert_allclose(spectral_distances(evals, flipped, src, kind="biharmonic"), D,
                               rtol=1e-10, atol=1e-12)
    D2 = spectral_distances(evals, evecs, src, kind="biharmonic", squared=True)
    np.testing.assert_allclose(np.sqrt(D2), D, rtol=1e-12)


#: Lowest Spearman correlation with the geodesic distance over the three sources, per kind;
#: bound: 1 - ρ at most 1.5× the measured 1 - ρ.
SPHERE_SPEARMAN = {"commute": 0.997,      # measured 0.9981 (2026-12-18)
                   "biharmonic": 0.9994}  # measured 0.99962 (2026-12-18)


@pytest.mark.parametrize("kind", ["commute", "biharmonic"])
def test_increase_with_geodesic_distance_on_sphere(sphere, kind):
    Vu, _, _, evals, evecs = sphere
    for src in (0, 123, 500):
        u = Vu / np.linalg.norm(Vu, axis=1, keepdims=True)
        angle = np.arccos(np.clip(u @ u[src], -1.0, 1.0))  # geodesic distance / radius
        d = spectral_distances(evals, evecs, src, kind=kind)
        assert spearmanr(d, angle)[0] > SPHERE_SPEARMAN[kind]


@pytest.mark.parametrize("kind", ["commute", "biharmonic"])
def test_increase_with_distance_on_flat_grid(kind):
    V, F = grid(21)
    Vu, _, _, evals, evecs = spectrum(V, F, 60)
    src = 10 * 21 + 10  # the centre
    r = np.linalg.norm(Vu - Vu[src], axis=1)
    d = spectral_distances(evals, evecs, src, kind=kind)
    # Not exactly radial: the free (Neumann) boundary bends the level sets near the corners.
    # Bound: 1 - ρ at most 1.5× the measured 1 - ρ (0.9980 commute, 0.9694 biharmonic,
    # 2026-12-18).
    assert spearmanr(d, r)[0] > {"commute": 0.997, "biharmonic": 0.954}[kind]
    # Along a ray from the centre the distance grows strictly.
    ray = src + np.arange(0, 11)
    assert np.all(np.diff(d[ray]) > 0)


def test_diffusion_distance_is_local_at_small_times(small_sphere_full):
    # d_t(x, y)^2 = HKS(x, 2t) + HKS(y, 2t) - 2 k_2t(x, y): at small t the heat kernel between
    # far-apart points vanishes, so far from the source only the two signatures remain.
    Vu, _, _, evals, evecs = small_sphere_full
    src = 0
    u = Vu / np.linalg.norm(Vu, axis=1, keepdims=True)
    far = np.arccos(np.clip(u @ u[src], -1, 1)) > np.pi / 2

    def cross_term(t):
        d2 = spectral_distances(evals, evecs, src, kind="diffusion", t=t, squared=True)
        h = heat_kernel_signature(evals, evecs, times=[2 * t])[:, 0]
        return np.abs(d2 - h[src] - h)[far].max() / (h[src] + h[far]).min()
    # Measured: 7.2e-5 at t = 1e-3 on this 42-vertex sphere (unit area, radius 0.28).
    assert cross_term(1e-3) < 1.1e-4  # measured 7.21e-5 (2026-12-18)
    assert cross_term(0.1) > 1e-1  # at large times far points still exchange heat (0.97)
    # ... and as t -> 0 the distance to every other vertex saturates to the same value.
    d = spectral_distances(evals, evecs, src, kind="diffusion", t=1e-3)
    others = np.delete(d, src)
    assert others.std() / others.mean() < 0.033  # measured 0.0221 (2026-12-18)


def test_hks_is_the_diagonal_of_the_dense_heat_kernel(small_sphere_full):
    _, L, mass, evals, evecs = small_sphere_full
    A = np.asarray(L.todense()) / mass[:, None]  # M^-1 L
    for t in (0.01, 0.05):
        # Heat operator H_t = exp(-t M^-1 L); its kernel w.r.t. the mass is H_t M^-1.
        K = scipy.linalg.expm(-t * A) / mass[None, :]
        hks = heat_kernel_signature(evals, evecs, times=[t])[:, 0]
        np.testing.assert_allclose(hks, np.diag(K), rtol=1e-8)


def test_hks_subset_and_automatic_times_match_matching(sphere):
    from matching.descriptors import hks
    from matching.descriptors import hks_times as matching_hks_times

    _, _, _, evals, evecs = sphere
    np.testing.assert_allclose(hks_times(evals, 7), matching_hks_times(evals, 7))
    H = heat_kernel_signature(evals, evecs, n_times=7)
    np.testing.assert_allclose(H, hks(evals, evecs, n_times=7), rtol=1e-12)
    np.testing.assert_allclose(heat_kernel_signature(evals, evecs, n_times=7,
                                                     vertices=[5, 9]), H[[5, 9]])
    t = default_diffusion_time(evals)
    times = hks_times(evals, 101)
    assert times[0] < t < times[-1]


def test_embedded_distances_from_interpolated_points(sphere):
    _, _, _, evals, evecs = sphere
    E = evecs * np.sqrt(distance_weights(evals, "commute"))
    p = 0.5 * (E[0] + E[1])
    d = embedded_distances(E, p[None])[0]
    np.testing.assert_allclose(d, np.linalg.norm(E - p, axis=1), rtol=1e-6, atol=1e-9)


def test_errors(sphere):
    _, _, _, evals, evecs = sphere
    with pytest.raises(SpectralDistanceError, match="unknown distance kind"):
        spectral_distances(evals, evecs, 0, kind="geodesic")
    with pytest.raises(SpectralDistanceError, match="has no time"):
        spectral_distances(evals, evecs, 0, kind="commute", t=1.0)
    with pytest.raises(SpectralDistanceError, match="out of range"):
        spectral_distances(evals, evecs, [0, 10_000], kind="biharmonic")
    with pytest.raises(SpectralDistanceError, match="shape"):
        spectral_distances(evals[:-1], evecs, 0, kind="biharmonic")
    with pytest.raises(SpectralDistanceError, match="positive"):
        spectral_distances(evals, evecs, 0, kind="diffusion", t=-1.0)
    with pytest.raises(SpectralDistanceError, match="non-zero eigenvalue"):
        spectral_distances(evals[:1], evecs[:, :1], 0, kind="commute")
    with pytest.raises(SpectralDistanceError, match="times"):
        heat_kernel_signature(evals, evecs, times=[0.0])
