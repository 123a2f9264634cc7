"""The lift of a proxy match to the fine meshes and the fine polish (pipeline step 3).

:func:`lift_and_polish`: C_{X,Y} from the proxy point map, by the least-squares lift
(``lift="fmap"``, :func:`fmap_hier.lift.lift_fmap`) or the assignments (``"p2p"``), then
``fine_refine``: ZoomOut from k_lift to K (its samples and their masses read from the shapes),
spectral ICP at k_lift, the fine-level BCICP (:func:`fine_bcicp`), or the nearest neighbours
of the lifted map. The fine point map searches the proxy cells (and, for big meshes, their
sub-cells: :func:`source_subcells`) nearest each target vertex.
"""

from __future__ import annotations

import time

import numpy as np

from fmap_hier.lift import lift_fmap, lift_point_map
from fmap_hier.pair_options import PairOptions
from fmap_hier.shape import PreparedShape
from matching.bcicp_fine import bcicp_fine_refine
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.icp import icp_refine
from matching.knn import split_cells
from matching.zoomout import zoomout
from simplify.threads import blas_threads

#: Basis size of the fine-level BCICP polish (``fine_refine="bcicp"``), the original's k.
FINE_BCICP_K = 50
#: Meshes above this many vertices skip the fine-level BCICP polish (its nearest-neighbour
#: searches are n_X · n_Y · 2k; ~20 s per pair at 5,000 vertices): the lifted map's nearest
#: neighbours instead ("none"), recorded in the pair's ``isometry`` record.
FINE_BCICP_MAX_VERTICES = 10_000


def fits_fine_bcicp(x: PreparedShape, y: PreparedShape) -> bool:
    """Whether both fine meshes are small enough for the fine-level BCICP."""
    return max(x.n_vertices, y.n_vertices) <= FINE_BCICP_MAX_VERTICES


def fine_bcicp(x: PreparedShape, y: PreparedShape, p2p: np.ndarray, options: PairOptions,
               *, lifted: bool) -> tuple[np.ndarray, np.ndarray]:
    """The fine-level BCICP (:func:`matching.bcicp_fine.bcicp_fine_refine`, k =
    FINE_BCICP_K) from the fine point map ``p2p`` (n_Y,): ``(C_XY (k, k), p2p (n_Y,))``.

    ``lifted``: whether ``p2p`` is a lifted proxy map (the hierarchy's polish) rather than a
    point map read off an initial map (direct matching, from the descriptor fit or a given
    ``initial_map``; with proxies a given map is lifted like any other). The original's
    local smoothing repairs the isolated wrong images of the latter and only holds the wrong
    regions of the former where they are, so it runs on the latter only (docs/benchmarks.md,
    "Non-isometric pairs"). ``options.fine_bcicp_iterations`` iterations."""
    k = min(FINE_BCICP_K, x.fine.evecs.shape[1], y.fine.evecs.shape[1])
    r = bcicp_fine_refine(x.unit_vertices, x.faces, x.fine.evecs, y.unit_vertices, y.faces,
                          y.fine.evecs, p2p_21=p2p, k=k, n_iter=options.fine_bcicp_iterations,
                          smoothing=not lifted)
    return (p2p_to_fmap(r.p2p_21, x.fine.evecs[:, :k], y.fine.evecs[:, :k], y.fine.mass),
            r.p2p_21)


def fine_zoomout_samples(x: PreparedShape, y: PreparedShape, k0: int, count: int
                          ) -> tuple[np.ndarray, np.ndarray] | None:
    """The samples ``zoomout(subsample=count)`` would draw on the two fine meshes from a
    k0 × k0 start, read from the shapes when precomputed; None (every vertex, as ZoomOut does
    then) when a mesh is not larger than ``count``."""
    if min(x.n_vertices, y.n_vertices) <= count:
        return None
    return x.zoomout_samples(k0, count), y.zoomout_samples(k0, count)


