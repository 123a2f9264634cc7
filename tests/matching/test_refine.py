"""ICP, ZoomOut and PMF on a shape and its rigidly moved, vertex-permuted copy.

The shape is an icosphere with a few radial Gaussian bumps of different sizes at random
directions: no intrinsic symmetry, simple eigenvalues, so the true map is the only good one.
"""

from __future__ import annotations

import numpy as np
import pytest
from meshes import icosphere
from scipy.optimize import linear_sum_assignment

from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.icp import icp_energy, icp_refine, procrustes_fmap
from matching.pmf import MAX_PMF_VERTICES, pmf
from matching.zoomout import farthest_point_sampling, zoomout
from simplify import cotangent_stiffness, laplacian_eigenpairs, normalize_area, vertex_masses

K = 30


def bumpy_sphere(level: int = 3) -> tuple[np.ndarray, np.ndarray]:
    V, F = icosphere(level)
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(5, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    amp = np.array([0.3, 0.2, 0.25, 0.15, 0.1])
    width = np.array([0.3, 0.5, 0.2, 0.4, 0.6])
    r = 1.0 + (amp * np.exp(-(1.0 - V @ dirs.T) / width**2)).sum(axis=1)
    return V * r[:, None], F


def spectrum(V, F, k):
    V, _ = normalize_area(V, F)
    mass = vertex_masses(V, F)
    evals, evecs = laplacian_eigenpairs(cotangent_stiffness(V, F), mass, k)
    return evals, evecs, mass


@pytest.fixture(scope="module")
def pair():
    """Shape 1, its moved + permuted copy (shape 2), eigenpairs with random signs on shape 2.

    Vertex i of shape 2 is vertex perm[i] of shape 1, so the true p2p_21 is ``perm``.
    """
    V1, F1 = bumpy_sphere(3)
    n = len(V1)
    rng = np.random.default_rng(0)
    perm = rng.permutation(n)
    inverse = np.empty(n, dtype=np.int64)
    inverse[perm] = np.arange(n)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V2 = (V1 @ Q.T + 1.0)[perm]
    F2 = inverse[F1]
    e1, P1, m1 = spectrum(V1, F1, K)
    e2, P2, m2 = spectrum(V2, F2, K)
    P2 = P2 * rng.choice([-1.0, 1.0], K)  # an equally valid basis; the true map is ±diag
    C_true = P2.T @ (m2[:, None] * P1[perm])
    return dict(V1=V1, V2=V2, perm=perm, e1=e1, P1=P1, m1=m1, e2=e2, P2=P2, m2=m2, C_true=C_true)


def noisy_init(pair, k, noise, seed):
    rng = np.random.default_rng(seed)
    return pair["C_true"][:k, :k] + noise * rng.normal(size=(k, k))


def mean_error(pair, p2p):
    V1 = pair["V1"]
    return float(np.linalg.norm(V1[p2p] - V1[pair["perm"]], axis=1).mean())


def test_true_fmap_is_signed_identity(pair):
    # Sanity of the fixture: the copy is exactly isometric, the true map a signed diagonal.
    C = pair["C_true"]
    assert np.allclose(np.abs(C), np.eye(K), atol=1e-8)


# ----------------------------------------------------------------------------------- ZoomOut


def test_zoomout_recovers_permutation_from_coarse_noisy_map(pair):
    C0 = noisy_init(pair, 4, 0.1, seed=4)
    init = fmap_to_p2p(C0, pair["P1"], pair["P2"])
    assert np.mean(init == pair["perm"]) < 0.2  # the init is far from the answer
    res = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=K)
    assert res.fmap_12.shape == (K, K)
    assert res.n_iterations == K - 4 == res.energies.size
    assert np.array_equal(res.p2p_21, pair["perm"])
    assert np.allclose(np.abs(res.fmap_12), np.eye(K), atol=1e-6)


