r"""BCICP-style refinement of a pair of point maps (Ren, Poulenard, Wonka, Ovsjanikov 2018).

"Continuous and Orientation-preserving Correspondences via Functional Maps" refines a map
between two shapes by alternating a spectral step, which keeps the two directions of the map
mutually consistent through their functional maps, with spatial repairs of the point maps that
the spectral step cannot express (holes in the coverage, discontinuities, small patches mapped
to the wrong place, local orientation flips); this is that scheme, implemented from the paper's
description (not from its code). Conventions (pyFM's): ``C_12`` is (k2 × k1) and maps
coefficients of functions on shape 1 to shape 2 in the M-orthonormal Laplacian eigenbases Φ1
(n1 × k1, Φ1ᵀ M1 Φ1 = I) and Φ2 (n2 × k2); ``p2p_21`` has length n2 and sends vertex i of shape
2 to vertex ``p2p_21[i]`` of shape 1, so that ``C_12 = Φ2ᵀ M2 Φ1[p2p_21]``; ``p2p_12`` (n1,) is
the other direction. :func:`bcicp_refine` runs step 0, the bidirectional spectral upsampling of
both maps from the initial size k to ``k_final``, then ``n_iter`` iterations at ``k_final`` of
step 1, the consistent functional maps (the orthogonal matrix nearest to (C_12 + C_21ᵀ) / 2 and
its transpose), step 2, the joint nearest neighbours of both maps (steps 0–2:
:mod:`matching.bcicp_spectral`), and step 3, the spatial repairs of each direction on dense
n × n geodesic matrices (:mod:`matching._bcicp_repair`; :func:`repair_point_maps` runs them
alone). The returned ``fmap_12`` / ``fmap_21`` are those of the final point maps
(``Φ2ᵀ M2 Φ1[p2p_21]`` and ``Φ1ᵀ M1 Φ2[p2p_12]``, of size ``k_final``, without the Procrustes
projection). The geodesic matrices and their squares take 4 · 8 n² bytes (about 130 MB at 2,000
vertices): BCICP is meant for proxies of a few hundred to ~2,000 vertices
(:data:`matching.geodesics.MAX_DENSE_VERTICES` is the hard limit, checked before any work). The
option and result types are in :mod:`matching.bcicp_types`; the measurements behind the scheme's
choices, and its timings, in docs/benchmarks.md ("BCICP on proxies").
"""

from __future__ import annotations

import time

import numpy as np

from matching._bcicp_repair import (
    _dominant_sign,
    _make_side,
    _repair_both,
    _repair_options,
    _Side,
)
from matching.bcicp_spectral import _upsample, consistent_fmaps, joint_nearest_neighbors
from matching.bcicp_types import BCICPIteration, BCICPOptions, BCICPResult, RepairResult
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.evaluation import bijectivity, coverage
from matching.geodesics import MAX_DENSE_VERTICES, geodesic_matrix
from matching.orientation import image_orientation
from matching.validation import (
    check_count,
    check_eigenpairs,
    check_fmap,
    check_mesh,
    check_point_map,
    check_weights,
)
from simplify.validation import options_or_default

__all__ = [
    "BCICPIteration",
    "BCICPOptions",
    "BCICPResult",
    "RepairResult",
    "bcicp_refine",
    "consistent_fmaps",
    "joint_nearest_neighbors",
    "repair_point_maps",
]


# ----------------------------------------------------------------------------- validation