def lift_and_polish(x: PreparedShape, y: PreparedShape, p2p_coarse: np.ndarray,
                    options: PairOptions, timings: dict[str, float]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Lift the proxy point map ``p2p_coarse`` (n_Ỹ,) of x → y to the fine meshes and polish
    it (``options.lift``, ``options.fine_refine``; module docstring). Writes the ``lift``
    and ``fine_refine`` seconds to ``timings``. Returns ``(C_XY (K, K) or smaller, fine p2p
    (n_Y,), the proxy map's C_X̃Ỹ (k_lift, k_lift), p2p_coarse as int64)``."""
    K = x.options.k
    kl = _lift_size(x, y, options)
    phi_x, phi_y, m_y = x.fine.evecs, y.fine.evecs, y.fine.mass
    # The fine point map searches, for each target vertex, the source vertices of the
    # n_probe proxy cells nearest to it in the embedding (None: every source vertex).
    cells = x.simplification.assignment if options.n_probe else None
    subcells = source_subcells(x, options) if cells is not None else None
    with blas_threads(options.threads):
        t0 = time.perf_counter()
        coarse_fmap = proxy_fmap(x, y, p2p_coarse, options)
        if options.lift == "fmap":
            C = lift_fmap(coarse_fmap, x.simplification.fmap[:, :kl],
                          y.simplification.fmap[:, :kl], regularization=options.regularization,
                          evals_source=x.fine.evals, evals_target=y.fine.evals)
            p2p = None
        else:
            p2p = lift_point_map(p2p_coarse, y.simplification.assignment,
                                 x.proxy_representatives())
            C = p2p_to_fmap(p2p, phi_x[:, :kl], phi_y[:, :kl], m_y)
        timings["lift"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        if options.fine_refine == "zoomout":
            samples = options.zoomout_samples
            sample_masses = None
            if samples == "proxy":
                samples = (x.proxy_representatives(), y.proxy_representatives())
            elif samples is not None:
                count = samples
                samples = fine_zoomout_samples(x, y, kl, count)
                if samples is not None:
                    sample_masses = y.zoomout_sample_masses(kl, count)
            r = zoomout(C, phi_x, phi_y, m_y, k_final=K, step=options.zoomout_step,
                        subsample=samples, final_cells=cells, n_probe=options.n_probe,
                        final_subcells=subcells, n_subprobe=options.n_subprobe,
                        sample_masses=sample_masses,
                        final_iterations=options.zoomout_final_iterations)
            C, p2p = r.fmap_12, r.p2p_21
        elif options.fine_refine == "icp":
            r = icp_refine(C, phi_x[:, :kl], phi_y[:, :kl])
            C, p2p = r.fmap_12, r.p2p_21
        elif options.fine_refine == "bcicp":
            if p2p is None:
                p2p = fmap_to_p2p(C, phi_x[:, :kl], phi_y[:, :kl], cells1=cells,
                                  n_probe=options.n_probe, subcells1=subcells,
                                  n_subprobe=options.n_subprobe)
            C, p2p = fine_bcicp(x, y, p2p, options, lifted=True)
        elif p2p is None:
            p2p = fmap_to_p2p(C, phi_x[:, :kl], phi_y[:, :kl], cells1=cells,
                              n_probe=options.n_probe, subcells1=subcells,
                              n_subprobe=options.n_subprobe)
        timings["fine_refine"] = time.perf_counter() - t0
    return C, p2p, coarse_fmap, np.asarray(p2p_coarse, dtype=np.int64)


def proxy_fmap(x: PreparedShape, y: PreparedShape, p2p_coarse: np.ndarray,
               options: PairOptions) -> np.ndarray:
    """C_X̃Ỹ (k_lift, k_lift) = Φ̃_Yᵀ M̃_Y Φ̃_X[p2p_coarse] of the proxy point map ``p2p_coarse``
    (n_Ỹ,) of x → y, at the lift's size (``options.k_lift``, at most the proxies' and x's
    basis)."""
    kl = _lift_size(x, y, options)
    return p2p_to_fmap(p2p_coarse, x.coarse.evecs[:, :kl], y.coarse.evecs[:, :kl],
                       y.coarse.mass)


def _lift_size(x: PreparedShape, y: PreparedShape, options: PairOptions) -> int:
    return min(options.k_lift, x.coarse.evecs.shape[1], y.coarse.evecs.shape[1], x.options.k)


def source_subcells(x: PreparedShape, options: PairOptions) -> np.ndarray | None:
    """Sub-cells of the source's proxy cells for the fine point map (``PairOptions``), or
    None when its cells are small enough to scan whole."""
    cells = x.simplification.assignment
    size = options.subcell_size
    if size is None or cells.size <= 2 * size * (int(cells.max()) + 1):
        return None
    return split_cells(x.unit_vertices, cells, size)
