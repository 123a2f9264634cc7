"""Product Manifold Filter: bijective matching of two equal-size shapes (Vestner et al. 2017).

For shapes with the same number n of vertices, the PMF seeks a permutation. It filters the
current matching with a kernel on the product manifold and re-projects onto permutations:

    S_t = K2_t Π K1_t,        Π ← argmax_{permutations P} ⟨P, S_t⟩  (linear assignment),

with Π the (n × n) matrix of p2p_21 (Π[i, p2p_21[i]] = 1) and K_t heat kernels at decreasing
times t (broad filtering first, sharp last). The heat kernels are built from the eigenpairs
in the mass-symmetrised frame Ψ = M^{1/2} Φ, which is Euclidean-orthonormal (Φ being
M-orthonormal, Φᵀ M Φ = I):

    K_t = Ψ diag(exp(−t λ)) Ψᵀ = M^{1/2} H_t M^{1/2},   H_t(x, y) = Σ_j e^{−tλ_j} φ_j(x) φ_j(y),

so each vertex counts with its area and K_t is a symmetric PSD operator with eigenvalues
≤ 1. It is never formed: S_t = Ψ2 D2 (Ψ2ᵀ Π Ψ1) D1 Ψ1ᵀ costs one (n × k)(k × n) product.

Properties (why this form): f_t(Π) = ⟨Π, K2_t Π K1_t⟩ is a convex quadratic of Π (K1, K2 PSD), and
the assignment step maximises its linearisation at the current Π, so at a fixed t the score
f_t never decreases; for an isometric permuted copy K2 = P K1 Pᵀ and the true permutation is a
fixed point (S = P K1², and a PSD Gram matrix's trace dominates every permuted diagonal sum).
The score matrix is dense (n × n) and the assignment is O(n³): hence the size limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from matching.conversions import p2p_to_fmap
from matching.descriptors import hks
from matching.errors import MatchingError
from matching.validation import (
    check_count,
    check_eigenpairs,
    check_point_map,
)

MAX_PMF_VERTICES = 3000
"""Largest n accepted: the dense (n × n) score matrix and the O(n³) assignment."""


@dataclass(frozen=True)
class PMFResult:
    """Outcome of :func:`pmf`.

    Attributes:
        p2p_21: (n,) int64 bijective point map (a permutation of 0..n−1): vertex i of shape 2
            ↔ vertex p2p_21[i] of shape 1.
        fmap_12: (k, k) functional map of that point map, Φ2ᵀ M2 Φ1[p2p_21].
        scores: (n_iterations,) f_t(Π_t) = ⟨Π_t, K2_t Π_t K1_t⟩ after each assignment, at
            that iteration's time t (non-decreasing while t stays constant).
        times: (n_iterations,) the diffusion times used.
        n_iterations: assignments performed.
    """

    p2p_21: np.ndarray
    fmap_12: np.ndarray
    scores: np.ndarray
    times: np.ndarray
    n_iterations: int


def default_time_schedule(evals1: np.ndarray, evals2: np.ndarray, n_iter: int) -> np.ndarray:
    """Geometrically decreasing times from 3/λ to 0.3/λ, λ = the largest eigenvalue used.

    At t = 3/λ_k the top basis functions are damped by e⁻³ (a broad first filter); at
    t = 0.3/λ_k by e^−0.3 only, so the last filters are about as sharp as k eigenpairs allow.
    For unit-area shapes λ_k ≈ 4πk (Weyl). Chosen on spot.obj (2,930 vertices) against a
    jittered, permuted copy from the HKS initialisation: broader starts (10/λ, 30/λ) were no
    more accurate and made the assignments 2–5× slower (flat score matrices are the hard case
    for the assignment solver).
    """
    lam = float(max(evals1[-1], evals2[-1]))
    if not lam > 0:
        raise MatchingError("the largest eigenvalue must be positive to set diffusion times")
    return np.geomspace(3.0 / lam, 0.3 / lam, n_iter)


def scaled_hks(evals: np.ndarray, evecs: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Scaled HKS (n, len(times)): Σ_j e^{−tλ_j} φ_j(x)² / Σ_j e^{−tλ_j} per time t.

    :func:`matching.descriptors.hks` divided by the heat trace Σ_j e^{−tλ_j}, so that every
    time has the same scale (Sun et al. 2009). ``evals`` (k,) >= 0, ``evecs`` (n, k)
    M-orthonormal, ``times`` (T,) > 0.
    """
    heat_trace = np.exp(-np.outer(evals, times)).sum(axis=0)  # (T,)
    return hks(evals, evecs, times=times) / heat_trace