def _check_meshes(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                  caller: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Both meshes as arrays (:func:`matching.validation.check_mesh`), then the size guard, before
    any other work (the geodesic matrices are the expensive part)."""
    V1, F1 = check_mesh(V1, F1, "mesh 1")
    V2, F2 = check_mesh(V2, F2, "mesh 2")
    for name, n in (("1", V1.shape[0]), ("2", V2.shape[0])):
        if n > MAX_DENSE_VERTICES:
            raise MatchingError(
                f"{caller}: mesh {name} has {n} vertices; BCICP needs dense n × n geodesic "
                f"matrices and is meant for proxies of a few hundred to ~2,000 vertices (at most "
                f"{MAX_DENSE_VERTICES}) — refine on simplified proxies "
                f"(simplify.simplify_mesh) and transfer the map to the full meshes")
    return V1, F1, V2, F2


def _check_geodesics(name: str, D: np.ndarray | None, n: int) -> np.ndarray | None:
    if D is None:
        return None
    D = np.asarray(D, dtype=np.float64)
    if D.shape != (n, n):
        raise MatchingError(f"geodesics{name} must be ({n}, {n}), got {D.shape}")
    if not np.isfinite(D).all() or (D < 0).any():
        raise MatchingError(f"geodesics{name} must be finite and non-negative (is the mesh "
                            f"connected?)")
    return D



# ----------------------------------------------------------------------------- main entry


def _geodesic_sides(V1, F1, mass1, D1, V2, F2, mass2, D2, method: str
                    ) -> tuple[_Side, _Side, float]:
    """Compute missing geodesic matrices, build the per-mesh data; returns (S1, S2, seconds)."""
    t0 = time.perf_counter()
    if D1 is None:
        D1 = geodesic_matrix(V1, F1, method=method)
    if D2 is None:
        D2 = geodesic_matrix(V2, F2, method=method)
    for name, D in (("1", D1), ("2", D2)):
        if not np.isfinite(D).all():
            raise MatchingError(f"the geodesic matrix of mesh {name} is not finite (is the mesh "
                                f"connected?)")
    seconds = time.perf_counter() - t0
    return _make_side(V1, F1, D1, mass1), _make_side(V2, F2, D2, mass2), seconds


def repair_point_maps(V1: np.ndarray, F1: np.ndarray, mass1: np.ndarray, V2: np.ndarray,
                      F2: np.ndarray, mass2: np.ndarray, *, p2p_21: np.ndarray,
                      p2p_12: np.ndarray, n_rounds: int = 1,
                      geodesics1: np.ndarray | None = None,
                      geodesics2: np.ndarray | None = None, geodesic_method: str = "heat",
                      orientation: bool = True, continuity_threshold: float = 3.0,
                      max_component_fraction: float = 0.2, coverage_radius: float = 2.0,
                      coverage_slack: float = 1.0, coverage_rounds: int = 8,
                      coverage_weight: float = 1.0, orientation_weight: float = 2.0,
                      inverse_weight: float = 0.5) -> RepairResult:
    """The spatial repairs of BCICP alone (step 3, :mod:`matching._bcicp_repair`), no spectral
    step.

    Args:
        V1, F1, mass1: shape 1, (n1, 3), (f1, 3), (n1,) lumped mass. V2, F2, mass2: shape 2.
        p2p_21: (n2,) map 2 → 1. p2p_12: (n1,) map 1 → 2.
        n_rounds: repair passes over both directions.
        Other options: as in :func:`bcicp_refine`.

    Returns:
        :class:`RepairResult`.
    """
    V1, F1, V2, F2 = _check_meshes(V1, F1, V2, F2, "repair_point_maps")
    n1, n2 = V1.shape[0], V2.shape[0]
    mass1 = check_weights("mass1", mass1, n1)
    mass2 = check_weights("mass2", mass2, n2)
    p2p_21 = check_point_map(p2p_21, n2, n1).copy()
    p2p_12 = check_point_map(p2p_12, n1, n2).copy()
    n_rounds = check_count("n_rounds", n_rounds, 0)
    opts = _repair_options(orientation, continuity_threshold, max_component_fraction,
                           coverage_radius, coverage_slack, coverage_rounds, coverage_weight,
                           orientation_weight, inverse_weight)
    D1 = _check_geodesics("1", geodesics1, n1)
    D2 = _check_geodesics("2", geodesics2, n2)
    S1, S2, _ = _geodesic_sides(V1, F1, mass1, D1, V2, F2, mass2, D2, geodesic_method)
    totals = np.zeros(3, dtype=np.int64)
    for _ in range(n_rounds):
        p2p_21, p2p_12, counts = _repair_both(p2p_21, p2p_12, S1, S2, opts)
        totals += counts
    return RepairResult(p2p_21=p2p_21, p2p_12=p2p_12, n_continuity_repaired=int(totals[0]),
                        n_orientation_repaired=int(totals[1]),
                        n_coverage_repaired=int(totals[2]))



def bcicp_refine(V1: np.ndarray, F1: np.ndarray, evals1: np.ndarray, evecs1: np.ndarray,
                 mass1: np.ndarray, V2: np.ndarray, F2: np.ndarray, evals2: np.ndarray,
                 evecs2: np.ndarray, mass2: np.ndarray, *,
                 fmap_12: np.ndarray | None = None, fmap_21: np.ndarray | None = None,
                 p2p_21: np.ndarray | None = None, p2p_12: np.ndarray | None = None,
                 geodesics1: np.ndarray | None = None, geodesics2: np.ndarray | None = None,
                 options: BCICPOptions | None = None, progress: bool = False) -> BCICPResult:
    """Refine a map between two small meshes with BCICP (see the module docstring).

    Args:
        V1, F1: shape 1, (n1, 3) and (f1, 3). V2, F2: shape 2. Consistently oriented, connected
            manifold meshes of at most :data:`~matching.geodesics.MAX_DENSE_VERTICES` vertices
            (BCICP is meant for proxies of a few hundred to ~2,000 vertices); typically at unit
            area.
        evals1, evecs1, mass1: (K1,), (n1, K1) Φ1 M1-orthonormal (Φ1ᵀ M1 Φ1 = I), (n1,) lumped
            mass; likewise for shape 2. The eigenvalues are only validated (the refinement
            works with the eigenvectors), for a signature shared with the other refiners.
        fmap_12: (k2, k1) initial C_12. Needed unless ``p2p_21`` is given.
        fmap_21: (k1, k2) initial C_21; default C_12ᵀ (the inverse of an orthogonal map).
        p2p_21: (n2,) initial map 2 → 1; default ``fmap_to_p2p(C_12)`` (pyFM's nearest
            neighbours of Φ2 among the rows of Φ1 C_12ᵀ). When given, ``fmap_12`` is optional.
        p2p_12: (n1,) initial map 1 → 2; default ``fmap_to_p2p(C_21)``, with C_21 as above or,
            without fmaps, C_12ᵀ of the fmap of ``p2p_21``.
        geodesics1, geodesics2: optional precomputed dense (n, n) geodesic matrices, in the units
            of V; computed with :func:`matching.geodesics.geodesic_matrix` otherwise.
        options: :class:`BCICPOptions` (the defaults when None).
        progress: show a tqdm progress bar over the iterations.

    Returns:
        :class:`BCICPResult`.

    Raises:
        MatchingError: malformed inputs, or a mesh above MAX_DENSE_VERTICES vertices (checked
        before any computation); also what :func:`~matching.geodesics.geodesic_matrix` raises.
    """
    t_start = time.perf_counter()
    o = options_or_default(options, BCICPOptions, "options", error=MatchingError)
    V1, F1, V2, F2 = _check_meshes(V1, F1, V2, F2, "bcicp_refine")
    n1, n2 = V1.shape[0], V2.shape[0]
    _, evecs1, mass1 = check_eigenpairs("1", evals1, evecs1, mass1, n=n1)
    _, evecs2, mass2 = check_eigenpairs("2", evals2, evecs2, mass2, n=n2)
    n_iter = check_count("n_iter", o.n_iter, 0)
    opts = _repair_options(o.orientation, o.continuity_threshold, o.max_component_fraction,
                           o.coverage_radius, o.coverage_slack, o.coverage_rounds,
                           o.coverage_weight, o.orientation_weight, o.inverse_weight)
    fmap_12, fmap_21, k1, k2, k_final, upsample_step = _basis_sizes(fmap_12, fmap_21, p2p_21,
                                                                    o, evecs1, evecs2)
    Phi1 = np.ascontiguousarray(evecs1[:, :k1])
    Phi2 = np.ascontiguousarray(evecs2[:, :k2])
    p2p_21, p2p_12, D1, D2 = _check_maps(p2p_21, p2p_12, geodesics1, geodesics2, n1, n2)

    # Geodesics (the expensive setup), then per-mesh data and the initial maps.
    S1, S2, t_geo = _geodesic_sides(V1, F1, mass1, D1, V2, F2, mass2, D2, o.geodesic_method)
    p2p_21, p2p_12 = _initial_maps(fmap_12, fmap_21, p2p_21, p2p_12, Phi1, Phi2, mass2, k1, k2)
    t_setup = time.perf_counter() - t_start - t_geo

    history = [_iteration_stats(0, p2p_21, p2p_12, S1, S2, 0.0, (0, 0, 0))]
    # 0: bidirectional spectral upsampling k → k_final (no-op when k_final == k).
    p2p_21, p2p_12, Phi1, Phi2, upsampled, t_up = _upsampling_step(
        p2p_21, p2p_12, Phi1, Phi2, evecs1, evecs2, mass1, mass2, k1, k_final, upsample_step,
        S1, S2)
    # 1–3, n_iter times at k_final.
    p2p_21, p2p_12, t_iter = _iterations(p2p_21, p2p_12, Phi1, Phi2, mass1, mass2, S1, S2, opts,
                                         n_iter, progress, history)

    timings = {"geodesics": t_geo, "setup": t_setup, "upsampling": t_up,
               "iterations": t_iter, "total": time.perf_counter() - t_start}
    return BCICPResult(fmap_12=p2p_to_fmap(p2p_21, Phi1, Phi2, mass2),
                       fmap_21=p2p_to_fmap(p2p_12, Phi2, Phi1, mass1),
                       p2p_21=p2p_21, p2p_12=p2p_12, history=history, timings=timings,
                       upsampled=upsampled)


# ----------------------------------------------------------------------------- its steps


def _basis_sizes(fmap_12: np.ndarray | None, fmap_21: np.ndarray | None,
                 p2p_21: np.ndarray | None, o: BCICPOptions, evecs1: np.ndarray,
                 evecs2: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, int, int,
                                              int, int]:
    """The initial fmaps, checked, and the sizes the refinement runs at:
    ``(fmap_12, fmap_21, k1, k2, k_final, upsample_step)``."""
    k, k_final, upsample_step = o.k, o.k_final, o.upsample_step
    if fmap_12 is None and p2p_21 is None:
        raise MatchingError("bcicp_refine needs an initial fmap_12 or an initial p2p_21")

    # Basis sizes.
    if fmap_12 is not None:
        fmap_12 = check_fmap(fmap_12)
        k2, k1 = fmap_12.shape
        if fmap_21 is not None:
            fmap_21 = check_fmap(fmap_21, name="fmap_21", shape=(k1, k2))
    else:
        k2 = k1 = min(evecs1.shape[1], evecs2.shape[1])
    if k is not None:
        k = check_count("k", k, 1)
        if k > min(k1, k2):
            raise MatchingError(f"k = {k} exceeds the initial functional map's size "
                                f"({k2}, {k1}) or the number of eigenvectors")
        k1 = k2 = int(k)
    if k1 > evecs1.shape[1] or k2 > evecs2.shape[1]:
        raise MatchingError(f"the refinement needs {k1} eigenvectors on shape 1 and {k2} on "
                            f"shape 2, got {evecs1.shape[1]} and {evecs2.shape[1]}")
    upsample_step = check_count("upsample_step", upsample_step, 1)
    if k1 != k2:
        # A rectangular initial map is refined at its own size (no upsampling).
        if k_final is not None:
            raise MatchingError(f"upsampling to k_final = {k_final} needs a square initial "
                                f"map, got ({k2}, {k1}); pass k to truncate it")
        k_final = k1
    elif k_final is None:
        k_final = min(evecs1.shape[1], evecs2.shape[1])
    else:
        k_final = check_count("k_final", k_final, k1, min(evecs1.shape[1], evecs2.shape[1]))
    return fmap_12, fmap_21, k1, k2, k_final, upsample_step


def _check_maps(p2p_21: np.ndarray | None, p2p_12: np.ndarray | None,
                geodesics1: np.ndarray | None, geodesics2: np.ndarray | None, n1: int, n2: int
                ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None,
                           np.ndarray | None]:
    """The optional initial point maps (copied) and geodesic matrices, checked."""
    if p2p_21 is not None:
        p2p_21 = check_point_map(p2p_21, n2, n1).copy()
    if p2p_12 is not None:
        p2p_12 = check_point_map(p2p_12, n1, n2).copy()
    D1 = _check_geodesics("1", geodesics1, n1)
    D2 = _check_geodesics("2", geodesics2, n2)
    return p2p_21, p2p_12, D1, D2


def _initial_maps(fmap_12: np.ndarray | None, fmap_21: np.ndarray | None,
                  p2p_21: np.ndarray | None, p2p_12: np.ndarray | None, Phi1: np.ndarray,
                  Phi2: np.ndarray, mass2: np.ndarray, k1: int, k2: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(p2p_21, p2p_12)``: the maps given, or those read off the initial fmaps (C_21 defaults
    to C_12ᵀ; without fmaps, C_12 is the fmap of ``p2p_21``)."""
    if fmap_12 is not None:
        C12 = fmap_12[:k2, :k1]
        C21 = fmap_21[:k1, :k2] if fmap_21 is not None else C12.T
    else:
        C12 = p2p_to_fmap(p2p_21, Phi1, Phi2, mass2)
        C21 = C12.T
    if p2p_21 is None:
        p2p_21 = fmap_to_p2p(C12, Phi1, Phi2)
    if p2p_12 is None:
        p2p_12 = fmap_to_p2p(C21, Phi2, Phi1)
    return p2p_21, p2p_12


def _upsampling_step(p2p_21: np.ndarray, p2p_12: np.ndarray, Phi1: np.ndarray, Phi2: np.ndarray,
                     evecs1: np.ndarray, evecs2: np.ndarray, mass1: np.ndarray,
                     mass2: np.ndarray, k1: int, k_final: int, upsample_step: int, S1: _Side,
                     S2: _Side) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                         BCICPIteration | None, float]:
    """Step 0 (:func:`matching.bcicp_spectral._upsample`) when ``k_final > k1``: returns the maps,
    the bases ``Phi1``, ``Phi2`` at ``k_final``, the statistics after it (None when nothing was
    upsampled) and its seconds."""
    t_up = time.perf_counter()
    if k_final > k1:
        p2p_21, p2p_12 = _upsample(p2p_21, p2p_12, evecs1, evecs2, mass1, mass2, k1, k_final,
                                   upsample_step)
        k1 = k2 = k_final
        Phi1 = np.ascontiguousarray(evecs1[:, :k1])
        Phi2 = np.ascontiguousarray(evecs2[:, :k2])
        upsampled = _iteration_stats(0, p2p_21, p2p_12, S1, S2, time.perf_counter() - t_up,
                                     (0, 0, 0))
    else:
        upsampled = None
    t_up = time.perf_counter() - t_up
    return p2p_21, p2p_12, Phi1, Phi2, upsampled, t_up


