"""Functional-map estimation: energy gradients, orientation operators, recovery of known maps."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import SPOT, icosphere

from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.fmap_solve import (
    DescriptorTerms,
    FmapEnergy,
    descriptor_coefficients,
    descriptor_terms,
    fit_fmap,
    fit_fmap_from_terms,
    fmap_from_descriptors,
    initial_fmap,
    multiplicative_operators,
    normalize_descriptors,
)
from matching.knn import nearest_neighbors
from matching.orientation import (
    face_gradients,
    gradient_operator,
    orientation_operator,
    orientation_operators,
    rotated_gradients,
)
from simplify import read_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import cotangent_stiffness, normalize_area, vertex_masses

# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def spectrum(V, F, k):
    mass = vertex_masses(V, F)
    evals, evecs = laplacian_eigenpairs(cotangent_stiffness(V, F), mass, k)
    return evals, evecs, mass


def wks(evals, evecs, n=30):
    """Wave kernel signature (Aubry et al. 2011) on the non-constant eigenpairs."""
    e = np.log(evals[1:])
    sigma = 7 * (e[-1] - e[0]) / n
    energies = np.linspace(e[0] + 2 * sigma, e[-1] - 2 * sigma, n)
    w = np.exp(-(energies[None, :] - e[:, None]) ** 2 / (2 * sigma**2))
    return evecs[:, 1:] ** 2 @ (w / w.sum(axis=0))


def rigid_permuted_copy(V, F, seed=0):
    """A rotated (det +1), vertex-permuted copy; returns V2, F2 and p2p_21 (the truth)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    perm = rng.permutation(len(V))
    inv = np.argsort(perm)
    return V[perm] @ Q.T + rng.normal(size=3), inv[F], perm


def mirror_symmetric_shape(level=3):
    """An icosphere squashed to an ellipsoid with bumps centred on the plane x = 0: its only
    non-trivial isometry is the mirror x → −x (front, top and bottom-back bumps break every
    rotation). The icosphere's vertex set is mirror-symmetric, so the mirror is a vertex map."""
    V, F = icosphere(level)

    def bump(centre, height, radius):
        return height * np.exp(-np.sum((V - centre) ** 2, axis=1) / radius**2)

    radius = (1 + bump([0, 1, 0], 0.5, 0.4) + bump([0, 0, 1], 0.25, 0.5)
              + bump([0, -0.6, -0.8], 0.15, 0.4))
    return V * radius[:, None] * [1.0, 1.5, 0.8], F


def random_energy(rng, k1=5, k2=6, d=4, reversing=False):
    A, B = rng.normal(size=(k1, d)), rng.normal(size=(k2, d))
    ev1, ev2 = np.sort(rng.uniform(0, 50, k1)), np.sort(rng.uniform(0, 60, k2))
    sym = [(lambda X: X + X.transpose(0, 2, 1))(rng.normal(size=(d, k, k))) for k in (k1, k2)]
    gen = [rng.normal(size=(d, k, k)) for k in (k1, k2)]
    energy = FmapEnergy(A, B, ev1, ev2, dcomm_ops=tuple(sym), orient_ops=tuple(gen),
                        orient_reversing=reversing, w_descr=0.3, w_lap=0.2, w_dcomm=0.7,
                        w_orient=0.05)
    return energy, (A, B, ev1, ev2, sym, gen)


# ---------------------------------------------------------------------------------------------
# energy and gradient
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("reversing", [False, True])
def test_term_values_match_their_definitions(reversing):
    rng = np.random.default_rng(1)
    energy, (A, B, ev1, ev2, (O1, O2), (G1, G2)) = random_energy(rng, reversing=reversing)
    C = rng.normal(size=(6, 5))
    s = -1.0 if reversing else 1.0
    scale = max(ev1.max(), ev2.max())
    L1, L2 = np.diag(ev1 / scale), np.diag(ev2 / scale)
    expected = {
        "descr": 0.5 * np.sum((C @ A - B) ** 2),
        "lap": 0.5 * np.sum((C @ L1 - L2 @ C) ** 2),
        "dcomm": sum(0.5 * np.sum((C @ P - Q @ C) ** 2) for P, Q in zip(O1, O2, strict=True)),
        "orient": sum(0.5 * np.sum((C @ P - s * Q @ C) ** 2) for P, Q in zip(G1, G2, strict=True)),
    }
    values = energy.values(C)
    for name, value in expected.items():
        assert values[name] == pytest.approx(value, rel=1e-12), name
    total, _ = energy(C)
    assert total == pytest.approx(sum(energy.weights[n] * v for n, v in expected.items()))


