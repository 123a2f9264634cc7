"""Tests of fmap_hier.proxy_distances: spectral quantities on a proxy, lifted to the fine mesh."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from meshes import icosphere
from scipy.stats import spearmanr

from fmap_hier.proxy_distances import (
    LIFTS,
    ProxySpectrum,
    barycentric_transfer,
    lift_to_fine,
    local_extrema,
    proxy_distances,
    proxy_hks,
    proxy_spectrum,
    spurious_extrema,
)
from simplify import simplify_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.errors import FmapHierError, SimplificationWarning
from simplify.operators import laplacian_operators, normalize_area, surface_area
from simplify.spectral_distances import (
    default_diffusion_time,
    heat_kernel_signature,
    hks_times,
    spectral_distances,
)


@pytest.fixture(scope="module")
def bumpy():
    V, F = icosphere(3)  # 642 vertices
    V = V * np.array([1.0, 1.4, 0.8]) * (1.0 + 0.05 * np.sin(4 * V[:, :1]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SimplificationWarning)
        simp = simplify_mesh(V, F, 160, k=30)
    return V, F, simp


@pytest.fixture(scope="module")
def proxy(bumpy):
    V, _, simp = bumpy
    return proxy_spectrum(simp, fine_vertices=V)


@pytest.mark.parametrize("kind", ["diffusion", "commute", "biharmonic"])
@pytest.mark.parametrize("lift", LIFTS)
def test_lifted_distances_correlate_with_fine(bumpy, proxy, kind, lift):
    _, _, simp = bumpy
    ev, Phi = simp.fine_eigenvalues, simp.fine_eigenvectors
    t = default_diffusion_time(ev) if kind == "diffusion" else None
    src = np.array([0, 200, 600])
    fine = spectral_distances(ev, Phi, src, kind=kind, t=t)
    lifted = proxy_distances(proxy, src, kind=kind, t=t, source_map=lift, lift=lift)
    assert lifted.shape == fine.shape
    # Worst over the kinds and sources on this 642 -> 160 proxy (measured 2026-12-18):
    # Spearman 0.9726 and relative L2 0.0875 for the assignment and weights lifts, 0.9911 and
    # 0.0305 for the barycentric one. Bounds: 1.5× the measured 1 - Spearman and L2.
    min_spearman, max_l2 = (0.986, 0.046) if lift == "barycentric" else (0.958, 0.132)
    for a, b in zip(lifted, fine, strict=True):
        assert spearmanr(a, b)[0] > min_spearman
        assert np.linalg.norm(a - b) / np.linalg.norm(b) < max_l2
    np.testing.assert_array_equal(lifted[np.arange(3), src], 0.0)


@pytest.mark.parametrize("lift", LIFTS)
def test_lifted_hks_correlates_with_fine(bumpy, proxy, lift):
    _, _, simp = bumpy
    ev, Phi = simp.fine_eigenvalues, simp.fine_eigenvectors
    times = hks_times(ev, 5)[1:4]
    fine = heat_kernel_signature(ev, Phi, times=times)
    lifted = proxy_hks(proxy, times=times, lift=lift)
    assert lifted.shape == fine.shape
    # measured worst 0.9719 (assignment, weights) and 0.99706 (barycentric), 2026-12-18;
    # bound: 1.5× the measured 1 - Spearman
    min_spearman = 0.9955 if lift == "barycentric" else 0.957
    for j in range(times.size):
        assert spearmanr(lifted[:, j], fine[:, j])[0] > min_spearman
    np.testing.assert_allclose(proxy_hks(proxy, times=times, lift=lift, vertices=[4, 7]),
                               lifted[[4, 7]])


def test_assignment_lift_is_piecewise_constant_and_matches_the_coarse_values(proxy):
    d = proxy_distances(proxy, [5], kind="biharmonic")[0]
    cells = proxy.assignment
    coarse = spectral_distances(proxy.evals, proxy.evecs, cells[5], kind="biharmonic")
    other = np.arange(proxy.n_fine) != 5
    # atol: at the source's own cell d = sqrt(rounding of d² ≈ 1e-18), i.e. ~1e-9, not 0.
    np.testing.assert_allclose(d[other], coarse[cells][other], rtol=1e-9, atol=1e-7)


def test_engine_restriction_makes_weights_equal_assignment(proxy):
    # Documented: the collapse engine's P has at most one entry per column, at the assignment.
    W = proxy.weights
    np.testing.assert_allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    dense_argmax = np.asarray(W.argmax(axis=1)).ravel()
    np.testing.assert_array_equal(dense_argmax, proxy.assignment)
    np.testing.assert_allclose(W.max(axis=1).toarray().ravel(), 1.0)


def test_weights_lift_uses_normalised_transpose_of_p():
    # Hand-made P: coarse 0 = avg(fine 0, 1), coarse 1 = 0.5 fine 1 + 0.5 fine 2; fine 3 unused.
    P = sp.csr_matrix(np.array([[0.5, 0.5, 0.0, 0.0], [0.0, 0.5, 0.5, 0.0]]))
    assignment = np.array([0, 0, 1, 1])
    from fmap_hier.proxy_distances import _lift_weights

    W = _lift_weights(P, assignment)
    p = ProxySpectrum(evals=np.zeros(1), evecs=np.ones((2, 1)), assignment=assignment,
                      weights=W)
    np.testing.assert_allclose(lift_to_fine(np.array([2.0, 4.0]), p, lift="weights"),
                               [2.0, 3.0, 4.0, 4.0])
    np.testing.assert_allclose(lift_to_fine(np.array([2.0, 4.0]), p, lift="assignment"),
                               [2.0, 2.0, 4.0, 4.0])
    out = lift_to_fine(np.array([[2.0, 4.0], [1.0, 0.0]]), p, lift="weights")
    np.testing.assert_allclose(out, [[2.0, 3.0, 4.0, 4.0], [1.0, 0.5, 0.0, 0.0]])


def test_barycentric_transfer_interpolates_closest_points():
    V, F = icosphere(2)
    rng = np.random.default_rng(1)
    tri = V[F[:10]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    X = tri.mean(axis=1) + 0.01 * normal  # just off the triangle centres, along the normals
    B = barycentric_transfer(X, V, F)
    assert B.shape == (10, V.shape[0])
    np.testing.assert_allclose(np.asarray(B.sum(axis=1)).ravel(), 1.0)
    assert (B.data >= 0).all() and np.diff(B.indptr).max() <= 3
    np.testing.assert_allclose(B @ V, V[F[:10]].mean(axis=1), atol=1e-12)
    # Linear functions are reproduced exactly on the coarse triangles.
    a = rng.normal(size=3)
    np.testing.assert_allclose(B @ (V @ a), (V[F[:10]].mean(axis=1)) @ a, atol=1e-12)


def test_recomputed_proxy_spectrum_gives_the_same_distances(bumpy, proxy):
    _, _, simp = bumpy
    bare = replace(simp, coarse_eigenvectors=None)
    again = proxy_spectrum(bare, k=proxy.evals.size)
    np.testing.assert_allclose(again.evals, proxy.evals, rtol=1e-6, atol=1e-9)
    d1 = proxy_distances(proxy, [1, 300], kind="commute")
    d2 = proxy_distances(again, [1, 300], kind="commute")
    np.testing.assert_allclose(d2, d1, rtol=1e-5, atol=1e-7)  # sqrt of rounding near 0
    # A Simplification works directly too, and a scalar source gives a 1-D result.
    assert proxy_distances(simp, 1, kind="commute").shape == (simp.n_fine,)
    assert proxy_spectrum(simp, k=10).evecs.shape == (simp.n_coarse, 10)


def test_unit_area_proxy_spectrum_is_the_spectrum_of_the_rescaled_proxy(bumpy, proxy):
    _, _, simp = bumpy
    k = proxy.evals.size
    Vc, _ = normalize_area(simp.vertices, simp.faces)  # the proxy at its own unit area
    L, mass = laplacian_operators(Vc, simp.faces)
    evals, evecs = laplacian_eigenpairs(L, mass, k)
    np.testing.assert_allclose(proxy.evals[1:], evals[1:], rtol=1e-6)
    # Φ̃ is M̃-orthonormal for the rescaled proxy; φ² (sign-free) equals the direct solve's
    # wherever the eigenvalue is simple.
    np.testing.assert_allclose(proxy.evecs.T @ (mass[:, None] * proxy.evecs), np.eye(k),
                               atol=1e-8)
    simple = np.flatnonzero(np.diff(evals[:8]) > 1e-6 * evals[7])[:3]
    np.testing.assert_allclose(proxy.evecs[:, simple] ** 2, evecs[:, simple] ** 2, atol=1e-8)
    # unit_area=False returns the stored eigenpairs (the fine mesh's scale) untouched.
    fine_scale = proxy_spectrum(simp, k=k, unit_area=False)
    np.testing.assert_array_equal(fine_scale.evals, simp.coarse_eigenvalues[:k])
    area = surface_area(simp.vertices * simp.scale, simp.faces)
    assert area != pytest.approx(1.0, abs=1e-3)  # the rescaling is not a no-op here
    np.testing.assert_allclose(proxy.evals, fine_scale.evals * area, rtol=1e-12)
    # The commute-time distance is scale-invariant: both scales give it.
    np.testing.assert_allclose(proxy_distances(proxy, [3], kind="commute"),
                               proxy_distances(fine_scale, [3], kind="commute"), rtol=1e-9)


def test_errors(bumpy, proxy):
    _, _, simp = bumpy
    with pytest.raises(FmapHierError, match="out of range"):
        proxy_distances(proxy, [simp.n_fine], kind="commute")
    with pytest.raises(FmapHierError, match="lift must be one of"):
        proxy_distances(proxy, 0, kind="commute", lift="nearest")
    with pytest.raises(FmapHierError, match="unknown distance kind"):
        proxy_distances(proxy, 0, kind="geodesic")
    no_positions = proxy_spectrum(simp)
    with pytest.raises(FmapHierError, match="fine vertex positions"):
        proxy_distances(no_positions, 0, kind="commute", lift="barycentric")
    with pytest.raises(FmapHierError, match="fine_vertices must have shape"):
        proxy_spectrum(simp, fine_vertices=np.zeros((3, 3)))
    with pytest.raises(FmapHierError, match="k = 1"):
        proxy_spectrum(simp, k=1)


# ---------------------------------------------------------------------------------------------
# local extrema
# ---------------------------------------------------------------------------------------------


def _bowl_with_dimple(m: int, dimple: tuple[int, int] | None):
    """A grid field with one minimum at the centre and optionally a dip at ``dimple``."""
    from meshes import grid

    V, F = grid(m)
    c = (m - 1) / 2
    f = (V[:, 0] - c) ** 2 + (V[:, 1] - c) ** 2 + 0.01 * V[:, 0]   # unique minimum near c
    if dimple is not None:
        f[dimple[0] * m + dimple[1]] -= 5.0
    return V, F, f


def test_local_extrema_on_a_bowl():
    _, F, f = _bowl_with_dimple(9, None)
    minima, maxima = local_extrema(F, f)
    assert np.flatnonzero(minima).tolist() == [int(np.argmin(f))]
    # The rim's maxima are the four corners (every other boundary vertex has a higher
    # neighbour towards a corner); none inside.
    assert sorted(np.flatnonzero(maxima).tolist()) == [0, 8, 72, 80]
    # Rows are independent fields; a constant field has no strict extremum.
    mins2, maxs2 = local_extrema(F, np.stack([f, -f, np.ones_like(f)]))
    np.testing.assert_array_equal(mins2[0], minima)
    np.testing.assert_array_equal(mins2[1], maxima)
    assert not mins2[2].any() and not maxs2[2].any()


def test_spurious_extrema_count_only_extrema_the_reference_lacks_nearby():
    _, F, ref = _bowl_with_dimple(9, None)
    _, _, dimpled = _bowl_with_dimple(9, (2, 6))
    assert spurious_extrema(F, ref, ref) == 0
    assert spurious_extrema(F, dimpled, ref) == 1      # the dimple is a new minimum
    assert spurious_extrema(F, ref, dimpled) == 0      # nothing of ref is missing there
    # A minimum displaced by one edge is not spurious; by two edges it is (the old minimum
    # stays a minimum of the shifted field, so nothing of the reference is missed).
    m, c = 9, 4
    shifted = [ref.copy() for _ in range(2)]
    for s, d in zip(shifted, (1, 2), strict=True):
        s[(c + d) * m + c] = ref.min() - 1.0
    assert spurious_extrema(F, np.stack(shifted), np.stack([ref, ref])).tolist() == [0, 1]
    assert spurious_extrema(F, np.stack([ref, ref]), np.stack(shifted)).tolist() == [0, 0]
    with pytest.raises(FmapHierError, match="same shape"):
        spurious_extrema(F, ref, np.stack([ref, ref]))
    with pytest.raises(FmapHierError, match="same shape"):
        spurious_extrema(F, ref[None], ref)
    with pytest.raises(FmapHierError, match="one field per row"):
        local_extrema(F, np.stack([ref, ref], axis=1))   # fields as columns
    with pytest.raises(FmapHierError, match="numeric"):
        local_extrema(F, [[1.0, 2.0], [3.0]])
    with pytest.raises(FmapHierError, match="NaN"):
        local_extrema(F, np.full_like(ref, np.nan))
    with pytest.raises(FmapHierError, match="faces index vertex 81 but the fields have 81"):
        local_extrema(F + 1, ref)
    with pytest.raises(FmapHierError, match="negative"):
        local_extrema(F - 1, ref)


def test_local_extrema_with_vertices_outside_every_face():
    # Random fields on a grid whose vertex numbering leaves isolated vertices first, in the
    # middle and last; brute force over the 1-rings is the reference.
    from meshes import grid

    _, F = grid(6)
    n_grid = 36
    new = np.concatenate([np.arange(1, 18), np.arange(19, 38)])   # skip 0, 18 and 38
    F = new[F]
    n = n_grid + 3
    rings = [set() for _ in range(n)]
    for a, b, c in F:
        rings[a] |= {b, c}
        rings[b] |= {a, c}
        rings[c] |= {a, b}
    values = np.random.default_rng(1).normal(size=(50, n))
    minima, maxima = local_extrema(F, values)
    for f, mins, maxs in zip(values, minima, maxima, strict=True):
        for v in range(n):
            nb = list(rings[v])
            assert mins[v] == (bool(nb) and bool(np.all(f[v] < f[nb])))
            assert maxs[v] == (bool(nb) and bool(np.all(f[v] > f[nb])))
    assert not minima[:, [0, 18, 38]].any() and not maxima[:, [0, 18, 38]].any()
