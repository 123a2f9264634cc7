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
  already found. Costs one extra factorisation (measured in ``docs/eigensolver.md``).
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

This module holds the entry point and the choice of method; the solvers (null space,
factorisations, ARPACK, LOBPCG, dense, the completion pass) are in :mod:`simplify._eigen_solvers`,
the input checks and the verification of the result in :mod:`simplify._eigen_checks`.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from simplify._eigen_checks import _finalize, _validate
from simplify._eigen_solvers import (
    HAVE_CHOLMOD,
    _indicators,
    _null_components,
    _solve_arpack,
    _solve_dense,
    _solve_lobpcg,
)
from simplify.errors import EigenSolverError
from simplify.threads import blas_threads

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

_DEFAULT_SIGMA_UNIT_AREA = -1e-3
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
    sigma, tol = _check_sigma_tol_threads(sigma, tol, threads, m)

    with blas_threads(threads):
        labels, ncomp = _null_components(Lc)
        c = ncomp if labels is not None else 0
        method = _resolve_method(method, n, k, c)
        evals, evecs = _solve(Lc, m, k, method, sigma, tol, labels, ncomp)
        return _finalize(Lc, m, evals[:k], evecs[:, :k], n_null=min(c, k), tol=tol,
                         method=method)


def _check_sigma_tol_threads(sigma: float | None, tol: float, threads: int | None,
                             m: np.ndarray) -> tuple[float, float]:
    """The shift (default ``-1e-3 / sum(m)``) and tolerance as floats, ``threads`` checked;
    raises :class:`~simplify.errors.EigenSolverError` on a bad value."""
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
    return sigma, tol


def _solve(Lc, m: np.ndarray, k: int, method: str, sigma: float, tol: float, labels,
           ncomp: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs by the resolved ``method`` in the complement of the null space (``ncomp``
    components, vertex ``labels``; None: no null space), the exact indicators first; not yet
    cut to k, nor verified."""
    n = m.shape[0]
    c = ncomp if labels is not None else 0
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
    return evals, evecs



# ---------------------------------------------------------------------------------------------
# method choice
# ---------------------------------------------------------------------------------------------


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

