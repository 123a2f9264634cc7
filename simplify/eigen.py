r"""The project's one eigensolver wrapper: smallest eigenpairs of a mesh Laplacian.

Problem
-------
For a symmetric positive semi-definite stiffness matrix ``L`` (n, n) (see
:func:`simplify.operators.cotangent_stiffness`) and a positive diagonal mass matrix
``M = diag(m)`` (see :func:`simplify.operators.vertex_masses`), :func:`laplacian_eigenpairs`
solves the generalized symmetric eigenproblem

.. math::  L \varphi_i = \lambda_i M \varphi_i, \qquad 0 \le \lambda_1 \le \dots \le \lambda_k,

for the ``k`` smallest eigenpairs, constant eigenvector included. With ``D = M^{1/2}`` it is
equivalent to the standard problem :math:`D^{-1} L D^{-1} \psi = \lambda \psi`,
:math:`\varphi = D^{-1}\psi`, which is what the solvers actually work on.

Returned arrays: ``evals`` (k,) float64 ascending and ``evecs`` (n, k) float64, C-contiguous,
**M-orthonormal**: ``evecs.T @ (m[:, None] * evecs) == I`` to ~1e-14 (enforced by a Cholesky
re-orthonormalisation of the Gram matrix when it is off by more than 1e-12).

Null space
----------
When ``L`` has zero row sums (every Laplacian does), the indicator function of each connected
component of the graph of ``L`` is an exact null vector. These are computed directly, M-normalised
(``1_C / sqrt(m(C))``) and returned first, ordered by the smallest vertex index of their component,
with eigenvalue exactly ``0.0``; the sparse solvers then work in the M-orthogonal complement of
that null space (deflation), so a mesh with ``c`` components yields ``c`` zero eigenvalues
robustly and deterministically. For a connected mesh ``evecs[:, 0]``
is exactly the constant ``1 / sqrt(sum(m))``.

Conventions
-----------
* Shift: the solvers factorise ``L - sigma M`` with ``sigma < 0`` (positive definite). The default
  is scale-aware, ``sigma = -1e-3 / sum(m)`` (i.e. ``-1e-3`` at unit area, where λ_2 ≈ 5–50).
* Signs: null-space (constant) eigenvectors have positive mean; every other eigenvector is flipped
  so that its entry of largest absolute value is positive (ties: the lowest index).
  Inside a degenerate eigenspace (e.g. the sphere's) the basis is whatever the solver returns.
* Deterministic: fixed starting vectors (seeded), fixed BLAS thread count, no global RNG; the same
  input gives bit-identical output.
* Completeness: single-vector Lanczos can miss copies of an *exactly* multiple eigenvalue
  (symmetric meshes such as icospheres). After a sparse solve, Sylvester's law of inertia
  (negative pivots of an LDLᵀ-type SuperLU factor of ``L − τM``, τ just below λ_k) counts the
  eigenvalues below λ_k; missed ones are found by re-running ARPACK in the complement of those
  already found. Costs one extra factorisation (~5 % at n = 28K).
* Verified: the result's M-orthonormality and residuals ``‖Lφ − λMφ‖ / (|λ| ‖Mφ‖)`` are checked
  before returning (failure raises :class:`~simplify.errors.EigenSolverError`).
* Spectra in this project are computed at unit total area
  (:func:`simplify.operators.normalize_area`); the wrapper itself does not rescale anything.

Methods (measured in ``docs/eigensolver.md`` with ``scripts/bench_eigen.py``)
---------------------------------------------------------------------------------
``"arpack_cholmod"``
    scipy ``eigsh`` shift-invert (ARPACK mode 3), ``(L - σM)^{-1}`` applied through a CHOLMOD
    Cholesky factor (``sksparse_minimal``).
``"arpack_superlu"``
    the same with scipy's SuperLU factorisation (``splu``, COLAMD column ordering; never
    ``MMD_AT_PLUS_A``, which takes minutes on unordered meshes).
``"lobpcg_cholmod"``
    scipy ``lobpcg`` preconditioned by the CHOLMOD factor of ``L - σM``, started from a few steps
    of block inverse iteration on a seeded random block.
``"dense"``
    LAPACK ``eigh`` (``scipy.linalg.eigh``) on the dense ``M^{-1/2} L M^{-1/2}``;
    n ≤ :data:`DENSE_MAX_N`.
``"auto"``
    ``"dense"`` when ``n <= max(250, 5 k)`` (the measured crossover) or when ``k`` is so close
    to ``n`` that ARPACK cannot run (``2k + 1 > n``), otherwise ``"arpack_cholmod"``
    (``"arpack_superlu"`` when ``sksparse_minimal`` is not importable; the explicit CHOLMOD
    methods fall back to SuperLU likewise, with a warning).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import connected_components

from simplify.errors import EigenSolverError, Fix
from simplify.threads import blas_threads

try:  # optional dependency (Linux wheels only); scipy's SuperLU is the fallback
    from sksparse_minimal import SparseCholesky as _SparseCholesky
except Exception:  # pragma: no cover - depends on the platform
    _SparseCholesky = None

__all__ = [
    "DEFAULT_THREADS",
    "DENSE_AUTO_MIN_N",
    "DENSE_AUTO_PER_K",
    "DENSE_MAX_N",
    "METHODS",
    "HAVE_CHOLMOD",
    "laplacian_eigenpairs",
]

METHODS = ("auto", "arpack_cholmod", "arpack_superlu", "lobpcg_cholmod", "dense")
HAVE_CHOLMOD = _SparseCholesky is not None

#: BLAS threads used inside the call (threadpoolctl). Measured on the 2-core host: one thread is
#: within ~25 % of two when the machine is quiet and 2.5–10× faster when the other core is busy
#: (see docs/eigensolver.md).
DEFAULT_THREADS = 1
#: "auto" uses dense LAPACK when n <= max(DENSE_AUTO_MIN_N, DENSE_AUTO_PER_K * k): the measured
#: crossover with ARPACK/CHOLMOD is n ≈ 250 (k = 20), 300 (k = 50), 450–600 (k = 100).
DENSE_AUTO_MIN_N = 250
DENSE_AUTO_PER_K = 5
#: Hard limit of the dense method (an n × n float64 matrix plus LAPACK workspace).
DENSE_MAX_N = 12_000

_SEED = 0x5EED_F4A9
_DEFAULT_SIGMA_UNIT_AREA = -1e-3
_ORTHO_TOL = 1e-12  # re-orthonormalise when max |ΦᵀMΦ − I| exceeds this
# The solver of last resort (exact, O(n³): only for small meshes, DENSE_MAX_N).
_DENSE = Fix("method", "dense", "small meshes")
_LOBPCG_MAXITER = 200
_MAX_COMPLETION_PASSES = 8
_warned_no_cholmod = False


# ---------------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------------


def laplacian_eigenpairs(
    L: Any,
    mass: Any,
    k: int,
    *,
    method: str = "auto",
    sigma: float | None = None,
    tol: float = 1e-10,
    threads: int | None = DEFAULT_THREADS,
) -> tuple[np.ndarray, np.ndarray]:
    r"""The ``k`` smallest eigenpairs of ``L φ = λ M φ`` with ``M = diag(mass)``.

    Parameters
    ----------
    L
        (n, n) symmetric positive semi-definite stiffness matrix, scipy sparse (any format) or a
        dense 2-D array; e.g. :func:`simplify.operators.cotangent_stiffness`.
    mass
        (n,) positive lumped masses, or an (n, n) scipy sparse diagonal matrix.
    k
        Number of eigenpairs, ``1 <= k <= n`` (the constant eigenpair counts).
    method
        ``"auto"`` (default), ``"arpack_cholmod"``, ``"arpack_superlu"``, ``"lobpcg_cholmod"`` or
        ``"dense"``; see the module docstring. Sparse methods switch to ``"dense"`` when ``k`` is
        too close to ``n`` for ARPACK (``2k + 1 > n``).
    sigma
        Negative shift of the factorised ``L − σM``; default ``-1e-3 / sum(mass)``.
    tol
        Relative accuracy requested from ARPACK on the shift-inverted Ritz values (``0`` =
        machine precision); for LOBPCG the relative residual target. Ignored by ``"dense"``.
    threads
        BLAS threads inside the call (applied with threadpoolctl); ``None`` leaves the current
        setting alone.

    Returns
    -------
    evals : (k,) float64, ascending.
    evecs : (n, k) float64, C-contiguous, ``evecs.T @ M @ evecs = I``; null-space vectors are
        the M-normalised component indicators (positive), other columns have their largest-|·|
        entry positive.

    Raises
    ------
    EigenSolverError
        Bad input (shape, non-finite, non-symmetric ``L``, non-positive mass, ``k`` out of
        range, unknown method, ``sigma >= 0``), ``L`` not positive semi-definite, or the solver
        did not converge / did not reach a sane residual; the message says what to try.
    """
    Lc, m, k = _validate(L, mass, k)
    n = m.shape[0]
    if method not in METHODS:
        raise EigenSolverError(f"unknown method {method!r}; choose one of {METHODS}")
    if sigma is None:
        sigma = _DEFAULT_SIGMA_UNIT_AREA / float(m.sum())
    else:
        sigma = float(sigma)
        if not np.isfinite(sigma) or sigma >= 0.0:
            raise EigenSolverError(
                f"sigma must be finite and negative (L − σM must be positive definite), got {sigma}"
            )
    tol = float(tol)
    if not np.isfinite(tol) or tol < 0.0:
        raise EigenSolverError(f"tol must be a finite number >= 0, got {tol}")
    if threads is not None and (isinstance(threads, (bool, np.bool_))
                                or not isinstance(threads, (int, np.integer)) or threads < 1):
        raise EigenSolverError(f"threads must be a positive integer or None, got {threads!r}")

    with blas_threads(threads):
        labels, ncomp = _null_components(Lc)
        c = ncomp if labels is not None else 0
        method = _resolve_method(method, n, k, c)
        if c >= k and method != "dense":
            evals, evecs = np.empty(0), np.empty((n, 0))  # the null space alone answers
        elif method == "dense":
            evals, evecs = _solve_dense(Lc, m, k)
            if c:  # replace the computed null vectors by the exact indicators (same space)
                evals, evecs = evals[c:], evecs[:, c:]
        elif method in ("arpack_cholmod", "arpack_superlu"):
            evals, evecs = _solve_arpack(Lc, m, k - c, sigma, tol, labels,
                                         cholmod=method == "arpack_cholmod")
        else:
            evals, evecs = _solve_lobpcg(Lc, m, k - c, sigma, tol, labels)
        if c:
            z = _indicators(labels, ncomp, m, count=min(c, k))
            # exact null vectors (L 1_C = 0 up to rounding): eigenvalue 0.0 exactly, which also
            # keeps them in component order through the final stable sort
            evals = np.concatenate([np.zeros(z.shape[1]), evals])
            evecs = np.hstack([z, evecs])
        return _finalize(Lc, m, evals[:k], evecs[:, :k], n_null=min(c, k), tol=tol,
                         method=method)


# ---------------------------------------------------------------------------------------------
# validation and setup
# ---------------------------------------------------------------------------------------------


def _validate(L: Any, mass: Any, k: Any) -> tuple[sp.csr_matrix, np.ndarray, int]:
    if sp.issparse(L):
        Lc = sp.csr_matrix(L, dtype=np.float64, copy=True)  # never mutate the caller's
    else:
        try:
            La = np.asarray(L, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise EigenSolverError(f"L must be sparse or a 2-D float array: {exc}") from None
        if La.ndim != 2:
            raise EigenSolverError(f"L must be 2-D, got shape {La.shape}")
        Lc = sp.csr_matrix(La)
    if Lc.shape[0] != Lc.shape[1] or Lc.shape[0] == 0:
        raise EigenSolverError(f"L must be square and non-empty, got shape {Lc.shape}")
    n = Lc.shape[0]
    Lc.sum_duplicates()
    if not np.all(np.isfinite(Lc.data)):
        raise EigenSolverError(
            "L has non-finite entries (degenerate / zero-area triangles give infinite cotangents)"
        )

    if sp.issparse(mass):
        if mass.shape != (n, n):
            raise EigenSolverError(f"mass matrix has shape {mass.shape}, expected {(n, n)}")
        mc = sp.coo_matrix(mass, dtype=np.float64)
        off = mc.row != mc.col
        if np.any(mc.data[off] != 0.0):
            raise EigenSolverError("mass matrix must be diagonal (lumped mass)")
        m = np.asarray(mc.diagonal(), dtype=np.float64)
    else:
        try:
            m = np.array(mass, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise EigenSolverError(f"mass must be an (n,) float array: {exc}") from None
        if m.shape != (n,):
            raise EigenSolverError(f"mass has shape {m.shape}, expected ({n},) to match L")
    if not np.all(np.isfinite(m)) or not np.all(m > 0.0):
        bad = int(np.count_nonzero(~(np.isfinite(m) & (m > 0.0))))
        raise EigenSolverError(
            f"masses must be finite and positive; {bad} vertices are not (unreferenced vertices "
            "or zero-area triangles? remove them first)"
        )

    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
        raise EigenSolverError(f"k must be an integer, got {k!r}")
    k = int(k)
    if k < 1:
        raise EigenSolverError(f"k must be >= 1, got {k}")
    if k > n:
        raise EigenSolverError(f"k = {k} exceeds the number of vertices n = {n}")

    # Symmetry (exact for cotangent_stiffness); tiny asymmetry is symmetrised away.
    Lt = Lc.T.tocsr()
    diff = Lc - Lt
    scale = float(np.max(np.abs(Lc.data))) if Lc.nnz else 0.0
    if diff.nnz:
        err = float(np.max(np.abs(diff.data)))
        if err > 1e-10 * scale:
            raise EigenSolverError(f"L is not symmetric (max |L − Lᵀ| = {err:.3g})")
        if err > 0.0:
            Lc = ((Lc + Lt) * 0.5).tocsr()
    if np.any(Lc.diagonal() < 0.0):
        raise EigenSolverError("L has negative diagonal entries: not positive semi-definite")
    Lc.sort_indices()
    return Lc, m, k


def _null_components(L: sp.csr_matrix) -> tuple[np.ndarray | None, int]:
    """Component labels of the graph of L if L has zero row sums (a Laplacian), else (None, 0).

    Labels are renumbered so that components are ordered by their smallest vertex index.
    """
    absrow = np.asarray(abs(L).sum(axis=1)).ravel()
    rowsum = np.asarray(L.sum(axis=1)).ravel()
    if np.any(np.abs(rowsum) > 1e-10 * absrow):  # not a Laplacian
        return None, 0
    G = L.copy()
    G.data = np.abs(G.data)
    G.eliminate_zeros()
    ncomp, lab = connected_components(G, directed=False)
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(first, kind="stable")  # component ids sorted by smallest vertex
    remap = np.empty(ncomp, dtype=np.int64)
    remap[order] = np.arange(ncomp)
    return remap[lab], int(ncomp)


def _indicators(labels: np.ndarray, ncomp: int, m: np.ndarray,
                count: int | None = None) -> np.ndarray:
    """(n, count) M-orthonormal indicators 1_C / sqrt(m(C)) of the first ``count`` components."""
    n = labels.shape[0]
    count = ncomp if count is None else count
    cm = np.bincount(labels, weights=m, minlength=ncomp)
    Z = np.zeros((n, count))
    rows = np.flatnonzero(labels < count)
    Z[rows, labels[rows]] = 1.0 / np.sqrt(cm[labels[rows]])
    return Z


def _resolve_method(method: str, n: int, k: int, c: int) -> str:
    global _warned_no_cholmod
    kk = k - c  # eigenpairs the sparse solver has to find in the deflated space
    too_close = kk > 0 and 2 * kk + 1 > n - c
    if method == "auto":
        if n <= max(DENSE_AUTO_MIN_N, DENSE_AUTO_PER_K * k) or too_close:
            method = "dense"
        else:
            method = "arpack_cholmod" if HAVE_CHOLMOD else "arpack_superlu"
    elif method != "dense" and too_close:
        method = "dense"
    if method.endswith("_cholmod") and not HAVE_CHOLMOD:
        if not _warned_no_cholmod:
            warnings.warn("sksparse_minimal is not importable; using scipy SuperLU instead of "
                          "CHOLMOD", RuntimeWarning, stacklevel=3)
            _warned_no_cholmod = True
        method = "arpack_superlu" if method == "arpack_cholmod" else "lobpcg_superlu"
    if method == "dense" and n > DENSE_MAX_N:
        raise EigenSolverError(
            f"dense eigensolver refused for n = {n} > {DENSE_MAX_N} (memory); use a sparse "
            f"method, or k well below n/2 (k = {k})"
        )
    return method


# ---------------------------------------------------------------------------------------------
# factorisations of A = L − σM
# ---------------------------------------------------------------------------------------------


def _factorize(L: sp.csr_matrix, m: np.ndarray, sigma: float, cholmod: bool):
    """Return ``solve(b)`` for ``(L − σM) x = b`` (b: (n,) or C-ordered (n, r))."""
    n = m.shape[0]
    A = (L - sigma * sp.diags(m, format="csr")).tocsc()
    A.sort_indices()
    if cholmod:
        A.indices = A.indices.astype(np.int32, copy=False)
        A.indptr = A.indptr.astype(np.int32, copy=False)
        try:
            F = _SparseCholesky(A)
        except ValueError as exc:
            raise _not_pd_error(sigma, str(exc)) from None
        # CHOLMOD picks a simplicial LDLᵀ for small matrices, which "succeeds" on indefinite
        # ones: require D > 0 (D = I for an LLᵀ factor).
        if not np.all(F.solve_D(np.ones(n)) > 0.0):
            raise _not_pd_error(sigma, "non-positive pivot in the LDLᵀ factor")
        try:  # simplicial LLᵀ solves are ~1.5x faster than supernodal with reference BLAS
            F._solver.change_factor(1, 0)
        except Exception:  # pragma: no cover - private API of sksparse_minimal; optional
            pass

        def solve(b: np.ndarray) -> np.ndarray:
            return F.solve_A(np.ascontiguousarray(b, dtype=np.float64))

        return solve
    # COLAMD ordering (never MMD_AT_PLUS_A: minutes on unordered meshes). Symmetric mode with
    # diagonal pivots keeps Pᵀ(L − σM)P = LDLᵀ, so the signs of diag(U) = D give the inertia.
    try:
        lu = sla.splu(A, permc_spec="COLAMD", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
    except RuntimeError as exc:  # "Factor is exactly singular"
        raise _not_pd_error(sigma, str(exc)) from None
    if np.array_equal(lu.perm_r, lu.perm_c) and not np.all(lu.U.diagonal() > 0.0):
        raise _not_pd_error(sigma, "non-positive pivot in the LU factor")
    return lu.solve


def _not_pd_error(sigma: float, detail: str) -> EigenSolverError:
    return EigenSolverError(
        f"L − σM (σ = {sigma:.3g}) could not be factorised as positive definite ({detail}): "
        "L is probably not positive semi-definite; check the mesh for degenerate or flipped "
        "triangles, or pass a more negative sigma"
    )


def _deflation(labels: np.ndarray | None, m: np.ndarray):
    """Projector onto the Euclidean complement of the scaled null space (ψ = √m φ coordinates)."""
    if labels is None:
        return lambda y: y
    sq = np.sqrt(m)
    cm = np.bincount(labels, weights=m)
    zhat = sq / np.sqrt(cm[labels])  # column c of Ẑ restricted to its support

    if cm.shape[0] == 1:  # connected: a single dot product

        def project1(y: np.ndarray) -> np.ndarray:
            return y - zhat * (zhat @ y)

        return project1

    def project(y: np.ndarray) -> np.ndarray:
        if y.ndim == 1:
            coef = np.bincount(labels, weights=zhat * y, minlength=cm.shape[0])
            return y - zhat * coef[labels]
        out = np.empty_like(y)
        for j in range(y.shape[1]):
            out[:, j] = project(y[:, j])
        return out

    return project


def _start_vector(n: int, m: np.ndarray, project, stream: int = 0) -> np.ndarray:
    """Deterministic ARPACK start vector in ψ coordinates (√m-weighted constant + seeded noise)."""
    rng = np.random.default_rng([_SEED, stream])
    v = np.sqrt(m / m.sum()) + rng.standard_normal(n) / np.sqrt(n)
    v = project(v)
    return v / np.linalg.norm(v)


# ---------------------------------------------------------------------------------------------
# solvers (each returns the kk smallest eigenpairs outside the null space, unsorted allowed)
# ---------------------------------------------------------------------------------------------


def _solve_dense(L: sp.csr_matrix, m: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    isq = 1.0 / np.sqrt(m)
    A = L.toarray()
    A *= isq[:, None]
    A *= isq[None, :]
    A = 0.5 * (A + A.T)
    try:
        w, Y = la.eigh(A, subset_by_index=[0, k - 1], driver="evr", overwrite_a=True,
                       check_finite=False)
    except (la.LinAlgError, ValueError) as exc:
        raise EigenSolverError(f"dense eigh failed: {exc}") from None
    if w[0] < -1e-8 * max(float(np.max(np.abs(w))), 1.0 / float(m.sum())):
        raise EigenSolverError(
            f"dense: negative eigenvalue {w[0]:.3g}; L is not positive semi-definite "
            "(check the mesh for degenerate or flipped triangles)"
        )
    return w, Y * isq[:, None]


def _eigsh(L, solve, m, kk, sigma, tol, project, v0, avail):
    """ARPACK shift-invert on D⁻¹LD⁻¹ restricted by ``project``; eigenvectors in ψ = Dφ."""
    n = m.shape[0]
    sq = np.sqrt(m)

    def opinv(x: np.ndarray) -> np.ndarray:  # (D⁻¹LD⁻¹ − σI)⁻¹ = D (L − σM)⁻¹ D
        x = np.ravel(x)
        return project(sq * solve(sq * project(x)))

    def amul(x: np.ndarray) -> np.ndarray:  # D⁻¹LD⁻¹ x; ARPACK's mode 3 only needs OPinv
        x = np.ravel(x)
        return project((L @ (project(x) / sq)) / sq)  # pragma: no cover

    OPinv = sla.LinearOperator((n, n), matvec=opinv, dtype=np.float64)
    A = sla.LinearOperator((n, n), matvec=amul, dtype=np.float64)
    ncv = min(avail, max(2 * kk + 1, 20))
    try:
        return sla.eigsh(A, k=kk, sigma=sigma, which="LM", OPinv=OPinv, v0=v0, ncv=ncv,
                         tol=tol)
    except sla.ArpackNoConvergence as exc:
        got = 0 if exc.eigenvalues is None else len(exc.eigenvalues)
        raise EigenSolverError(
            f"ARPACK shift-invert did not converge ({got} of {kk} eigenpairs; n = {n}, "
            f"sigma = {sigma:.3g}, tol = {tol:g}); check the mesh for near-degenerate triangles "
            "and tiny disconnected pieces, or try another solver",
            fixes=[Fix("tol", max(10.0 * tol, 1e-8), "a looser tolerance"), _DENSE,
                   Fix("method", "lobpcg_cholmod")],
        ) from None
    except sla.ArpackError as exc:
        raise EigenSolverError(f"ARPACK failed ({exc}); n = {n}, k = {kk}, sigma = {sigma:.3g}; "
                               "try another solver or shift", fixes=[_DENSE]) from None


def _count_missing(L, m, w, c):
    """Eigenvalues below max(w) that the solver missed, by Sylvester's law of inertia.

    Factorises ``L − τM`` (τ just below max(w)) with symmetric diagonal pivoting, so the number
    of negative pivots is the number of eigenvalues below τ. Returns None when that cannot be
    decided (singular shift, off-diagonal pivoting).
    """
    lam = float(np.max(w)) if w.size else 0.0
    if lam <= 0.0:
        return None
    tau = lam * (1.0 - 1e-8)
    A = (L - tau * sp.diags(m, format="csr")).tocsc()
    try:
        lu = sla.splu(A, permc_spec="COLAMD", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    below = int(np.count_nonzero(lu.U.diagonal() < 0.0))
    return below - (c + int(np.count_nonzero(w < tau)))


def _complete(L, m, w, Y, kk, c, solve, sigma, tol, project):
    """Find eigenpairs a single-vector Krylov method missed inside exactly degenerate eigenspaces.

    Lanczos from one start vector sees one direction per eigenspace and finds further copies of
    a multiple eigenvalue only through rounding, which can fail on exactly symmetric meshes. The
    inertia count detects that; each pass then reruns ARPACK in the complement of everything
    found so far (fresh seeded start) and merges.
    """
    n = m.shape[0]
    for attempt in range(1, _MAX_COMPLETION_PASSES + 2):
        missing = _count_missing(L, m, w, c)
        if not missing or missing < 0:
            return w, Y
        if attempt > _MAX_COMPLETION_PASSES:
            break
        avail = n - c - Y.shape[1]
        k2 = min(missing + 2, avail - 1)
        if k2 < 1:
            break
        Q = Y

        def proj2(y: np.ndarray, Q: np.ndarray = Q) -> np.ndarray:
            y = project(y)
            return y - Q @ (Q.T @ y)

        v0 = _start_vector(n, m, proj2, stream=attempt)
        w2, Y2 = _eigsh(L, solve, m, k2, sigma, tol, proj2, v0, avail)
        tau = float(np.max(w)) * (1.0 - 1e-8)
        if not np.any(w2 < tau):  # nothing new below λ_k: trust what we have
            return w, Y
        W = np.concatenate([w, w2])
        order = np.argsort(W, kind="stable")[:kk]
        w, Y = W[order], np.hstack([Y, Y2])[:, order]
    raise EigenSolverError(
        f"{missing} eigenvalue(s) below λ_k = {float(np.max(w)):.6g} were missed inside "
        "(nearly) degenerate eigenspaces; use another solver",
        fixes=[_DENSE, Fix("method", "lobpcg_cholmod")],
    )


def _solve_arpack(L, m, kk, sigma, tol, labels, cholmod):
    n = m.shape[0]
    solve = _factorize(L, m, sigma, cholmod)
    project = _deflation(labels, m)
    c = 0 if labels is None else int(labels.max()) + 1
    v0 = _start_vector(n, m, project)
    w, Y = _eigsh(L, solve, m, kk, sigma, tol, project, v0, n - c)
    w, Y = _complete(L, m, w, Y, kk, c, solve, sigma, tol, project)
    return w, Y / np.sqrt(m)[:, None]


def _solve_lobpcg(L, m, kk, sigma, tol, labels):
    n = m.shape[0]
    cholmod = HAVE_CHOLMOD
    solve = _factorize(L, m, sigma, cholmod)
    c = 0 if labels is None else int(labels.max()) + 1
    bs = min(kk + max(4, kk // 5), (n - c) // 3)  # buffer vectors speed up the last pairs
    if bs < kk:
        raise EigenSolverError(f"lobpcg needs n >= 3 k; n = {n}, k = {kk}", fixes=[_DENSE])
    M = sp.diags(m, format="csr")
    rng = np.random.default_rng(_SEED)
    X = rng.standard_normal((n, bs))
    Z = _indicators(labels, c, m) if c else None

    def proj(X: np.ndarray) -> np.ndarray:  # M-orthogonal complement of the null space
        return X if Z is None else X - Z @ (Z.T @ (m[:, None] * X))

    X = proj(X)
    for _ in range(2):  # block inverse iteration: a good initial subspace
        X = proj(solve(np.ascontiguousarray(m[:, None] * X)))
        X, _ = np.linalg.qr(X)
    prec = sla.LinearOperator((n, n), matmat=lambda B: solve(np.ascontiguousarray(B)),
                              matvec=lambda b: solve(np.ravel(b)), dtype=np.float64)
    # lobpcg's tol is absolute on ‖L x − λ M x‖ (x M-normalised): scale by a λ estimate
    X0 = X / np.sqrt(np.einsum("ij,ij->j", X, m[:, None] * X))
    lam_est = float(np.max(np.einsum("ij,ij->j", X0, L @ X0)))
    atol = max(tol, 1e-10) * lam_est * float(np.sqrt(m.max()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        w, Y = sla.lobpcg(L, X, B=M, M=prec, Y=Z, tol=atol, maxiter=_LOBPCG_MAXITER,
                          largest=False)
    order = np.argsort(w, kind="stable")[:kk]
    w, Y = w[order], Y[:, order]
    sq = np.sqrt(m)
    w, Y = _complete(L, m, w, Y * sq[:, None], kk, c, solve, sigma, tol, _deflation(labels, m))
    return w, Y / sq[:, None]


# ---------------------------------------------------------------------------------------------
# post-processing
# ---------------------------------------------------------------------------------------------


def _finalize(L, m, evals, evecs, *, n_null, tol, method):
    n, k = evecs.shape
    evals = np.asarray(evals, dtype=np.float64)
    evecs = np.asarray(evecs, dtype=np.float64)
    order = np.argsort(evals, kind="stable")
    evals, evecs = evals[order], evecs[:, order]

    # M-orthonormality (ARPACK / eigh give it to ~1e-15 already; enforce cheaply when not)
    Mphi = m[:, None] * evecs
    G = evecs.T @ Mphi
    err = float(np.max(np.abs(G - np.eye(k))))
    if err > _ORTHO_TOL:
        try:
            R = la.cholesky(0.5 * (G + G.T), lower=False)
        except la.LinAlgError:
            raise EigenSolverError(
                f"{method}: eigenvectors are numerically dependent (max |ΦᵀMΦ − I| = {err:.2g});"
                " try another solver or a tighter tolerance",
                fixes=[_DENSE, Fix("tol", tol / 100.0, "a tighter tolerance")],
            ) from None
        evecs = la.solve_triangular(R, evecs.T, trans="T", lower=False).T
        Mphi = m[:, None] * evecs

    # sanity: PSD and residuals
    lam_scale = max(float(np.max(np.abs(evals))), 1.0 / float(m.sum()))
    if evals[0] < -1e-8 * lam_scale:
        raise EigenSolverError(
            f"{method}: negative eigenvalue {evals[0]:.3g}; L is not positive semi-definite "
            "(check the mesh for degenerate or flipped triangles)"
        )
    R = L @ evecs - Mphi * evals
    den = np.linalg.norm(Mphi, axis=0) * np.maximum(np.abs(evals), 1.0 / float(m.sum()))
    res = float(np.max(np.linalg.norm(R, axis=0) / den))
    limit = max(1e-6, 1e4 * tol)
    if not np.isfinite(res) or res > limit:
        raise EigenSolverError(
            f"{method}: eigenpairs not accurate (max relative residual {res:.2g} > {limit:.2g}); "
            "try another solver or the tightest tolerance",
            fixes=[_DENSE, Fix("method", "arpack_cholmod"), Fix("tol", 0.0, "machine precision")],
        )

    # signs: null vectors are positive indicators already; others: largest |entry| positive
    if k > n_null:
        sub = evecs[:, n_null:]
        idx = np.argmax(np.abs(sub), axis=0)  # first occurrence = lowest index on ties
        flip = sub[idx, np.arange(sub.shape[1])] < 0.0
        sub[:, flip] *= -1.0
    return np.ascontiguousarray(evals), np.ascontiguousarray(evecs)
