"""``simplify_mesh``: the spectrum-preserving simplifier's public entry point."""

from __future__ import annotations

import time
import warnings
from numbers import Integral, Real

import numpy as np

from simplify.eigen import laplacian_eigenpairs
from simplify.energy import spectral_energy
from simplify.engine import COSTS, MIN_COMPONENT_VERTICES, PLACEMENTS, CollapseEngine
from simplify.errors import SimplificationError, SimplificationWarning
from simplify.operators import laplacian_operators, normalize_area
from simplify.result import Simplification
from simplify.validation import validate_mesh

#: μ = MASS_WEIGHT_SCALE · K · w: with M-orthonormal bases at unit area E grows like K³ and the
#: mass term like K², so this keeps one w meaningful across K (w = 1 ↔ μ = 10⁶ at K = 100).
MASS_WEIGHT_SCALE = 1e4
DEFAULT_MASS_WEIGHT = 1.0


def simplify_mesh(
    V: np.ndarray,
    F: np.ndarray,
    n_vertices: int,
    *,
    cost: str = "spectral",
    k: int = 100,
    placement: str = "optimal",
    mass_weight: float | None = None,
    progress: bool = False,
) -> Simplification:
    """Simplify a triangle mesh to ``n_vertices`` vertices by greedy edge collapse.

    The mesh is scaled to unit area, its K smallest Laplace–Beltrami eigenpairs
    (L φ = λ M φ, L = −cotmatrix, M barycentric lumped, Φᵀ M Φ = I) are computed, and edges are
    collapsed in order of increasing cost until ``n_vertices`` remain:

    * ``"spectral"`` (Lescoat et al. 2020): ΔE of E = ‖PZ − M̃⁻¹L̃PF‖²_M̃, Z = M⁻¹LΦ, placement
      on the segment by a 3-point parabola (``placement="optimal"``) or the midpoint; ours,
      optional: ``placement="quadric"`` also tries the QEM minimiser off the segment, and
      ``mass_weight`` w > 0 adds μ Σ_v (M̃_v − ρ_v)² ‖PF_v‖⁴ with μ = 10⁴·K·w (ρ_v the fine mass
      merged into v), a local surrogate of ‖C‖_D² — see the README's measurements;
    * ``"qem"``: Garland–Heckbert quadrics (area-weighted, with boundary planes), placement at
      the quadric minimiser (``"optimal"``) or the midpoint; P uses the minimiser's parameter
      projected on the segment;
    * ``"edge_length"``: shortest edge first, midpoint placement.

    A collapse is valid when the link condition holds, it does not join two boundary vertices
    through the interior, flips no face normal, creates no degenerate triangle and leaves every
    connected component at least 4 vertices.

    Args:
        V: (n, 3) vertex positions.
        F: (f, 3) triangles (validated: manifold, consistently oriented, no unreferenced
            vertices; boundaries and several components are fine).
        n_vertices: target vertex count m, 4·(number of components) ≤ m < n.
        cost: "spectral", "qem" or "edge_length".
        k: number K of fine eigenpairs kept by the spectral cost and used for the reduced
            functional map.
        placement: "optimal", "midpoint", or (spectral cost only) "quadric".
        mass_weight: weight w ≥ 0 of the mass-preservation term (spectral cost only). ``None``
            (default) means w = DEFAULT_MASS_WEIGHT = 1 for the spectral cost: on the 8 meshes
            of the README's table it lowered both ‖C‖_L and ‖C‖_D against the paper's cost.
            ``0`` is exactly the paper's cost.
        progress: show a tqdm progress bar.

    Returns:
        A :class:`~simplify.result.Simplification` (coarse mesh in the input's units;
        eigenvalues, energy and the functional map C_{X,X̃} = Φ̃ᵀ M̃ P Φ at unit area).

    Raises:
        MeshError: invalid mesh. SimplificationError: invalid target or option.
    """
    t_start = time.perf_counter()
    if cost not in COSTS:
        raise SimplificationError(f"unknown cost {cost!r}; choose one of {sorted(COSTS)}")
    if placement not in PLACEMENTS:
        raise SimplificationError(
            f"unknown placement {placement!r}; choose one of {sorted(PLACEMENTS)}")
    if placement == "quadric" and cost != "spectral":
        raise SimplificationError('placement="quadric" is an option of the spectral cost; the '
                                  'qem cost already places vertices at the quadric minimiser')
    if mass_weight is None:
        mass_weight = DEFAULT_MASS_WEIGHT if cost == "spectral" else 0.0
    if (isinstance(mass_weight, bool) or not isinstance(mass_weight, Real)
            or not np.isfinite(mass_weight) or mass_weight < 0):
        raise SimplificationError(f"mass_weight must be a finite number ≥ 0, got {mass_weight!r}")
    if mass_weight > 0 and cost != "spectral":
        raise SimplificationError("mass_weight applies to the spectral cost only")
    if isinstance(k, bool) or not isinstance(k, Integral) or k < 1:
        raise SimplificationError(f"k must be a positive integer, got {k!r}")
    if isinstance(n_vertices, bool) or not isinstance(n_vertices, Integral):
        raise SimplificationError(f"n_vertices must be an integer, got {n_vertices!r}")
    V, F = validate_mesh(V, F)
    n = V.shape[0]
    n_vertices = int(n_vertices)
    k = int(k)
    if n_vertices >= n:
        raise SimplificationError(
            f"target of {n_vertices} vertices is not below the input's {n}; ask for fewer")
    engine_probe_components = _count_components(F, n)
    floor = MIN_COMPONENT_VERTICES * engine_probe_components
    if n_vertices < floor:
        raise SimplificationError(
            f"target of {n_vertices} vertices is below {MIN_COMPONENT_VERTICES} per connected "
            f"component ({engine_probe_components} components need at least {floor})")
    if k >= n:
        raise SimplificationError(f"k = {k} eigenpairs needs a mesh with more than {k} vertices "
                                  f"(this one has {n})")
    if n_vertices < 3 * k:
        warnings.warn(
            f"target of {n_vertices} vertices is below 3·k = {3 * k}: the coarse mesh is too "
            f"small to hold {k} eigenvectors well", SimplificationWarning, stacklevel=2)

    Vu, scale = normalize_area(V, F)
    L, mass = laplacian_operators(Vu, F)
    t0 = time.perf_counter()
    evals, evecs = laplacian_eigenpairs(L, mass, k)
    t_eig = time.perf_counter() - t0

    t0 = time.perf_counter()
    engine = CollapseEngine(Vu, F, cost=cost, placement=placement,
                            basis=evecs if cost == "spectral" else None,
                            mass_weight=MASS_WEIGHT_SCALE * k * float(mass_weight))
    reached = engine.run(n_vertices, progress=progress, desc=f"simplify ({cost})")
    out = engine.output(reached)
    t_red = time.perf_counter() - t0
    if not reached:
        warnings.warn(
            f"no valid collapse remains at {out.vertices.shape[0]} vertices (target "
            f"{n_vertices}); the result is larger than asked", SimplificationWarning,
            stacklevel=2)

    t0 = time.perf_counter()
    Lc, mass_c = laplacian_operators(out.vertices, out.faces)
    kc = min(k, out.vertices.shape[0])
    cevals, cevecs = laplacian_eigenpairs(Lc, mass_c, kc)
    t_ceig = time.perf_counter() - t0

    P = out.restriction
    PF = P @ evecs
    fmap = cevecs.T @ (mass_c[:, None] * PF)
    Z = (L @ evecs) / mass[:, None]
    energy, _ = spectral_energy(out.vertices, out.faces, PF, P @ Z)
    return Simplification(
        vertices=out.vertices / scale,
        faces=out.faces,
        restriction=P,
        assignment=out.assignment,
        fine_eigenvalues=evals,
        coarse_eigenvalues=cevals,
        fmap=fmap,
        energy=energy,
        cost=cost,
        placement=placement,
        mass_weight=float(mass_weight),
        k=k,
        n_collapses=out.n_collapses,
        n_rejections=out.n_rejections,
        n_reevaluations=out.n_reevaluations,
        reached_target=reached,
        timings={"eigensolve": t_eig, "reduction": t_red, "coarse_eigensolve": t_ceig,
                 "total": time.perf_counter() - t_start},
        fine_eigenvectors=evecs,
        coarse_eigenvectors=cevecs,
        scale=scale,
    )


def _count_components(F: np.ndarray, n: int) -> int:
    from simplify.validation import connected_components

    return int(np.unique(connected_components(F, n)).size)