@pytest.mark.parametrize("name", ["descr", "lap", "dcomm", "orient", "total"])
def test_gradient_matches_finite_differences(name):
    rng = np.random.default_rng(2)
    energy, _ = random_energy(rng)
    C = rng.normal(size=(6, 5))

    def f(X):
        return energy(X) if name == "total" else energy.term(name, X)

    _, grad = f(C)
    h = 1e-6
    fd = np.empty_like(C)
    for idx in np.ndindex(*C.shape):
        E = np.zeros_like(C)
        E[idx] = h
        fd[idx] = (f(C + E)[0] - f(C - E)[0]) / (2 * h)
    assert np.abs(grad).max() > 1e-3
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6 * np.abs(grad).max())


def test_hessian_traces_match_explicit_hessians():
    rng = np.random.default_rng(3)
    for reversing in (False, True):
        energy, _ = random_energy(rng, reversing=reversing)
        traces = energy.hessian_traces()
        for name in ("descr", "lap", "dcomm", "orient"):
            # The gradient is affine in C: column (a, b) of the Hessian is ∇(E_ab) − ∇(0).
            g0 = energy.term(name, np.zeros((6, 5)))[1]
            diag = [(energy.term(name, np.eye(1, 30, i).reshape(6, 5))[1] - g0).ravel()[i]
                    for i in range(30)]
            assert traces[name] == pytest.approx(sum(diag), rel=1e-10), name


# ---------------------------------------------------------------------------------------------
# orientation operators
# ---------------------------------------------------------------------------------------------


def test_gradient_operator_matches_igl_and_linear_functions():
    igl = pytest.importorskip("igl")
    V, F = mirror_symmetric_shape(level=2)
    G = gradient_operator(V, F)
    assert abs(G - igl.grad(V, F)).max() < 1e-10
    # The gradient of a linear function x ↦ a·x is the projection of a onto each face plane.
    a = np.array([0.3, -1.2, 0.7])
    g = face_gradients(V, F, V @ a)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(g, a - (n @ a)[:, None] * n, atol=1e-12)
    np.testing.assert_allclose((G @ (V @ a)).reshape(3, -1).T, g, atol=1e-12)
    # J∇f is tangent and orthogonal to ∇f.
    r = rotated_gradients(V, F, V @ a)
    assert np.abs(np.sum(r * g, axis=1)).max() < 1e-12
    assert np.abs(np.sum(r * n, axis=1)).max() < 1e-12


def test_orientation_operators_match_sparse_projection():
    V, F = mirror_symmetric_shape(level=2)
    evals, evecs, mass = spectrum(V, F, 12)
    descr = np.stack([V[:, 0] ** 2 + V[:, 1], np.sin(3 * V[:, 2]) + V[:, 0]], axis=1)
    ops = orientation_operators(V, F, descr, evecs, mass)
    assert ops.shape == (2, 12, 12)
    for j in range(2):
        op = orientation_operator(V, F, rotated_gradients(V, F, descr[:, j]))
        np.testing.assert_allclose(ops[j], evecs.T @ (mass[:, None] * (op @ evecs)),
                                   atol=1e-12 * np.abs(ops[j]).max())
    # Closed surface: the rotated gradient field is divergence-free and kills constants.
    scale = np.abs(ops).max()
    assert np.abs(ops[:, 0, :]).max() < 1e-12 * scale
    assert np.abs(ops[:, :, 0]).max() < 1e-12 * scale
    # Restricting the basis gives the leading block.
    np.testing.assert_allclose(orientation_operators(V, F, descr, evecs, mass, k=5),
                               ops[:, :5, :5], atol=1e-14 * scale)


def test_orientation_operators_do_not_depend_on_the_face_blocks(monkeypatch):
    import matching.orientation as orientation

    V, F = mirror_symmetric_shape(level=2)
    _, evecs, mass = spectrum(V, F, 12)
    descr = np.stack([V[:, 0] ** 2 + V[:, 1], np.sin(3 * V[:, 2]) + V[:, 0],
                      V[:, 1] * V[:, 2]], axis=1)
    whole = orientation_operators(V, F, descr, evecs, mass)
    # 12 · 3 elements per face: blocks of 1, 7 and 10 faces (with 7, the last block is
    # shorter).
    for faces_per_block in (1, 7, 10):
        monkeypatch.setattr(orientation, "_BLOCK_ELEMENTS", faces_per_block * 12 * 3)
        np.testing.assert_allclose(orientation_operators(V, F, descr, evecs, mass), whole,
                                   atol=1e-13 * np.abs(whole).max())


