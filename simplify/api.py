"""``simplify_mesh``: the spectrum-preserving simplifier's public entry point."""

from __future__ import annotations

import time
import warnings
from numbers import Real

import numpy as np

from simplify.eigen import laplacian_eigenpairs
from simplify.energy import spectral_energy
from simplify.engine import COSTS, MIN_COMPONENT_VERTICES, PLACEMENTS, CollapseEngine
from simplify.errors import Fix, SimplificationError, SimplificationWarning
from simplify.operators import laplacian_operators, normalize_area
from simplify.prereduce import check_prereducer, qem_prereduce
from simplify.progress import stage
from simplify.result import Simplification
from simplify.schedule import check_schedule, collapse_schedule
from simplify.validation import check_count, connected_components, is_count, validate_mesh

#: μ = MASS_WEIGHT_SCALE · K · w: with M-orthonormal bases at unit area E grows like K³ and the
#: mass term like K², so this keeps one w meaningful across K (w = 1 ↔ μ = 10⁶ at K = 100).
MASS_WEIGHT_SCALE = 1e4
DEFAULT_MASS_WEIGHT = 1.0

#: ``prereduce="auto"``: meshes with more vertices than this are first reduced with the QEM
#: cost (no eigenpairs needed) to :data:`AUTO_PREREDUCE_SIZE` vertices (or 2 × the target, if
#: larger); smaller meshes take the direct path, unchanged. See the README's scale table.
AUTO_PREREDUCE_THRESHOLD = 200_000
AUTO_PREREDUCE_SIZE = 50_000
# The fix of a pre-reduction size that cannot work: let the size follow the target.
_AUTO_PREREDUCE = Fix("prereduce", "auto", "a working size chosen from the target")
#: ``fine_spectrum="auto"``: up to this many input vertices the composed functional map is
#: computed against the input's own eigenpairs; above it against the pre-reduced mesh's (the
#: fine eigensolve would dominate time and memory, see the README's scale table).
AUTO_FINE_SPECTRUM_MAX = 500_000