def _iterations(p2p_21: np.ndarray, p2p_12: np.ndarray, Phi1: np.ndarray, Phi2: np.ndarray,
                mass1: np.ndarray, mass2: np.ndarray, S1: _Side, S2: _Side, opts: dict,
                n_iter: int, progress: bool, history: list[BCICPIteration]
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Steps 1–3, ``n_iter`` times; appends each iteration's statistics to ``history``. Returns
    the maps and the seconds."""
    iterator = range(1, n_iter + 1)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="bcicp", unit="it")
    t_iter = time.perf_counter()
    for it in iterator:
        t0 = time.perf_counter()
        # 1–2: consistent functional maps, joint nearest neighbours.
        C12 = p2p_to_fmap(p2p_21, Phi1, Phi2, mass2)
        C21 = p2p_to_fmap(p2p_12, Phi2, Phi1, mass1)
        C12, C21 = consistent_fmaps(C12, C21)
        p2p_21, p2p_12 = joint_nearest_neighbors(C12, C21, Phi1, Phi2)
        # 3: spatial repairs of each direction, each using the other as its inverse.
        p2p_21, p2p_12, counts = _repair_both(p2p_21, p2p_12, S1, S2, opts)
        history.append(_iteration_stats(it, p2p_21, p2p_12, S1, S2,
                                        time.perf_counter() - t0, counts))
    t_iter = time.perf_counter() - t_iter
    return p2p_21, p2p_12, t_iter


def _iteration_stats(it: int, p2p_21: np.ndarray, p2p_12: np.ndarray, S1: _Side, S2: _Side,
                     seconds: float, counts: tuple[int, int, int]) -> BCICPIteration:
    n1, n2 = S1.n, S2.n
    rt1 = p2p_21[p2p_12]
    rt2 = p2p_12[p2p_21]
    err = 0.5 * (S1.D[np.arange(n1), rt1].mean() / np.sqrt(S1.area)
                 + S2.D[np.arange(n2), rt2].mean() / np.sqrt(S2.area))
    flip = 0.5 * (_flip_fraction(p2p_12, S1, S2) + _flip_fraction(p2p_21, S2, S1))
    return BCICPIteration(
        iteration=it, coverage_12=coverage(p2p_12, n2), coverage_21=coverage(p2p_21, n1),
        # mean of the two one-sided round-trip fractions (shape 1's, then shape 2's)
        bijectivity=0.5 * (bijectivity(p2p_12, p2p_21) + bijectivity(p2p_21, p2p_12)),
        roundtrip_error=float(err), flipped_fraction=flip,
        n_continuity_repaired=int(counts[0]), n_orientation_repaired=int(counts[1]),
        n_coverage_repaired=int(counts[2]), seconds=seconds)


def _flip_fraction(p2p: np.ndarray, src: _Side, tgt: _Side) -> float:
    orient = image_orientation(tgt.V, tgt.normals, src.F, p2p)
    return float(np.mean(_dominant_sign(orient) * orient < 0))