def test_orientation_operators_flip_sign_under_reflection_and_not_rotation():
    V, F = mirror_symmetric_shape(level=2)
    evals, evecs, mass = spectrum(V, F, 8)
    descr = wks(evals, evecs, n=6)
    ops = orientation_operators(V, F, descr, evecs, mass)
    # Mirror image with re-oriented faces (normals stay outward): the same intrinsic data.
    mirrored = orientation_operators(V * [-1, 1, 1], F[:, ::-1], descr, evecs, mass)
    np.testing.assert_allclose(mirrored, -ops, atol=1e-12 * np.abs(ops).max())
    Q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    np.testing.assert_allclose(orientation_operators(V @ Q.T, F, descr, evecs, mass), ops,
                               atol=1e-12 * np.abs(ops).max())


# ---------------------------------------------------------------------------------------------
# precomputation helpers
# ---------------------------------------------------------------------------------------------


def test_helpers_compute_their_formulas():
    V, F = icosphere(2)
    V = V * [1.0, 1.3, 0.7]
    evals, evecs, mass = spectrum(V, F, 10)
    descr = wks(evals, evecs, n=5)
    unit = normalize_descriptors(descr, mass)
    np.testing.assert_allclose(mass @ unit**2, 1.0)
    A = descriptor_coefficients(descr, evecs, mass, k=7)
    np.testing.assert_allclose(A, evecs[:, :7].T @ (mass[:, None] * descr))
    # A function in the span of the basis is reproduced from its coefficients.
    f = evecs[:, :7] @ np.arange(1.0, 8.0)
    np.testing.assert_allclose(descriptor_coefficients(f, evecs, mass, k=7)[:, 0],
                               np.arange(1.0, 8.0), atol=1e-10)
    O = multiplicative_operators(descr, evecs, mass, k=7)
    np.testing.assert_allclose(O[2], evecs[:, :7].T @ (mass[:, None] * descr[:, 2:3]
                                                       * evecs[:, :7]), atol=1e-14)
    np.testing.assert_allclose(O, O.transpose(0, 2, 1), atol=1e-15)


def test_initial_fmap_maps_constants_to_constants():
    V, F = icosphere(2)
    _, ev1, m1 = spectrum(V, F, 6)
    _, ev2, m2 = spectrum(2.0 * V, F, 5)
    x0 = initial_fmap(ev1, m1, -ev2, m2, k1=6, k2=5)  # a flipped first eigenvector on shape 2
    assert x0.shape == (5, 6)
    assert x0[0, 0] == pytest.approx(-2.0)  # −sqrt(area2 / area1)
    assert np.count_nonzero(x0) == 1
    # The constant 1 on shape 1 is sent to the constant 1 on shape 2.
    ones1 = ev1.T @ m1
    np.testing.assert_allclose((-ev2) @ (x0 @ ones1), 1.0, atol=1e-10)


# ---------------------------------------------------------------------------------------------
# recovery of known maps
# ---------------------------------------------------------------------------------------------


def test_fit_recovers_an_isometric_copy_of_spot():
    V1, F1 = read_mesh(SPOT)
    V1, _ = normalize_area(V1, F1)
    V2, F2, truth = rigid_permuted_copy(V1, F1, seed=4)
    k = 20
    ev1, ph1, m1 = spectrum(V1, F1, k)
    ev2, ph2, m2 = spectrum(V2, F2, k)
    fit = fit_fmap(wks(ev1, ph1), wks(ev2, ph2), ev1, ph1, m1, ev2, ph2, m2, k1=k, k2=k,
                   V1=V1, F1=F1, V2=V2, F2=F2)
    assert fit.converged and fit.n_iterations > 0 and fit.w_orient > 0
    C = fit.fmap_12
    low = 12
    np.testing.assert_allclose(np.abs(np.diag(C)[:low]), 1.0, atol=9e-4)  # measured 5.6e-4
    off = C[:low, :low] - np.diag(np.diag(C[:low, :low]))
    assert np.abs(off).max() < 5e-4  # measured 3.3e-4 (2026-12-18)
    # An exact copy: every vertex is recovered (measured: all of them, 2026-12-18).
    np.testing.assert_array_equal(fmap_to_p2p(C, ph1, ph2), truth)
    # Reported terms are the energy's values at the returned map.
    weighted = (fit.w_descr * fit.energy_descr + fit.w_lap * fit.energy_lap
                + fit.w_dcomm * fit.energy_dcomm + fit.w_orient * fit.energy_orient)
    assert fit.energy == pytest.approx(weighted)
    assert fit.seconds >= fit.seconds_optimize > 0