def simplify_mesh(
        V: np.ndarray, F: np.ndarray, n_vertices: int, *, cost: str = "spectral", k: int = 100,
        placement: str = "optimal", mass_weight: float | None = None, progress: bool = False,
        prereduce: int | str | None = "auto", fine_spectrum: bool | str = "auto",
        schedule: str = "auto", prereducer: str = "auto") -> Simplification:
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
            (default): DEFAULT_MASS_WEIGHT = 1 for the spectral cost; 0 is exactly the paper's cost.
        progress: show a tqdm progress bar.
        prereduce: QEM pre-reduction for big meshes (ours): ``"auto"`` (default) pre-reduces
            meshes of more than AUTO_PREREDUCE_THRESHOLD = 200,000 vertices to
            max(AUTO_PREREDUCE_SIZE = 50,000, 2·n_vertices) vertices; an int w pre-reduces to w
            vertices whenever the input has more than w (n_vertices < w is required); ``None``
            never pre-reduces; smaller meshes take exactly the direct path. With pre-reduction
            the spectral collapse runs on the working mesh Y (w vertices, eigenpairs of Y) and
            the two stages compose: P = P_spectral · P_qem (m × n, rows sum to 1), assignment =
            a_spectral[a_qem].
        fine_spectrum: with pre-reduction, what the functional map is measured against:
            ``True``: the input's own K eigenpairs (C = Φ̃ᵀ M̃ P Φ with the composed P; costs a
            fine eigensolve); ``False``: the working mesh's (C = Φ̃ᵀ M̃ P_spectral Φ_Y, and
            ``fine_eigenvalues`` / ``fine_eigenvectors`` are then Y's — see
            ``Simplification.spectrum_of``); ``"auto"``: True up to AUTO_FINE_SPECTRUM_MAX =
            500,000 input vertices. Ignored without pre-reduction.
        schedule: ``"auto"`` (default, ours; spectral cost only): QEM collapses while the mesh
            has more than 80·K vertices, then the spectral cost with lazy re-evaluation down to
            50·K, then the spectral cost as the paper runs it; one engine carries the fine
            basis through all three, so P and C are those of the input. ``"single"``: the
            requested cost from the first collapse to the last. See :mod:`simplify.schedule`.
        prereducer: the implementation of the QEM pre-reduction (:mod:`simplify.prereduce`):
            ``"auto"`` (default): ``fast-simplification``, checked (a valid manifold, the
            input's components, no sliver), and when the check fails its collapses replayed
            by the collapse engine (a warning says why); ``"fast"`` (an error instead of the
            fallback), ``"replay"`` or ``"engine"`` (the engine alone, slower).
            ``Simplification.prereducer`` records which ran. Ignored without pre-reduction.

    Returns:
        A :class:`~simplify.result.Simplification` (coarse mesh in the input's units;
        eigenvalues, energy and the functional map C_{X,X̃} = Φ̃ᵀ M̃ P Φ at unit area).

    Raises:
        MeshError: invalid mesh. SimplificationError: invalid target or option.
    """
    t_start = time.perf_counter()
    mass_weight, schedule = _check_options(cost, placement, mass_weight, k, schedule,
                                           n_vertices, prereduce, prereducer, fine_spectrum)
    V, F, m, k, working, fine = _check_target(V, F, n_vertices, k, prereduce, fine_spectrum)
    options = dict(cost=cost, k=k, placement=placement, mass_weight=float(mass_weight),
                   progress=progress, schedule=schedule, t_start=t_start)
    if working is None:
        return _simplify_direct(V, F, m, **options)
    return _simplify_prereduced(V, F, m, working, fine_spectrum=fine, prereducer=prereducer,
                                **options)


def _check_options(cost, placement, mass_weight, k, schedule, n_vertices, prereduce,
                   prereducer, fine_spectrum):
    """The option checks of :func:`simplify_mesh` (before the mesh is looked at), in its order;
    returns (mass_weight, schedule) with their defaults resolved (w for ``None``; "single" for
    the costs with one phase)."""
    if cost not in COSTS:
        raise SimplificationError(f"unknown cost {cost!r}; choose one of {sorted(COSTS)}")
    if placement not in PLACEMENTS:
        raise SimplificationError(
            f"unknown placement {placement!r}; choose one of {sorted(PLACEMENTS)}")
    if placement == "quadric" and cost != "spectral":
        raise SimplificationError(
            "the quadric placement is an option of the spectral cost (the qem cost already "
            "places vertices at the quadric minimiser)",
            fixes=[Fix("cost", "spectral"), Fix("placement", "optimal")])
    if mass_weight is None:
        mass_weight = DEFAULT_MASS_WEIGHT if cost == "spectral" else 0.0
    if (isinstance(mass_weight, bool) or not isinstance(mass_weight, Real)
            or not np.isfinite(mass_weight) or mass_weight < 0):
        raise SimplificationError(f"mass_weight must be a finite number ≥ 0, got {mass_weight!r}")
    if mass_weight > 0 and cost != "spectral":
        raise SimplificationError(
            f"a mass-preservation weight ({mass_weight:g}) applies to the spectral cost only",
            fixes=[Fix("cost", "spectral"), Fix("mass_weight", 0.0, "no mass term")])
    check_count("k", k)
    check_schedule(schedule)
    if cost != "spectral":
        schedule = "single"  # what runs: the other costs have one phase
    if not is_count(n_vertices, None):
        raise SimplificationError(f"n_vertices must be an integer, got {n_vertices!r}")
    if not (prereduce is None or prereduce == "auto" or is_count(prereduce)):
        raise SimplificationError(
            f"prereduce must be 'auto', None or a positive vertex count, got {prereduce!r}")
    check_prereducer(prereducer)
    if not (fine_spectrum == "auto" or isinstance(fine_spectrum, bool)):
        raise SimplificationError(
            f"fine_spectrum must be True, False or 'auto', got {fine_spectrum!r}")
    return mass_weight, schedule


def _check_target(V, F, n_vertices, k, prereduce, fine_spectrum):
    """The mesh validated and the target, k and the pre-reduction's working size checked
    against it (a warning when m < 3·k); returns (V, F, n_vertices, k, working size or None,
    fine_spectrum with "auto" resolved on the pre-reduced path)."""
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
    working = _working_size(prereduce, n, n_vertices)
    if working is not None:
        if working <= n_vertices:
            raise SimplificationError(
                f"a pre-reduced working mesh of {working} vertices must be larger than the "
                f"target of {n_vertices} vertices", fixes=[_AUTO_PREREDUCE])
        if working <= k:
            raise SimplificationError(
                f"a pre-reduced working mesh of {working} vertices must be larger than k = {k} "
                f"(it needs more than {k} vertices for its eigenpairs)",
                fixes=[_AUTO_PREREDUCE])
        if fine_spectrum == "auto":
            fine_spectrum = n <= AUTO_FINE_SPECTRUM_MAX
    # after every error: a call that is refused gets its error alone, not a warning too
    if n_vertices < 3 * k:
        warnings.warn(
            f"target of {n_vertices} vertices is below 3·k = {3 * k}: the coarse mesh is too "
            f"small to hold {k} eigenvectors well", SimplificationWarning, stacklevel=3)
    return V, F, n_vertices, k, working, fine_spectrum


def _simplify_direct(V, F, n_vertices: int, *, cost: str, k: int, placement: str,
                     mass_weight: float, progress: bool, schedule: str,
                     t_start: float) -> Simplification:
    """The direct path: eigenpairs of the unit-area input, the collapses, the coarse spectrum,
    the functional map and the energy."""
    n = V.shape[0]
    Vu, scale = normalize_area(V, F)
    L, mass = laplacian_operators(Vu, F)
    t0 = time.perf_counter()
    with stage(f"eigensolve ({n:,} vertices, k = {k})", progress):
        evals, evecs = laplacian_eigenpairs(L, mass, k)
    t_eig = time.perf_counter() - t0

    out, reached, t_red = _reduce(Vu, F, n_vertices, cost=cost, placement=placement,
                                  basis=evecs, k=k, mass_weight=float(mass_weight),
                                  schedule=schedule, progress=progress, stacklevel=4)
    cevals, cevecs, mass_c, t_ceig = _coarse_spectrum(out, k)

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
        schedule=schedule,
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


def _reduce(V: np.ndarray, F: np.ndarray, n_vertices: int, *, cost: str, placement: str,
            basis: np.ndarray, k: int, mass_weight: float, schedule: str, progress: bool,
            stacklevel: int):
    """Run the collapse engine on a unit-area mesh down to ``n_vertices``, phase by phase of
    ``collapse_schedule``; warn when it runs out of valid collapses. Returns (engine output,
    reached, seconds)."""
    t0 = time.perf_counter()
    phases = collapse_schedule(V.shape[0], n_vertices, k, cost=cost, schedule=schedule)
    engine = CollapseEngine(V, F, cost=cost, placement=placement,
                            basis=basis if cost == "spectral" else None,
                            mass_weight=MASS_WEIGHT_SCALE * k * mass_weight)
    reached = False
    for phase in phases:
        engine.set_phase(phase.cost, eager_radius=phase.eager_radius)
        lazy = ", lazy" if phase.cost == "spectral" and phase.eager_radius == 1 else ""
        reached = engine.run(phase.until, progress=progress,
                             desc=f"simplify ({phase.cost}{lazy})")
    out = engine.output(reached)
    del engine  # its per-vertex state is large; free it before the coarse eigensolve
    seconds = time.perf_counter() - t0
    if not reached:
        warnings.warn(
            f"no valid collapse remains at {out.vertices.shape[0]} vertices (target "
            f"{n_vertices}); the result is larger than asked", SimplificationWarning,
            stacklevel=stacklevel)
    return out, reached, seconds


def _coarse_spectrum(out, k: int):
    """min(k, m) eigenpairs of the coarse mesh (at the fine mesh's unit-area scale), its lumped
    mass and the seconds taken."""
    t0 = time.perf_counter()
    Lc, mass_c = laplacian_operators(out.vertices, out.faces)
    cevals, cevecs = laplacian_eigenpairs(Lc, mass_c, min(k, out.vertices.shape[0]))
    return cevals, cevecs, mass_c, time.perf_counter() - t0


def _count_components(F: np.ndarray, n: int) -> int:
    return int(np.unique(connected_components(F, n)).size)


def _working_size(prereduce, n: int, n_vertices: int) -> int | None:
    """Vertex count of the QEM-pre-reduced working mesh, or None for the direct path."""
    if prereduce is None:
        return None
    if prereduce == "auto":
        if n <= AUTO_PREREDUCE_THRESHOLD:
            return None
        working = max(AUTO_PREREDUCE_SIZE, 2 * n_vertices)
        return working if working < n else None
    return int(prereduce) if int(prereduce) < n else None


def _simplify_prereduced(V, F, n_vertices: int, working: int, *, cost: str, k: int,
                         placement: str, mass_weight: float, progress: bool,
                         fine_spectrum: bool, schedule: str, prereducer: str,
                         t_start: float) -> Simplification:
    """QEM pre-reduction to ``working`` vertices, then the requested cost on the working mesh.

    Everything is computed in the input's unit-area frame (the working and coarse meshes are
    not rescaled), so fine, working and coarse spectra are comparable. Memory: the QEM engine
    is released before the fine eigensolve (when asked for), so the peak is the larger of the
    engine state on the input (~1 KB per vertex) and the fine eigensolve (factor + Lanczos
    basis + the (n, K) eigenvectors).
    """
    timings: dict[str, float] = {}
    Vu, scale = normalize_area(V, F)

    pre = qem_prereduce(Vu, F, working, method=prereducer, progress=progress)
    timings["prereduce"] = pre.seconds
    if pre.note:
        instead = ("its collapses were replayed by the collapse engine" if pre.method == "replay"
                   else "the collapse engine ran alone")
        warnings.warn(f"the fast QEM pre-reduction's output was not used ({pre.note}); "
                      f"{instead} instead", SimplificationWarning, stacklevel=3)
    reached = pre.reached_target
    Vw, Fw = pre.vertices, pre.faces
    nw = Vw.shape[0]
    if nw <= n_vertices:  # pragma: no cover - both stop at or near `working` ≥ 2 × target
        raise SimplificationError(f"the pre-reduction stopped at {nw} vertices, not above the "
                                  f"target of {n_vertices}")
    if not reached:
        warnings.warn(f"the QEM pre-reduction stopped at {nw} vertices (asked {working})",
                      SimplificationWarning, stacklevel=3)

    Lw, mass_w = laplacian_operators(Vw, Fw)
    t0 = time.perf_counter()
    with stage(f"working eigensolve ({nw:,} vertices, k = {k})", progress):
        evals_w, evecs_w = laplacian_eigenpairs(Lw, mass_w, k)
    timings["working_eigensolve"] = time.perf_counter() - t0

    out, reached, timings["reduction"] = _reduce(
        Vw, Fw, n_vertices, cost=cost, placement=placement, basis=evecs_w, k=k,
        mass_weight=mass_weight, schedule=schedule, progress=progress, stacklevel=4)
    cevals, cevecs, mass_c, timings["coarse_eigensolve"] = _coarse_spectrum(out, k)

    # Composition: both factors are row-stochastic, so is the product.
    P = (out.restriction @ pre.restriction).tocsr()
    P.sort_indices()
    assignment = out.assignment[pre.assignment]
    if fine_spectrum:
        L, mass = laplacian_operators(Vu, F)
        t0 = time.perf_counter()
        with stage(f"eigensolve ({Vu.shape[0]:,} vertices, k = {k})", progress):
            evals, evecs = laplacian_eigenpairs(L, mass, k)
        timings["eigensolve"] = time.perf_counter() - t0
        R = P
        spectrum_of = "input"
    else:  # the working mesh stands in for the input (honestly labelled)
        L, mass, evals, evecs, R = Lw, mass_w, evals_w, evecs_w, out.restriction
        spectrum_of = "prereduced"
    PF = R @ evecs
    fmap = cevecs.T @ (mass_c[:, None] * PF)
    Z = (L @ evecs) / mass[:, None]
    energy, _ = spectral_energy(out.vertices, out.faces, PF, R @ Z)
    timings["total"] = time.perf_counter() - t_start
    return Simplification(
        vertices=out.vertices / scale, faces=out.faces, restriction=P, assignment=assignment,
        fine_eigenvalues=evals, coarse_eigenvalues=cevals, fmap=fmap, energy=energy,
        cost=cost, placement=placement, mass_weight=mass_weight, schedule=schedule, k=k,
        n_collapses=pre.n_collapses + out.n_collapses,
        n_rejections=pre.n_rejections + out.n_rejections,
        n_reevaluations=pre.n_reevaluations + out.n_reevaluations,
        reached_target=reached, timings=timings, fine_eigenvectors=evecs,
        coarse_eigenvectors=cevecs, scale=scale, prereduced_vertices=nw,
        spectrum_of=spectrum_of, prereducer=pre.method,
    )