def test_zoomout_orthogonality_defect_decreases_to_zero(pair):
    # The recorded quantity is ‖C_kᵀ C_k − I‖²_F / k of each fitted map.
    res = zoomout(noisy_init(pair, 4, 0.1, seed=4), pair["P1"], pair["P2"], pair["m2"],
                  k_final=K)
    assert np.all(np.diff(res.energies) <= 1e-12)
    assert res.energies[0] > 1e-3 and res.energies[-1] < 1e-10


def test_zoomout_larger_step_and_adjoint(pair):
    C0 = noisy_init(pair, 4, 0.1, seed=4)
    res = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=K, step=3)
    assert res.n_iterations == 9  # 4 → 7 → … → 28 → 30, the last step clipped
    assert res.fmap_12.shape == (K, K)
    assert np.array_equal(res.p2p_21, pair["perm"])
    res = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=K, adjoint=True)
    assert np.array_equal(res.p2p_21, pair["perm"])


def test_zoomout_subsampled_improves_the_map(pair):
    C0 = noisy_init(pair, 4, 0.1, seed=4)
    before = mean_error(pair, fmap_to_p2p(C0, pair["P1"], pair["P2"]))
    res = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=20, subsample=300)
    assert res.p2p_21.shape == pair["perm"].shape
    assert mean_error(pair, res.p2p_21) < 0.066 * before  # measured 0.0441 (2026-12-18)


def test_zoomout_final_cells_search_agrees_with_the_full_search(pair):
    from scipy.cluster.vq import kmeans2

    C0 = noisy_init(pair, 4, 0.1, seed=4)
    kw = {"k_final": 20, "subsample": 300}
    full = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], **kw)
    # compact cells of shape 1 (k-means of its positions), all probed: exactly the full search
    _, cells = kmeans2(pair["V1"], 30, seed=1, minit="++")
    every = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], final_cells=cells, n_probe=30, **kw)
    np.testing.assert_array_equal(every.p2p_21, full.p2p_21)
    np.testing.assert_array_equal(every.fmap_12, full.fmap_12)
    few = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], final_cells=cells, n_probe=4, **kw)
    # 4 of 30 cells probed: approximate, but measured identical (2026-12-18); at most one
    # near-tie may differ
    assert np.sum(few.p2p_21 != full.p2p_21) <= 1
    with pytest.raises(MatchingError, match="adjoint"):
        zoomout(C0, pair["P1"], pair["P2"], pair["m2"], final_cells=cells, adjoint=True, **kw)
    # sub-cells of ≤ 8 vertices nested in the cells, every one scanned: the full search too
    from matching.knn import split_cells

    sub = split_cells(pair["V1"], cells, 8)
    exact = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], final_cells=cells, n_probe=30,
                    final_subcells=sub, n_subprobe=10**6, **kw)
    np.testing.assert_array_equal(exact.p2p_21, full.p2p_21)
    # and a few scanned: approximate (measured 2026-12-24: identical; up to 1 % may differ)
    some = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], final_cells=cells, n_probe=4,
                   final_subcells=sub, n_subprobe=8, **kw)
    assert np.mean(some.p2p_21 != full.p2p_21) <= 0.01


def test_zoomout_sample_masses_are_the_voronoi_masses(pair):
    from matching.zoomout import voronoi_masses

    C0 = noisy_init(pair, 4, 0.1, seed=4)
    s1 = farthest_point_sampling(pair["P1"][:, :4], 200)
    s2 = farthest_point_sampling(pair["P2"][:, :4], 200)
    kw = {"k_final": 16, "subsample": (s1, s2)}
    own = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], **kw)
    w = voronoi_masses(pair["P2"][:, :4], s2, pair["m2"])
    assert w.shape == (200,) and np.isclose(w.sum(), pair["m2"].sum())
    given = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], sample_masses=w, **kw)
    np.testing.assert_array_equal(own.fmap_12, given.fmap_12)
    # other weights change the fit: they are used
    other = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], sample_masses=np.ones(200), **kw)
    assert not np.array_equal(other.fmap_12, own.fmap_12)
    with pytest.raises(MatchingError, match="sample_masses"):
        zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=16, subsample=200,
                sample_masses=w)
    with pytest.raises(MatchingError, match="sample_masses"):
        zoomout(C0, pair["P1"], pair["P2"], pair["m2"], sample_masses=w[:-1], **kw)