@pytest.fixture(scope="module")
def symmetric_pair():
    V1, F1 = mirror_symmetric_shape(level=3)
    mirror = nearest_neighbors(V1 * [-1, 1, 1], V1)
    assert np.abs(V1[mirror] - V1 * [-1, 1, 1]).max() < 1e-12  # an exact vertex symmetry
    V1, _ = normalize_area(V1, F1)
    V2, F2, direct = rigid_permuted_copy(V1, F1, seed=5)
    k = 30
    ev1, ph1, m1 = spectrum(V1, F1, k)
    ev2, ph2, m2 = spectrum(V2, F2, k)
    return dict(V1=V1, F1=F1, V2=V2, F2=F2, spectra=(ev1, ph1, m1, ev2, ph2, m2),
                descr=(wks(ev1, ph1), wks(ev2, ph2)), direct=direct, mirrored=mirror[direct])


def _fit(pair, k=20, **kwargs):
    ev1, ph1, m1, ev2, ph2, m2 = pair["spectra"]
    meshes = {key: pair[key] for key in ("V1", "F1", "V2", "F2")}
    fit = fit_fmap(*pair["descr"], ev1, ph1, m1, ev2, ph2, m2, k1=k, k2=k, **meshes, **kwargs)
    p2p = fmap_to_p2p(fit.fmap_12, ph1, ph2)
    V1 = pair["V1"]
    errors = {name: np.linalg.norm(V1[p2p] - V1[pair[name]], axis=1).mean()
              for name in ("direct", "mirrored")}
    return fit, p2p, errors


def test_descriptors_cannot_tell_a_symmetric_shape_from_its_mirror(symmetric_pair):
    pair = symmetric_pair
    ev1, ph1, m1, ev2, ph2, m2 = pair["spectra"]
    k = 20
    d1, d2 = (normalize_descriptors(d, m) for d, m in zip(pair["descr"], (m1, m2), strict=True))
    G1 = orientation_operators(pair["V1"], pair["F1"], d1, ph1, m1, k=k)
    G2 = orientation_operators(pair["V2"], pair["F2"], d2, ph2, m2, k=k)
    energy = FmapEnergy(descriptor_coefficients(d1, ph1, m1, k=k),
                        descriptor_coefficients(d2, ph2, m2, k=k), ev1[:k], ev2[:k],
                        dcomm_ops=(multiplicative_operators(d1, ph1, m1, k=k),
                                   multiplicative_operators(d2, ph2, m2, k=k)),
                        orient_ops=(G1, G2))
    true = {name: p2p_to_fmap(pair[name], ph1[:, :k], ph2[:, :k], m2)
            for name in ("direct", "mirrored")}
    direct, mirrored = energy.values(true["direct"]), energy.values(true["mirrored"])
    assert not np.allclose(true["direct"], true["mirrored"], atol=0.5)
    for name in ("descr", "lap", "dcomm"):
        assert direct[name] == pytest.approx(mirrored[name], rel=1e-6, abs=1e-9), name
    assert direct["orient"] < 1e-3 * mirrored["orient"]


def test_orientation_term_picks_the_direct_map_on_a_symmetric_shape(symmetric_pair):
    fit, p2p, errors = _fit(symmetric_pair)
    assert fit.w_orient > 0
    # An exact copy: the direct map exactly (measured: every vertex, 2026-12-18); the mirror
    # map is far (measured mean error 0.248).
    np.testing.assert_array_equal(p2p, symmetric_pair["direct"])
    assert errors["direct"] == 0 and errors["mirrored"] > 0.16
    # With the orientation-reversing sign the mirror map wins instead (measured: exactly).
    _, p2p_rev, errors_rev = _fit(symmetric_pair, orient_reversing=True)
    np.testing.assert_array_equal(p2p_rev, symmetric_pair["mirrored"])
    assert errors_rev["mirrored"] == 0 and errors_rev["direct"] > 0.16


