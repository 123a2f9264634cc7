r"""Spectral point descriptors: heat and wave kernel signatures, and their landmark variants.

All functions take the Laplace–Beltrami eigenpairs of one shape, ``evals`` (k,) ascending and
``evecs`` (n, k) **M-orthonormal** (Φᵀ M Φ = I), as returned by
:func:`simplify.eigen.laplacian_eigenpairs` — normally computed at unit total area, which makes the
automatic time / energy ranges comparable across shapes.

Heat kernel signature (Sun, Ovsjanikov & Guibas 2009)
    HKS(x, t) = Σ_i exp(−t λ_i) φ_i(x)²  — the diagonal of the (truncated) heat kernel.
    Automatic times: ``n_times`` values log-spaced in [4 ln10 / λ_max, 4 ln10 / λ_min⁺]
    (λ_min⁺ the first non-zero eigenvalue): at the smallest time the highest frequency kept is
    damped by e^{−4 ln10} = 1e−4, at the largest time the lowest non-constant one is.

Wave kernel signature (Aubry, Schlickewei & Cremers 2011)
    WKS(x, e) = Σ_i w_i(e) φ_i(x)² / Σ_i w_i(e),  w_i(e) = exp(−(e − log λ_i)² / (2σ²)),
    over the non-zero eigenvalues only (log 0 is undefined; the constant eigenvector carries no
    shape information). Automatic energies: ``n_energies`` values evenly spaced in
    [log λ_min⁺ + 2σ, log λ_max − 2σ] with σ = 7 (log λ_max − log λ_min⁺) / n_energies (the
    authors' choice, as in pyFM). Each energy column is divided by its sum of weights Σ_i w_i(e),
    so that Σ_x m_x WKS(x, e) = 1 for every energy.

Landmark variants (pyFM's ``lm_HKS`` / ``lm_WKS``)
    k_t(x, l) = Σ_i exp(−t λ_i) φ_i(x) φ_i(l) and its wave analogue: the kernel between every
    vertex and a landmark l. Columns are grouped by landmark: column ``j * T + s`` is landmark
    ``landmarks[j]`` at time / energy ``s`` (T of them).

Invariances: every descriptor is quadratic in each eigenvector (φ_i(x)² or φ_i(x) φ_i(l)), so it
does not depend on eigenvector signs, and sums over complete eigenspaces do not depend on the
basis chosen inside them; it is therefore an isometry invariant (up to truncation splitting a
degenerate eigenspace).
"""

from __future__ import annotations

import numpy as np

from matching.errors import MatchingError
from matching.validation import (
    check_count,
    check_eigenpairs,
    check_indices,
    check_weights,
)

__all__ = [
    "KINDS",
    "hks",
    "hks_landmarks",
    "hks_times",
    "wks",
    "wks_landmarks",
    "wks_energies",
    "descriptors",
]

KINDS = ("wks", "hks")
#: An eigenvalue counts as zero when |λ| <= _ZERO_REL_TOL · max |λ| (the project's solver returns
#: ≈1e−15 for the null space; a relative threshold keeps this scale-independent).
_ZERO_REL_TOL = 1e-9
_HKS_DECAY = 4.0 * np.log(10.0)  # e^{−4 ln10} = 1e−4 damping at the ends of the time range
_WKS_SIGMA_FACTOR = 7.0
_WKS_MARGIN = 2.0  # energies stay 2σ inside [log λ_min⁺, log λ_max]


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------


def _check_landmarks(landmarks: np.ndarray, n: int) -> np.ndarray:
    """(p,) int64 vertex indices in [0, n); a single index is accepted as p = 1."""
    return check_indices("landmarks", np.atleast_1d(landmarks), n)


def _nonzero(evals: np.ndarray) -> np.ndarray:
    """Boolean mask of the eigenvalues that are not (numerically) zero."""
    return evals > _ZERO_REL_TOL * np.abs(evals).max()


