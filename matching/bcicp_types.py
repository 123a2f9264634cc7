"""The option and result types of the BCICP refinement (:mod:`matching.bcicp`).

:class:`BCICPOptions` holds the options of :func:`matching.bcicp.bcicp_refine` (checked there,
against the data they apply to); :class:`BCICPResult` is its output: the final point maps
``p2p_21`` (n2,) and ``p2p_12`` (n1,), their functional maps ``fmap_12`` (k2 × k1)
= Φ2ᵀ M2 Φ1[p2p_21] and ``fmap_21`` (k1 × k2) = Φ1ᵀ M1 Φ2[p2p_12], and one
:class:`BCICPIteration` of map statistics per iteration; :class:`RepairResult` is the output of
:func:`matching.bcicp.repair_point_maps` (the repaired maps and the counts of each repair).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BCICPIteration", "BCICPOptions", "BCICPResult", "RepairResult"]


@dataclass
class BCICPIteration:
    """Statistics of the point maps after one BCICP iteration (iteration 0 = the initial maps).

    Attributes:
        iteration: 0 for the initial maps, then 1..n_iter.
        coverage_12: fraction of shape-2 vertices that are the image of some vertex under p2p_12.
        coverage_21: fraction of shape-1 vertices hit by p2p_21.
        bijectivity: fraction of vertices whose round trip returns to themselves exactly
            (x = p2p_21[p2p_12[x]] on shape 1, likewise on shape 2), averaged over both shapes.
        roundtrip_error: mean geodesic distance between a vertex and its round-trip image,
            divided by sqrt(area), averaged over both shapes.
        flipped_fraction: fraction of triangles whose image has the minority orientation,
            averaged over both directions (computed even when ``orientation=False``).
        n_coverage_repaired: vertices moved by the coverage repair (both directions).
        n_continuity_repaired: vertices re-mapped because of discontinuities or outlier
            components (both directions).
        n_orientation_repaired: vertices re-mapped because of local flips only (both directions).
        seconds: wall time of the iteration.
    """

    iteration: int
    coverage_12: float
    coverage_21: float
    bijectivity: float
    roundtrip_error: float
    flipped_fraction: float
    n_coverage_repaired: int = 0
    n_continuity_repaired: int = 0
    n_orientation_repaired: int = 0
    seconds: float = 0.0


@dataclass
class BCICPResult:
    """Output of :func:`matching.bcicp.bcicp_refine`.

    Attributes:
        fmap_12: (k2, k1) C_12 = Φ2ᵀ M2 Φ1[p2p_21] of the final map.
        fmap_21: (k1, k2) C_21 = Φ1ᵀ M1 Φ2[p2p_12] of the final map.
        p2p_21: (n2,) final map shape 2 → shape 1.
        p2p_12: (n1,) final map shape 1 → shape 2.
        history: one :class:`BCICPIteration` per iteration, ``history[0]`` being the initial maps.
        timings: seconds per stage: "geodesics", "setup", "upsampling", "iterations", "total".
        upsampled: statistics of the maps after the spectral upsampling (iteration 0, its
            seconds the upsampling time), None when no upsampling ran (k_final = k).
    """

    fmap_12: np.ndarray
    fmap_21: np.ndarray
    p2p_21: np.ndarray
    p2p_12: np.ndarray
    history: list[BCICPIteration] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    upsampled: BCICPIteration | None = None

    @property
    def coverage(self) -> np.ndarray:
        """(n_iter + 1, 2) coverage of [shape 2 by p2p_12, shape 1 by p2p_21] per iteration."""
        return np.array([[h.coverage_12, h.coverage_21] for h in self.history])

    @property
    def bijectivity(self) -> np.ndarray:
        """(n_iter + 1,) exact round-trip fraction per iteration."""
        return np.array([h.bijectivity for h in self.history])

    @property
    def n_repaired(self) -> np.ndarray:
        """(n_iter,) vertices changed by the repairs (all kinds, both directions) per iteration."""
        return np.array([h.n_coverage_repaired + h.n_continuity_repaired
                         + h.n_orientation_repaired for h in self.history[1:]], dtype=np.int64)


@dataclass
class RepairResult:
    """Output of :func:`matching.bcicp.repair_point_maps`.

    Attributes:
        p2p_21: (n2,) repaired map shape 2 → shape 1.
        p2p_12: (n1,) repaired map shape 1 → shape 2.
        n_continuity_repaired, n_orientation_repaired, n_coverage_repaired: vertices changed by
            each repair, both directions and all rounds together.
    """

    p2p_21: np.ndarray
    p2p_12: np.ndarray
    n_continuity_repaired: int = 0
    n_orientation_repaired: int = 0
    n_coverage_repaired: int = 0


@dataclass(frozen=True)
class BCICPOptions:
    """The options of :func:`matching.bcicp.bcicp_refine` (checked there, against the data
    they apply to).

    Attributes:
        n_iter: number of BCICP iterations at size ``k_final`` after the upsampling (0 returns
            the upsampled maps, or the initial maps without upsampling).
        k: basis size of the initial maps (k1 = k2 = k); default the shape of ``fmap_12``, or
            min(K1, K2) without it. Larger initial fmaps are truncated.
        k_final: basis size of the BCICP iterations; default min(K1, K2), all the eigenvectors
            given. When larger than ``k``, the maps are first upsampled k → k_final by
            bidirectional spectral upsampling (step 0, :mod:`matching.bcicp`); ``k_final = k``
            refines at the initial size only (the original scheme).
        upsample_step: size increase per upsampling step.
        geodesic_method: "heat" or "exact", when the geodesics are computed here.
        orientation: detect and repair local orientation flips.
        continuity_threshold: an edge is discontinuous when its image is longer than this times
            max(scaled edge length, mean target edge length).
        max_component_fraction: the largest fraction of the vertices that a piece cut off by
            discontinuous edges may hold to be treated as an outlier component.
        coverage_radius: coverage moves go at most this many mean edge lengths.
        coverage_slack: largest increase of the (normalised) stress accepted for a coverage move.
        coverage_rounds: coverage rounds per direction and iteration.
        coverage_weight: penalty, in normalised stress units, for re-mapping a bad vertex onto a
            target vertex already used by a trusted vertex.
        orientation_weight: penalty for the fraction of a re-mapped vertex's triangles flipped.
        inverse_weight: bonus for re-mapping a bad vertex b onto a target vertex y whose image
            under the other direction is b (a mutual match).
    """

    n_iter: int = 5
    k: int | None = None
    k_final: int | None = None
    upsample_step: int = 1
    geodesic_method: str = "heat"
    orientation: bool = True
    continuity_threshold: float = 3.0
    max_component_fraction: float = 0.2
    coverage_radius: float = 2.0
    coverage_slack: float = 1.0
    coverage_rounds: int = 8
    coverage_weight: float = 1.0
    orientation_weight: float = 2.0
    inverse_weight: float = 0.5

