"""Input and output checks of :func:`simplify.eigen.laplacian_eigenpairs` (private to it).

:func:`_validate` turns ``L`` (n, n), scipy sparse or dense, into a sorted float64 CSR copy that
is symmetric (an asymmetry up to 1e-10 of the largest entry is symmetrised away) with a
non-negative diagonal, the masses (n,) or an (n, n) sparse diagonal into a finite positive (n,)
array, and checks 1 ≤ k ≤ n. :func:`_finalize` sorts the eigenpairs ``evals`` (k,), ``evecs``
(n, k), re-orthonormalises ``evecs`` by a Cholesky factor of the Gram matrix ΦᵀMΦ when it is off
the identity by more than 1e-12, rejects a negative eigenvalue or a relative residual
‖Lφ − λMφ‖ / (max(|λ|, 1 / Σm) ‖Mφ‖) above max(1e-6, 10⁴ · tol), and fixes the signs (the
largest-|·| entry positive; the null vectors are positive already). Every failure is an
:class:`~simplify.errors.EigenSolverError` that says what to try.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from simplify._eigen_solvers import _DENSE
from simplify.errors import EigenSolverError, Fix

_ORTHO_TOL = 1e-12  # re-orthonormalise when max |ΦᵀMΦ − I| exceeds this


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

