"""Tests of simplify.eigen.laplacian_eigenpairs (small generated meshes only)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from meshes import icosphere, wavy_grid

import simplify._eigen_solvers as _eigen_solvers
import simplify.eigen as eigen
from simplify.eigen import laplacian_eigenpairs
from simplify.errors import EigenSolverError, FmapHierError
from simplify.operators import cotangent_stiffness, normalize_area, vertex_masses

SPARSE = ["arpack_cholmod", "arpack_superlu", "lobpcg_cholmod"]
ALL = ["dense", *SPARSE]


def operators(V, F):
    V, _ = normalize_area(V, F)
    return cotangent_stiffness(V, F), vertex_masses(V, F)


def bumpy_sphere(level: int = 3):
    """Icosphere with a smooth radial bump: no symmetry, so a simple (non-degenerate) spectrum."""
    V, F = icosphere(level)
    x, y, z = V.T
    r = 1.0 + 0.15 * x * y + 0.1 * z**3 + 0.05 * x
    return V * r[:, None], F


@pytest.fixture(scope="module")
def bumpy():
    return operators(*bumpy_sphere(3))  # 642 vertices


@pytest.fixture(scope="module")
def bumpy_dense(bumpy):
    L, m = bumpy
    return laplacian_eigenpairs(L, m, 30, method="dense")


def residuals(L, m, w, X):
    MX = m[:, None] * X
    R = L @ X - MX * w
    return np.linalg.norm(R[:, 1:], axis=0) / np.linalg.norm(MX[:, 1:] * w[1:], axis=0)


# --------------------------------------------------------------------------- basic properties


@pytest.mark.parametrize("method", [*ALL, "auto"])
def test_basic_properties(bumpy, method):
    L, m = bumpy
    n, k = m.shape[0], 30
    w, X = laplacian_eigenpairs(L, m, k, method=method)
    assert w.shape == (k,) and X.shape == (n, k)
    assert w.dtype == np.float64 and X.dtype == np.float64 and X.flags.c_contiguous
    assert np.all(np.diff(w) >= 0.0)
    # λ_1 ≈ 0 with a constant, positive eigenvector
    assert abs(w[0]) < 1e-10 * w[-1]
    assert np.ptp(X[:, 0]) < 1e-12 and X[0, 0] > 0
    assert np.isclose(X[0, 0], 1.0 / np.sqrt(m.sum()), rtol=1e-12)
    assert w[1] > 1.0  # unit area: λ_2 is O(10)
    # M-orthonormal, small residual
    assert np.max(np.abs(X.T @ (m[:, None] * X) - np.eye(k))) < 1e-8
    assert np.max(residuals(L, m, w, X)) < 1e-8
    # sign convention: entry of largest |.| positive
    idx = np.argmax(np.abs(X[:, 1:]), axis=0)
    assert np.all(X[idx, np.arange(1, k)] > 0)


@pytest.mark.parametrize("method", SPARSE)
def test_sparse_methods_agree_with_dense(bumpy, bumpy_dense, method):
    L, m = bumpy
    wd, Xd = bumpy_dense
    w, X = laplacian_eigenpairs(L, m, 30, method=method)
    np.testing.assert_allclose(w[1:], wd[1:], rtol=1e-9)
    assert abs(w[0] - wd[0]) < 1e-9
    # simple spectrum + the sign convention ⇒ the same vectors, not only the same subspaces
    gaps = np.minimum(np.diff(wd, prepend=-np.inf)[1:], np.diff(wd, append=np.inf)[1:])
    assert np.min(gaps / wd[1:]) > 1e-4  # the test mesh really has a simple spectrum
    np.testing.assert_allclose(X, Xd, atol=1e-6)


def test_mesh_with_boundary_agrees_with_dense():
    L, m = operators(*wavy_grid(20))
    wd, Xd = laplacian_eigenpairs(L, m, 12, method="dense")
    w, X = laplacian_eigenpairs(L, m, 12, method="arpack_cholmod")
    np.testing.assert_allclose(w[1:], wd[1:], rtol=1e-9)
    overlap = np.abs(np.einsum("ij,ij->j", X, m[:, None] * Xd))
    np.testing.assert_allclose(overlap, 1.0, atol=1e-8)


def test_mass_as_sparse_diagonal_matrix(bumpy):
    L, m = bumpy
    a = laplacian_eigenpairs(L, m, 10)
    for M in (sp.diags(m), sp.diags(m).tocsr(), sp.dia_array(sp.diags(m))):
        b = laplacian_eigenpairs(L, M, 10)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_dense_L_input_and_input_not_mutated(bumpy):
    L, m = bumpy
    L2, m2 = L.copy(), m.copy()
    a = laplacian_eigenpairs(L2, m2, 8, method="arpack_cholmod")
    assert (L2 != L).nnz == 0 and np.array_equal(m2, m)
    b = laplacian_eigenpairs(L.toarray(), m, 8, method="arpack_cholmod")
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


# --------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("method", [*ALL, "auto"])
def test_bit_identical_twice(bumpy, method):
    L, m = bumpy
    a = laplacian_eigenpairs(L, m, 20, method=method)
    b = laplacian_eigenpairs(L.copy(), m.copy(), 20, method=method)
    assert a[0].tobytes() == b[0].tobytes()
    assert a[1].tobytes() == b[1].tobytes()


def test_threads_none_and_two(bumpy):
    L, m = bumpy
    a = laplacian_eigenpairs(L, m, 10, threads=None)
    b = laplacian_eigenpairs(L, m, 10, threads=2)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- components


def two_components():
    V, F = icosphere(2)  # 162 vertices each
    V2 = 0.5 * V + [4.0, 0.0, 0.0]  # a smaller second sphere
    return np.vstack([V, V2]), np.vstack([F, F + len(V)])


@pytest.mark.parametrize("method", [*ALL, "auto"])
def test_two_components_give_two_zero_eigenvalues(method):
    V, F = two_components()
    L, m = operators(V, F)
    n, k = m.shape[0], 12
    w, X = laplacian_eigenpairs(L, m, k, method=method)
    lam_scale = w[-1]
    assert np.all(np.abs(w[:2]) < 1e-10 * lam_scale)
    assert w[2] > 1e-3 * lam_scale
    # the null vectors are the M-normalised component indicators, first component first
    first = np.arange(n) < n // 2
    for j, part in enumerate((first, ~first)):
        np.testing.assert_allclose(X[part, j], 1.0 / np.sqrt(m[part].sum()), rtol=1e-12)
        assert np.all(X[~part, j] == 0.0)
    assert np.max(np.abs(X.T @ (m[:, None] * X) - np.eye(k))) < 1e-8
    MX = m[:, None] * X
    assert np.max(np.linalg.norm(L @ X[:, 2:] - MX[:, 2:] * w[2:], axis=0)
                  / np.linalg.norm(MX[:, 2:] * w[2:], axis=0)) < 1e-8


def test_two_components_sparse_equals_dense():
    L, m = operators(*two_components())
    wd, Xd = laplacian_eigenpairs(L, m, 12, method="dense")
    w, X = laplacian_eigenpairs(L, m, 12, method="arpack_cholmod")
    np.testing.assert_allclose(w[2:], wd[2:], rtol=1e-9)
    np.testing.assert_allclose(X[:, :2], Xd[:, :2], rtol=0, atol=1e-14)


def test_fewer_eigenpairs_than_components():
    L, m = operators(*two_components())
    w, X = laplacian_eigenpairs(L, m, 1, method="arpack_cholmod")
    assert w.shape == (1,) and abs(w[0]) < 1e-10
    assert np.ptp(X[: len(m) // 2, 0]) == 0.0 and np.all(X[len(m) // 2:, 0] == 0.0)


@pytest.mark.parametrize("method", [*ALL, "auto"])
def test_many_components_order_and_exact_zeros(method):
    V, F = icosphere(1)
    parts = [(V * (1.0 + 0.2 * i) + [3.0 * i, 0.0, 0.0], F + len(V) * i) for i in range(5)]
    order = [3, 0, 4, 1, 2]  # vertex blocks shuffled: component order follows the lowest index
    Vs = np.vstack([parts[i][0] for i in order])
    Fs = np.vstack([parts[i][1] - len(V) * i + len(V) * j for j, i in enumerate(order)])
    L, m = operators(Vs, Fs)
    w, X = laplacian_eigenpairs(L, m, 8, method=method)
    assert np.all(w[:5] == 0.0) and w[5] > 1.0
    block = np.arange(len(m)) // len(V)
    for j in range(5):
        assert np.all(X[block == j, j] > 0) and np.all(X[block != j, j] == 0.0)


def test_non_laplacian_operator_no_deflation(bumpy):
    """A Schrödinger-type L + diag(v) (no zero row sums): no constant mode, still correct."""
    L, m = bumpy
    H = (L + sp.diags(50.0 * m * (1.0 + np.arange(len(m)) % 3))).tocsr()
    wd, Xd = laplacian_eigenpairs(H, m, 10, method="dense")
    w, X = laplacian_eigenpairs(H, m, 10, method="arpack_cholmod")
    assert w[0] > 10.0
    np.testing.assert_allclose(w, wd, rtol=1e-9)
    overlap = np.abs(np.einsum("ij,ij->j", X, m[:, None] * Xd))
    np.testing.assert_allclose(overlap, 1.0, atol=1e-8)


# --------------------------------------------------------------------------- sphere spectrum


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("method", ["arpack_cholmod", "dense"])
def test_sphere_multiplicities(seed, method):
    """Property: for any rotation and scale of a sphere, the unit-area spectrum groups into
    multiplicities 1, 3, 5, 7 at λ ≈ l(l+1)·4π (the unit-area sphere has radius 1/√(4π))."""
    rng = np.random.default_rng(seed)
    V, F = icosphere(3)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    V = (V @ Q.T) * rng.uniform(0.1, 10.0) + rng.uniform(-5, 5, size=3)
    L, m = operators(V, F)
    w, X = laplacian_eigenpairs(L, m, 16, method=method)
    assert abs(w[0]) < 1e-10 * w[-1]
    start = 1
    for ell, rtol in ((1, 0.01), (2, 0.02), (3, 0.04)):
        group = w[start:start + 2 * ell + 1]
        exact = ell * (ell + 1) * 4.0 * np.pi
        np.testing.assert_allclose(group, exact, rtol=rtol)
        # tight cluster inside, clear gap to the next level
        assert np.ptp(group) < 0.2 * (2 * ell + 2) * 4.0 * np.pi * rtol * 10
        start += 2 * ell + 1
    levels = [w[1:4], w[4:9], w[9:16]]
    for lo, hi in zip(levels, levels[1:], strict=False):
        assert hi.min() - lo.max() > 0.5 * (hi.mean() - lo.mean())
    assert np.max(np.abs(X.T @ (m[:, None] * X) - np.eye(16))) < 1e-8


@pytest.mark.parametrize("k", [26, 40])
@pytest.mark.parametrize("method", SPARSE)
def test_exactly_degenerate_spectrum_is_complete(method, k):
    """Icosahedral symmetry gives exact multiplicities (3, 4, 5); single-vector Lanczos can miss
    copies, which the inertia check must detect and repair: same spectrum as dense LAPACK."""
    L, m = operators(*icosphere(3))
    wd, _ = laplacian_eigenpairs(L, m, k, method="dense")
    w, X = laplacian_eigenpairs(L, m, k, method=method)
    np.testing.assert_allclose(w[1:], wd[1:], rtol=1e-9)
    assert np.max(np.abs(X.T @ (m[:, None] * X) - np.eye(k))) < 1e-8
    assert np.max(residuals(L, m, w, X)) < 1e-8


# --------------------------------------------------------------------------- size edge cases


def test_k_equal_n_and_close_to_n():
    L, m = operators(*icosphere(0))  # 12 vertices
    w, X = laplacian_eigenpairs(L, m, 12, method="arpack_cholmod")  # falls back to dense
    assert w.shape == (12,) and X.shape == (12, 12)
    assert np.max(np.abs(X.T @ (m[:, None] * X) - np.eye(12))) < 1e-10
    wd, _ = laplacian_eigenpairs(L, m, 12, method="dense")
    np.testing.assert_allclose(w, wd, rtol=1e-10, atol=1e-10)
    w1, _ = laplacian_eigenpairs(L, m, 1)
    assert w1.shape == (1,) and abs(w1[0]) < 1e-10


def test_auto_uses_dense_for_small_meshes(bumpy, monkeypatch):
    L, m = bumpy
    called = []
    orig = eigen._solve_dense
    monkeypatch.setattr(eigen, "_solve_dense", lambda *a: called.append(1) or orig(*a))
    laplacian_eigenpairs(L, m, 130)  # n = 642 <= 5 k
    assert called
    called.clear()
    laplacian_eigenpairs(L, m, 10)  # n = 642 > 250 and > 5 k
    assert not called


# --------------------------------------------------------------------------- failures


@pytest.fixture(scope="module")
def small():
    return operators(*icosphere(1))  # 42 vertices


def _bad_inputs(L, m):
    n = len(m)
    Lnan = L.copy().tolil()
    Lnan[0, 1] = Lnan[1, 0] = np.nan
    asym = L.copy().tolil()
    asym[0, 1] += 0.5
    m_neg, m_zero, m_nan = m.copy(), m.copy(), m.copy()
    m_neg[3], m_zero[3], m_nan[3] = -1.0, 0.0, np.nan
    offdiag = sp.diags(m).tolil()
    offdiag[0, 1] = 0.1
    masses = r"masses must be finite and positive; 1 vertices are not"
    sigma = r"sigma must be finite and negative \(L − σM must be positive definite\), got "
    threads = "threads must be a positive integer or None, got "
    return [
        ("non-square", (L[:, :-1], m, 4), {},
         rf"L must be square and non-empty, got shape \({n}, {n - 1}\)"),
        ("1-D L", (np.ones(n), m, 4), {}, rf"L must be 2-D, got shape \({n},\)"),
        ("mass length", (L, m[:-1], 4), {},
         rf"mass has shape \({n - 1},\), expected \({n},\) to match L"),
        ("mass matrix shape", (L, sp.diags(m[:-1]), 4), {},
         rf"mass matrix has shape \({n - 1}, {n - 1}\), expected \({n}, {n}\)"),
        ("non-diagonal mass", (L, offdiag, 4), {}, r"mass matrix must be diagonal"),
        ("negative mass", (L, m_neg, 4), {}, masses),
        ("zero mass", (L, m_zero, 4), {}, masses),
        ("nan mass", (L, m_nan, 4), {}, masses),
        ("nan L", (Lnan.tocsr(), m, 4), {}, "L has non-finite entries"),
        ("asymmetric L", (asym.tocsr(), m, 4), {}, r"L is not symmetric \(max \|L − Lᵀ\| = 0\.5\)"),
        ("k = 0", (L, m, 0), {}, "k must be >= 1, got 0"),
        ("k < 0", (L, m, -3), {}, "k must be >= 1, got -3"),
        ("k > n", (L, m, n + 1), {}, rf"k = {n + 1} exceeds the number of vertices n = {n}"),
        ("k float", (L, m, 2.5), {}, r"k must be an integer, got 2\.5"),
        ("k bool", (L, m, True), {}, "k must be an integer, got True"),
        ("method", (L, m, 4), {"method": "magic"}, "unknown method 'magic'"),
        ("sigma = 0", (L, m, 4), {"sigma": 0.0}, sigma + r"0\.0"),
        ("sigma > 0", (L, m, 4), {"sigma": 1.0}, sigma + r"1\.0"),
        ("sigma nan", (L, m, 4), {"sigma": np.nan}, sigma + "nan"),
        ("tol < 0", (L, m, 4), {"tol": -1.0}, r"tol must be a finite number >= 0, got -1\.0"),
        ("threads = 0", (L, m, 4), {"threads": 0}, threads + "0"),
        ("threads str", (L, m, 4), {"threads": "2"}, threads + "'2'"),
        ("threads float", (L, m, 4), {"threads": 1.5}, threads + r"1\.5"),
    ]


def test_bad_inputs_raise(small):
    for name, args, kwargs, match in _bad_inputs(*small):
        with pytest.raises(EigenSolverError, match=match):
            laplacian_eigenpairs(*args, **kwargs)
            pytest.fail(f"no error for {name}")


def test_error_type_hierarchy(small):
    L, m = small
    with pytest.raises(FmapHierError, match="k must be >= 1, got 0"):
        laplacian_eigenpairs(L, m, 0)


@pytest.mark.parametrize("method", ALL)
def test_indefinite_L_raises(small, method):
    """Zero row sums and a non-negative diagonal, yet indefinite: one edge weight made negative."""
    L, m = small
    A = L.tolil()
    j = int(L[0].indices[L[0].indices != 0][0])  # a neighbour of vertex 0
    w_old = -A[0, j]
    c = 0.9 * min(A[0, 0] - w_old, A[j, j] - w_old)  # new weight −c keeps diag(A) >= 0
    A[0, j] = A[j, 0] = c
    A[0, 0] = A[0, 0] - w_old - c
    A[j, j] = A[j, j] - w_old - c
    A = A.tocsr()
    assert np.all(A.diagonal() >= 0) and np.allclose(A.sum(axis=1), 0.0)
    assert np.linalg.eigvalsh(A.toarray()).min() < -1e-3  # really indefinite
    with pytest.raises(EigenSolverError, match="positive"):
        laplacian_eigenpairs(A, m, 6, method=method)


def test_arpack_no_convergence_is_reported(bumpy, monkeypatch):
    L, m = bumpy

    def fail(*args, **kwargs):
        raise sla.ArpackNoConvergence("no convergence", np.zeros(2), np.zeros((len(m), 2)))

    monkeypatch.setattr(_eigen_solvers.sla, "eigsh", fail)
    with pytest.raises(EigenSolverError, match="did not converge"):
        laplacian_eigenpairs(L, m, 10, method="arpack_cholmod")


def test_fallback_without_cholmod(bumpy, monkeypatch):
    L, m = bumpy
    ref = laplacian_eigenpairs(L, m, 10, method="arpack_superlu")
    monkeypatch.setattr(eigen, "HAVE_CHOLMOD", False)  # the method choice
    monkeypatch.setattr(_eigen_solvers, "HAVE_CHOLMOD", False)  # lobpcg's factorisation
    monkeypatch.setattr(_eigen_solvers, "_SparseCholesky", None)
    monkeypatch.setattr(eigen, "_warned_no_cholmod", False)
    w, X = laplacian_eigenpairs(L, m, 10)  # auto → arpack_superlu, silently
    assert np.array_equal(w, ref[0])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        w2, _ = laplacian_eigenpairs(L, m, 10, method="arpack_cholmod")
        w3, _ = laplacian_eigenpairs(L, m, 10, method="lobpcg_cholmod")
    assert any(issubclass(r.category, RuntimeWarning) for r in rec)
    np.testing.assert_allclose(w2, ref[0], rtol=1e-12)
    np.testing.assert_allclose(w3[1:], ref[0][1:], rtol=1e-9)
