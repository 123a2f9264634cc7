"""The numerical solvers behind :func:`simplify.eigen.laplacian_eigenpairs` (private to it).

They solve ``L φ = λ M φ`` (L (n, n) CSR, M = diag(m), m (n,)) on the standard form
D⁻¹ L D⁻¹ ψ = λ ψ, φ = D⁻¹ ψ, D = M^{1/2}, in the M-orthogonal complement of the exact null
space, the c component indicators 1_C / sqrt(m(C)) ((n, c), :func:`_null_components`,
:func:`_indicators`), and each returns the kk smallest remaining eigenpairs ((kk,), (n, kk),
unsorted allowed): :func:`_solve_dense` (LAPACK ``eigh`` on the dense matrix),
:func:`_solve_arpack` (ARPACK shift-invert, (L − σM)⁻¹ applied through the CHOLMOD or SuperLU
factor of :func:`_factorize`, deflated by :func:`_deflation`) and :func:`_solve_lobpcg` (LOBPCG
preconditioned by that factor). After the Krylov solvers :func:`_complete` counts the
eigenvalues below λ_k by Sylvester's law of inertia (the negative pivots of an LDLᵀ-type SuperLU
factor of L − τM, τ just below λ_k) and re-runs ARPACK in the complement of those found for any
copy of a multiple eigenvalue that was missed. Start vectors are seeded (:data:`_SEED`), so the
same input gives bit-identical output.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import connected_components

from simplify.errors import EigenSolverError, Fix

try:  # optional dependency (Linux wheels only); scipy's SuperLU is the fallback
    from sksparse_minimal import SparseCholesky as _SparseCholesky
except Exception:  # pragma: no cover - depends on the platform
    _SparseCholesky = None

HAVE_CHOLMOD = _SparseCholesky is not None

_SEED = 0x5EED_F4A9
# The solver of last resort (exact, O(n³): only for small meshes, simplify.eigen.DENSE_MAX_N).
_DENSE = Fix("method", "dense", "small meshes")
_LOBPCG_MAXITER = 200
_MAX_COMPLETION_PASSES = 8


# ---------------------------------------------------------------------------------------------
# null space
# ---------------------------------------------------------------------------------------------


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

