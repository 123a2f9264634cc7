"""Input validation shared by the matching modules (and the application's matching options):
one checker per kind of argument.

Every checker returns the argument in the form the computations use (float64 / int64 arrays,
Python numbers) or raises :class:`matching.errors.MatchingError` with a message that names the
argument. Checks that relate several arguments of one function (equal sizes, matching shapes)
stay in that function; what an argument must be on its own is decided here, once.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

import numpy as np

from matching.errors import MatchingError
from simplify import validation as _simplify_validation
from simplify.threads import blas_threads as _blas_threads

__all__ = [
    "check_basis",
    "check_count",
    "check_evals",
    "check_fmap",
    "check_indices",
    "check_matrix",
    "check_mesh",
    "check_nonnegative",
    "check_point_map",
    "check_weights",
]


# ---------------------------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------------------------


def check_count(name: str, value: int, minimum: int = 1, maximum: int | None = None) -> int:
    """An integer in [minimum, maximum] (no upper bound when ``maximum`` is None; bools are
    refused), else MatchingError (:func:`simplify.validation.check_count`)."""
    return _simplify_validation.check_count(name, value, minimum, maximum, error=MatchingError)


def blas_threads(threads: int | None) -> AbstractContextManager:
    """:func:`simplify.threads.blas_threads` with ``threads`` checked like :func:`check_count`
    (≥ 1; None leaves the current setting)."""
    return _blas_threads(None if threads is None else check_count("threads", threads, 1))


def check_nonnegative(name: str, value: float) -> float:
    """A finite number >= 0 (a weight, a tolerance, ...) as a float, else MatchingError."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise MatchingError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(value) or value < 0:
        raise MatchingError(f"{name} must be finite and non-negative, got {value}")
    return value


# ---------------------------------------------------------------------------------------------
# dense arrays
# ---------------------------------------------------------------------------------------------


