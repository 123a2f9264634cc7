"""The data of a prepared shape: its options (:class:`ShapeOptions`), the prepared shape
itself (:class:`PreparedShape`) and the constants that fix what a cached shape holds — a small
module of its own, so that :mod:`fmap_hier.shape` (which computes shapes) and
:mod:`fmap_hier.cache` (which stores them) both import it and not each other."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fmap_hier.lift import representative_vertices
from matching.descriptors import KINDS
from matching.errors import MatchingError
from matching.fmap_solve import DescriptorTerms
from matching.spectrum import Spectrum
from matching.symmetry import SelfSymmetry
from matching.zoomout import farthest_point_sampling
from simplify.errors import Fix, SimplificationError
from simplify.repair import RepairOptions, RepairReport
from simplify.result import Simplification
from simplify.schedule import check_schedule
from simplify.validation import check_count, is_count

__all__ = ["FINE_INIT_K", "FINE_INIT_THREADS", "FINE_SAMPLES_COUNT", "FINE_SAMPLES_DIM",
           "FINE_SAMPLES_SEED", "NO_PROXY", "PIPELINE_VERSION", "REPAIR", "SHAPE_THREADS",
           "SYMMETRY_K_INIT", "PreparedShape", "ShapeOptions"]

#: Bumped whenever a change of the code changes what a cached shape holds or means: old cache
#: files are then recomputed, never trusted. (That includes the fine-init terms: a change to
#: the descriptors, ``orientation_operators``, ``multiplicative_operators`` or the descriptor
#: normalisation of ``matching`` must bump it.)
PIPELINE_VERSION = 8  # 8: self-symmetries from parity starts too, ranked by the residual

#: ZoomOut's farthest-point samples of the fine mesh are drawn once per shape for the pair
#: stage's defaults (``PairOptions``: a k_lift = k_init = 20 start, 2,500 samples, seed 0):
#: in the spectral embedding Φ[:, :FINE_SAMPLES_DIM]. They depend on the shape alone, and at
#: 28K vertices drawing them took half of the fine polish (1.3 of 2.6 s per pair). The cache
#: records the dimension and seed with the samples and ignores samples drawn otherwise.
FINE_SAMPLES_DIM = 20
FINE_SAMPLES_COUNT = 2500
FINE_SAMPLES_SEED = 0  # matching.zoomout's default seed, the one the pair stage draws with

#: The fine init's per-shape terms (descriptor coefficients, multiplicative and orientation
#: operators: :func:`matching.initial_map_terms`) are computed once per shape with a proxy, for
#: the pair stage's default ``k_init`` (``PairOptions.k_init``) with the orientation term. At
#: 28K vertices they were 0.5 of the fine init's 0.56 s per pair. Cache files without them
#: (written before) stay valid: the pair stage then computes the terms itself. They are
#: computed with FINE_INIT_THREADS BLAS threads and used only by pair stages that run with as
#: many (``PairOptions.threads``, 1 by default): with another thread count the descriptors'
#: reductions round differently, and the two paths would not give the same bits.
FINE_INIT_K = 20
FINE_INIT_THREADS = 1
#: BLAS threads of the whole per-shape stage (``compute_shape``): shapes are prepared in
#: parallel processes instead (``prepare_shapes``, ``fmap-hier run``). Without the limit, two
#: workers on a 2-core machine spent 12–14 s each in the 2,500 matrix-vector products of the
#: fine ZoomOut samples of a 28K cat (0.37 s on one thread), and the shape stage took 22 s.
SHAPE_THREADS = 1
#: Size of the reversing map that :func:`matching.symmetry.self_symmetry` fits (the initial
#: map's default size; fewer when the shape has fewer eigenpairs).
SYMMETRY_K_INIT = 20

#: The fix of a repairable mesh error (:attr:`simplify.errors.MeshError.repairable`), offered
#: by every loader with a ``repair`` option (:func:`load_mesh`).
REPAIR = Fix("repair", True, "repair the mesh before use")
#: The way out of a proxy that cannot work: no proxy.
NO_PROXY = Fix("coarse", 0, "match the fine meshes directly")


@dataclass(frozen=True)
class ShapeOptions:
    """Parameters of the per-shape stage (everything that changes a :class:`PreparedShape`).

    Attributes:
        k: fine eigenpairs K (and the proxy's, min(K, coarse)).
        coarse: proxy size in vertices; 0 = no proxy (direct matching on the fine mesh).
        cost: the simplifier's collapse cost ("spectral", "qem", "edge_length").
        mass_weight: the spectral cost's mass-preservation weight (None: its default).
        schedule: the simplifier's collapse schedule, "auto" (QEM, then the spectral cost) or
            "single" (the cost alone); see :mod:`simplify.schedule`.
        descriptor: "wks" or "hks"; n_descr and descr_subsample as in
            :func:`matching.descriptors.descriptors`.
        repair: repair the input mesh first (:class:`simplify.repair.RepairOptions`; also
            given as True for the defaults, or as their dict) instead of rejecting an invalid
            one; None (or False): no repair. Part of the cache key and of the recorded
            parameters only when set, so unrepaired keys are those of before the option.
    """

    k: int = 100
    coarse: int = 600
    cost: str = "spectral"
    mass_weight: float | None = None
    schedule: str = "auto"
    descriptor: str = "wks"
    n_descr: int = 100
    descr_subsample: int = 5
    repair: RepairOptions | None = None

    def __post_init__(self) -> None:
        for name in ("k", "n_descr", "descr_subsample"):
            check_count(name, getattr(self, name))
        if not is_count(self.coarse, 0):
            raise SimplificationError(f"coarse must be an integer ≥ 0 (0: no proxy), got "
                                      f"{self.coarse!r}")
        if self.coarse and self.coarse < self.k + 1:
            raise SimplificationError(
                f"a proxy of {self.coarse} vertices cannot hold k = {self.k} eigenvectors",
                fixes=[Fix("coarse", 3 * self.k, "or more: a proxy that holds them"),
                       NO_PROXY])
        check_schedule(self.schedule)
        if self.descriptor not in KINDS:
            raise MatchingError(f"unknown descriptor {self.descriptor!r}; choose one of {KINDS}")
        object.__setattr__(self, "repair", RepairOptions.coerce(self.repair))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready ``{option: value}``; ``repair`` only when set."""
        out: dict[str, Any] = {
            "k": int(self.k), "coarse": int(self.coarse), "cost": self.cost,
            "mass_weight": None if self.mass_weight is None else float(self.mass_weight),
            "schedule": self.schedule, "descriptor": self.descriptor, "n_descr": int(self.n_descr),
            "descr_subsample": int(self.descr_subsample)}
        if self.repair is not None:
            out["repair"] = self.repair.as_dict()
        return out


@dataclass(frozen=True)
class PreparedShape:
    """One shape, ready to be matched.

    Shapes: n fine vertices, m proxy vertices, K fine eigenpairs, K̃ = min(K, m) coarse ones,
    d descriptors.

    Attributes:
        name: a label (file stem, or given).
        vertices: (n, 3) fine positions in the input's units. faces: (f, 3) int64.
        mesh_hash: hex SHA-256 of the validated (V, F) arrays (:func:`mesh_hash`).
        options: the :class:`ShapeOptions` it was prepared with.
        key: cache key (hash of ``mesh_hash``, ``options`` and :data:`PIPELINE_VERSION`).
        scale: factor 1/sqrt(area) to unit area.
        fine: :class:`matching.Spectrum` of the fine mesh at unit area (K pairs).
        simplification: the proxy (None when ``options.coarse == 0``); its
            ``fine_eigenvectors`` is None (they are ``fine.evecs``).
        coarse: :class:`matching.Spectrum` of the proxy (None without a proxy).
        descriptors: (m, d) descriptors of the proxy, or (n, d) of the fine mesh without one.
        timings: seconds of each stage when it was computed ("read", "repair", "eigensolve",
            "simplify", "coarse_eigensolve", "descriptors", "symmetry", "zoomout_samples",
            "init_terms", "total").
        from_cache: whether this object was read from the cache.
        fine_samples: (FINE_SAMPLES_COUNT,) farthest-point samples of the fine vertices in
            Φ[:, :FINE_SAMPLES_DIM] (seed 0), or None when the mesh is not larger than that
            (ZoomOut then runs at full resolution) or has fewer than FINE_SAMPLES_DIM
            eigenpairs; see :meth:`zoomout_samples`.
        fine_sample_masses: (FINE_SAMPLES_COUNT,) the masses of the samples' Voronoi cells in
            the same embedding (:func:`matching.zoomout.voronoi_masses`), the weights of
            ZoomOut's sampled fit when this shape is the target (an n × s search: 3 s at 250K
            vertices, now paid once per shape); None with ``fine_samples``; see
            :meth:`zoomout_sample_masses`.
        init_terms: the fine init's :class:`matching.DescriptorTerms` at k = FINE_INIT_K with
            orientation operators (shapes with a proxy and ≥ FINE_INIT_K eigenpairs), or None;
            see :meth:`fine_init_terms`.
        symmetry: the intrinsic left/right symmetry of the matched mesh (the proxy, or the fine
            mesh without one; :func:`matching.symmetry.self_symmetry`), or None when the shape
            has none that passes its tests; the pair stage searches the map's orientation with
            it (:mod:`matching.orientation_search`).
        repair_report: what the repair of the input changed
            (:class:`simplify.repair.RepairReport`; None without ``options.repair``).
        vertex_map: (n,) the input's vertex of each vertex when the repair renumbered them,
            else None. These two come from loading the input (:class:`LoadedMesh`), which
            happens on every preparation: the cache does not store them.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    mesh_hash: str
    options: ShapeOptions
    key: str
    scale: float
    fine: Spectrum
    simplification: Simplification | None
    coarse: Spectrum | None
    descriptors: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    from_cache: bool = False
    fine_samples: np.ndarray | None = None
    fine_sample_masses: np.ndarray | None = None
    init_terms: DescriptorTerms | None = None
    symmetry: SelfSymmetry | None = None
    repair_report: RepairReport | None = None
    vertex_map: np.ndarray | None = None

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    def zoomout_samples(self, k0: int, count: int) -> np.ndarray:
        """(count,) farthest-point samples of the fine vertices in Φ[:, :k0], seed 0: exactly
        what ``matching.zoomout(..., subsample=count)`` draws from a k0 × k0 start, read from
        :attr:`fine_samples` when (k0, count) are the precomputed ones."""
        if (self.fine_samples is not None and k0 == FINE_SAMPLES_DIM
                and count == self.fine_samples.size):
            return self.fine_samples
        return farthest_point_sampling(self.fine.evecs[:, :k0], count, seed=FINE_SAMPLES_SEED)

    def zoomout_sample_masses(self, k0: int, count: int) -> np.ndarray | None:
        """:attr:`fine_sample_masses` when (k0, count) are the precomputed samples' settings,
        else None (``matching.zoomout`` then computes the masses of the samples it gets)."""
        if (self.fine_sample_masses is not None and k0 == FINE_SAMPLES_DIM
                and self.fine_samples is not None and count == self.fine_samples.size):
            return self.fine_sample_masses
        return None

    def fine_init_terms(self, k_init: int, orientation: bool, *,
                        threads: int | None = FINE_INIT_THREADS) -> DescriptorTerms | None:
        """The precomputed terms of ``matching.fit_initial_map(..., k_init=k_init,
        orientation=orientation)`` on the fine mesh with this shape's descriptor options, for
        a fit run with ``threads`` BLAS threads, or None when they were not precomputed for
        these arguments."""
        t = self.init_terms
        if (t is None or t.k != k_init or (t.orientation is not None) != bool(orientation)
                or threads != FINE_INIT_THREADS):
            return None
        return t

    @property
    def unit_vertices(self) -> np.ndarray:
        """(n, 3) fine positions at unit area."""
        return self.vertices * self.scale

    @property
    def matched_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(V, F) of the mesh the pair stage matches: the proxy (input units), else the fine."""
        if self.simplification is None:
            return self.vertices, self.faces
        return self.simplification.vertices, self.simplification.faces

    def proxy_representatives(self) -> np.ndarray:
        """(m,) for each proxy vertex, the fine vertex merged into it that lies closest to it
        (:func:`fmap_hier.lift.representative_vertices`)."""
        if self.simplification is None:
            raise SimplificationError(f"{self.name} was prepared without a proxy (coarse size 0)")
        s = self.simplification
        return representative_vertices(self.unit_vertices, s.vertices * self.scale,
                                       s.assignment)

    @property
    def matched_spectrum(self) -> Spectrum:
        return self.fine if self.coarse is None else self.coarse
