"""BCICP refinement: repairs a noisy map between a mesh and a rotated, permuted copy of it."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from meshes import icosphere

from matching.bcicp import (
    BCICPOptions,
    bcicp_refine,
    consistent_fmaps,
    joint_nearest_neighbors,
    repair_point_maps,
)
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.evaluation import bijectivity, coverage
from matching.geodesics import MAX_DENSE_VERTICES, geodesic_matrix
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import cotangent_stiffness, normalize_area, vertex_masses

K = 20


def _asymmetric_blob() -> tuple[np.ndarray, np.ndarray]:
    """A 642-vertex sphere pushed into a lumpy, elongated shape with no symmetry."""
    V, F = icosphere(3)
    x, y, z = V.T
    r = 1.0 + 0.35 * np.exp(-8 * ((x - 0.8) ** 2 + y ** 2 + z ** 2)) \
        + 0.2 * np.exp(-10 * (x ** 2 + (y - 0.7) ** 2 + (z - 0.5) ** 2)) + 0.1 * x * y
    V = V * r[:, None] * np.array([1.6, 1.0, 0.8])
    return normalize_area(V, F)[0], F


def _spectrum(V, F):
    mass = vertex_masses(V, F)
    evals, evecs = laplacian_eigenpairs(cotangent_stiffness(V, F), mass, K)
    return evals, evecs, mass


@pytest.fixture(scope="module")
def pair():
    """Shape 1, and shape 2 = shape 1 rotated and with its vertices permuted.

    Vertex i of shape 2 is vertex perm[i] of shape 1, so the true p2p_21 is perm and the true
    p2p_12 its inverse.
    """
    V1, F1 = _asymmetric_blob()
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(V1))
    inv = np.argsort(perm)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))                  # a rotation, so orientation is kept
    V2, F2 = V1[perm] @ Q.T, inv[F1]
    D1 = geodesic_matrix(V1, F1)
    D2 = geodesic_matrix(V2, F2)
    return dict(V1=V1, F1=F1, V2=V2, F2=F2, s1=_spectrum(V1, F1), s2=_spectrum(V2, F2),
                D1=D1, D2=D2, true_21=perm, true_12=inv)


def _noisy(true: np.ndarray, n_target: int, seed: int) -> np.ndarray:
    """The true map with 20 % of the vertices sent to random vertices."""
    rng = np.random.default_rng(seed)
    p = true.copy()
    idx = rng.choice(len(p), len(p) // 5, replace=False)
    p[idx] = rng.integers(0, n_target, idx.size)
    return p


def _mean_error(p2p_21, pair) -> float:
    return float(pair["D1"][p2p_21, pair["true_21"]].mean())


def _refine(*args, **kw):
    """:func:`bcicp_refine` with its options given as keywords, sorted into the BCICPOptions
    object by field name."""
    names = {f.name for f in fields(BCICPOptions)}
    options = BCICPOptions(**{k: kw.pop(k) for k in list(kw) if k in names})
    return bcicp_refine(*args, options=options, **kw)


def _run(pair, **kw):
    return _refine(pair["V1"], pair["F1"], *pair["s1"], pair["V2"], pair["F2"],
                   *pair["s2"], geodesics1=pair["D1"], geodesics2=pair["D2"], **kw)


def test_refinement_repairs_noisy_map(pair):
    n1, n2 = len(pair["V1"]), len(pair["V2"])
    p21 = _noisy(pair["true_21"], n1, 1)
    p12 = _noisy(pair["true_12"], n2, 2)
    res = _run(pair, p2p_21=p21, p2p_12=p12, n_iter=3)
    init, last = res.history[0], res.history[-1]
    assert len(res.history) == 4
    # history[0] describes the initial maps.
    assert init.coverage_21 == pytest.approx(coverage(p21, n1))
    assert init.coverage_12 == pytest.approx(coverage(p12, n2))
    # Gains: bounds at 1/1.5 of the measured gains (coverage +0.168 / +0.164, bijectivity
    # +0.363, 2026-12-18).
    assert last.coverage_12 > init.coverage_12 + 0.11
    assert last.coverage_21 > init.coverage_21 + 0.11
    assert last.bijectivity > init.bijectivity + 0.24
    # Exact copy: the refined maps are exactly the true bijection, orientation-preserving
    # (measured: every vertex both ways, no flipped triangle, round trip error 0, 2026-12-18).
    assert init.roundtrip_error > 0 and last.roundtrip_error == 0
    assert _mean_error(p21, pair) > 0 and _mean_error(res.p2p_21, pair) == 0
    np.testing.assert_array_equal(res.p2p_21, pair["true_21"])
    np.testing.assert_array_equal(res.p2p_12, pair["true_12"])
    assert last.flipped_fraction == 0
    # The returned functional maps are those of the returned point maps.
    np.testing.assert_allclose(res.fmap_12, p2p_to_fmap(res.p2p_21, pair["s1"][1],
                                                        pair["s2"][1], pair["s2"][2]))
    assert res.fmap_21.shape == (K, K)
    assert res.n_repaired.shape == (3,)
    assert res.coverage.shape == (4, 2)
    assert set(res.timings) >= {"geodesics", "iterations", "total"}


def test_refinement_from_fmap_only(pair):
    """Starting from a functional map (the p2p init is derived from it)."""
    C12 = p2p_to_fmap(pair["true_21"], pair["s1"][1], pair["s2"][1], pair["s2"][2])
    C12 = C12 + 0.1 * np.random.default_rng(3).normal(size=C12.shape)
    res = _run(pair, fmap_12=C12, n_iter=2, orientation=False)
    init = _refine(pair["V1"], pair["F1"], *pair["s1"], pair["V2"], pair["F2"],
                        *pair["s2"], geodesics1=pair["D1"], geodesics2=pair["D2"],
                        fmap_12=C12, n_iter=0)
    np.testing.assert_array_equal(init.p2p_21, fmap_to_p2p(C12, pair["s1"][1], pair["s2"][1]))
    # measured: bijectivity 0.561 -> 1, the true map exactly (2026-12-18)
    assert res.history[-1].bijectivity == 1 > res.history[0].bijectivity
    assert _mean_error(init.p2p_21, pair) > 0
    np.testing.assert_array_equal(res.p2p_21, pair["true_21"])


def test_upsampling_recovers_the_map_from_a_small_noisy_fmap(pair):
    """From a small noisy map, the bidirectional spectral upsampling (k -> k_final) alone, with
    no BCICP iteration, recovers most of the true map, far more than the BCICP iterations at
    the initial size; the iterations then run at k_final."""
    k0 = 6
    C = p2p_to_fmap(pair["true_21"], pair["s1"][1][:, :k0], pair["s2"][1][:, :k0],
                    pair["s2"][2])
    C = C + 0.15 * np.random.default_rng(7).normal(size=C.shape)   # ~11 % exact at k0
    small = _run(pair, fmap_12=C, n_iter=2, k_final=k0)
    up = _run(pair, fmap_12=C, n_iter=2)                      # default k_final = all K
    only = _run(pair, fmap_12=C, n_iter=0)                    # upsampling, no iteration
    assert small.fmap_12.shape == (k0, k0) and small.upsampled is None
    assert up.fmap_12.shape == (K, K) and up.fmap_21.shape == (K, K)
    exact_up = np.mean(up.p2p_21 == pair["true_21"])
    assert exact_up == 1  # measured: every vertex (2026-12-18)
    # BCICP at the initial size: the 6-dimensional embedding is too coarse to recover as much
    # (measured 0.590 exact; bound at 1/1.5 of the measured gap 0.410).
    assert exact_up > np.mean(small.p2p_21 == pair["true_21"]) + 0.27
    np.testing.assert_allclose(up.fmap_12, p2p_to_fmap(up.p2p_21, pair["s1"][1],
                                                       pair["s2"][1], pair["s2"][2]))
    # measured: the true map exactly, from the upsampling alone (2026-12-18)
    np.testing.assert_array_equal(only.p2p_21, pair["true_21"])
    # history[0] describes the initial maps, `upsampled` the maps after the upsampling.
    assert only.history[0].bijectivity == pytest.approx(small.history[0].bijectivity)
    # measured gain +0.917 (2026-12-18); bound at 1/1.5 of it
    assert only.upsampled.bijectivity > only.history[0].bijectivity + 0.61
    p_init = fmap_to_p2p(C, pair["s1"][1][:, :k0], pair["s2"][1][:, :k0])
    assert _mean_error(p_init, pair) > 0 and _mean_error(only.p2p_21, pair) == 0
    assert "upsampling" in up.timings


def test_upsampling_options_are_checked(pair, monkeypatch):
    import matching.bcicp as bcicp

    monkeypatch.setattr(bcicp, "geodesic_matrix", None)      # must fail before geodesics
    for kw, match in [
            (dict(fmap_12=np.eye(10), k_final=8),             # below the initial size
             rf"k_final must be an integer in \[10, {K}\], got 8"),
            (dict(fmap_12=np.eye(10), k_final=K + 1),         # above the eigenvectors
             rf"k_final must be an integer in \[10, {K}\], got {K + 1}"),
            (dict(fmap_12=np.eye(10), upsample_step=0),
             "upsample_step must be an integer >= 1, got 0"),
            (dict(fmap_12=np.eye(10)[:8], k_final=K),         # rectangular initial map
             rf"upsampling to k_final = {K} needs a square initial map, got \(8, 10\)")]:
        with pytest.raises(MatchingError, match=match):
            _refine(pair["V1"], pair["F1"], *pair["s1"], pair["V2"], pair["F2"],
                         *pair["s2"], **kw)


def test_spatial_repair_alone_improves_noisy_map(pair):
    """The repairs without any spectral step: continuity/outliers re-mapped, coverage filled."""
    n1, n2 = len(pair["V1"]), len(pair["V2"])
    p21 = _noisy(pair["true_21"], n1, 4)
    p12 = _noisy(pair["true_12"], n2, 5)
    rep = repair_point_maps(pair["V1"], pair["F1"], pair["s1"][2], pair["V2"], pair["F2"],
                            pair["s2"][2], p2p_21=p21, p2p_12=p12, n_rounds=2,
                            geodesics1=pair["D1"], geodesics2=pair["D2"])
    # measured error ratio 0.167, repaired 0.2095 of the vertices (2026-12-18)
    assert _mean_error(rep.p2p_21, pair) < 0.25 * _mean_error(p21, pair)
    assert coverage(rep.p2p_21, n1) > coverage(p21, n1)
    assert coverage(rep.p2p_12, n2) > coverage(p12, n2)
    assert rep.n_continuity_repaired > 0.14 * (n1 + n2)
    # The true map needs no repair and comes back untouched (measured: exactly, 2026-12-18).
    ok = repair_point_maps(pair["V1"], pair["F1"], pair["s1"][2], pair["V2"], pair["F2"],
                           pair["s2"][2], p2p_21=pair["true_21"], p2p_12=pair["true_12"],
                           geodesics1=pair["D1"], geodesics2=pair["D2"])
    np.testing.assert_array_equal(ok.p2p_21, pair["true_21"])
    np.testing.assert_array_equal(ok.p2p_12, pair["true_12"])


def test_orientation_repair_undoes_local_swaps(pair):
    """Swapping the images of two adjacent vertices breaks no edge (continuity cannot see it)
    but flips their triangles; only the orientation-aware repair puts them back."""
    D1, F1 = pair["D1"], pair["F1"]
    E = np.unique(np.sort(F1[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    rng = np.random.default_rng(0)
    swaps: list[tuple[int, int]] = []
    for a, b in E[rng.permutation(len(E))]:
        if not swaps or D1[np.r_[a, b]][:, np.ravel(swaps)].min() > 0.2:   # well apart
            swaps.append((a, b))
        if len(swaps) == 8:
            break
    a, b = np.array(swaps).T
    p12 = pair["true_12"].copy()
    p12[a], p12[b] = pair["true_12"][b], pair["true_12"][a]
    kw = dict(p2p_21=pair["true_21"], p2p_12=p12, geodesics1=D1, geodesics2=pair["D2"],
              n_rounds=2)
    args = (pair["V1"], F1, pair["s1"][2], pair["V2"], pair["F2"], pair["s2"][2])
    fixed = repair_point_maps(*args, orientation=True, **kw)
    blind = repair_point_maps(*args, orientation=False, **kw)
    wrong = np.sum(p12 != pair["true_12"])
    assert wrong == 16
    assert np.sum(blind.p2p_12 != pair["true_12"]) == wrong
    # measured: all 16 swapped vertices put back (2026-12-18)
    np.testing.assert_array_equal(fixed.p2p_12, pair["true_12"])
    assert fixed.n_orientation_repaired == 16


def test_consistent_fmaps_are_orthogonal_inverses():
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    C12, C21 = consistent_fmaps(Q, Q.T)
    np.testing.assert_allclose(C12, Q, atol=1e-12)
    A, B = consistent_fmaps(Q + 0.1 * rng.normal(size=(6, 6)), Q.T)
    np.testing.assert_allclose(A @ A.T, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(B, A.T)
    with pytest.raises(MatchingError, match=r"fmap_21 must have shape \(3, 3\), got \(4, 4\)"):
        consistent_fmaps(np.eye(3), np.eye(4))


def test_joint_nearest_neighbors_identity(pair):
    evecs = pair["s1"][1]
    p21, p12 = joint_nearest_neighbors(np.eye(K), np.eye(K), evecs, evecs)
    n = len(evecs)
    # The same basis and identity maps: the identity, exactly (measured, 2026-12-18).
    np.testing.assert_array_equal(p21, np.arange(n))
    np.testing.assert_array_equal(p12, np.arange(n))
    assert bijectivity(p12, p21) == 1


def test_size_guard_raises_before_any_work(monkeypatch):
    import matching.bcicp as bcicp

    def fail(*args, **kwargs):
        raise AssertionError("geodesics must not be computed for an oversized mesh")

    monkeypatch.setattr(bcicp, "geodesic_matrix", fail)
    n = MAX_DENSE_VERTICES + 1
    V = np.zeros((n, 3))
    F = np.array([[0, 1, 2]])
    evecs, evals, mass = np.zeros((n, 3)), np.zeros(3), np.ones(n)
    with pytest.raises(MatchingError, match="2,000 vertices"):
        _refine(V, F, evals, evecs, mass, V, F, evals, evecs, mass,
                     fmap_12=np.eye(3))
    with pytest.raises(MatchingError, match="proxies"):
        repair_point_maps(V, F, mass, V, F, mass, p2p_21=np.zeros(n, dtype=int),
                          p2p_12=np.zeros(n, dtype=int))


def test_bad_inputs(pair, monkeypatch):
    import matching.bcicp as bcicp

    monkeypatch.setattr(bcicp, "geodesic_matrix", None)      # all must fail before geodesics
    V1, F1, V2, F2 = pair["V1"], pair["F1"], pair["V2"], pair["F2"]
    e1, P1, m1 = pair["s1"]
    e2, P2, m2 = pair["s2"]
    n1, n2 = len(V1), len(V2)
    C = np.eye(K)
    base = dict(V1=V1, F1=F1, evals1=e1, evecs1=P1, mass1=m1, V2=V2, F2=F2, evals2=e2,
                evecs2=P2, mass2=m2)
    cases = [
        (dict(), "needs an initial fmap_12 or an initial p2p_21"),  # no init at all
        (dict(fmap_12=np.eye(K + 5)),                               # more than the basis
         rf"needs {K + 5} eigenvectors on shape 1 and {K + 5} on shape 2, got {K} and {K}"),
        (dict(fmap_12=C, fmap_21=np.eye(K - 1)),                    # wrong C_21 shape
         rf"fmap_21 must have shape \({K}, {K}\), got \({K - 1}, {K - 1}\)"),
        (dict(fmap_12=np.full((K, K), np.nan)), "fmap_12 contains NaN or inf"),
        (dict(p2p_21=np.full(n2, n1)),                              # index out of range
         rf"point map values must lie in \[0, {n1}\), found \[{n1}, {n1}\]"),
        (dict(p2p_21=np.zeros(n2 - 1, dtype=int)),                  # wrong length
         rf"point map must have shape \({n2},\), got \({n2 - 1},\)"),
        (dict(fmap_12=C, n_iter=-1), "n_iter must be an integer >= 0, got -1"),
        (dict(fmap_12=C, k=0), "k must be an integer >= 1, got 0"),
        (dict(fmap_12=C, continuity_threshold=0.5), "continuity_threshold must exceed 1, got 0.5"),
        (dict(fmap_12=C, geodesics1=np.zeros((3, 3))),
         rf"geodesics1 must be \({n1}, {n1}\), got \(3, 3\)"),
        (dict(fmap_12=C, mass1=-m1), "mass1 must be finite and positive"),
        (dict(fmap_12=C, V1=V1[:, :2]),
         rf"mesh 1: V must be an \(n, 3\) array with n >= 3, got shape \({n1}, 2\)"),
        (dict(fmap_12=C, F1=F1 + n1), rf"mesh 1: F indices must lie in \[0, {n1}\)"),
        (dict(fmap_12=C, evecs2=P2[:-1]), rf"evecs2 must be \({n2}, K\), got \({n2 - 1}, {K}\)"),
    ]
    for case, match in cases:
        kw = {**base, **case}
        args = [kw.pop(name) for name in ("V1", "F1", "evals1", "evecs1", "mass1", "V2", "F2",
                                          "evals2", "evecs2", "mass2")]
        with pytest.raises(MatchingError, match=match):
            _refine(*args, **kw)