@pytest.mark.parametrize("kwargs", [{}, {"w_orient": 0}, {"w_dcomm": 0, "w_orient": 0.5}])
def test_fit_from_precomputed_terms_is_the_same_fit(symmetric_pair, kwargs):
    pair = symmetric_pair
    ev1, ph1, m1, ev2, ph2, m2 = pair["spectra"]
    k = 20
    fit, _, _ = _fit(pair, k=k, **kwargs)
    use_orient = kwargs.get("w_orient", None) != 0
    terms = [descriptor_terms(d, ph, m, k=k, V=V if use_orient else None,
                              F=F if use_orient else None,
                              multiplicative=kwargs.get("w_dcomm", 1) > 0)
             for d, ph, m, V, F in zip(pair["descr"], (ph1, ph2), (m1, m2),
                                       (pair["V1"], pair["V2"]), (pair["F1"], pair["F2"]),
                                       strict=True)]
    again = fit_fmap_from_terms(*terms, ev1, ph1, m1, ev2, ph2, m2, **kwargs)
    np.testing.assert_array_equal(again.fmap_12, fit.fmap_12)   # bit for bit
    assert again.w_orient == fit.w_orient and again.energy == fit.energy
    assert terms[0].k == k and terms[0].coefficients.shape == (k, pair["descr"][0].shape[1])


def test_truncated_terms_are_the_terms_of_the_smaller_basis(symmetric_pair):
    pair = symmetric_pair
    _, ph1, m1, *_ = pair["spectra"]
    d1 = pair["descr"][0]
    big = descriptor_terms(d1, ph1, m1, k=20, V=pair["V1"], F=pair["F1"])
    small = descriptor_terms(d1, ph1, m1, k=12, V=pair["V1"], F=pair["F1"])
    cut = big.truncated(12)
    assert cut.k == 12
    for name in ("coefficients", "multiplicative", "orientation"):
        np.testing.assert_allclose(getattr(cut, name), getattr(small, name), rtol=1e-12,
                                   atol=1e-12)
    assert DescriptorTerms(big.coefficients).truncated(5).orientation is None
    with pytest.raises(MatchingError, match="k"):
        big.truncated(21)


def test_fit_from_terms_rejects_inconsistent_terms(symmetric_pair):
    pair = symmetric_pair
    ev1, ph1, m1, ev2, ph2, m2 = pair["spectra"]
    d1, d2 = pair["descr"]
    t1 = descriptor_terms(d1, ph1, m1, k=10)
    t2 = descriptor_terms(d2, ph2, m2, k=10)
    with pytest.raises(MatchingError, match="orientation operators in both"):
        fit_fmap_from_terms(t1, t2, ev1, ph1, m1, ev2, ph2, m2, w_orient=1.0)
    with pytest.raises(MatchingError, match="multiplicative operators in both"):
        fit_fmap_from_terms(DescriptorTerms(t1.coefficients), t2, ev1, ph1, m1, ev2, ph2, m2)
    with pytest.raises(MatchingError, match="descriptors; they must match"):
        fit_fmap_from_terms(t1, descriptor_terms(d2[:, :5], ph2, m2, k=10), ev1, ph1, m1,
                            ev2, ph2, m2, w_dcomm=0)
    with pytest.raises(MatchingError, match="must be a DescriptorTerms"):
        fit_fmap_from_terms(t1.coefficients, t2, ev1, ph1, m1, ev2, ph2, m2)
    with pytest.raises(MatchingError, match="k for evecs1"):
        fit_fmap_from_terms(descriptor_terms(d1, ph1, m1, k=30), t2, ev1, ph1[:, :20], m1,
                            ev2, ph2, m2)
    with pytest.raises(MatchingError, match="multiplicative must be a finite"):
        fit_fmap_from_terms(DescriptorTerms(t1.coefficients, t1.multiplicative[:3]), t2, ev1,
                            ph1, m1, ev2, ph2, m2)
    with pytest.raises(MatchingError, match="coefficients must be a finite"):
        fit_fmap_from_terms(DescriptorTerms(t1.coefficients[0]), t2, ev1, ph1, m1, ev2, ph2, m2)
    oriented = descriptor_terms(d1, ph1, m1, k=10, V=pair["V1"], F=pair["F1"])
    with pytest.raises(MatchingError, match="only one of the terms has orientation"):
        fit_fmap_from_terms(oriented, t2, ev1, ph1, m1, ev2, ph2, m2)
    unoriented = fit_fmap_from_terms(t1, t2, ev1, ph1, m1, ev2, ph2, m2)
    np.testing.assert_array_equal(
        fit_fmap_from_terms(oriented, t2, ev1, ph1, m1, ev2, ph2, m2, w_orient=0).fmap_12,
        unoriented.fmap_12)
    with pytest.raises(MatchingError, match="both V and F"):
        descriptor_terms(d1, ph1, m1, k=10, V=pair["V1"])
    with pytest.raises(MatchingError, match="vertices, the basis"):
        descriptor_terms(d1, ph1, m1, k=10, V=pair["V1"][:-1], F=pair["F1"])


