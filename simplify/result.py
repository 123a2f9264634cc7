"""Result type of :func:`simplify.simplify_mesh`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class Simplification:
    """A coarse proxy of a fine mesh and the operators that relate the two.

    Shapes: n fine vertices, m coarse vertices, K eigenpairs on the fine mesh, K̃ = min(K, m) on
    the coarse one.

    Attributes:
        vertices: (m, 3) float64 coarse positions, in the input's units.
        faces: (g, 3) int64 coarse triangles, consistently oriented like the input.
        restriction: P, (m, n) CSR, non-negative, rows sum to 1; maps fine functions to coarse.
        assignment: (n,) int64, the coarse vertex each fine vertex was merged into (the binary
            restriction).
        fine_eigenvalues: (K,) λ of the fine mesh at unit area, ascending.
        coarse_eigenvalues: (K̃,) λ̃ of the coarse mesh at unit area, ascending.
        fmap: (K̃, K) reduced functional map C_{X,X̃} = Φ̃ᵀ M̃ P Φ.
        energy: final value of E = ‖PZ − M̃⁻¹L̃PF‖²_M̃ (at unit area; 0 at the start).
        cost: the collapse cost used ("spectral", "qem" or "edge_length").
        placement: "optimal", "midpoint" or "quadric".
        mass_weight: weight w of the mass-preservation term (0: the paper's cost).
        schedule: the collapse schedule, "auto" or "single" (:mod:`simplify.schedule`).
        k: number of fine eigenpairs K.
        n_collapses: number of collapses performed (= n − m).
        n_rejections: candidate collapses popped from the queue and rejected as invalid.
        n_reevaluations: queued candidates re-evaluated because their neighbourhood changed.
        reached_target: False when the engine ran out of valid collapses before the target.
        timings: seconds per stage: "eigensolve", "reduction", "coarse_eigensolve", "total".
        fine_eigenvectors: (n, K) Φ, M-orthonormal at unit area.
        coarse_eigenvectors: (m, K̃) Φ̃, M̃-orthonormal at unit area.
        scale: the factor 1/sqrt(fine area) that took the input to unit area.
        prereduced_vertices: size w of the QEM-pre-reduced working mesh (0: no
            pre-reduction; see ``simplify_mesh(prereduce=...)``). With pre-reduction,
            ``restriction`` and ``assignment`` are the compositions of the two stages and
            ``n_collapses`` etc. add up both; timings gain "prereduce" and
            "working_eigensolve".
        spectrum_of: which mesh ``fine_eigenvalues``, ``fine_eigenvectors`` and ``fmap`` refer
            to: "input" (always without pre-reduction), or "prereduced" (the working mesh, when
            the fine eigensolve was skipped: ``fine_spectrum=False``).
        prereducer: the implementation of the pre-reduction that ran, "fast"
            (fast-simplification), "replay" (its collapses committed by the engine) or
            "engine" ("" without pre-reduction).
    """

    vertices: np.ndarray
    faces: np.ndarray
    restriction: sp.csr_matrix
    assignment: np.ndarray
    fine_eigenvalues: np.ndarray
    coarse_eigenvalues: np.ndarray
    fmap: np.ndarray
    energy: float
    cost: str
    k: int
    n_collapses: int
    n_rejections: int
    n_reevaluations: int
    reached_target: bool
    timings: dict[str, float] = field(default_factory=dict)
    placement: str = "optimal"
    mass_weight: float = 0.0
    schedule: str = "single"
    fine_eigenvectors: np.ndarray | None = None
    coarse_eigenvectors: np.ndarray | None = None
    scale: float = 1.0
    prereduced_vertices: int = 0
    spectrum_of: str = "input"
    prereducer: str = ""

    @property
    def n_fine(self) -> int:
        return int(self.restriction.shape[1])

    @property
    def n_coarse(self) -> int:
        return int(self.vertices.shape[0])