def test_zoomout_explicit_samples_all_vertices_matches_full(pair):
    # Every vertex as a sample: each Voronoi cell is the vertex itself, so the weighted
    # least-squares fit is the M2-orthonormal projection and the result equals the full run.
    n = pair["P1"].shape[0]
    C0 = noisy_init(pair, 4, 0.1, seed=4)
    full = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=12)
    sub = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=12,
                  subsample=(np.arange(n), np.arange(n)))
    assert np.allclose(full.fmap_12, sub.fmap_12, atol=1e-8)
    assert np.array_equal(full.p2p_21, sub.p2p_21)


def test_zoomout_position_samples_improve_and_match_explicit_samples(pair):
    # FPS of the vertex positions (pyFM's mesh_zoomout_refine samples in 3D): an int subsample
    # with positions is exactly the explicit-sample run on those FPS samples, the Voronoi cells
    # weighting the fit being taken in 3D in both, and it improves the map.
    V1, V2 = pair["V1"], pair["V2"]
    C0 = noisy_init(pair, 4, 0.1, seed=4)
    before = mean_error(pair, fmap_to_p2p(C0, pair["P1"], pair["P2"]))
    res = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=20, subsample=300,
                  positions=(V1, V2), seed=2)
    explicit = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=20,
                       subsample=(farthest_point_sampling(V1, 300, seed=2),
                                  farthest_point_sampling(V2, 300, seed=2)),
                       positions=(V1, V2))
    assert np.array_equal(res.fmap_12, explicit.fmap_12)
    assert mean_error(pair, res.p2p_21) < 0.0124 * before  # measured 0.00824 (2026-12-18)
    # The 3D samples differ from the spectral ones, so the runs must differ somewhere.
    spectral = zoomout(C0, pair["P1"], pair["P2"], pair["m2"], k_final=20, subsample=300, seed=2)
    assert not np.allclose(spectral.fmap_12, res.fmap_12)


def test_zoomout_full_steps_finish_at_full_resolution(pair):
    # The last full_steps steps run on every vertex: the result equals a sampled run stopped
    # full_steps · step earlier, continued by a full-resolution run from its map.
    P1, P2, m2 = pair["P1"], pair["P2"], pair["m2"]
    C0 = noisy_init(pair, 4, 0.2, seed=5)
    hybrid = zoomout(C0, P1, P2, m2, k_final=20, step=2, subsample=150, full_steps=3)
    head = zoomout(C0, P1, P2, m2, k_final=14, step=2, subsample=150)
    tail = zoomout(head.fmap_12, P1, P2, m2, k_final=20, step=2)
    assert hybrid.n_iterations == 8 == head.n_iterations + tail.n_iterations
    assert np.allclose(hybrid.fmap_12, tail.fmap_12, atol=1e-12)
    assert np.array_equal(hybrid.p2p_21, tail.p2p_21)
    assert np.allclose(hybrid.energies, np.r_[head.energies, tail.energies])
    # More full steps than steps: every step at full resolution, i.e. the plain run.
    every = zoomout(C0, P1, P2, m2, k_final=20, step=2, subsample=150, full_steps=99)
    plain = zoomout(C0, P1, P2, m2, k_final=20, step=2)
    assert np.allclose(every.fmap_12, plain.fmap_12, atol=1e-12)


