r"""Spectral distances and the heat kernel signature, from Laplace–Beltrami eigenpairs.

All functions take the K smallest eigenpairs of one mesh, ``evals`` (K,) ascending and ``evecs``
(n, K) **M-orthonormal** (Φᵀ M Φ = I), as returned by
:func:`simplify.eigen.laplacian_eigenpairs` — normally at unit total area, which makes times
comparable across meshes. Everything is truncated to those K modes.

Each distance is the Euclidean distance in a weighted spectral embedding
ψ(x) = (√w_k φ_k(x))_k:

.. math::  d(x, y)^2 = \sum_k w_k\,\big(\varphi_k(x) - \varphi_k(y)\big)^2

* diffusion distance at time t (Coifman & Lafon 2006): w_k = e^{−2tλ_k};
* commute-time distance: w_k = 1/λ_k over the non-zero eigenvalues (k ≥ 2 on a connected mesh);
* biharmonic distance (Lipman et al. 2010): w_k = 1/λ_k² over the non-zero eigenvalues.

Eigenvalues below ``ZERO_EIGENVALUE_RTOL · λ_max`` count as zero (the eigensolver returns the
null space with eigenvalue exactly 0): they are dropped from the commute-time and biharmonic sums
(1/λ is undefined there; on a connected mesh the constant mode contributes nothing anyway) and kept
in the diffusion sum (weight 1). None of the distances depends on eigenvector signs, nor on the
basis chosen inside a complete eigenspace.

Heat kernel signature (Sun, Ovsjanikov & Guibas 2009): HKS(x, t) = Σ_k e^{−tλ_k} φ_k(x)², the
diagonal of the truncated heat kernel.

Cost and memory: distances from s sources are one (s × K)·(K × n) product plus the squared norms
of the n embedded vertices, O(s·n·K) time and O(s·n + n·K) memory; no n × n matrix is ever
formed. d² = ‖ψ(x)‖² + ‖ψ(y)‖² − 2 ψ(x)·ψ(y) loses relative precision only when d² is below
~1e−13 of ‖ψ‖² (far closer than adjacent vertices); tiny negative values are clipped to 0 and the
distance of a source to itself is set to exactly 0.

Automatic times (same rule as :func:`matching.descriptors.hks_times`, which this package may not
import): HKS times log-spaced in [4 ln10 / λ_max, 4 ln10 / λ_min⁺], λ_min⁺ the first non-zero
eigenvalue, so that the highest kept mode is damped by 1e−4 at the smallest time and the lowest
non-constant one at the largest. The default diffusion time is the geometric middle of that
range, 4 ln10 / √(λ_min⁺ λ_max).
"""

from __future__ import annotations

import numpy as np

from simplify.errors import SpectralDistanceError
from simplify.validation import check_count

__all__ = [
    "DISTANCE_KINDS",
    "SpectralDistanceError",
    "ZERO_EIGENVALUE_RTOL",
    "biharmonic_distances",
    "commute_time_distances",
    "default_diffusion_time",
    "diffusion_distances",
    "distance_weights",
    "embedded_distances",
    "heat_kernel_signature",
    "hks_times",
    "spectral_distances",
    "spectral_embedding",
]

#: Names accepted by ``kind`` in :func:`spectral_distances`.
DISTANCE_KINDS: tuple[str, ...] = ("diffusion", "commute", "biharmonic")
#: Eigenvalues ≤ this fraction of the largest one are treated as exact zeros.
ZERO_EIGENVALUE_RTOL = 1e-9
_HKS_DECAY = 4.0 * np.log(10.0)


# ---------------------------------------------------------------------------------------------
# checks


def _check_spectrum(evals, evecs) -> tuple[np.ndarray, np.ndarray]:
    """(evals (K,), evecs (n, K)) as float64, finite, λ ≥ 0, else SpectralDistanceError; the
    check :func:`matching.validation.check_eigenpairs` makes for matching's errors (simplify
    cannot import matching: the layering)."""
    evals = np.asarray(evals, dtype=np.float64)
    evecs = np.asarray(evecs, dtype=np.float64)
    if evals.ndim != 1 or evals.size == 0:
        raise SpectralDistanceError(f"evals must be a non-empty 1-D array, got shape "
                                    f"{evals.shape}")
    if evecs.ndim != 2 or evecs.shape[1] != evals.size or evecs.shape[0] == 0:
        raise SpectralDistanceError(f"evecs must have shape (n, {evals.size}) to match evals, "
                                    f"got {evecs.shape}")
    if not (np.isfinite(evals).all() and np.isfinite(evecs).all()):
        raise SpectralDistanceError("evals / evecs contain NaN or infinite values")
    if evals.min() < -1e-8 * max(1.0, abs(evals).max()):
        raise SpectralDistanceError(f"eigenvalues must be >= 0 (Laplacian spectrum), found "
                                    f"{evals.min():g}")
    return evals, evecs


