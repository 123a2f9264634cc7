"""The options of the pair stage (:class:`PairOptions`) and the names they take.

One frozen dataclass, passed whole to :func:`fmap_hier.pipeline.match_shapes`, ``match`` and
``run_dataset`` (the command line builds it in :mod:`fmap_hier.commands._common`); the
pipeline's module docstring says what each stage does with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from matching.api import REFINEMENTS
from matching.errors import MatchingError
from matching.orientation_search import SEARCH_K
from matching.validation import check_count
from simplify.validation import is_count

__all__ = ["FINE_REFINES", "INITS", "LIFTS", "PAIR_KINDS", "PairOptions"]

PAIR_KINDS = ("auto", "near-isometric", "non-isometric")
FINE_REFINES = ("zoomout", "icp", "bcicp", "none")
LIFTS = ("fmap", "p2p")
INITS = ("fine", "proxy")


@dataclass(frozen=True)
class PairOptions:
    """Options of the pair stage (module docstring).

    Attributes:
        refine: proxy refinement ("bcicp", "icp", "zoomout", "pmf", "none"); None = "bcicp"
            with proxies, "zoomout" for direct matching.
        k_init: size of the descriptor-based initial map.
        k_proxy: eigenpairs used by the proxy matching (None: all the proxies have, ≤ K).
        k_lift: size of the proxy map that is lifted (≤ the proxies' eigenpairs).
        lift: "fmap" or "p2p".
        regularization: α of the lift's Laplacian-commutativity term.
        fine_refine: "zoomout", "icp", "bcicp" (:func:`matching.bcicp_fine.bcicp_fine_refine`
            on the fine meshes from the lifted map's nearest neighbours, k =
            :data:`fmap_hier.polish.FINE_BCICP_K`; for meshes up to
            :data:`fmap_hier.polish.FINE_BCICP_MAX_VERTICES`) or "none".
        zoomout_samples, zoomout_step: farthest-point samples of the ZoomOut iterations (None:
            all vertices; "proxy": one fine vertex per proxy vertex) and the size increase per
            step; matching's defaults (measured: docs/benchmarks.md, "Matching vs pyFM").
        zoomout_final_iterations: full-resolution iterations at the final size after the last
            ZoomOut step, wherever ZoomOut runs (fine polish, direct matching,
            ``refine="zoomout"``); 0: the pipeline's budget is the fine polish's time
            (docs/design.md, "Hierarchical matching").
        n_probe: the fine point map compares each target vertex with the source vertices of
            its ``n_probe`` nearest proxy cells only
            (:func:`matching.knn.partitioned_nearest_neighbors`); 0 searches every source
            vertex. 16: nearly the exact map at a fraction of the time (docs/design.md).
        subcell_size, n_subprobe: when the proxy cells hold more than 2 × ``subcell_size``
            source vertices on average (meshes above ~150K vertices with 600-vertex proxies),
            each cell is split into sub-cells of at most ``subcell_size`` vertices
            (:func:`matching.knn.split_cells`, in 3D) and the fine point map scans only the
            ``n_subprobe`` nearest sub-cells of the probed cells, so its cost stops growing
            with the cell size (nearly the same map: docs/benchmarks.md, "Large pairs");
            None: always one level.
        init: where the initial map is fitted with proxies: "fine" (then restricted to the
            proxies) or "proxy" (module docstring).
        orientation: orientation-preserving term in the initial map.
        symmetry: search the map's orientation with the shapes' self-symmetries
            (:mod:`matching.orientation_search`; docs/design.md, "Mirror flips"), on the proxies
            or, for direct matching, on the fine meshes; for a non-isometric pair, which is
            not searched, the mirror check of its refined map instead
            (:mod:`fmap_hier.mirror_check`); no effect without a source symmetry.
        k_init_search: a second initial map size the orientation search also starts from
            (near-isometric pairs; None: k_init's only): a fit's basin depends on its size.
        k_search: the size up to which the orientation search refines its candidates
            (``search_k`` of :func:`matching.match_meshes`,
            :data:`matching.orientation_search.SEARCH_K`; None: the matched size); the chosen
            one continues from there.
        pair_kind: "auto" tells near-isometric from non-isometric pairs by their spectra
            (:func:`matching.isometry.spectral_distortion`), or force "near-isometric" /
            "non-isometric". A non-isometric pair's initial map uses the wide-band descriptors
            :data:`fmap_hier.pipeline.NONISOMETRIC_DESCRIPTORS` at size ``k_init_nonisometric``.
        k_init_nonisometric: size of a non-isometric pair's initial map.
        fine_refine_nonisometric: the fine polish of a non-isometric pair (``fine_refine``'s
            values; "bcicp": ZoomOut's upsampling assumes eigenfunctions that correspond in
            order; docs/design.md, "Non-isometric pairs"); with "bcicp" direct matching of such
            a pair refines its initial map by the fine-level BCICP too.
        fine_bcicp_iterations: bidirectional + bijective iterations of the fine-level BCICP
            (``n_iter`` of :func:`matching.bcicp_fine.bcicp_fine_refine`; 10, the original's:
            3 measured 4 % worse on the TOSCA gorilla → man pairs, docs/benchmarks.md).
        threads: BLAS threads (threadpoolctl) for the pair stage.
    """

    refine: str | None = None
    k_init: int = 20
    k_proxy: int | None = None
    k_lift: int = 20
    lift: str = "fmap"
    regularization: float = 0.0
    fine_refine: str = "zoomout"
    zoomout_samples: int | str | None = 2500
    zoomout_step: int = 2
    zoomout_final_iterations: int = 0
    n_probe: int = 16
    subcell_size: int | None = 128
    n_subprobe: int = 16
    init: str = "fine"
    orientation: bool = True
    symmetry: bool = True
    k_init_search: int | None = 14
    k_search: int | None = SEARCH_K
    pair_kind: str = "auto"
    k_init_nonisometric: int = 30
    fine_refine_nonisometric: str = "bcicp"
    fine_bcicp_iterations: int = 10
    threads: int = 1

    def __post_init__(self) -> None:
        if self.refine is not None and self.refine not in REFINEMENTS:
            raise MatchingError(f"unknown refine {self.refine!r}; choose one of {REFINEMENTS}")
        for name in ("fine_refine", "fine_refine_nonisometric"):
            if getattr(self, name) not in FINE_REFINES:
                raise MatchingError(f"unknown {name} {getattr(self, name)!r}; choose one of "
                                    f"{FINE_REFINES}")
        if self.init not in INITS:
            raise MatchingError(f"unknown init {self.init!r}; choose one of {INITS}")
        if self.pair_kind not in PAIR_KINDS:
            raise MatchingError(f"unknown pair_kind {self.pair_kind!r}; choose one of "
                                f"{PAIR_KINDS}")
        if self.lift not in LIFTS:
            raise MatchingError(f"unknown lift {self.lift!r}; choose one of {LIFTS}")
        if self.k_proxy is not None and not is_count(self.k_proxy, 2):
            raise MatchingError(f"k_proxy must be an integer ≥ 2 or None, got {self.k_proxy!r}")
        zs = self.zoomout_samples
        if not (zs is None or zs == "proxy" or is_count(zs)):
            raise MatchingError(f"zoomout_samples must be a positive integer, None or 'proxy', "
                                f"got {zs!r}")
        check_count("n_probe", self.n_probe, 0)
        check_count("n_subprobe", self.n_subprobe)
        if self.subcell_size is not None:
            check_count("subcell_size", self.subcell_size, 2)
        check_count("zoomout_final_iterations", self.zoomout_final_iterations, 0)
        check_count("fine_bcicp_iterations", self.fine_bcicp_iterations, 0)
        for name in ("k_init", "k_init_nonisometric", "k_lift", "threads", "zoomout_step"):
            check_count(name, getattr(self, name))
        for name in ("k_init_search", "k_search"):
            if getattr(self, name) is not None:
                check_count(name, getattr(self, name), 2)
        if not (np.isfinite(self.regularization) and self.regularization >= 0):
            raise MatchingError(f"regularization must be ≥ 0, got {self.regularization!r}")

    def resolved_refine(self, direct: bool) -> str:
        if self.refine is not None:
            return self.refine
        return "zoomout" if direct else "bcicp"