def test_zoomout_final_iterations_are_full_resolution_fixed_point_steps(pair):
    # Each final iteration is one full-resolution conversion + full M2 fit at size k_final.
    P1, P2, m2 = pair["P1"], pair["P2"], pair["m2"]
    C0 = noisy_init(pair, 4, 0.2, seed=5)
    base = zoomout(C0, P1, P2, m2, k_final=20, step=2, subsample=150, search_precision="double")
    more = zoomout(C0, P1, P2, m2, k_final=20, step=2, subsample=150, final_iterations=2,
                   search_precision="double")
    C = base.fmap_12
    for _ in range(2):
        C = p2p_to_fmap(fmap_to_p2p(C, P1[:, :20], P2[:, :20]), P1[:, :20], P2[:, :20], m2)
    np.testing.assert_allclose(more.fmap_12, C, atol=1e-12)
    np.testing.assert_array_equal(more.p2p_21, fmap_to_p2p(C, P1[:, :20], P2[:, :20]))
    assert more.n_iterations == base.n_iterations + 2
    np.testing.assert_allclose(more.energies[:base.n_iterations], base.energies)
    # On this exact isometry they improve what the sampled run found (measured mean error
    # 0.0668 -> 0.0263, 2026-12-18).
    assert mean_error(pair, more.p2p_21) < 0.6 * mean_error(pair, base.p2p_21)
    with pytest.raises(MatchingError, match="final_iterations"):
        zoomout(C0, P1, P2, m2, k_final=20, final_iterations=-1)


def test_zoomout_single_precision_searches_give_the_double_precision_result(pair):
    # Single precision only changes near-ties of the intermediate searches; the returned point
    # map is searched in double precision, and on this isometry both recover the same map.
    P1, P2, m2 = pair["P1"], pair["P2"], pair["m2"]
    C0 = noisy_init(pair, 4, 0.2, seed=6)
    kw = dict(k_final=20, step=2, subsample=150, final_iterations=1)
    single = zoomout(C0, P1, P2, m2, **kw)  # the default
    double = zoomout(C0, P1, P2, m2, search_precision="double", **kw)
    # measured: the same map (mean error 0.0797 both, 2026-12-18); one near-tie may differ
    assert np.sum(single.p2p_21 != double.p2p_21) <= 1
    np.testing.assert_array_equal(single.p2p_21, fmap_to_p2p(single.fmap_12, P1, P2))
    with pytest.raises(MatchingError, match="search_precision"):
        zoomout(C0, P1, P2, m2, k_final=20, search_precision="float16")


@pytest.mark.parametrize("subsample", [None, 150])
def test_zoomout_searches_steps_in_single_and_the_returned_map_in_double(pair, monkeypatch,
                                                                         subsample):
    import importlib

    zoomout_module = importlib.import_module("matching.zoomout")  # the package exports the function
    calls = []

    def spy(*args, precision="double", **kw):
        calls.append(precision)
        return fmap_to_p2p(*args, precision=precision, **kw)

    monkeypatch.setattr(zoomout_module, "fmap_to_p2p", spy)
    P1, P2, m2 = pair["P1"], pair["P2"], pair["m2"]
    C0 = noisy_init(pair, 4, 0.2, seed=7)
    res = zoomout(C0, P1, P2, m2, k_final=12, step=2, subsample=subsample, final_iterations=2)
    assert calls == ["single"] * 6 + ["double"]  # 4 steps, 2 final iterations, the result
    calls.clear()
    cells = np.arange(P1.shape[0]) % 9
    zoomout(C0, P1, P2, m2, k_final=12, step=2, subsample=subsample, final_iterations=1,
            final_cells=cells, n_probe=9)
    assert calls == ["single"] * 4 + ["double"] * 2  # the partitioned search is double only
    calls.clear()
    double = zoomout(C0, P1, P2, m2, k_final=12, step=2, subsample=subsample,
                     final_iterations=2, search_precision="double")
    assert calls == ["double"] * 7
    assert np.sum(res.p2p_21 != double.p2p_21) <= 1  # measured: the same map (2026-12-18)


def test_farthest_point_sampling_is_deterministic_and_greedy():
    X = np.random.default_rng(3).normal(size=(200, 3))
    s = farthest_point_sampling(X, 20, seed=7)
    assert np.array_equal(s, farthest_point_sampling(X, 20, seed=7))
    assert np.unique(s).size == 20
    # Each new sample is the point farthest from the earlier ones.
    for j in range(1, 20):
        d = np.linalg.norm(X[:, None] - X[s[:j]][None], axis=2).min(axis=1)
        assert np.isclose(d[s[j]], d.max())
    with pytest.raises(MatchingError, match="cannot sample 201 of 200 points"):
        farthest_point_sampling(X, 201)
    # Duplicated points: every row is still sampled exactly once.
    D = np.vstack([X[:10], X[:10]])
    assert np.array_equal(np.sort(farthest_point_sampling(D, 20)), np.arange(20))