def _positive_range(evals: np.ndarray) -> tuple[float, float]:
    pos = evals[_nonzero(evals)]
    if pos.size == 0:
        raise MatchingError("all eigenvalues are zero: an automatic time / energy range needs at "
                            "least one non-zero eigenvalue (compute more eigenpairs)")
    return float(pos.min()), float(pos.max())


def _check_samples(name: str, values: np.ndarray, *, positive: bool) -> np.ndarray:
    values = np.atleast_1d(np.asarray(values, dtype=np.float64))
    if values.ndim != 1 or values.size == 0:
        raise MatchingError(f"{name} must be a non-empty 1-D array, got shape {values.shape}")
    if not np.isfinite(values).all():
        raise MatchingError(f"{name} contains NaN or inf")
    if positive and (values <= 0).any():
        raise MatchingError(f"{name} must be > 0, found {values.min():g}")
    return values


# ---------------------------------------------------------------------------------------------
# sample ranges
# ---------------------------------------------------------------------------------------------


def hks_times(evals: np.ndarray, n_times: int = 100) -> np.ndarray:
    """Automatic HKS times: (n_times,) log-spaced in [4 ln10 / λ_max, 4 ln10 / λ_min⁺]."""
    n_times = check_count("n_times", n_times)
    evals = np.asarray(evals, dtype=np.float64)
    lo, hi = _positive_range(evals)
    return np.geomspace(_HKS_DECAY / hi, _HKS_DECAY / lo, n_times)


def wks_energies(evals: np.ndarray, n_energies: int = 100) -> tuple[np.ndarray, float]:
    """Automatic WKS energies and bandwidth: ``(energies (n_energies,), sigma)``.

    σ = 7 (log λ_max − log λ_min⁺) / n_energies and the energies are evenly spaced in
    [log λ_min⁺ + 2σ, log λ_max − 2σ] (for very few energies the interval can be reversed; it
    is used as is, as in the reference implementation).
    """
    n_energies = check_count("n_energies", n_energies)
    evals = np.asarray(evals, dtype=np.float64)
    lo, hi = _positive_range(evals)
    e_min, e_max = np.log(lo), np.log(hi)
    sigma = _WKS_SIGMA_FACTOR * (e_max - e_min) / n_energies
    if sigma <= 0:  # a single distinct non-zero eigenvalue: any positive bandwidth will do
        sigma = 1.0
    return np.linspace(e_min + _WKS_MARGIN * sigma, e_max - _WKS_MARGIN * sigma, n_energies), sigma


# ---------------------------------------------------------------------------------------------
# spectral filters: (T, k) coefficient matrices
# ---------------------------------------------------------------------------------------------


def _heat_coefficients(evals: np.ndarray, n_times: int, times: np.ndarray | None) -> np.ndarray:
    if times is None:
        times = hks_times(evals, n_times)
    else:
        times = _check_samples("times", times, positive=True)
    return np.exp(-np.outer(times, evals))  # (T, k)


def _wave_coefficients(evals: np.ndarray, n_energies: int, energies: np.ndarray | None,
                       sigma: float | None) -> np.ndarray:
    if energies is None:
        energies, auto_sigma = wks_energies(evals, n_energies)
        if sigma is None:
            sigma = auto_sigma
    else:
        energies = _check_samples("energies", energies, positive=False)
        if sigma is None:
            lo, hi = _positive_range(evals)
            sigma = _WKS_SIGMA_FACTOR * (np.log(hi) - np.log(lo)) / energies.size
            if sigma <= 0:
                sigma = 1.0
    sigma = float(sigma)
    if not np.isfinite(sigma) or sigma <= 0:
        raise MatchingError(f"sigma must be finite and > 0, got {sigma}")
    keep = _nonzero(evals)
    if not keep.any():
        raise MatchingError("the WKS needs at least one non-zero eigenvalue")
    coefs = np.zeros((energies.size, evals.size))
    log_ev = np.log(evals[keep])
    coefs[:, keep] = np.exp(-np.square(energies[:, None] - log_ev[None, :]) / (2.0 * sigma**2))
    total = coefs.sum(axis=1, keepdims=True)
    if (total <= 0).any():  # an energy far outside the spectrum underflows every weight
        raise MatchingError("some WKS energies lie so far from log(evals) that all their weights "
                            "underflow; choose energies inside [log λ_min⁺, log λ_max] or a "
                            "larger sigma")
    return coefs / total  # each energy normalised by its sum of weights