def _check_sources(sources, n: int) -> tuple[np.ndarray, bool]:
    """(s,) int64 source indices and whether a single scalar source was given."""
    scalar = np.ndim(sources) == 0
    idx = np.atleast_1d(np.asarray(sources))
    if idx.ndim != 1 or idx.size == 0:
        raise SpectralDistanceError("sources must be a vertex index or a non-empty 1-D array "
                                    "of vertex indices")
    if idx.dtype.kind not in "iu":
        if idx.dtype.kind == "f" and np.all(idx == np.round(idx)):
            idx = idx.astype(np.int64)
        else:
            raise SpectralDistanceError(f"sources must be integer vertex indices, got dtype "
                                        f"{idx.dtype}")
    idx = idx.astype(np.int64)
    if idx.min() < 0 or idx.max() >= n:
        bad = idx[(idx < 0) | (idx >= n)][0]
        raise SpectralDistanceError(f"source vertex {int(bad)} is out of range: the mesh has "
                                    f"{n} vertices (valid indices 0..{n - 1})")
    return idx, scalar


def _nonzero_mask(evals: np.ndarray) -> np.ndarray:
    return evals > ZERO_EIGENVALUE_RTOL * max(float(np.abs(evals).max()), np.finfo(float).tiny)


def _positive_range(evals: np.ndarray) -> tuple[float, float]:
    pos = evals[_nonzero_mask(evals)]
    if pos.size == 0:
        raise SpectralDistanceError("all eigenvalues are zero: an automatic time needs at least "
                                    "one non-constant eigenpair (ask for k >= 2)")
    return float(pos.min()), float(pos.max())


def _check_time(t) -> float:
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise SpectralDistanceError(f"t must be a positive number, got {t!r}") from None
    if not (np.isfinite(t) and t > 0):
        raise SpectralDistanceError(f"t must be a positive finite number, got {t!r}")
    return t


# ---------------------------------------------------------------------------------------------
# times


def hks_times(evals, n_times: int = 100) -> np.ndarray:
    """Automatic HKS times: (n_times,) log-spaced in [4 ln10 / λ_max, 4 ln10 / λ_min⁺]."""
    check_count("n_times", n_times, error=SpectralDistanceError)
    lo, hi = _positive_range(np.asarray(evals, dtype=np.float64).ravel())
    return np.geomspace(_HKS_DECAY / hi, _HKS_DECAY / lo, int(n_times))


def default_diffusion_time(evals) -> float:
    """4 ln10 / √(λ_min⁺ λ_max): the geometric middle of the automatic HKS time range.

    At unit area this is a medium scale: the modes near λ_max are damped far below the lowest
    ones, so truncating at K hardly matters, while λ_min⁺ still weighs e^{−2tλ_min⁺} ≫ 0.
    """
    lo, hi = _positive_range(np.asarray(evals, dtype=np.float64).ravel())
    return float(_HKS_DECAY / np.sqrt(lo * hi))


# ---------------------------------------------------------------------------------------------
# distances


def distance_weights(evals, kind: str, *, t: float | None = None) -> np.ndarray:
    """Weights w_k (K,) of the squared distance Σ_k w_k (φ_k(x) − φ_k(y))² (module docstring).

    Args:
        evals: (K,) eigenvalues, ascending, >= 0.
        kind: "diffusion", "commute" or "biharmonic".
        t: diffusion time (> 0); default :func:`default_diffusion_time`. Only for "diffusion".
    """
    evals = np.asarray(evals, dtype=np.float64).ravel()
    if kind == "diffusion":
        t = default_diffusion_time(evals) if t is None else _check_time(t)
        return np.exp(-2.0 * t * np.maximum(evals, 0.0))
    if kind not in DISTANCE_KINDS:
        raise SpectralDistanceError(f"unknown distance kind {kind!r}; choose one of "
                                    f"{', '.join(DISTANCE_KINDS)}")
    if t is not None:
        raise SpectralDistanceError(f"t is the diffusion time; the {kind} distance has no time")
    keep = _nonzero_mask(evals)
    if not keep.any():
        raise SpectralDistanceError(f"the {kind} distance needs at least one non-zero "
                                    "eigenvalue (ask for k >= 2)")
    w = np.zeros_like(evals)
    w[keep] = 1.0 / evals[keep] if kind == "commute" else 1.0 / evals[keep] ** 2
    return w


def spectral_embedding(evals, evecs, kind: str, *, t: float | None = None) -> np.ndarray:
    """ψ = Φ diag(√w): (n, K) embedding whose Euclidean distances are the spectral distances."""
    evals, evecs = _check_spectrum(evals, evecs)
    return evecs * np.sqrt(distance_weights(evals, kind, t=t))


