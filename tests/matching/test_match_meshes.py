"""match_meshes end to end: a known isometry is recovered; bad requests are refused."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import SPOT

from matching.api import Spectrum, fit_initial_map, initial_map_terms, match_meshes, mesh_spectrum
from matching.errors import MatchingError
from simplify import read_mesh, simplify_mesh
from simplify.threads import blas_threads


@pytest.fixture(scope="module")
def spot_pair():
    """A 900-vertex Spot and a rotated, translated, vertex-permuted copy with known truth."""
    V, F = read_mesh(SPOT)
    coarse = simplify_mesh(V, F, 900, cost="qem", k=5)
    V1, F1 = coarse.vertices, coarse.faces
    rng = np.random.default_rng(7)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))  # a rotation, not a reflection
    perm = rng.permutation(V1.shape[0])  # vertex i of shape 2 is vertex perm[i] of shape 1
    inv = np.argsort(perm)
    V2 = V1[perm] @ Q.T + [0.3, -1.0, 2.0]
    F2 = inv[F1]
    return V1, F1, V2, F2, perm


def _error(V1, p2p, truth):
    """Mean Euclidean distance of the mapped points to the true ones, relative to the size."""
    scale = np.linalg.norm(V1.max(0) - V1.min(0))
    return np.linalg.norm(V1[p2p] - V1[truth], axis=1).mean() / scale


@pytest.mark.parametrize("refine", ["zoomout", "icp", "none"])
def test_isometry_is_recovered(spot_pair, refine):
    V1, F1, V2, F2, perm = spot_pair
    res = match_meshes(V1, F1, V2, F2, refine=refine, k=40, k_init=20)
    assert res.p2p_21.shape == (V2.shape[0],)
    assert res.fmap_12.shape[0] == res.fmap_12.shape[1]
    # An exact (rigid, permuted) copy: every vertex is recovered, with or without refinement
    # (measured: all 900 for zoomout, icp and none, 2026-12-18).
    np.testing.assert_array_equal(res.p2p_21, perm)
    assert _error(V1, res.p2p_21, perm) == 0
    assert set(res.timings) >= {"eigensolve", "init", "refine", "total"}


def test_precomputed_spectra_are_used(spot_pair):
    V1, F1, V2, F2, perm = spot_pair
    s1 = mesh_spectrum(V1, F1, 40)[1]
    s2 = mesh_spectrum(V2, F2, 40)[1]
    a = match_meshes(V1, F1, V2, F2, k=40, k_init=20, spectrum1=s1, spectrum2=s2)
    b = match_meshes(V1, F1, V2, F2, k=40, k_init=20)
    assert np.array_equal(a.p2p_21, b.p2p_21)


def test_precomputed_descriptors_are_used(spot_pair):
    from matching.descriptors import descriptors

    V1, F1, V2, F2, perm = spot_pair
    s1 = mesh_spectrum(V1, F1, 40)[1]
    s2 = mesh_spectrum(V2, F2, 40)[1]
    d1 = descriptors(s1.evals, s1.evecs, s1.mass, kind="wks", n_descr=100, subsample=5)
    d2 = descriptors(s2.evals, s2.evecs, s2.mass, kind="wks", n_descr=100, subsample=5)
    kw = {"k": 40, "k_init": 20, "spectrum1": s1, "spectrum2": s2}
    a = match_meshes(V1, F1, V2, F2, descriptors1=d1, descriptors2=d2, **kw)
    b = match_meshes(V1, F1, V2, F2, **kw)
    assert np.array_equal(a.p2p_21, b.p2p_21)
    # other descriptors change the initial map: they are really used
    c = match_meshes(V1, F1, V2, F2, descriptors1=d1[:, :3], descriptors2=d2[:, :3], **kw)
    assert not np.array_equal(c.fmap_init, b.fmap_init)
    with pytest.raises(MatchingError, match="both"):
        match_meshes(V1, F1, V2, F2, descriptors1=d1, **kw)
    with pytest.raises(MatchingError, match="columns"):
        match_meshes(V1, F1, V2, F2, descriptors1=d1, descriptors2=d2[:, :5], **kw)


def test_given_initial_map_is_refined_instead_of_the_descriptor_one(spot_pair):
    V1, F1, V2, F2, perm = spot_pair
    s1 = mesh_spectrum(V1, F1, 40)[1]
    s2 = mesh_spectrum(V2, F2, 40)[1]
    kw = {"k": 40, "k_init": 20, "spectrum1": s1, "spectrum2": s2}
    with blas_threads(1):  # match_meshes's default: the same rounding, bit for bit
        C0, timings = fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20)
    assert set(timings) == {"descriptors", "init"}
    default = match_meshes(V1, F1, V2, F2, **kw)
    np.testing.assert_array_equal(C0, default.fmap_init)  # the same init, on its own
    given = match_meshes(V1, F1, V2, F2, fmap_init=C0, **kw)
    np.testing.assert_array_equal(given.p2p_21, default.p2p_21)
    assert given.timings["init"] == 0.0
    # A different start is really used: -C0 gives another (unrefined) point map.
    plain = match_meshes(V1, F1, V2, F2, refine="none", **kw)
    other = match_meshes(V1, F1, V2, F2, refine="none", fmap_init=-C0, **kw)
    np.testing.assert_array_equal(other.fmap_init, -C0)
    assert (other.p2p_21 == plain.p2p_21).mean() < 0.5
    # Per-shape terms computed once give the same init, bit for bit (with the same number of
    # BLAS threads everywhere: the fit itself runs with one).
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, "blas"):
        C1 = fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20)[0]
        C1_plain = fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20, orientation=False)[0]
    terms = (initial_map_terms(V1, F1, s1, k_init=20), initial_map_terms(V2, F2, s2, k_init=20))
    C_terms, t_terms = fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20, terms=terms)
    np.testing.assert_array_equal(C_terms, C1)
    assert t_terms["descriptors"] == 0.0
    plain_terms = (initial_map_terms(V1, F1, s1, k_init=20, orientation=False),
                   initial_map_terms(V2, F2, s2, k_init=20, orientation=False))
    np.testing.assert_array_equal(
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20, orientation=False,
                        terms=plain_terms)[0], C1_plain)
    with pytest.raises(MatchingError, match="k_init = 10"):
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=10, terms=terms)
    with pytest.raises(MatchingError, match="orientation=True, the fit asks for False"):
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20, orientation=False, terms=terms)
    with pytest.raises(MatchingError, match="must be a pair"):
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20, terms=terms[:1])
    with pytest.raises(MatchingError, match="descriptors or terms"):
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=20, terms=terms,
                        descriptors1=np.ones((V1.shape[0], 3)),
                        descriptors2=np.ones((V2.shape[0], 3)))
    with pytest.raises(MatchingError, match="F indices"):
        fit_initial_map(V1, F1 + V1.shape[0], s1, V2, F2, s2)
    with pytest.raises(MatchingError, match="eigenpairs given"):
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=41)
    with pytest.raises(MatchingError, match="k_init"):
        fit_initial_map(V1, F1, s1, V2, F2, s2, k_init=1)
    with pytest.raises(MatchingError, match="zoomout_final_iterations"):
        match_meshes(V1, F1, V2, F2, refine="icp", zoomout_final_iterations=-1, **kw)
    with pytest.raises(MatchingError, match="zoomout_search_precision"):
        match_meshes(V1, F1, V2, F2, zoomout_search_precision="half", **kw)
    for refine in ("icp", "zoomout"):   # named before any work, whatever the refinement
        for step in (0, 0.5):
            with pytest.raises(MatchingError, match="zoomout_step"):
                match_meshes(V1, F1, V2, F2, refine=refine, zoomout_step=step, **kw)
    with pytest.raises(MatchingError, match="fmap_init must have shape"):
        match_meshes(V1, F1, V2, F2, fmap_init=C0[:10, :10], **kw)
    with pytest.raises(MatchingError, match="NaN"):
        match_meshes(V1, F1, V2, F2, fmap_init=np.full((20, 20), np.nan), **kw)
    for threads in (0, -1, True, 1.5):
        with pytest.raises(MatchingError, match="threads"):
            match_meshes(V1, F1, V2, F2, threads=threads, **kw)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"refine": "magic"}, "unknown refinement"),
        ({"k": 1}, "integer"),
        ({"k": 20, "k_init": 30}, "exceeds"),
        ({"k": 5000}, "more than"),
        ({"refine": "pmf", "k": 20, "k_init": 10}, "equal size"),
    ],
)
def test_bad_requests(spot_pair, kwargs, match):
    V1, F1, V2, F2, _ = spot_pair
    if kwargs.get("refine") == "pmf":
        smaller = simplify_mesh(V2, F2, 850, cost="edge_length", k=5)
        V2, F2 = smaller.vertices, smaller.faces
    with pytest.raises(MatchingError, match=match):
        match_meshes(V1, F1, V2, F2, **kwargs)


def test_bad_spectrum_is_refused(spot_pair):
    V1, F1, V2, F2, _ = spot_pair
    s1 = mesh_spectrum(V1, F1, 10)[1]
    with pytest.raises(MatchingError, match="eigenpairs given"):
        match_meshes(V1, F1, V2, F2, k=20, k_init=10, spectrum1=s1)
    bad = Spectrum(s1.evals, np.full_like(s1.evecs, np.nan), s1.mass)
    with pytest.raises(MatchingError, match="NaN"):
        match_meshes(V1, F1, V2, F2, k=10, k_init=5, spectrum1=bad)


def test_zoomout_search_precision_reaches_zoomout(spot_pair, monkeypatch):
    import importlib

    zoomout_module = importlib.import_module("matching.zoomout")
    api = importlib.import_module("matching.api")
    seen = []

    def spy(*args, **kw):
        seen.append(kw["search_precision"])
        return zoomout_module.zoomout(*args, **kw)

    monkeypatch.setattr(api, "zoomout", spy)
    V1, F1, V2, F2, _ = spot_pair
    kw = {"k": 30, "k_init": 10, "spectrum1": mesh_spectrum(V1, F1, 30)[1],
          "spectrum2": mesh_spectrum(V2, F2, 30)[1]}
    single = match_meshes(V1, F1, V2, F2, **kw)
    double = match_meshes(V1, F1, V2, F2, zoomout_search_precision="double", **kw)
    assert seen == ["single", "double"]
    # measured: the same map, and it is the truth (2026-12-18); one near-tie may differ
    assert np.sum(single.p2p_21 != double.p2p_21) <= 1
    np.testing.assert_array_equal(double.p2p_21, spot_pair[4])


def test_default_zoomout_adds_two_final_iterations(spot_pair):
    """The default refinement is ZoomOut followed by 2 full-resolution fixed-point iterations
    (matching.zoomout's ``final_iterations``), from the same initial map."""
    from matching.zoomout import zoomout

    V1, F1, V2, F2, perm = spot_pair
    s1, s2 = mesh_spectrum(V1, F1, 30)[1], mesh_spectrum(V2, F2, 30)[1]
    kw = {"k": 30, "k_init": 10, "spectrum1": s1, "spectrum2": s2}
    default = match_meshes(V1, F1, V2, F2, **kw)
    # 900 vertices ≤ the 2,500 default samples: every step at full resolution
    with blas_threads(1):  # match_meshes's default: the same rounding, bit for bit
        own = zoomout(default.fmap_init, s1.evecs, s2.evecs, s2.mass, k_final=30, step=2,
                      final_iterations=2)
    np.testing.assert_array_equal(default.fmap_12, own.fmap_12)
    np.testing.assert_array_equal(default.p2p_21, own.p2p_21)
    assert own.n_iterations == 10 + 2  # 10 → 30 in steps of 2, then the 2 final iterations
    plain = match_meshes(V1, F1, V2, F2, zoomout_final_iterations=0, **kw)
    np.testing.assert_array_equal(plain.fmap_init, default.fmap_init)
    # measured: both recover the truth exactly (2026-12-18)
    np.testing.assert_array_equal(default.p2p_21, perm)
    np.testing.assert_array_equal(plain.p2p_21, perm)


def test_given_initial_point_map_is_refined(spot_pair):
    V1, F1, V2, F2, perm = spot_pair
    s1 = mesh_spectrum(V1, F1, 40)[1]
    s2 = mesh_spectrum(V2, F2, 40)[1]
    kw = {"k": 40, "k_init": 20, "spectrum1": s1, "spectrum2": s2}
    # The truth, with a quarter of the vertices sent to random places.
    rng = np.random.default_rng(3)
    noisy = perm.copy()
    hit = rng.random(perm.size) < 0.25
    noisy[hit] = rng.integers(0, V1.shape[0], hit.sum())
    kept = match_meshes(V1, F1, V2, F2, refine="none", p2p_init=noisy, **kw)
    np.testing.assert_array_equal(kept.p2p_21, noisy)  # "none" returns the given map
    assert kept.fmap_init.shape == (20, 20) and kept.timings["init"] == 0.0
    for refine in ("zoomout", "bcicp"):
        res = match_meshes(V1, F1, V2, F2, refine=refine, p2p_init=noisy, **kw)
        assert _error(V1, res.p2p_21, perm) < 0.3 * _error(V1, noisy, perm), refine
    with pytest.raises(MatchingError, match="not both"):
        match_meshes(V1, F1, V2, F2, p2p_init=noisy, fmap_init=kept.fmap_init, **kw)
    with pytest.raises(MatchingError, match="point map"):
        match_meshes(V1, F1, V2, F2, p2p_init=noisy[:-1], **kw)