def _signature(evecs: np.ndarray, coefs: np.ndarray) -> np.ndarray:
    """Σ_i c_{s,i} φ_i(x)² for every vertex x and sample s: (n, T), one GEMM."""
    return np.square(evecs) @ coefs.T


def _landmark_kernel(evecs: np.ndarray, coefs: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Σ_i c_{s,i} φ_i(x) φ_i(l_j) as an (n, p·T) array, landmark-major columns."""
    p, T = landmarks.size, coefs.shape[0]
    # (p, T, k) weights φ_i(l_j) c_{s,i}, flattened so one GEMM gives all p·T columns.
    weights = evecs[landmarks][:, None, :] * coefs[None, :, :]
    return evecs @ weights.reshape(p * T, -1).T


# ---------------------------------------------------------------------------------------------
# public signatures
# ---------------------------------------------------------------------------------------------


def hks(evals: np.ndarray, evecs: np.ndarray, *, n_times: int = 100,
        times: np.ndarray | None = None) -> np.ndarray:
    """Heat kernel signature HKS(x, t) = Σ_i exp(−t λ_i) φ_i(x)².

    Args:
        evals: (k,) Laplacian eigenvalues, >= 0 (zero ones included: the constant eigenvector
            contributes the constant 1/area).
        evecs: (n, k) M-orthonormal eigenvectors.
        n_times: number of automatic times, log-spaced in [4 ln10 / λ_max, 4 ln10 / λ_min⁺]
            (λ_min⁺ the first non-zero eigenvalue); ignored when ``times`` is given.
        times: (T,) explicit positive times.

    Returns:
        (n, T) float64, non-increasing in t for every vertex; Σ_x m_x HKS(x, t) = Σ_i e^{−tλ_i}.
    """
    evals, evecs = check_eigenpairs("", evals, evecs, zero_tol=_ZERO_REL_TOL)
    return _signature(evecs, _heat_coefficients(evals, n_times, times))


def wks(evals: np.ndarray, evecs: np.ndarray, *, n_energies: int = 100,
        energies: np.ndarray | None = None, sigma: float | None = None) -> np.ndarray:
    """Wave kernel signature WKS(x, e) = Σ_i w_i(e) φ_i(x)² / Σ_i w_i(e) (Aubry et al. 2011).

    ``w_i(e) = exp(−(e − log λ_i)² / (2σ²))`` over the non-zero eigenvalues only.

    Args:
        evals: (k,) Laplacian eigenvalues, >= 0.
        evecs: (n, k) M-orthonormal eigenvectors.
        n_energies: number of automatic energies, evenly spaced in
            [log λ_min⁺ + 2σ, log λ_max − 2σ]; ignored when ``energies`` is given.
        energies: (E,) explicit log-eigenvalue energies.
        sigma: bandwidth; default 7 (log λ_max − log λ_min⁺) / E.

    Returns:
        (n, E) float64 with Σ_x m_x WKS(x, e) = 1 for every energy (each column is normalised by
        its sum of weights).
    """
    evals, evecs = check_eigenpairs("", evals, evecs, zero_tol=_ZERO_REL_TOL)
    return _signature(evecs, _wave_coefficients(evals, n_energies, energies, sigma))


def hks_landmarks(evals: np.ndarray, evecs: np.ndarray, landmarks: np.ndarray, *,
                  n_times: int = 100, times: np.ndarray | None = None) -> np.ndarray:
    """Heat kernel to landmarks, k_t(x, l) = Σ_i exp(−t λ_i) φ_i(x) φ_i(l).

    Args:
        evals, evecs, n_times, times: as in :func:`hks`.
        landmarks: (p,) vertex indices.

    Returns:
        (n, p·T) float64; column ``j * T + s`` is landmark ``landmarks[j]`` at time ``s``
        (so row ``landmarks[j]`` of block j is ``hks`` at that vertex).
    """
    evals, evecs = check_eigenpairs("", evals, evecs, zero_tol=_ZERO_REL_TOL)
    landmarks = _check_landmarks(landmarks, evecs.shape[0])
    return _landmark_kernel(evecs, _heat_coefficients(evals, n_times, times), landmarks)


def wks_landmarks(evals: np.ndarray, evecs: np.ndarray, landmarks: np.ndarray, *,
                  n_energies: int = 100, energies: np.ndarray | None = None,
                  sigma: float | None = None) -> np.ndarray:
    """Wave kernel to landmarks, Σ_i w_i(e) φ_i(x) φ_i(l) / Σ_i w_i(e).

    Args:
        evals, evecs, n_energies, energies, sigma: as in :func:`wks`.
        landmarks: (p,) vertex indices.

    Returns:
        (n, p·E) float64, landmark-major columns as in :func:`hks_landmarks`.
    """
    evals, evecs = check_eigenpairs("", evals, evecs, zero_tol=_ZERO_REL_TOL)
    landmarks = _check_landmarks(landmarks, evecs.shape[0])
    return _landmark_kernel(evecs, _wave_coefficients(evals, n_energies, energies, sigma),
                            landmarks)


def descriptors(evals: np.ndarray, evecs: np.ndarray, mass: np.ndarray, *, kind: str = "wks",
                n_descr: int = 100, subsample: int | None = None,
                landmarks: np.ndarray | None = None, normalize: bool = True) -> np.ndarray:
    """Descriptor matrix for functional-map estimation (pyFM's ``preprocess``).

    Builds ``n_descr`` automatic WKS energies or HKS times; with ``landmarks`` the landmark
    kernels (``n_descr`` per landmark) are appended after them, giving (1 + p)·n_descr columns.
    Then keeps every ``subsample``-th column (0, s, 2s, ...) and, when ``normalize``, scales each
    kept column d to unit M-norm, ‖d‖_M = sqrt(dᵀ M d) = 1.

    Args:
        evals: (k,) eigenvalues, evecs: (n, k) M-orthonormal eigenvectors of the shape.
        mass: (n,) lumped mass diagonal (positive).
        kind: "wks" or "hks".
        n_descr: times / energies per signature.
        subsample: column step (None or 1 keeps all).
        landmarks: (p,) vertex indices for the landmark kernels, or None.
        normalize: M-normalise each column.

    Returns:
        (n, d) float64 with d = ceil((1 + p) · n_descr / subsample).
    """
    evals, evecs = check_eigenpairs("", evals, evecs, zero_tol=_ZERO_REL_TOL)
    n = evecs.shape[0]
    if kind not in KINDS:
        raise MatchingError(f"unknown descriptor kind {kind!r}; choose one of {KINDS}")
    n_descr = check_count("n_descr", n_descr)
    step = 1 if subsample is None else check_count("subsample", subsample)
    mass = check_weights("mass", mass, n)

    if kind == "wks":
        coefs = _wave_coefficients(evals, n_descr, None, None)
    else:
        coefs = _heat_coefficients(evals, n_descr, None)
    blocks = [_signature(evecs, coefs)]
    if landmarks is not None:
        blocks.append(_landmark_kernel(evecs, coefs, _check_landmarks(landmarks, n)))
    descr = np.hstack(blocks) if len(blocks) > 1 else blocks[0]
    descr = np.ascontiguousarray(descr[:, ::step])
    if normalize:
        norms = np.sqrt(mass @ np.square(descr))
        if (norms <= 0).any() or not np.isfinite(norms).all():
            raise MatchingError("a descriptor column is identically zero and cannot be "
                                "M-normalised (e.g. a landmark kernel with too few eigenpairs)")
        descr /= norms[None, :]
    return descr
