"""``match_meshes``: direct (non-hierarchical) functional-map matching of two meshes.

This is the baseline the hierarchical pipeline must beat, and the building block it runs on the
proxies. Conventions: C_12 is (k2 × k1), maps coefficients on shape 1 to shape 2 in
M-orthonormal eigenbases; p2p_21 gives, for each vertex of shape 2, a vertex of shape 1.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from matching.bcicp import BCICPOptions, bcicp_refine
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.descriptors import descriptors
from matching.errors import MatchingError
from matching.fmap_solve import (
    DescriptorTerms,
    check_terms,
    descriptor_terms,
    fit_fmap,
    fit_fmap_from_terms,
)
from matching.icp import icp_refine
from matching.knn import check_precision
from matching.orientation_search import SEARCH_K, OrientationSearch, search_orientation
from matching.pmf import pmf
from matching.spectrum import Spectrum, check_spectrum, mesh_spectrum
from matching.validation import (
    blas_threads,
    check_count,
    check_fmap,
    check_indices,
    check_matrix,
    check_mesh,
    check_point_map,
)
from matching.zoomout import farthest_point_sampling, voronoi_masses, zoomout
from simplify.errors import Fix
from simplify.operators import normalize_area
from simplify.validation import validate_mesh

REFINEMENTS = ("zoomout", "icp", "bcicp", "pmf", "none")


@dataclass(frozen=True)
class MatchResult:
    """A correspondence between shape 1 and shape 2.

    Attributes:
        fmap_12: (k2, k1) refined functional map C_12.
        p2p_21: (n2,) for each vertex of shape 2 a vertex of shape 1.
        fmap_init: (k_init, k_init) the map estimated from descriptors before refinement.
        refine: the refinement used.
        timings: seconds per stage ("eigensolve", "descriptors", "init", "refine", "total").
        p2p_12: (n1,) the reverse point map when the refinement provides one (BCICP), else None.
        orientation: the orientation search's record (with ``symmetry1``), else None.
    """

    fmap_12: np.ndarray
    p2p_21: np.ndarray
    fmap_init: np.ndarray
    refine: str
    timings: dict[str, float] = field(default_factory=dict)
    p2p_12: np.ndarray | None = None
    orientation: OrientationSearch | None = None


def fit_initial_map(V1: np.ndarray, F1: np.ndarray, spectrum1: Spectrum, V2: np.ndarray,
                    F2: np.ndarray, spectrum2: Spectrum, *, k_init: int = 20,
                    descriptor: str = "wks", n_descr: int = 100, subsample: int = 5,
                    orientation: bool = True, descriptors1: np.ndarray | None = None,
                    descriptors2: np.ndarray | None = None,
                    terms: tuple[DescriptorTerms, DescriptorTerms] | None = None
                    ) -> tuple[np.ndarray, dict[str, float]]:
    """The descriptor-based initial map of :func:`match_meshes`, on its own.

    Descriptors (unless given) → C_12 of size ``k_init`` × ``k_init`` by L-BFGS-B over
    descriptor preservation, Laplacian and descriptor commutativity and, with ``orientation``,
    the orientation-preserving term (:func:`matching.fmap_solve.fit_fmap`). With ``terms``
    the per-shape part of that energy is taken as given (:func:`initial_map_terms`, e.g.
    computed once per shape) and the fit is the same, bit for bit.

    Args:
        V1, F1, V2, F2: validated meshes (:func:`simplify.validate_mesh`; only array-level
            checks here), in any units (scaled to unit area here, for the orientation term's
            normals and gradients).
        spectrum1, spectrum2: their unit-area :class:`Spectrum` (≥ k_init pairs).
        k_init, descriptor, n_descr, subsample, orientation, descriptors1, descriptors2: as in
            :func:`match_meshes`.
        terms: ``(initial_map_terms(V1, F1, spectrum1, ...), initial_map_terms(V2, ...))``
            with the same k_init and orientation (both checked); the descriptors are then not
            recomputed (timing "descriptors" is 0) and ``descriptor``, ``n_descr`` and
            ``subsample`` are not used — the terms hold the descriptors they were computed
            with, which is the caller's responsibility.

    Returns:
        ``(C_12 (k_init, k_init), timings)`` with timings "descriptors" and "init" (seconds).
    """
    V1, F1 = check_mesh(V1, F1, "shape 1")
    V2, F2 = check_mesh(V2, F2, "shape 2")
    k_init = check_count("k_init", k_init, 2)
    spectrum1 = check_spectrum("spectrum1", spectrum1, V1.shape[0], k_init)
    spectrum2 = check_spectrum("spectrum2", spectrum2, V2.shape[0], k_init)
    if terms is not None:
        if descriptors1 is not None or descriptors2 is not None:
            raise MatchingError("pass descriptors or terms, not both")
        if not isinstance(terms, (tuple, list)) or len(terms) != 2:
            raise MatchingError("terms must be a pair (terms of shape 1, terms of shape 2)")
        for name, t in zip(("terms[0]", "terms[1]"), terms, strict=True):
            if check_terms(name, t).k != k_init:
                raise MatchingError(f"{name} must be the DescriptorTerms of k_init = {k_init} "
                                    "(initial_map_terms)")
            if (t.orientation is not None) != bool(orientation):
                raise MatchingError(f"{name} was computed with orientation="
                                    f"{t.orientation is not None}, the fit asks for "
                                    f"{bool(orientation)}")
        t0 = time.perf_counter()
        fit = fit_fmap_from_terms(terms[0], terms[1], spectrum1.evals, spectrum1.evecs,
                                  spectrum1.mass, spectrum2.evals, spectrum2.evecs,
                                  spectrum2.mass, w_orient=None if orientation else 0.0)
        return fit.fmap_12, {"descriptors": 0.0, "init": time.perf_counter() - t0}
    fmap_12, _, timings = _initial_map(
        normalize_area(V1, F1)[0], F1, spectrum1, normalize_area(V2, F2)[0], F2, spectrum2,
        k_init=k_init, descriptor=descriptor, n_descr=n_descr, subsample=subsample,
        orientation=orientation, given=(descriptors1, descriptors2))
    return fmap_12, timings


def initial_map_terms(V: np.ndarray, F: np.ndarray, spectrum: Spectrum, *, k_init: int = 20,
                      descriptor: str = "wks", n_descr: int = 100, subsample: int = 5,
                      orientation: bool = True, threads: int | None = 1) -> DescriptorTerms:
    """The per-shape part of :func:`fit_initial_map`'s energy for one shape: its descriptors
    (as :func:`fit_initial_map` computes them) turned into :class:`DescriptorTerms` at size
    ``k_init`` (coefficients, multiplicative and, with ``orientation``, orientation operators
    on the unit-area mesh). Compute it once per shape and pass pairs of it as
    ``fit_initial_map(..., terms=)``: the fit is then the one without terms bit for bit when
    both run with the same number of BLAS threads (``threads``, 1 by default as in
    :func:`matching.fmap_solve.fit_fmap`; None leaves the caller's limit).
    """
    V, F = check_mesh(V, F, "shape")
    k_init = check_count("k_init", k_init, 2)
    spectrum = check_spectrum("spectrum", spectrum, V.shape[0], k_init)
    with blas_threads(threads):
        d = descriptors(spectrum.evals, spectrum.evecs, spectrum.mass, kind=descriptor,
                        n_descr=n_descr, subsample=subsample)
        mesh = (normalize_area(V, F)[0], F) if orientation else (None, None)
        return descriptor_terms(d, spectrum.evecs, spectrum.mass, k=k_init, V=mesh[0],
                                F=mesh[1])


def _initial_map(V1, F1, spectrum1, V2, F2, spectrum2, *, k_init, descriptor, n_descr,
                 subsample, orientation, given, reverse: bool = False
                 ) -> tuple[np.ndarray, np.ndarray | None, dict[str, float]]:
    """:func:`fit_initial_map` on checked spectra and unit-area meshes: (C_12, the reverse
    direction's C_21 fitted from the same descriptors when ``reverse`` else None, timings)."""
    n1, n2 = V1.shape[0], V2.shape[0]
    ev1, phi1, m1 = spectrum1.evals, spectrum1.evecs, spectrum1.mass
    ev2, phi2, m2 = spectrum2.evals, spectrum2.evecs, spectrum2.mass
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if given[0] is None and given[1] is None:
        d1 = descriptors(ev1, phi1, m1, kind=descriptor, n_descr=n_descr, subsample=subsample)
        d2 = descriptors(ev2, phi2, m2, kind=descriptor, n_descr=n_descr, subsample=subsample)
    elif given[0] is None or given[1] is None:
        raise MatchingError("pass both descriptors1 and descriptors2, or neither")
    else:
        d1 = check_matrix("descriptors1", given[0], n1)
        d2 = check_matrix("descriptors2", given[1], n2)
        if d1.shape[1] != d2.shape[1]:
            raise MatchingError(f"descriptors1 and descriptors2 have {d1.shape[1]} and "
                                f"{d2.shape[1]} columns; they must match")
    timings["descriptors"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    w_orient = None if orientation else 0.0
    mesh_kw = {"V1": V1, "F1": F1, "V2": V2, "F2": F2} if orientation else {}
    fit = fit_fmap(d1, d2, ev1, phi1, m1, ev2, phi2, m2, k1=k_init, k2=k_init,
                   w_orient=w_orient, **mesh_kw)
    fmap_21 = None
    if reverse:
        mesh_kw = {"V1": V2, "F1": F2, "V2": V1, "F2": F1} if orientation else {}
        fmap_21 = fit_fmap(d2, d1, ev2, phi2, m2, ev1, phi1, m1, k1=k_init, k2=k_init,
                           w_orient=w_orient, **mesh_kw).fmap_12
    timings["init"] = time.perf_counter() - t0
    return fit.fmap_12, fmap_21, timings


def match_meshes(
    V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray, *, refine: str = "zoomout",
    k: int = 100, k_init: int = 20, spectrum1: Spectrum | None = None,
    spectrum2: Spectrum | None = None, descriptor: str = "wks", n_descr: int = 100,
    subsample: int = 5, orientation: bool = True,
    zoomout_samples: int | tuple[np.ndarray, np.ndarray] | None = 2500, zoomout_step: int = 2,
    zoomout_final_iterations: int = 2, zoomout_search_precision: str = "single",
    descriptors1: np.ndarray | None = None, descriptors2: np.ndarray | None = None,
    fmap_init: np.ndarray | None = None, fmap_init_21: np.ndarray | None = None,
    p2p_init: np.ndarray | None = None, symmetry1: np.ndarray | None = None,
    symmetry2: np.ndarray | None = None, search_inits: Sequence[np.ndarray] = (),
    search_k: int | None = SEARCH_K, threads: int | None = 1,
    progress: bool = False) -> MatchResult:
    """Match shape 1 to shape 2 with functional maps.

    Pipeline: both meshes at unit area → K eigenpairs (the project's eigensolver, unless
    given) → WKS/HKS descriptors → C_12 of size ``k_init`` by least squares with Laplacian and
    descriptor commutativity and the orientation-preserving term (L-BFGS-B) → refinement:
    ``"zoomout"`` (spectral upsampling from ``k_init`` to ``k``), ``"icp"`` (at ``k_init``),
    ``"bcicp"`` (BCICP-style, proxies up to ~2,000 vertices), ``"pmf"`` (Product Manifold
    Filter, equal sizes only) or ``"none"``.

    Args:
        V1, F1: shape 1, (n1, 3) and (f1, 3). V2, F2: shape 2.
        refine: one of REFINEMENTS.
        k: eigenpairs used (ZoomOut's final size; BCICP/PMF's basis size).
        k_init: size of the descriptor-based initial map (20: larger inits flip more often).
        spectrum1, spectrum2: precomputed unit-area :class:`Spectrum` of each shape (≥ k pairs).
        descriptor: "wks" or "hks". n_descr, subsample: descriptor count and column stride.
        orientation: use the orientation-preserving term (prevents left/right flips).
        zoomout_samples: ZoomOut's accelerated variant (Melzi et al. 2019): the iterations run on
            this many farthest-point samples of each shape's spectral embedding, the final point
            map at full resolution; ``None`` (or meshes not larger) runs every step at full
            resolution; a pair ``(s1, s2)`` of vertex index arrays gives the samples explicitly.
        zoomout_final_iterations: extra full-resolution iterations at size k after the last
            step (``zoomout``'s ``final_iterations``, each one more n2 × n1 search; 2: they
            take back most of what the sampled steps cost).
        zoomout_search_precision: "single" or "double": arithmetic of ZoomOut's step searches
            (``zoomout``'s ``search_precision``; the returned map is always double precision).
        zoomout_step: ZoomOut's size increase per iteration (k_init → k). ``zoomout_samples=None,
            zoomout_step=1, zoomout_final_iterations=0`` is pyFM's algorithm, up to
            single-precision near-ties in the step searches.
        threads: BLAS threads for the whole call (threadpoolctl; ``None``: as set). One by
            default: more made these chains of mid-sized GEMMs slower.
        descriptors1, descriptors2: precomputed (n1, d) and (n2, d) descriptor matrices (e.g.
            from a cache); then ``descriptor``, ``n_descr`` and ``subsample`` are not used.
        fmap_init: a (k_init, k_init) initial C_12 to refine instead of :func:`fit_initial_map`'s
            (no descriptors computed; e.g. transported from other meshes).
        p2p_init: an (n2,) initial point map 2 → 1 to refine instead (not with ``fmap_init``):
            ``"bcicp"`` and ``"pmf"`` start from the point map itself, the other refinements
            from its (k_init × k_init) functional map (``fmap_init`` of the result);
            ``"none"`` returns it unchanged.
        symmetry1: (n1,) shape 1's intrinsic self-symmetry (vertex ↦ mirror vertex;
            :func:`matching.symmetry.self_symmetry`), or None. With it the orientation is
            searched (:mod:`matching.orientation_search`: the initial map and its compositions
            with it refined by ZoomOut, one chosen; ``refine`` starts from it, ``"zoomout"``'s
            result is the winner).
            ``MatchResult.orientation`` records the search.
        symmetry2: (n2,) shape 2's self-symmetry, or None (only with ``symmetry1``): the
            search then also tries, part by part, the parts where the chosen map does not
            commute with the two symmetries, and the reverse direction's search, whose initial
            map C_21 is fitted like the forward one or given as ``fmap_init_21``.
        fmap_init_21: the reverse direction's (k_init, k_init) initial C_21, with
            ``fmap_init`` (e.g. transported from other meshes as the forward one); without it
            and with ``fmap_init`` or ``p2p_init``, the search has no reverse candidate.
        search_inits: other square initial maps C_12 (each at most k × k, e.g. a smaller
            fit) that the orientation search also starts from (with ``symmetry1``).
        search_k: the size up to which the orientation search's candidates are refined by
            ZoomOut (:data:`matching.orientation_search.SEARCH_K`), clipped to [k_init, k]
            and raised to the largest of ``search_inits`` (None: k). Below k, their ZoomOuts
            stop there
            without final iterations; the chosen one is then continued to k, the rest of the
            same ZoomOut (``"zoomout"``; a chosen fitted map ends exactly as without the
            search), or its point map starts the other refinements.
        progress: progress bars where the refinement supports them.

    Returns:
        :class:`MatchResult`.
    """
    return _match(V1, F1, V2, F2, refine=refine, k=k, k_init=k_init, spectrum1=spectrum1,
                  spectrum2=spectrum2, descriptor=descriptor, n_descr=n_descr,
                  subsample=subsample, orientation=orientation, zoomout_samples=zoomout_samples,
                  zoomout_step=zoomout_step, zoomout_final_iterations=zoomout_final_iterations,
                  zoomout_search_precision=zoomout_search_precision,
                  given=(descriptors1, descriptors2), fmap_init=fmap_init,
                  fmap_init_21=fmap_init_21, p2p_init=p2p_init, symmetry1=symmetry1,
                  symmetry2=symmetry2, search_inits=search_inits, search_k=search_k,
                  threads=threads, progress=progress)


def _match(V1, F1, V2, F2, *, refine, k, k_init, spectrum1, spectrum2, descriptor, n_descr,
           subsample, orientation, zoomout_samples, zoomout_step, zoomout_final_iterations,
           zoomout_search_precision, given, fmap_init, fmap_init_21, p2p_init, symmetry1,
           symmetry2, search_inits, search_k, threads, progress) -> MatchResult:
    """:func:`match_meshes` (``given`` = (descriptors1, descriptors2)), within the BLAS thread
    limit ``threads``."""
    with blas_threads(threads):  # checks threads (a positive integer or None)
        t_start = time.perf_counter()
        _check_options(refine, k, k_init, zoomout_step, zoomout_final_iterations,
                       zoomout_search_precision, search_k)
        V1, F1 = validate_mesh(V1, F1)
        V2, F2 = validate_mesh(V2, F2)
        n1, n2 = V1.shape[0], V2.shape[0]
        if k >= min(n1, n2):
            raise MatchingError(f"k = {k} needs meshes with more than {k} vertices "
                                f"(got {n1} and {n2})")
        timings: dict[str, float] = {}

        t0 = time.perf_counter()
        V1, spectrum1 = _unit_spectrum(V1, F1, spectrum1, "spectrum1", k)
        V2, spectrum2 = _unit_spectrum(V2, F2, spectrum2, "spectrum2", k)
        timings["eigensolve"] = time.perf_counter() - t0
        ev1, phi1, m1 = spectrum1.evals[:k], spectrum1.evecs[:, :k], spectrum1.mass
        ev2, phi2, m2 = spectrum2.evals[:k], spectrum2.evecs[:, :k], spectrum2.mass

        C0, C0_21, p2p_init = _start_maps(
            V1, F1, Spectrum(ev1, phi1, m1), V2, F2, Spectrum(ev2, phi2, m2), timings,
            k_init=k_init, descriptor=descriptor, n_descr=n_descr, subsample=subsample,
            orientation=orientation, given=given, fmap_init=fmap_init, fmap_init_21=fmap_init_21,
            p2p_init=p2p_init, reverse=symmetry1 is not None and symmetry2 is not None)

        largest = max((np.shape(C)[0] for C in search_inits if np.ndim(C) == 2), default=0)
        k_search = _search_size(search_k, k_init, k, zoomout_step, largest=largest)
        samples = zoomout_samples
        if isinstance(samples, (int, np.integer)) and min(n1, n2) <= samples:
            samples = None
        sample_masses = None
        if samples is not None and symmetry1 is not None and k_search < k:
            samples, sample_masses = _fixed_samples(phi1, m1, phi2, m2, samples, k_init)
        zoomouts = _zoomouts(phi1, m1, phi2, m2, step=zoomout_step, samples=samples,
                             sample_masses=sample_masses,
                             final_iterations=zoomout_final_iterations,
                             search_precision=zoomout_search_precision)

        search = None
        if symmetry1 is not None:
            t0 = time.perf_counter()
            search = _orientation_search(V1, F1, V2, F2, phi1, m1, phi2, m2, C0, C0_21,
                                         symmetry1, symmetry2, search_inits, k, k_search,
                                         zoomouts)
            timings["orientation_search"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        C, p2p, p2p_12 = _refine(refine, V1, F1, ev1, phi1, m1, V2, F2, ev2, phi2, m2, k=k,
                                 k_init=k_init, C0=C0, p2p_init=p2p_init, search=search,
                                 zoomouts=zoomouts, progress=progress)
        timings["refine"] = time.perf_counter() - t0
        timings["total"] = time.perf_counter() - t_start
        return MatchResult(fmap_12=C, p2p_21=p2p, fmap_init=C0, refine=refine, timings=timings,
                           p2p_12=p2p_12, orientation=search)


def _check_options(refine, k, k_init, zoomout_step, zoomout_final_iterations,
                   zoomout_search_precision, search_k):
    """:func:`match_meshes`' checks of its options, before any work."""
    if refine not in REFINEMENTS:
        raise MatchingError(f"unknown refinement {refine!r}; choose one of {REFINEMENTS}")
    for name, value in (("k", k), ("k_init", k_init)):
        check_count(name, value, 2)
    if k_init > k:
        raise MatchingError(f"the initial map ({k_init} x {k_init}) exceeds the {k} "
                            "eigenpairs", fixes=[Fix("k", k_init, "or more eigenpairs"),
                                                 Fix("k_init", k, "a smaller initial map")])
    check_count("zoomout_step", zoomout_step, 1)
    check_count("zoomout_final_iterations", zoomout_final_iterations, 0)
    check_precision("zoomout_search_precision", zoomout_search_precision)
    if search_k is not None:
        check_count("search_k", search_k, 2)


def _unit_spectrum(V, F, spectrum, name, k) -> tuple[np.ndarray, Spectrum]:
    """(V (n, 3) at unit area, its Spectrum of ≥ k pairs): ``spectrum`` checked, or computed
    when None."""
    if spectrum is None:
        return mesh_spectrum(V, F, k)
    return normalize_area(V, F)[0], check_spectrum(name, spectrum, V.shape[0], k)


def _start_maps(V1, F1, spectrum1, V2, F2, spectrum2, timings, *, k_init, descriptor, n_descr,
                subsample, orientation, given, fmap_init, fmap_init_21, p2p_init, reverse
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """:func:`match_meshes`' initial maps on the unit-area meshes and their k-pair spectra:
    (C0 (k_init, k_init), the reverse direction's C0_21 (k_init, k_init) or None — fitted
    when ``reverse`` (both symmetries), for the orientation search's reverse candidate —
    and the checked ``p2p_init`` (n2,) or None); the stages' seconds go to ``timings``."""
    n1, n2 = V1.shape[0], V2.shape[0]
    phi1, phi2, m2 = spectrum1.evecs, spectrum2.evecs, spectrum2.mass
    if fmap_init is not None and p2p_init is not None:
        raise MatchingError("pass fmap_init or p2p_init, not both")
    C0_21 = None
    if fmap_init_21 is not None:
        if fmap_init is None:
            raise MatchingError("fmap_init_21 goes with fmap_init (the two directions' "
                                "initial maps)")
        C0_21 = check_fmap(fmap_init_21, name="fmap_init_21", shape=(k_init, k_init))
    if p2p_init is not None:
        p2p_init = check_point_map(p2p_init, n2, n1)
        C0 = p2p_to_fmap(p2p_init, phi1[:, :k_init], phi2[:, :k_init], m2)
        timings["descriptors"] = timings["init"] = 0.0
    elif fmap_init is None:
        C0, C0_21, t_init = _initial_map(
            V1, F1, spectrum1, V2, F2, spectrum2, k_init=k_init, descriptor=descriptor,
            n_descr=n_descr, subsample=subsample, orientation=orientation, given=given,
            reverse=reverse)
        timings.update(t_init)
    else:
        C0 = check_fmap(fmap_init, name="fmap_init", shape=(k_init, k_init))
        timings["descriptors"] = timings["init"] = 0.0
    return C0, C0_21, p2p_init


def _search_size(search_k, k_init, k, step, *, largest: int = 0) -> int:
    """The orientation search's refinement size of :func:`match_meshes` (``search_k`` and
    ``step`` checked): k for None, else at least ``largest`` (the largest given start),
    clipped to [k_init, k] and rounded up to a size ZoomOut's steps from k_init reach
    (k_init + a multiple of ``step``), so that the chosen candidate's continuation takes the
    steps (sizes) of a ZoomOut that never stopped — the same map up to rounding, the sample
    basis being factored at each run's own size."""
    if search_k is None:
        return k
    steps = -((k_init - max(search_k, largest, k_init)) // step)  # ceil
    return min(k_init + steps * step, k)


def _fixed_samples(phi1, m1, phi2, m2, samples, k_init):
    """((s1,), (s2,)) ZoomOut's samples (drawn as ``zoomout`` draws them from a k_init start
    when ``samples`` is a count) and (w2 (s2,), w1 (s1,)) the Voronoi masses of each side's
    samples in Φ[:, :k_init], for both directions: a continued ZoomOut (from a larger start)
    then fits on the samples and weights it started with."""
    if isinstance(samples, (int, np.integer)):
        samples = (farthest_point_sampling(phi1[:, :k_init], samples),
                   farthest_point_sampling(phi2[:, :k_init], samples))
    else:
        samples = (check_indices("zoomout_samples[0]", samples[0], phi1.shape[0], unique=True),
                   check_indices("zoomout_samples[1]", samples[1], phi2.shape[0], unique=True))
    return samples, (voronoi_masses(phi2[:, :k_init], samples[1], m2),
                     voronoi_masses(phi1[:, :k_init], samples[0], m1))


def _zoomouts(phi1, m1, phi2, m2, *, step, samples, sample_masses, final_iterations,
              search_precision) -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    """:func:`match_meshes`' ZoomOut, one function for both directions: (start map C (k0, k0),
    final size k, ``back`` (C is a reverse map C_21), ``final`` (with the final iterations))
    → (refined map (k, k), point map); the search's
    :data:`matching.orientation_search.Refinement` functions are its partial applications.
    ``sample_masses``: None, or (w2, w1) the masses of the two sides' explicit samples."""
    def run(C: np.ndarray, k: int, *, back: bool = False,
            final: bool = True) -> tuple[np.ndarray, np.ndarray]:
        sub = samples[::-1] if back and isinstance(samples, tuple) else samples
        masses = None if sample_masses is None else sample_masses[int(back)]
        evecs1, evecs2, mass2 = (phi2, phi1, m1) if back else (phi1, phi2, m2)
        res = zoomout(C, evecs1, evecs2, mass2, k_final=k, step=step, subsample=sub,
                      sample_masses=masses, final_iterations=final_iterations if final else 0,
                      search_precision=search_precision)
        return res.fmap_12, res.p2p_21

    return run


def _orientation_search(V1, F1, V2, F2, phi1, m1, phi2, m2, C0, C0_21, symmetry1, symmetry2,
                        search_inits, k, k_search, zoomouts) -> OrientationSearch:
    """:func:`match_meshes`' orientation search (``symmetry1`` given), its inputs checked; the
    candidates refined by ``zoomouts`` (:func:`_zoomouts`) up to ``k_search`` (≤ k; below k
    without the final iterations, so that the chosen one can be continued)."""
    n1, n2 = V1.shape[0], V2.shape[0]
    symmetry1 = check_point_map(symmetry1, n1, n1)
    if symmetry2 is not None:
        symmetry2 = check_point_map(symmetry2, n2, n2)
    alternatives = [check_fmap(C, name=f"search_inits[{i}]", square=True)
                    for i, C in enumerate(search_inits)]
    for i, C in enumerate(alternatives):
        if C.shape[0] > k:
            raise MatchingError(f"search_inits[{i}] must be at most {k} x {k} (the final "
                                f"size), got {C.shape[0]} x {C.shape[1]}")
    final = k_search == k
    return search_orientation(
        V1, F1, V2, F2, phi1, m1, phi2, m2, C0, symmetry1,
        lambda C: zoomouts(C, k_search, final=final), symmetry2=symmetry2,
        fmap_init_21=C0_21, refine_21=lambda C: zoomouts(C, k_search, back=True, final=final),
        alternatives=alternatives)


def _refine(refine, V1, F1, ev1, phi1, m1, V2, F2, ev2, phi2, m2, *, k, k_init, C0, p2p_init,
            search, zoomouts, progress
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`match_meshes`' refinement from C0 (k_init, k_init) or, after a search, from its
    choice: (C_12, p2p_21 (n2,), p2p_12 (n1,) or None)."""
    n1, n2 = V1.shape[0], V2.shape[0]
    p2p_12 = None
    # A search that keeps the fitted map leaves the refinement exactly as without it.
    kept = search is None or search.choice == "fitted"
    start = C0 if kept else p2p_to_fmap(search.p2p_21, phi1[:, :k_init], phi2[:, :k_init], m2)
    # the point map a refinement that takes one starts from (None: read off ``start``)
    start_p2p = p2p_init if kept else None
    if refine == "zoomout" and search is not None and search.fmap_12.shape[0] == k:
        C, p2p = search.fmap_12, search.p2p_21  # the candidates are ZoomOut's own results
    elif refine == "zoomout" and search is not None:
        # the rest of the chosen candidate's ZoomOut (its steps stopped at the search's size)
        C, p2p = zoomouts(search.fmap_12, k)
    elif refine == "zoomout":
        C, p2p = zoomouts(C0, k)
    elif refine == "none":
        C = start
        p2p = start_p2p if start_p2p is not None else fmap_to_p2p(start, phi1, phi2)
    elif refine == "icp":
        res = icp_refine(start, phi1[:, :k_init], phi2[:, :k_init])
        C, p2p = res.fmap_12, res.p2p_21
    elif refine == "bcicp":
        res = bcicp_refine(V1, F1, ev1, phi1, m1, V2, F2, ev2, phi2, m2, fmap_12=start,
                           p2p_21=start_p2p, options=BCICPOptions(k=k_init),
                           progress=progress)
        C, p2p, p2p_12 = res.fmap_12, res.p2p_21, res.p2p_12
    else:  # pmf
        if n1 != n2:
            raise MatchingError(f"the Product Manifold Filter needs shapes of equal size, got "
                                f"{n1} and {n2} vertices",
                                fixes=[Fix("refine", "bcicp"), Fix("refine", "zoomout")])
        res = pmf(ev1, phi1, m1, ev2, phi2, m2, k=k, p2p_init_21=(
            start_p2p if start_p2p is not None else fmap_to_p2p(start, phi1, phi2)))
        C, p2p = res.fmap_12, res.p2p_21
    return C, p2p, p2p_12