def hks_assignment(evals1: np.ndarray, evecs1: np.ndarray, evals2: np.ndarray,
                   evecs2: np.ndarray, *, n_times: int = 16) -> np.ndarray:
    """Bijective p2p_21 minimising Σ_i ‖hks2(i) − hks1(p2p[i])‖² (log-scaled HKS, LAP).

    The default PMF initialisation: needs no prior map, exact for isometric copies whose HKS
    separate the vertices (no intrinsic symmetry).
    """
    lam = float(max(evals1[-1], evals2[-1]))
    lam0 = float(min(evals1[evals1 > 1e-12 * lam].min(), evals2[evals2 > 1e-12 * lam].min()))
    times = np.geomspace(4.0 / lam0, 1.0 / lam, n_times)
    # Log scale so every time counts comparably (HKS values span orders of magnitude).
    h1 = np.log(scaled_hks(evals1, evecs1, times))
    h2 = np.log(scaled_hks(evals2, evecs2, times))
    cost = (np.einsum("ij,ij->i", h2, h2)[:, None] - 2.0 * h2 @ h1.T
            + np.einsum("ij,ij->i", h1, h1)[None, :])
    _, cols = linear_sum_assignment(cost)
    return cols.astype(np.int64)


def pmf(evals1: np.ndarray, evecs1: np.ndarray, mass1: np.ndarray, evals2: np.ndarray,
        evecs2: np.ndarray, mass2: np.ndarray, *, p2p_init_21: np.ndarray | None = None,
        n_iter: int = 6, t_schedule: np.ndarray | None = None,
        k: int | None = None) -> PMFResult:
    """Bijective map between two equal-size shapes by the Product Manifold Filter.

    Args:
        evals1: (≥k,) ascending eigenvalues; evecs1: (n, ≥k) M1-orthonormal eigenvectors
            (Φ1ᵀ M1 Φ1 = I); mass1: (n,) lumped masses of shape 1. Likewise for shape 2, with
            the same n.
        p2p_init_21: (n,) initial point map (need not be bijective); default
            :func:`hks_assignment`.
        n_iter: number of iterations of the default schedule (ignored with ``t_schedule``).
        t_schedule: diffusion times, one per iteration (normally decreasing); default
            :func:`default_time_schedule`.
        k: eigenpairs used in the kernels (default: all columns both shapes have). Keep whole
            eigenspaces (do not cut a repeated eigenvalue) for the kernel to be basis-free.

    Returns:
        :class:`PMFResult` (bijective p2p_21, its fmap, per-iteration scores and times).

    Raises:
        MatchingError: n1 ≠ n2, n > MAX_PMF_VERTICES, shape mismatches, NaNs, negative
            eigenvalues, k larger than the eigenpairs given, bad times or initial map.
    """
    n1 = np.shape(evecs1)[0] if np.ndim(evecs1) == 2 else None
    n2 = np.shape(evecs2)[0] if np.ndim(evecs2) == 2 else None
    if n1 is None or n2 is None:
        raise MatchingError("evecs1 and evecs2 must be (n, k) arrays")
    if n1 != n2:
        raise MatchingError(f"the PMF needs shapes of equal size, got {n1} and {n2} vertices")
    if n1 > MAX_PMF_VERTICES:
        raise MatchingError(f"the PMF builds dense {n1} × {n1} score matrices; at most "
                            f"{MAX_PMF_VERTICES} vertices are supported (use coarse proxies)")
    available = min(np.shape(evecs1)[1], np.shape(evecs2)[1])
    k = available if k is None else check_count("k", k, 1)
    # Eigenvalues slightly below 0 (the null space's round-off) are clamped for the kernels.
    evals1, evecs1, mass1 = check_eigenpairs("1", evals1, evecs1, mass1, k=k, zero_tol=1e-8)
    evals2, evecs2, mass2 = check_eigenpairs("2", evals2, evecs2, mass2, k=k, zero_tol=1e-8)
    evals1, evals2 = np.maximum(evals1, 0.0), np.maximum(evals2, 0.0)

    if t_schedule is None:
        times = default_time_schedule(evals1, evals2, check_count("n_iter", n_iter, 1))
    else:
        times = np.asarray(t_schedule, dtype=np.float64).ravel()
        if times.size < 1 or not (np.isfinite(times).all() and (times > 0).all()):
            raise MatchingError("t_schedule must be a non-empty array of positive times")
    if p2p_init_21 is None:
        p2p = hks_assignment(evals1, evecs1, evals2, evecs2)
    else:
        p2p = check_point_map(p2p_init_21, n2, n1)

    psi1 = np.sqrt(mass1)[:, None] * evecs1
    psi2 = np.sqrt(mass2)[:, None] * evecs2
    scores = np.empty(times.size)
    for it, t in enumerate(times):
        d1, d2 = np.exp(-t * evals1), np.exp(-t * evals2)
        G = psi2.T @ psi1[p2p]                      # Ψ2ᵀ Π Ψ1, (k × k)
        S = (psi2 * d2) @ ((G * d1) @ psi1.T)       # K2 Π K1, (n × n)
        rows, p2p = linear_sum_assignment(S, maximize=True)
        del S
        p2p = p2p.astype(np.int64)
        G = psi2.T @ psi1[p2p]
        # f_t(Π) = tr(Πᵀ K2 Π K1) = ‖D2^{1/2} G D1^{1/2}‖²_F.
        scores[it] = float(np.sum(G * G * np.outer(d2, d1)))
    return PMFResult(p2p_21=p2p, fmap_12=p2p_to_fmap(p2p, evecs1, evecs2, mass2),
                     scores=scores, times=times, n_iterations=times.size)