# --------------------------------------------------------------------------------------- ICP


def test_icp_energy_never_increases_and_map_improves(pair):
    C0 = noisy_init(pair, 20, 0.2, seed=2)
    before = np.mean(fmap_to_p2p(C0, pair["P1"], pair["P2"]) == pair["perm"])
    res = icp_refine(C0, pair["P1"], pair["P2"], n_iter=30, tol=0.0)
    E = res.energies
    assert E.size == res.n_iterations >= 2
    assert np.all(np.diff(E) <= 1e-9 * E[0])
    assert E[-1] < 1e-12 * E[0]  # the exact map: measured E[-1] / E[0] = 8.6e-28 (2026-12-18)
    assert np.allclose(res.fmap_12.T @ res.fmap_12, np.eye(20), atol=1e-10)
    # The returned point map is the nearest-neighbour step of the final map: no worse.
    assert icp_energy(res.fmap_12, res.p2p_21, pair["P1"][:, :20], pair["P2"][:, :20]) \
        <= E[-1] * (1 + 1e-12)
    assert before < 0.3  # the init is far from the answer: measured 0.201 exact (2026-12-18)
    np.testing.assert_array_equal(res.p2p_21, pair["perm"])  # measured: exactly


def test_icp_with_rotated_basis_recovers_nonsymmetric_map(pair):
    # Any M2-orthonormal basis of the same span works for ICP; a random rotation makes the
    # true map a dense non-symmetric orthogonal matrix (catches transposition mistakes).
    k = 16
    Q, _ = np.linalg.qr(np.random.default_rng(8).normal(size=(k, k)))
    P2 = pair["P2"][:, :k] @ Q
    C_true = P2.T @ (pair["m2"][:, None] * pair["P1"][pair["perm"], :k])
    assert np.abs(C_true - C_true.T).max() > 0.5
    C0 = C_true + 0.1 * np.random.default_rng(9).normal(size=(k, k))
    res = icp_refine(C0, pair["P1"], P2, n_iter=20)
    assert np.array_equal(res.p2p_21, pair["perm"])
    assert np.allclose(res.fmap_12, C_true, atol=1e-8)
    assert np.all(np.diff(res.energies) <= 1e-9 * res.energies[0])


def test_icp_energy_matches_definition_and_procrustes_is_optimal(pair):
    k = 8
    rng = np.random.default_rng(10)
    P1, P2, w = pair["P1"][:, :k], pair["P2"][:, :k], pair["m2"]
    p2p = rng.integers(0, P1.shape[0], P2.shape[0])
    C = np.linalg.qr(rng.normal(size=(k, k)))[0]
    direct = sum(w[i] * np.sum((P2[i] - C @ P1[p2p[i]]) ** 2) for i in range(P2.shape[0]))
    assert np.isclose(icp_energy(C, p2p, P1, P2, w), direct)
    best = procrustes_fmap(p2p, P1, P2, w)
    e_best = icp_energy(best, p2p, P1, P2, w)
    for _ in range(20):  # no nearby orthogonal map does better
        R = np.linalg.qr(np.eye(k) + 0.05 * rng.normal(size=(k, k)))[0]
        assert e_best <= icp_energy(best @ R, p2p, P1, P2, w) + 1e-12


def test_icp_weighted_adjoint_is_monotone(pair):
    C0 = noisy_init(pair, 12, 0.3, seed=5)
    res = icp_refine(C0, pair["P1"], pair["P2"], n_iter=15, tol=0.0, adjoint=True,
                     mass2=pair["m2"])
    assert np.all(np.diff(res.energies) <= 1e-9 * res.energies[0])