def test_without_orientation_the_symmetric_shape_is_ambiguous(symmetric_pair):
    # The energy and the initial point are mirror-invariant, so L-BFGS stays on maps that
    # cannot separate left from right: neither the direct nor the mirror map is recovered.
    fit, _, errors = _fit(symmetric_pair, w_orient=0)
    assert fit.w_orient == 0 and fit.energy_orient == 0
    # measured 0.123 and 0.125 (2026-12-18): both far from either map
    assert errors["direct"] > 0.08 and errors["mirrored"] > 0.08


def test_fmap_from_descriptors_rescales_and_recovers_the_direct_map(symmetric_pair):
    pair = symmetric_pair
    # Meshes in other units: the convenience works at unit area internally.
    V1, V2 = 3.0 * pair["V1"], 3.0 * pair["V2"]
    fit, p2p = fmap_from_descriptors(V1, pair["F1"], V2, pair["F2"], *pair["descr"],
                                     k1=20, k2=20)
    assert fit.fmap_12.shape == (20, 20) and p2p.shape == (len(V2),)
    np.testing.assert_array_equal(p2p, pair["direct"])  # measured: exact (2026-12-18)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------


def test_bad_inputs_raise_matching_error(symmetric_pair):
    pair = symmetric_pair
    ev1, ph1, m1, ev2, ph2, m2 = pair["spectra"]
    d1, d2 = pair["descr"]
    args = (d1, d2, ev1, ph1, m1, ev2, ph2, m2)
    ok = dict(k1=5, k2=5, w_orient=0)

    def fails(*a, match=None, **kw):
        with pytest.raises(MatchingError, match=match):
            fit_fmap(*a, **{**ok, **kw})

    fails(d1, d2[:, :-1], *args[2:], match="same number of columns")
    fails(d1[:-1], *args[1:], match="rows")
    bad = d1.copy()
    bad[3, 2] = np.nan
    fails(bad, *args[1:], match="NaN")
    fails(*args, k1=31, match="k for evecs1")
    fails(*args, k2=0, match="k for evecs2")
    fails(d1, d2, ev1[:3], *args[3:], match="evals1")
    fails(d1, d2, ev1, ph1, m1[:-1], *args[5:], match="mass")
    fails(d1, d2, ev1, ph1, -m1, *args[5:], match="positive")
    fails(*args, w_descr=-1.0, match="w_descr")
    fails(*args, w_lap=np.inf, match="w_lap")
    fails(*args, w_orient=1.0, match="needs the meshes")
    fails(*args, V1=pair["V1"], F1=pair["F1"], match="all of V1")
    fails(*args, x0=np.zeros((4, 5)), match="x0")
    fails(*args, maxiter=0, match="maxiter")
    fails(*args, threads=0, match="threads")
    fails(*args, w_orient=None, V1=pair["V1"][:-1], F1=pair["F1"], V2=pair["V2"],
          F2=pair["F2"], match="vertices")
    with pytest.raises(MatchingError, match="F indices"):
        orientation_operators(pair["V1"], pair["F1"] + 1, d1, ph1, m1)
    with pytest.raises(MatchingError, match="k must"):
        orientation_operators(pair["V1"], pair["F1"], d1, ph1, m1, k=99)
    with pytest.raises(MatchingError, match="field"):
        orientation_operator(pair["V1"], pair["F1"], np.zeros((3, 3)))
    energy, _ = random_energy(np.random.default_rng(0))
    with pytest.raises(MatchingError, match="C must"):
        energy(np.zeros((5, 6)))
    with pytest.raises(MatchingError, match="unknown energy term"):
        energy.term("nope", np.zeros((6, 5)))
    with pytest.raises(MatchingError, match="operators must have shapes"):
        FmapEnergy(np.ones((3, 2)), np.ones((4, 2)), np.arange(3.0), np.arange(4.0),
                   dcomm_ops=(np.ones((2, 3, 3)), np.ones((2, 3, 3))))