def embedded_distances(embedding: np.ndarray, points: np.ndarray, *,
                       squared: bool = False) -> np.ndarray:
    """Euclidean distances (s, n) between ``points`` (s, K) and the rows of ``embedding`` (n, K).

    Computed as ‖p‖² + ‖ψ(y)‖² − 2 p·ψ(y) (one matrix product, no (s, n, K) temporary), with tiny
    negative values from rounding clipped to 0. ``points`` may be rows of ``embedding`` or any
    other points of the embedding space (e.g. interpolated ones).
    """
    E = np.asarray(embedding, dtype=np.float64)
    P = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if E.ndim != 2 or P.ndim != 2 or P.shape[1] != E.shape[1]:
        raise SpectralDistanceError(f"points {P.shape} and embedding {E.shape} must be 2-D "
                                    "with the same number of columns")
    sq = np.einsum("ij,ij->i", E, E)
    sq_pts = np.einsum("ij,ij->i", P, P)
    D2 = P @ E.T
    D2 *= -2.0
    D2 += sq_pts[:, None]
    D2 += sq[None, :]
    np.maximum(D2, 0.0, out=D2)
    return D2 if squared else np.sqrt(D2, out=D2)


def spectral_distances(evals, evecs, sources, *, kind: str, t: float | None = None,
                       squared: bool = False) -> np.ndarray:
    """Spectral distances from one or several source vertices to every vertex.

    Args:
        evals: (K,) eigenvalues, evecs: (n, K) M-orthonormal eigenvectors of one mesh.
        sources: a vertex index, or (s,) vertex indices.
        kind: "diffusion", "commute" or "biharmonic" (weights in the module docstring).
        t: diffusion time (default :func:`default_diffusion_time` of ``evals``); diffusion only.
        squared: return d² instead of d.

    Returns:
        (n,) for a scalar source, else (s, n) float64: row j holds d(sources[j], ·).
    """
    evals, evecs = _check_spectrum(evals, evecs)
    src, scalar = _check_sources(sources, evecs.shape[0])
    E = evecs * np.sqrt(distance_weights(evals, kind, t=t))
    D = embedded_distances(E, E[src], squared=True)
    D[np.arange(src.size), src] = 0.0  # exactly, whatever the rounding of the expansion
    if not squared:
        np.sqrt(D, out=D)
    return D[0] if scalar else D


def diffusion_distances(evals, evecs, sources, *, t: float | None = None,
                        squared: bool = False) -> np.ndarray:
    """Diffusion distance d_t(x, y)² = Σ_k e^{−2tλ_k} (φ_k(x) − φ_k(y))² (see
    :func:`spectral_distances` for the arguments and shapes)."""
    return spectral_distances(evals, evecs, sources, kind="diffusion", t=t, squared=squared)


def commute_time_distances(evals, evecs, sources, *, squared: bool = False) -> np.ndarray:
    """Commute-time distance d(x, y)² = Σ_{λ_k > 0} (φ_k(x) − φ_k(y))² / λ_k (see
    :func:`spectral_distances`)."""
    return spectral_distances(evals, evecs, sources, kind="commute", squared=squared)


def biharmonic_distances(evals, evecs, sources, *, squared: bool = False) -> np.ndarray:
    """Biharmonic distance d(x, y)² = Σ_{λ_k > 0} (φ_k(x) − φ_k(y))² / λ_k² (see
    :func:`spectral_distances`)."""
    return spectral_distances(evals, evecs, sources, kind="biharmonic", squared=squared)


# ---------------------------------------------------------------------------------------------
# heat kernel signature


def _check_times(evals: np.ndarray, times, n_times: int) -> np.ndarray:
    if times is None:
        return hks_times(evals, n_times)
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if times.ndim != 1 or times.size == 0 or not np.isfinite(times).all() or (times <= 0).any():
        raise SpectralDistanceError("times must be a non-empty 1-D array of positive numbers")
    return times


def heat_kernel_signature(evals, evecs, *, times=None, n_times: int = 100,
                          vertices=None) -> np.ndarray:
    """HKS(x, t) = Σ_k e^{−tλ_k} φ_k(x)² at every vertex, or at the given ones.

    Args:
        evals: (K,) eigenvalues, evecs: (n, K) M-orthonormal eigenvectors.
        times: (T,) positive times, or a single time; default :func:`hks_times` (``n_times``).
        n_times: number of automatic times (ignored when ``times`` is given).
        vertices: None (all n vertices) or (s,) vertex indices.

    Returns:
        (n, T) or (s, T) float64; column j is time ``times[j]``.
    """
    evals, evecs = _check_spectrum(evals, evecs)
    times = _check_times(evals, times, n_times)
    rows = evecs if vertices is None else evecs[_check_sources(vertices, evecs.shape[0])[0]]
    return (rows * rows) @ np.exp(-np.outer(np.maximum(evals, 0.0), times))