def test_icp_stops_at_a_fixed_point(pair):
    res = icp_refine(pair["C_true"][:10, :10], pair["P1"], pair["P2"], n_iter=50)
    assert res.n_iterations == 1
    assert np.array_equal(res.p2p_21, pair["perm"])
    assert res.energies[0] < 1e-16


# --------------------------------------------------------------------------------------- PMF


def test_pmf_recovers_permutation_from_shuffled_init(pair):
    perm = pair["perm"]
    rng = np.random.default_rng(5)
    init = perm.copy()
    moved = rng.choice(perm.size, perm.size * 2 // 5, replace=False)
    init[moved] = init[rng.permutation(moved)]
    assert np.mean(init == perm) < 0.7
    res = pmf(pair["e1"], pair["P1"], pair["m1"], pair["e2"], pair["P2"], pair["m2"],
              p2p_init_21=init, n_iter=6)
    assert np.array_equal(np.sort(res.p2p_21), np.arange(perm.size))  # bijective
    assert np.array_equal(res.p2p_21, perm)
    assert res.n_iterations == 6 and res.fmap_12.shape == (K, K)


def test_pmf_default_init_and_fixed_time_monotone(pair):
    res = pmf(pair["e1"], pair["P1"], pair["m1"], pair["e2"], pair["P2"], pair["m2"], n_iter=3)
    assert np.array_equal(res.p2p_21, pair["perm"])
    n = pair["perm"].size
    t = np.full(5, 5.0 / pair["e1"][-1])
    res = pmf(pair["e1"], pair["P1"], pair["m1"], pair["e2"], pair["P2"], pair["m2"],
              p2p_init_21=np.random.default_rng(6).integers(0, n, n), t_schedule=t)
    assert np.all(np.diff(res.scores) >= -1e-12 * res.scores[0])  # fixed t: f_t ascends
    assert np.array_equal(res.times, t)


def test_pmf_step_matches_dense_definition():
    # One iteration = linear assignment maximising ⟨P, K2 Π K1⟩ with the dense kernels
    # K = M^{1/2} Φ e^{−tΛ} Φᵀ M^{1/2}; scores = ⟨Π, K2 Π K1⟩ for the new Π.
    rng = np.random.default_rng(11)
    n, k, t = 40, 6, 0.3

    def basis(seed):
        r = np.random.default_rng(seed)
        m = r.uniform(0.5, 1.5, n)
        Q = np.linalg.qr(r.normal(size=(n, k)))[0]
        return np.sort(r.uniform(0, 5, k)), Q / np.sqrt(m)[:, None], m  # Φᵀ M Φ = I

    (e1, P1, m1), (e2, P2, m2) = basis(1), basis(2)
    init = rng.integers(0, n, n)
    res = pmf(e1, P1, m1, e2, P2, m2, p2p_init_21=init, t_schedule=[t])

    def kernel(e, P, m):
        psi = np.sqrt(m)[:, None] * P
        return psi @ np.diag(np.exp(-t * e)) @ psi.T

    K1, K2 = kernel(e1, P1, m1), kernel(e2, P2, m2)
    Pi = np.zeros((n, n))
    Pi[np.arange(n), init] = 1.0
    _, expected = linear_sum_assignment(K2 @ Pi @ K1, maximize=True)
    assert np.array_equal(res.p2p_21, expected)
    Pi_new = np.zeros((n, n))
    Pi_new[np.arange(n), expected] = 1.0
    assert np.isclose(res.scores[0], np.sum(Pi_new * (K2 @ Pi_new @ K1)))


def test_pmf_rejects_unequal_and_oversized():
    rng = np.random.default_rng(0)
    e = np.linspace(0.0, 10.0, 5)
    P = rng.normal(size=(50, 5))
    with pytest.raises(MatchingError, match="equal size"):
        pmf(e, P, np.ones(50), e, P[:49], np.ones(49))
    big = np.zeros((MAX_PMF_VERTICES + 1, 5))
    m = np.ones(MAX_PMF_VERTICES + 1)
    with pytest.raises(MatchingError, match="at most"):
        pmf(e, big, m, e, big, m)
    with pytest.raises(MatchingError, match=r"evals1 must be a 1-D array, at least 6 values, "
                                            r"got shape \(5,\)"):
        pmf(e, P, np.ones(50), e, P, np.ones(50), k=6)
    with pytest.raises(MatchingError, match=r"point map values must lie in \[0, 50\), found "
                                            r"\[50, 50\]"):
        pmf(e, P, np.ones(50), e, P, np.ones(50), p2p_init_21=np.full(50, 50))


# -------------------------------------------------------------------------------- bad inputs


def test_bad_inputs_raise_matching_error(pair):
    P1, P2, m2 = pair["P1"], pair["P2"], pair["m2"]
    C = np.eye(6)
    bad = P1.copy()
    bad[3, 2] = np.nan
    n1, n2 = len(P1), len(P2)
    cases = [
        (lambda: icp_refine(np.eye(6, 5), P1, P2),              # not square
         r"fmap_12 must be square \(k × k\), got \(6, 5\)"),
        (lambda: icp_refine(np.eye(K + 1), P1, P2),             # k too large
         rf"evecs1 has {K} eigenvectors, {K + 1} are needed"),
        (lambda: icp_refine(C, bad, P2), "evecs1 contains NaN or inf"),       # NaN basis
        (lambda: icp_refine(C * np.nan, P1, P2), "fmap_12 contains NaN or inf"),  # NaN map
        (lambda: icp_refine(C, P1, P2, n_iter=0), "n_iter must be an integer >= 1, got 0"),
        (lambda: icp_refine(C, P1, P2, mass2=m2[:-1]),
         rf"mass2 must have shape \({n2},\), got \({n2 - 1},\)"),
        (lambda: zoomout(np.eye(6, 5), P1, P2, m2, k_final=10),
         r"fmap_12 must be square \(k × k\), got \(6, 5\)"),
        (lambda: zoomout(C, P1, P2, m2, k_final=K + 1),         # too few eigenvectors
         rf"evecs1 has {K} eigenvectors, {K + 1} are needed"),
        (lambda: zoomout(C, P1, P2, m2, k_final=5),             # k0 > k_final
         "the initial map is 6 × 6, larger than the final size 5 × 5"),
        (lambda: zoomout(C, bad, P2, m2, k_final=10), "evecs1 contains NaN or inf"),
        (lambda: zoomout(C, P1, P2, m2[:-1], k_final=10),
         rf"mass2 must have shape \({n2},\), got \({n2 - 1},\)"),
        (lambda: zoomout(C, P1, P2, -m2, k_final=10), "mass2 must be finite and positive"),
        (lambda: zoomout(C, P1, P2, m2, k_final=10, step=0),
         "step must be an integer >= 1, got 0"),
        (lambda: zoomout(C, P1, P2, m2, k_final=10, subsample=5),  # fewer samples than k
         "5 samples on shape 2 cannot determine a 10 × 10 map"),
        (lambda: zoomout(C, P1, P2, m2, k_final=10, subsample=(np.arange(20), np.full(20, -1))),
         rf"subsample\[1\] values must lie in \[0, {n2}\), found \[-1, -1\]"),
        (lambda: zoomout(C, P1, P2, m2, k_final=10, positions=(pair["V1"], pair["V2"])),
         r"positions must be a pair \(V1, V2\) and needs subsample"),
        (lambda: zoomout(C, P1, P2, m2, k_final=10, subsample=50,
                         positions=(pair["V1"][:-1], pair["V2"])),
         rf"positions have {n1 - 1} and {n2} rows, the bases {n1} and {n2}"),
        (lambda: zoomout(C, P1, P2, m2, k_final=10, subsample=50, full_steps=-1),
         "full_steps must be an integer >= 0, got -1"),
        (lambda: pmf(pair["e1"], bad, pair["m1"], pair["e2"], P2, m2),
         "evecs1 contains NaN or inf"),
    ]
    for case, match in cases:
        with pytest.raises(MatchingError, match=match):
            case()