def check_matrix(name: str, a: np.ndarray, n_rows: int | None = None) -> np.ndarray:
    """A finite float64 2-D array, with ``n_rows`` rows when given; an (m,) array is read as
    one column (m, 1). Else MatchingError."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise MatchingError(f"{name} must be a 2-D array, got shape {a.shape}")
    if n_rows is not None and a.shape[0] != n_rows:
        raise MatchingError(f"{name} must have {n_rows} rows, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise MatchingError(f"{name} contains NaN or inf")
    return a


def check_basis(name: str, basis: np.ndarray, k: int | None = None) -> np.ndarray:
    """The first ``k`` columns (all when None) of a finite (n ≥ 1, ≥ k) array of per-vertex
    columns — an M-orthonormal eigenbasis Φ (Φᵀ M Φ = I), or any point embedding — as a
    C-contiguous float64 array, else MatchingError.

    Only the columns returned are checked for NaN / inf: the others are never used.
    """
    basis = np.asarray(basis, dtype=np.float64)
    if basis.ndim != 2 or basis.shape[0] < 1:
        raise MatchingError(f"{name} must be an (n, k) array, got shape {basis.shape}")
    if k is not None and basis.shape[1] < k:
        raise MatchingError(f"{name} has {basis.shape[1]} eigenvectors, {k} are needed")
    basis = np.ascontiguousarray(basis[:, :k])
    if not np.isfinite(basis).all():
        raise MatchingError(f"{name} contains NaN or inf")
    return basis


def check_evals(name: str, evals: np.ndarray, k: int | None = None) -> np.ndarray:
    """The first ``k`` values (all when None) of a finite, non-empty 1-D array of eigenvalues,
    else MatchingError. (The sign is left to the caller: tolerances for the null space differ.)
    """
    evals = np.asarray(evals, dtype=np.float64)
    if evals.ndim != 1 or evals.size == 0 or (k is not None and evals.size < k):
        need = "non-empty" if k is None else f"at least {k} values"
        raise MatchingError(f"{name} must be a 1-D array, {need}, got shape {evals.shape}")
    evals = evals[:k]
    if not np.isfinite(evals).all():
        raise MatchingError(f"{name} contains NaN or inf")
    return evals


def check_eigenpairs(name: str, evals: np.ndarray, evecs: np.ndarray,
                     mass: np.ndarray | None = None, *, n: int | None = None,
                     k: int | None = None, zero_tol: float | None = None
                     ) -> tuple[np.ndarray, ...]:
    """One mesh's eigenpairs as float64: ``(evals (K,), evecs (n, K))``, and its ``mass`` (n,)
    third when given; the first ``k`` of each when ``k`` is set (:func:`check_evals`,
    :func:`check_basis`, :func:`check_weights`), else MatchingError. ``name`` is the suffix of
    the argument names in the messages ("1", "2" or ""); ``n`` the required number of rows;
    with ``zero_tol`` an eigenvalue below −zero_tol · max |λ| is an error (a Laplacian's are
    ≥ 0; the null space's round-off is tolerated, at any scale of the mesh). The one eigenpair
    check of :mod:`matching` (:func:`matching.spectrum.check_spectrum` checks a ``Spectrum``)."""
    evals = check_evals(f"evals{name}", evals, k)
    evecs = check_basis(f"evecs{name}", evecs, k)
    if n is not None and evecs.shape[0] != n:
        raise MatchingError(f"evecs{name} must be ({n}, K), got {evecs.shape}")
    if evals.shape != (evecs.shape[1],):
        raise MatchingError(f"evals{name} has {evals.size} values but evecs{name} has "
                            f"{evecs.shape[1]} columns; pass matching eigenpairs (e.g. "
                            f"evals[:k], evecs[:, :k])")
    scale = max(float(np.abs(evals).max()), np.finfo(float).tiny)
    if zero_tol is not None and (evals < -zero_tol * scale).any():
        raise MatchingError(f"evals{name} must be >= 0 (Laplacian eigenvalues), found "
                            f"{evals.min():g}")
    if mass is None:
        return evals, evecs
    return evals, evecs, check_weights(f"mass{name}", mass, evecs.shape[0])


def check_weights(name: str, w: np.ndarray, n: int, *, allow_zero: bool = False) -> np.ndarray:
    """Finite positive (n,) per-vertex weights, e.g. lumped masses (non-negative with
    ``allow_zero``), as float64, else MatchingError."""
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (n,):
        raise MatchingError(f"{name} must have shape ({n},), got {w.shape}")
    sign_ok = (w >= 0) if allow_zero else (w > 0)
    if not (np.isfinite(w).all() and sign_ok.all()):
        raise MatchingError(f"{name} must be finite and "
                            f"{'non-negative' if allow_zero else 'positive'}")
    return w


def check_fmap(fmap: np.ndarray, *, name: str = "fmap_12", square: bool = False,
               shape: tuple[int, int] | None = None) -> np.ndarray:
    """A finite, non-empty (k2, k1) float64 functional map — square, or of the given ``shape``,
    when asked — else MatchingError."""
    fmap = np.asarray(fmap, dtype=np.float64)
    if fmap.ndim != 2 or min(fmap.shape) < 1:
        raise MatchingError(f"{name} must be a non-empty (k2, k1) array, got {fmap.shape}")
    if shape is not None and fmap.shape != tuple(shape):
        raise MatchingError(f"{name} must have shape {tuple(shape)}, got {fmap.shape}")
    if square and fmap.shape[0] != fmap.shape[1]:
        raise MatchingError(f"{name} must be square (k × k), got {fmap.shape}")
    if not np.isfinite(fmap).all():
        raise MatchingError(f"{name} contains NaN or inf")
    return fmap


# ---------------------------------------------------------------------------------------------
# indices
# ---------------------------------------------------------------------------------------------


def _index_values(name: str, idx: np.ndarray, n: int) -> np.ndarray:
    if not np.issubdtype(idx.dtype, np.integer):
        raise MatchingError(f"{name} must hold integers, got dtype {idx.dtype}")
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise MatchingError(f"{name} values must lie in [0, {n}), found "
                            f"[{idx.min()}, {idx.max()}]")
    return idx.astype(np.int64, copy=False)


def check_indices(name: str, idx: np.ndarray, n: int, *, unique: bool = False,
                  allow_empty: bool = False) -> np.ndarray:
    """A 1-D integer array of vertex indices in [0, n) as int64 — non-empty unless
    ``allow_empty``, without repeats when ``unique`` — else MatchingError."""
    idx = np.asarray(idx)
    if idx.ndim != 1 or (idx.size == 0 and not allow_empty):
        what = "1-D" if allow_empty else "non-empty 1-D"
        raise MatchingError(f"{name} must be a {what} array of vertex indices, got shape "
                            f"{idx.shape}")
    idx = _index_values(name, idx, n)
    if unique and np.unique(idx).size != idx.size:
        raise MatchingError(f"{name} has repeated indices")
    return idx


def check_point_map(p2p: np.ndarray, n_target: int, n_source: int) -> np.ndarray:
    """Validate a point map of length ``n_target`` with values in [0, n_source); int64."""
    p2p = np.asarray(p2p)
    if p2p.shape != (n_target,):
        raise MatchingError(f"point map must have shape ({n_target},), got {p2p.shape}")
    return _index_values("point map", p2p, n_source)


# ---------------------------------------------------------------------------------------------
# meshes
# ---------------------------------------------------------------------------------------------


def check_mesh(V: np.ndarray, F: np.ndarray, name: str | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh as C-contiguous (n, 3) finite float64 positions (n ≥ 3) and non-empty
    (f, 3) int64 faces indexing them, else MatchingError (``name`` prefixes the message).

    Only array-level checks: manifoldness, orientation etc. are :func:`simplify.validate_mesh`'s.
    """
    where = f"{name}: " if name else ""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] < 3:
        raise MatchingError(f"{where}V must be an (n, 3) array with n >= 3, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise MatchingError(f"{where}F must be a non-empty (f, 3) array, got shape {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        raise MatchingError(f"{where}F must hold integers, got dtype {F.dtype}")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise MatchingError(f"{where}F indices must lie in [0, {V.shape[0]}), found "
                            f"[{F.min()}, {F.max()}]")
    if not np.isfinite(V).all():
        raise MatchingError(f"{where}V contains NaN or inf")
    return V, np.ascontiguousarray(F, dtype=np.int64)
