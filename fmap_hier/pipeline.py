r"""The hierarchical matching pipeline: match the proxies, lift the result, polish it.

Per pair (both shapes prepared by :func:`fmap_hier.shape.prepare_shape`):

1. **Proxy matching** — :func:`matching.match_meshes` on the two proxies (an initial map, then
   ``refine``: BCICP-style, ICP or ZoomOut), giving the proxy point map p2p_{ỸX̃} and from it
   C_{X̃,Ỹ} = Φ̃_Yᵀ M̃_Y Φ̃_X[p2p] of size ``k_lift``. The initial map (``init``): ``"fine"``
   (default) fits the k_init × k_init descriptor map with the orientation term on the *fine*
   meshes (:func:`matching.fit_initial_map`) and restricts it to the proxies,
   C⁰_{X̃,Ỹ} = C_{Y,Ỹ} C⁰_{X,Y} C_{X,X̃}⁺ (:func:`fmap_hier.lift.restrict_fmap`); ``"proxy"``
   fits it on the proxies (on 600-vertex proxies of left/right-symmetric shapes the
   orientation term is much less reliable than on the fine meshes: docs/design.md, "Tried
   and not adopted").
2. **Lift** — ``lift="fmap"``: C_{X,Y} = argmin ‖C_{Y,Ỹ} C − C_{X̃,Ỹ} C_{X,X̃}‖²
   (:func:`fmap_hier.lift.lift_fmap`, optional Laplacian-commutativity regulariser);
   ``lift="p2p"``: the proxy point map carried through the assignments
   (:func:`fmap_hier.lift.lift_point_map`), C_{X,Y} = Φ_Yᵀ M_Y Φ_X[p2p].
3. **Fine polish** — ``fine_refine="zoomout"``: ZoomOut on the fine shapes from k_lift to K;
   ``"icp"``: spectral ICP at k_lift; ``"none"``: the fine point map is the nearest neighbour
   of the lifted map. A non-isometric pair is then checked against its mirror image through
   the source's self-symmetry (:mod:`fmap_hier.mirror_check`): when the mirror image keeps the
   orientation on more of the target, the mirrored candidate (that mirror image after a short
   fine-BCICP polish, or, after another polish, the mirrored proxy map lifted and polished)
   is built and the higher-scoring of the two maps is kept.

Without proxies (``coarse=0`` when preparing) the pair is matched directly on the fine meshes
(the baseline): ``match_meshes`` with ``refine`` (default ZoomOut).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fmap_hier.correspondence import Correspondence
from fmap_hier.evaluation import (  # noqa: F401 - re-exported, the pipeline's public names
    MAX_EVALUATED,
    evaluate_correspondence,
    evaluate_point_map,
    ground_truth,
)
from fmap_hier.lift import restrict_fmap
from fmap_hier.mirror_check import MirrorCheck, check_mirror, polished_mirror
from fmap_hier.pair_options import (  # noqa: F401 - re-exported, the pipeline's public names
    FINE_REFINES,
    INITS,
    LIFTS,
    PAIR_KINDS,
    PairOptions,
)
from fmap_hier.pair_records import (  # noqa: F401 - pair_parameters re-exported (public)
    isometry_record,
    orientation_record,
    pair_parameters,
    report_dict,
)
from fmap_hier.polish import fine_bcicp, fine_zoomout_samples, fits_fine_bcicp, lift_and_polish
from fmap_hier.shape import PreparedShape, ShapeOptions, prepare_shapes
from matching.api import MatchResult, fit_initial_map, match_meshes
from matching.errors import MatchingError
from matching.validation import check_point_map
from simplify.progress import stage
from simplify.threads import blas_threads
from simplify.validation import options_or_default

__all__ = ["PairOptions", "evaluate_correspondence", "evaluate_point_map", "match", "match_shapes",
           "pair_parameters"]

#: Descriptors of the initial map of a non-isometric pair: 5 wave-kernel signatures of 50
#: energies (every 10th), bands twice as wide as the default 100-energy ones, as the original
#: BCICP code uses: shapes of different build share their coarse vibration modes, not their
#: fine ones (docs/benchmarks.md, "Non-isometric pairs").
NONISOMETRIC_DESCRIPTORS = {"n_descr": 50, "subsample": 10}
#: Largest matched mesh (vertices) on which the orientation search also uses the target's
#: symmetry, the reverse direction and the second initial map size (k_init_search): every
#: candidate ends in a full n2 × n1 point-map search, and on the fine meshes of direct
#: matching at 28K vertices those extras took minutes (docs/benchmarks.md). Proxies and 5K
#: meshes are far below; above it, and for non-isometric pairs, the search uses the source's
#: symmetry only.
SEARCH_EXTRAS_MAX_VERTICES = 10_000


def _check_pair(x: PreparedShape, y: PreparedShape) -> None:
    if (x.options.k, x.options.coarse) != (y.options.k, y.options.coarse):
        raise MatchingError("source and target were prepared with different k or coarse "
                            f"sizes ({x.options.k}/{x.options.coarse} and "
                            f"{y.options.k}/{y.options.coarse})")
    # Descriptors of different kinds or sizes cannot be compared with each other.
    dx, dy = ((s.options.descriptor, s.options.n_descr, s.options.descr_subsample)
              for s in (x, y))
    if dx != dy:
        raise MatchingError("source and target were prepared with different descriptor "
                            f"options (descriptor, n_descr, descr_subsample = {dx} and {dy}); "
                            "prepare both with the same ones")


def _check_numbering(x: PreparedShape, y: PreparedShape) -> None:
    """Ground truth indexes the input files' vertices: refuse it for a shape whose repair
    renumbered them (``PreparedShape.vertex_map``), rather than evaluate the wrong vertices."""
    renumbered = [s.name for s in (x, y) if s.vertex_map is not None]
    if renumbered:
        raise MatchingError(
            f"the repair removed, merged or split vertices of {' and '.join(renumbered)}, so "
            "the ground truth (indices of the input's vertices) no longer applies; match "
            "without ground truth, or repair the mesh files themselves first and give the "
            "ground truth of the repaired meshes")


def match_shapes(x: PreparedShape, y: PreparedShape, options: PairOptions | None = None, *,
                 gt: Any = None, initial_map: np.ndarray | None = None,
                 progress: bool = False) -> Correspondence:
    """Match prepared shapes X (source) → Y (target); see the module docstring.

    Args:
        x, y: prepared source and target (same ``k`` and ``coarse``).
        options: :class:`PairOptions` (default options when None).
        gt: ground truth for the evaluation (see :func:`ground_truth`), or None.
        initial_map: (n_Y,) a fine point map Y → X (target vertex → source vertex) to refine
            instead of the descriptor-based initial map, e.g. another method's result: with
            proxies it is carried onto them (each target proxy vertex takes the proxy cell of
            its representative's image), then refined, lifted and polished as usual; the
            orientation search does not run (the map's orientation is the caller's).
        progress: progress bars where the refinements have them.

    Returns:
        :class:`~fmap_hier.correspondence.Correspondence`; ``timings`` has one entry per stage.
    """
    options = options or PairOptions()
    _check_pair(x, y)
    if gt is not None:
        _check_numbering(x, y)
    direct = x.simplification is None
    if initial_map is not None:
        if np.shape(initial_map) != (y.n_vertices,):
            raise MatchingError(f"initial_map must hold one {x.name} vertex per {y.name} "
                                f"vertex, shape ({y.n_vertices},); got {np.shape(initial_map)}")
        initial_map = check_point_map(initial_map, y.n_vertices, x.n_vertices)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    plan = _plan_pair(x, y, options, direct, initial_map, timings, progress)
    res = _match_level(x, y, options, plan, timings, progress)
    fmap, p2p, coarse_fmap, coarse_p2p, check = _fine_level(x, y, options, plan, res,
                                                            timings, progress)
    # here, not in a step: the mirrored-map warning points at match_shapes's caller
    orientation = orientation_record(x, y, p2p, res.orientation, check)
    timings["total"] = time.perf_counter() - t_start

    params = pair_parameters(x.options, options)
    corr = Correspondence(fmap=fmap, p2p=p2p, coarse_fmap=coarse_fmap, coarse_p2p=coarse_p2p,
                          source_name=x.name, target_name=y.name, source_hash=x.mesh_hash,
                          target_hash=y.mesh_hash, n_source=x.n_vertices, parameters=params,
                          timings=timings, source_repair=report_dict(x.repair_report),
                          target_repair=report_dict(y.repair_report), orientation=orientation,
                          isometry=plan.isometry)
    if gt is not None:
        t0 = time.perf_counter()
        with stage("evaluation against the ground truth", progress):
            corr = evaluate_correspondence(corr, x.vertices, x.faces, gt)
        corr.timings["evaluate"] = time.perf_counter() - t0
    return corr


@dataclass(frozen=True)
class _PairPlan:
    """How :func:`match_shapes` matches a pair, decided before the matching
    (:func:`_plan_pair`): the refinement, the pair's isometry record (the fine polish adds
    its ``fine_refine``), the matched size, the initial map and its orientation search."""

    direct: bool
    refine: str
    isometry: dict[str, Any]
    direct_bcicp: bool
    k_match: int
    init: _InitSpec
    meshes: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # matched Vx, Fx, Vy, Fy
    symmetries: tuple[np.ndarray | None, np.ndarray | None]
    extras: bool
    fmap_init: np.ndarray | None
    fmap_init_21: np.ndarray | None
    p2p_init: np.ndarray | None


def _plan_pair(x: PreparedShape, y: PreparedShape, options: PairOptions, direct: bool,
               initial_map: np.ndarray | None, timings: dict[str, float],
               progress: bool) -> _PairPlan:
    """Step 1 of :func:`match_shapes`: the pair's plan, with the initial maps fitted on the
    fine meshes (the hierarchy's "fine" init) or carried from ``initial_map``."""
    refine = options.resolved_refine(direct)
    K = x.options.k
    isometry = isometry_record(x, y, options)
    # Direct matching of a non-isometric pair: the fine-level BCICP refines the (searched)
    # initial map itself, instead of ZoomOut (which drifts on such pairs).
    direct_bcicp = (direct and options.refine is None and isometry["kind"] == "non-isometric"
                    and options.fine_refine_nonisometric == "bcicp" and fits_fine_bcicp(x, y))
    if direct_bcicp:
        refine = "none"
    k_match = K if direct else min(K, x.coarse.evecs.shape[1], y.coarse.evecs.shape[1],
                                   options.k_proxy or K)
    init = _init_spec(x, options, isometry["kind"], k_match)

    Vx, Fx = x.matched_mesh
    Vy, Fy = y.matched_mesh
    fmap_init = fmap_init_21 = p2p_init = None
    symmetries = (None, None) if initial_map is not None else (_symmetry(x, options),
                                                               _symmetry(y, options))
    # The extras rest on near-isometry (a correct map commutes with the symmetries; the
    # reverse map's transpose is its inverse), and so does the search's choice itself (the
    # orientation score and the residual rank an isometry's candidates): a non-isometric pair
    # is not searched (35 TOSCA gorilla -> man pairs alone: 0.284 and 10 mirrored without the
    # search, 0.321 and 14 with it; docs/benchmarks.md).
    extras = (isometry["kind"] == "near-isometric"
              and max(Vx.shape[0], Vy.shape[0]) <= SEARCH_EXTRAS_MAX_VERTICES)
    if isometry["kind"] != "near-isometric":
        symmetries = (None, None)
    elif not extras:
        symmetries = (symmetries[0], None)
    if initial_map is not None:
        p2p_init = initial_map if direct else \
            x.simplification.assignment[initial_map[y.proxy_representatives()]]
    elif not direct and options.init == "fine":
        with stage("initial map on the fine meshes", progress):
            fmap_init = _fine_initial_map(x, y, options, init, timings)  # stage "fine_init"
            if all(s is not None for s in symmetries):
                # the reverse direction's, for the orientation search's reverse candidate
                fmap_init_21 = _fine_initial_map(y, x, options, init, timings)
    return _PairPlan(direct, refine, isometry, direct_bcicp, k_match, init, (Vx, Fx, Vy, Fy),
                     symmetries, extras, fmap_init, fmap_init_21, p2p_init)


def _match_level(x: PreparedShape, y: PreparedShape, options: PairOptions, plan: _PairPlan,
                 timings: dict[str, float], progress: bool) -> MatchResult:
    """Step 2 of :func:`match_shapes`: :func:`matching.match_meshes` on the proxies, or on
    the fine meshes for direct matching (with the orientation search's second start)."""
    direct, refine, k_match, init = plan.direct, plan.refine, plan.k_match, plan.init
    K = x.options.k
    Vx, Fx, Vy, Fy = plan.meshes
    symmetries, extras, fmap_init = plan.symmetries, plan.extras, plan.fmap_init
    t0 = time.perf_counter()
    match_samples = options.zoomout_samples
    if match_samples == "proxy":
        match_samples = PairOptions.zoomout_samples
    if direct and refine == "zoomout" and match_samples is not None and init.k <= K:
        # (a bad k_init is left to match_meshes's check, before any sampling)
        with blas_threads(options.threads):
            match_samples = fine_zoomout_samples(x, y, init.k, match_samples)
    # the cached descriptors were computed from each shape's whole matched spectrum
    cached_descr = init.shape_descriptors and (
        k_match == x.matched_spectrum.evals.size == y.matched_spectrum.evals.size)
    # The orientation search's second start, with the extras, where the first one is fitted
    # on the fine meshes (the hierarchy's "fine" init, direct matching); too large an init is
    # left to match_meshes's error.
    search_inits = ()
    if (symmetries[0] is not None and extras and (fmap_init is not None or direct)
            and init.k <= k_match):
        search_inits = _search_inits(x, y, options, init, cached_descr, timings)
    with stage("matching the fine meshes" if direct else "matching the proxies", progress):
        res = match_meshes(Vx, Fx, Vy, Fy, refine=refine, k=k_match,
                           k_init=init.k, spectrum1=x.matched_spectrum,
                           spectrum2=y.matched_spectrum, descriptor=x.options.descriptor,
                           n_descr=init.n_descr, subsample=init.subsample,
                           orientation=options.orientation, zoomout_samples=match_samples,
                           zoomout_step=options.zoomout_step,
                           zoomout_final_iterations=options.zoomout_final_iterations,
                           descriptors1=x.descriptors if cached_descr else None,
                           descriptors2=y.descriptors if cached_descr else None,
                           fmap_init=fmap_init, fmap_init_21=plan.fmap_init_21,
                           p2p_init=plan.p2p_init,
                           symmetry1=symmetries[0], symmetry2=symmetries[1],
                           search_inits=search_inits, search_k=options.k_search,
                           threads=options.threads, progress=progress)
    timings["match" if direct else "coarse_match"] = time.perf_counter() - t0
    if fmap_init is None:
        timings[f"{'' if direct else 'coarse_'}init"] = res.timings.get("init", 0.0)
    timings[f"{'' if direct else 'coarse_'}refine"] = res.timings.get("refine", 0.0)
    if "orientation_search" in res.timings:
        timings[f"{'' if direct else 'coarse_'}orientation_search"] = \
            res.timings["orientation_search"]
    return res


def _fine_level(x: PreparedShape, y: PreparedShape, options: PairOptions, plan: _PairPlan,
                res: MatchResult, timings: dict[str, float], progress: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None,
                           MirrorCheck | None]:
    """Step 3 of :func:`match_shapes`: the fine map ``(fmap, p2p, coarse_fmap, coarse_p2p)``
    from the matched one: the fine-level BCICP (direct, non-isometric), the match itself
    (direct), else lifted and polished; for a non-isometric pair that was not given its
    initial map, then the mirror check (:mod:`fmap_hier.mirror_check`), also returned (else
    None)."""
    isometry = plan.isometry
    coarse_fmap = coarse_p2p = None
    # builds the mirrored candidate from the fitted (fmap, p2p, coarse_fmap, coarse_p2p)
    # (fmap_hier.mirror_check): T's mirror image polished by the fine BCICP that refined T,
    # or again from the mirrored matched map; None: this path has no mirror check
    mirror_candidate: Callable[[tuple], tuple] | None = None
    if plan.direct_bcicp:
        t0 = time.perf_counter()
        with blas_threads(options.threads), stage("fine BCICP", progress):
            fmap, p2p = fine_bcicp(x, y, res.p2p_21, options, lifted=False)
        timings["fine_refine"] = time.perf_counter() - t0
        isometry["fine_refine"] = "bcicp"

        def mirror_candidate(fitted: tuple) -> tuple:
            return polished_mirror(x, y, fitted[1], fitted[3], options)
    elif plan.direct:
        fmap, p2p = res.fmap_12, res.p2p_21
    else:
        polish = _polish_options(x, y, options, isometry)
        with stage("lift and fine polish", progress):
            fmap, p2p, coarse_fmap, coarse_p2p = lift_and_polish(x, y, res.p2p_21, polish,
                                                                 timings)

        def mirror_candidate(fitted: tuple) -> tuple:
            if polish.fine_refine == "bcicp":
                return polished_mirror(x, y, fitted[1], fitted[3], polish)
            return lift_and_polish(x, y, x.symmetry.p2p[res.p2p_21], polish, {})
    check = None
    if (mirror_candidate is not None and isometry["kind"] == "non-isometric"
            and options.symmetry and x.symmetry is not None and plan.p2p_init is None):
        t0 = time.perf_counter()
        fitted = (fmap, p2p, coarse_fmap, coarse_p2p)

        def mirrored() -> tuple[tuple, np.ndarray]:
            with stage("the mirrored candidate", progress):
                refined = mirror_candidate(fitted)
            return refined, refined[1]

        check, (fmap, p2p, coarse_fmap, coarse_p2p) = check_mirror(x, y, p2p, fitted,
                                                                   mirrored)
        timings["mirror_check"] = time.perf_counter() - t0
    return fmap, p2p, coarse_fmap, coarse_p2p, check


@dataclass(frozen=True)
class _InitSpec:
    """The descriptor-based initial map of a pair: its size and descriptors (the shapes' own,
    cached, or the non-isometric wide-band ones)."""

    k: int
    n_descr: int
    subsample: int
    shape_descriptors: bool


def _init_spec(x: PreparedShape, options: PairOptions, kind: str, k_match: int) -> _InitSpec:
    """The pair's initial map; a non-isometric pair's is at most as large as the ``k_match``
    eigenpairs matched (unless even ``k_init`` is larger: then the usual error says so)."""
    if kind == "non-isometric":
        k = options.k_init_nonisometric if k_match < options.k_init else \
            min(options.k_init_nonisometric, k_match)
        return _InitSpec(k, shape_descriptors=False, **NONISOMETRIC_DESCRIPTORS)
    return _InitSpec(options.k_init, x.options.n_descr, x.options.descr_subsample, True)


def _polish_options(x: PreparedShape, y: PreparedShape, options: PairOptions,
                    isometry: dict[str, Any]) -> PairOptions:
    """The options the fine polish runs with: a non-isometric pair's own polish, and no
    fine-level BCICP above :data:`fmap_hier.polish.FINE_BCICP_MAX_VERTICES` (recorded as
    ``isometry["fine_refine"]``)."""
    polish = options.fine_refine if isometry["kind"] == "near-isometric" else \
        options.fine_refine_nonisometric
    if polish == "bcicp" and not fits_fine_bcicp(x, y):
        polish = "none"
    isometry["fine_refine"] = polish
    return options if polish == options.fine_refine else replace(options, fine_refine=polish)


def _symmetry(x: PreparedShape, options: PairOptions) -> np.ndarray | None:
    """A shape's self-symmetry for the orientation search, or None (off, or none)."""
    return x.symmetry.p2p if options.symmetry and x.symmetry is not None else None


def _fine_initial_map(x: PreparedShape, y: PreparedShape, options: PairOptions,
                      init: _InitSpec, timings: dict[str, float], *,
                      k: int | None = None) -> np.ndarray:
    """The k × k initial map (default: ``init.k``) fitted on the fine meshes, restricted to
    the proxies (none: the fine map itself). A smaller k than ``init.k`` takes the leading
    blocks of the shapes' terms for ``init.k`` (:meth:`DescriptorTerms.truncated`)."""
    t0 = time.perf_counter()
    k = init.k if k is None else k
    # The per-shape part of the energy, when both shapes hold it for these options (the same
    # fit, bit for bit: PreparedShape.fine_init_terms).
    terms = tuple(s.fine_init_terms(init.k, options.orientation, threads=options.threads)
                  for s in (x, y)) if init.shape_descriptors else (None, None)
    if k < init.k:
        terms = tuple(None if t is None else t.truncated(k) for t in terms)
    with blas_threads(options.threads):
        C_fine, _ = fit_initial_map(
            x.vertices, x.faces, x.fine, y.vertices, y.faces, y.fine, k_init=k,
            descriptor=x.options.descriptor, n_descr=init.n_descr,
            subsample=init.subsample, orientation=options.orientation,
            terms=terms if all(t is not None for t in terms) else None)
    C = C_fine if x.simplification is None else restrict_fmap(
        C_fine, x.simplification.fmap, y.simplification.fmap, size=(k, k))
    timings["fine_init"] = timings.get("fine_init", 0.0) + time.perf_counter() - t0
    return C


def _search_inits(x: PreparedShape, y: PreparedShape, options: PairOptions, init: _InitSpec,
                  cached_descr: bool, timings: dict[str, float]) -> tuple[np.ndarray, ...]:
    """The orientation search's other initial map (``PairOptions.k_init_search``) of a
    near-isometric pair: fitted on the fine meshes from the shapes' terms and restricted to the
    proxies, or for direct matching from the shapes' cached descriptors; none otherwise."""
    k = options.k_init_search
    if k is None or k >= init.k or not init.shape_descriptors:
        return ()
    t0 = time.perf_counter()
    if x.simplification is not None:
        C = _fine_initial_map(x, y, options, init, {}, k=k)  # timed below as "search_init"
    elif cached_descr:
        with blas_threads(options.threads):
            C, _ = fit_initial_map(x.vertices, x.faces, x.fine, y.vertices, y.faces, y.fine,
                                   k_init=k, orientation=options.orientation,
                                   descriptors1=x.descriptors, descriptors2=y.descriptors)
    else:
        return ()
    timings["search_init"] = time.perf_counter() - t0
    return (C,)


# ---------------------------------------------------------------------------------------------
# one call
# ---------------------------------------------------------------------------------------------


def match(source: Any, target: Any, *, shape: ShapeOptions | None = None,
          pair: PairOptions | None = None, gt: Any = None, cache: bool = True,
          cache_dir: str | os.PathLike[str] | None = None, source_name: str | None = None,
          target_name: str | None = None, jobs: int = 2,
          progress: bool = False) -> Correspondence:
    """Match a source shape to a target shape hierarchically (module docstring).

    Args:
        source, target: mesh file paths or (V, F) pairs of arrays.
        shape: the per-shape options, :class:`fmap_hier.shape.ShapeOptions` (proxy size
            ``coarse``, 0 for direct matching; eigenpairs ``k``; the simplifier's ``cost``;
            ``repair`` both meshes first instead of rejecting an invalid one, recorded in
            ``parameters["shape"]["repair"]`` and part of the shape cache key; ...); defaults
            when None.
        pair: the per-pair options, :class:`PairOptions`; defaults when None.
        gt: ground truth for an evaluation (:func:`ground_truth`), or None.
        cache, cache_dir: the shape cache (:mod:`fmap_hier.cache`); on by default.
        source_name, target_name: labels (default: file stems).
        jobs: worker processes for the shape stage: when neither shape is cached, both are
            prepared at once (2 by default: on a 2-core machine this nearly halves a run from
            scratch, whose time is the two simplifications).
        progress: progress bars.

    Returns:
        :class:`~fmap_hier.correspondence.Correspondence`; its ``timings`` include the shape
        stage ("prepare_source", "prepare_target") and "total".
    """
    shape = options_or_default(shape, ShapeOptions, "shape", error=MatchingError)
    pair = options_or_default(pair, PairOptions, "pair", error=MatchingError)
    t_start = time.perf_counter()
    shapes, prep_times = prepare_shapes([source, target], names=[source_name, target_name],
                                        options=shape, jobs=jobs, cache=cache,
                                        cache_dir=cache_dir, progress=progress)
    corr = match_shapes(shapes[0], shapes[1], pair, gt=gt, progress=progress)
    corr.timings["prepare_source"] = prep_times[0]
    corr.timings["prepare_target"] = prep_times[1]
    corr.timings["total"] = time.perf_counter() - t_start
    return corr
