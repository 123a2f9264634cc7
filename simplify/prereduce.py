"""QEM pre-reduction of big meshes to a working size, with its restriction and assignment.

Three implementations of one step (``simplify_mesh(prereduce=...)`` picks the working size):

* ``"fast"``: `fast-simplification <https://github.com/pyvista/fast-simplification>`_
  (pyvista's decimation: Garland–Heckbert quadrics collapsed in threshold passes, compiled).
  Its collapse records are replayed by the library into the assignment (each input vertex →
  the working vertex it was merged into). The restriction is the mass-weighted mean over each
  merged cluster, P[k, i] = M_ii / Σ_{j→k} M_jj: the M-orthogonal projection onto the
  clusters' indicator functions, row-stochastic and exact for the collapses made (the
  library does not report where each intermediate vertex was placed, which the engine's
  merge rule would need). The output is checked (a valid oriented manifold with as many
  components as the input, no triangle below the engine's quality floor or the input's
  worst).
* ``"replay"``: the library's collapse records committed in their order by this package's
  collapse engine with the QEM cost, each one only where the engine's checks accept it
  (link condition, flips, quality floor; ``CollapseEngine.replay``), in passes until a pass
  adds almost nothing; then the engine's greedy queue collapses the rest to the exact size.
  Positions and P are the engine's (METHOD §2), so the output is valid by construction.
* ``"engine"``: the collapse engine alone (greedy, a link-condition and flip check per
  collapse; P merged with each collapse's placement parameter, as in METHOD §2).

``"auto"`` (default) is ``"fast"``, falling back to ``"replay"`` (with the records already
computed) when its check fails, as on noisy surfaces (folded faces: the library skips the
link condition). Speed and spectral quality of each: ``docs/benchmarks.md`` ("QEM
pre-reduction").
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from simplify._geometry_kernels import MIN_TRIANGLE_QUALITY
from simplify.engine import CollapseEngine
from simplify.errors import Fix, MeshError, SimplificationError
from simplify.operators import face_areas, mesh_edges, vertex_masses
from simplify.progress import stage
from simplify.validation import connected_components, validate_mesh

PREREDUCERS = ("auto", "fast", "replay", "engine")
#: fast-simplification aims at a face count, so its vertex count is approximate (boundaries
#: shrink at their own rate); below this fraction of the asked size "replay" runs instead
#: (the working size is ≥ 2 × the target, so the target stays below it).
MIN_SIZE_RATIO = 0.9
#: ``"replay"`` reads the records again while a pass still commits this share of the
#: collapses left to do (a rejected record makes later ones about its vertices fail too; a
#: second pass recovers some, a third almost none: 18,000 then 1,200 on a noisy armadillo).
REPLAY_MIN_GAIN = 0.05


def check_prereducer(prereducer: str) -> str:
    """``prereducer`` if it is one of :data:`PREREDUCERS`, else SimplificationError (the one
    check of the option: ``simplify_mesh`` and :func:`qem_prereduce`)."""
    if prereducer not in PREREDUCERS:
        raise SimplificationError(
            f"prereducer must be one of {', '.join(map(repr, PREREDUCERS))}, got "
            f"{prereducer!r}")
    return prereducer


@dataclass(frozen=True)
class Prereduction:
    """A QEM pre-reduction (n input vertices → w working vertices), at the input's scale.

    Attributes:
        vertices: (w, 3) float64 working-mesh positions.
        faces: (g, 3) int64 working-mesh triangles.
        restriction: (w, n) CSR, non-negative, rows summing to 1.
        assignment: (n,) int64, the working vertex each input vertex was merged into.
        method: "fast", "replay" or "engine", the implementation that produced it.
        note: why the library's own output was not used ("" otherwise).
        n_collapses, n_rejections, n_reevaluations: the engine's counters (collapses only
            for "fast"; with "replay" a record rejected in two passes counts twice).
        n_replayed: the library's records the engine committed ("replay"; 0 otherwise).
        reached_target: False when the engine ran out of valid collapses.
        seconds: wall time.
    """

    vertices: np.ndarray
    faces: np.ndarray
    restriction: sp.csr_matrix
    assignment: np.ndarray
    method: str
    note: str
    n_collapses: int
    n_rejections: int
    n_reevaluations: int
    reached_target: bool
    seconds: float
    n_replayed: int = 0


def qem_prereduce(V: np.ndarray, F: np.ndarray, n_vertices: int, *, method: str = "auto",
                  progress: bool = False) -> Prereduction:
    """Reduce a validated manifold mesh (V (n, 3), F (f, 3)) to about ``n_vertices`` vertices
    with the QEM cost. ``"engine"`` stops at exactly ``n_vertices`` (unless no valid collapse
    is left); ``"fast"`` asks for the face count a mesh of that many vertices and the input's
    Euler characteristic has (:func:`target_faces`): exact for closed meshes, approximate with
    boundaries (at least MIN_SIZE_RATIO × ``n_vertices``, else ``"replay"`` runs); without
    the library's records (the library missing, or no reduction to ask of it) ``"auto"`` and
    ``"replay"`` run the engine alone and say why in ``note``."""
    check_prereducer(method)
    t0 = time.perf_counter()
    if method == "engine":
        return _finish(_engine(V, F, n_vertices, progress), "engine", "", t0)
    with stage(f"pre-reduce (fast-simplification, {V.shape[0]:,} → {n_vertices:,} "
               "vertices)", progress):
        collapses, result, note = _fast(V, F, n_vertices, check=method != "replay")
    if result is not None:
        return _finish(result, "fast", "", t0)
    if collapses is None and method != "fast":
        return _finish(_engine(V, F, n_vertices, progress), "engine", note, t0)
    if method == "fast":
        raise SimplificationError(
            f"the fast-simplification pre-reduction failed: {note}",
            fixes=[Fix("prereducer", "replay", "its collapses replayed by the engine"),
                   Fix("prereducer", "engine", "the collapse engine")])
    return _finish(_replay(V, F, n_vertices, collapses, progress), "replay", note, t0)


def _finish(parts: dict, method: str, note: str, t0: float) -> Prereduction:
    return Prereduction(method=method, note=note, seconds=time.perf_counter() - t0, **parts)


def _engine(V, F, n_vertices: int, progress: bool) -> dict:
    qem = CollapseEngine(V, F, cost="qem", placement="optimal")
    return _engine_result(qem, qem.run(n_vertices, progress=progress, desc="pre-reduce (qem)"))


def _replay(V, F, n_vertices: int, collapses: np.ndarray, progress: bool) -> dict:
    """The library's records committed by the engine where it accepts them (passes while
    one commits REPLAY_MIN_GAIN of what is left), then its greedy queue to ``n_vertices``."""
    qem = CollapseEngine(V, F, cost="qem", placement="optimal")
    replayed = 0
    while qem.n_alive > n_vertices:
        left = qem.n_alive - n_vertices
        qem.replay(collapses, n_vertices, progress=progress, desc="pre-reduce (replay)")
        gained = left - (qem.n_alive - n_vertices)
        replayed += gained
        if gained < REPLAY_MIN_GAIN * left:
            break
    reached = qem.run(n_vertices, progress=progress, desc="pre-reduce (qem)")
    return dict(_engine_result(qem, reached), n_replayed=replayed)


def _engine_result(qem: CollapseEngine, reached: bool) -> dict:
    out = qem.output(reached)
    del qem
    gc.collect()  # the engine's state is ~1 KB per input vertex; free it before eigensolves
    return dict(vertices=out.vertices, faces=out.faces, restriction=out.restriction,
                assignment=out.assignment, n_collapses=out.n_collapses,
                n_rejections=out.n_rejections, n_reevaluations=out.n_reevaluations,
                reached_target=reached)


def target_faces(F: np.ndarray, n: int, n_vertices: int) -> int:
    """Faces of a mesh with ``n_vertices`` vertices and the Euler characteristic χ of the
    input (n vertices, F (f, 3)): 3f = 2e − b and n − e + f = χ give f = 2(n_vertices − χ) − b,
    with the b boundary edges of the input scaled like a length, b·sqrt(n_vertices / n)
    (decimation shortens boundaries by about that)."""
    edges, counts = mesh_edges(F, return_counts=True)
    chi = n - edges.shape[0] + F.shape[0]
    boundary = np.count_nonzero(counts == 1) * np.sqrt(n_vertices / n)
    return max(int(round(2 * (n_vertices - chi) - boundary)), 4)


def _fast(V, F, n_vertices: int, *, check: bool = True
          ) -> tuple[np.ndarray | None, dict | None, str]:
    """fast-simplification's collapse records (c, 2) (None if the library cannot run) and,
    when ``check``, its reduction with the replayed assignment if it passes the check:
    (records, result or None, why not)."""
    try:
        import fast_simplification
    except ImportError:  # pragma: no cover - a core dependency; kept for broken installs
        return None, None, "fast-simplification is not installed"
    n = V.shape[0]
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    goal = target_faces(F, n, n_vertices)
    if goal >= F.shape[0]:
        return None, None, f"the target of {goal} faces is not below the input's {F.shape[0]}"
    _, _, collapses = fast_simplification.simplify(V, F, target_count=goal,
                                                   return_collapses=True)
    collapses = np.asarray(collapses, dtype=np.int64).reshape(-1, 2)
    if not check:
        return collapses, None, ""
    Vw, Fw, assignment = fast_simplification.replay_simplification(V, F, collapses)
    Fw = np.asarray(Fw, dtype=np.int64).reshape(-1, 3)
    assignment = np.asarray(assignment, dtype=np.int64)
    why = _check_working(V, F, Vw, Fw, assignment, n_vertices)
    if why:
        return collapses, None, why
    P = cluster_mean_restriction(assignment, vertex_masses(V, F), Vw.shape[0])
    return collapses, dict(vertices=np.asarray(Vw, dtype=np.float64), faces=Fw, restriction=P,
                           assignment=assignment, n_collapses=int(len(collapses)),
                           n_rejections=0, n_reevaluations=0, reached_target=True), ""


def cluster_mean_restriction(assignment: np.ndarray, mass: np.ndarray,
                             n_clusters: int) -> sp.csr_matrix:
    """(w, n) CSR P[k, i] = M_ii / Σ_{j: a_j = k} M_jj for a_i = k: the mass-weighted mean over
    each cluster of an assignment a (n,) with values in range(w) and masses M (n,) > 0; the
    M-orthogonal projection onto the clusters' indicator functions (rows sum to 1)."""
    n = assignment.shape[0]
    cluster_mass = np.bincount(assignment, weights=mass, minlength=n_clusters)
    P = sp.csr_matrix((mass / cluster_mass[assignment], (assignment, np.arange(n))),
                      shape=(n_clusters, n))
    P.sort_indices()
    return P


def _check_working(V, F, Vw, Fw, assignment, n_vertices: int) -> str:
    """Why the library's working mesh cannot be used ("" if it can)."""
    w = Vw.shape[0]
    if not MIN_SIZE_RATIO * n_vertices <= w < V.shape[0]:
        return (f"it stopped at {w} vertices, asked {n_vertices} (it aims at a face count; "
                f"at least {MIN_SIZE_RATIO:g}× the asked size is accepted)")
    if assignment.shape != (V.shape[0],) or assignment.min() < 0 or assignment.max() >= w:
        return "its collapse replay does not assign every input vertex to a working vertex"
    if np.bincount(assignment, minlength=w).min() == 0:
        return "a working vertex has no input vertex merged into it"
    try:
        validate_mesh(Vw, Fw)
    except MeshError as err:  # its first sentence: what is wrong, not how to fix the output
        return f"its output is not a valid manifold mesh ({str(err).split(';')[0]})"
    n_in = np.unique(connected_components(F, V.shape[0])).size
    n_out = np.unique(connected_components(Fw, w)).size
    if n_out != n_in:
        return f"its output has {n_out} connected components, the input {n_in}"
    # The engine's rule: no new triangle below the floor, unless the input was already worse.
    floor = min(MIN_TRIANGLE_QUALITY, float(triangle_quality(V, F).min()))
    low = int(np.count_nonzero(triangle_quality(Vw, Fw) < floor))
    if low:
        return f"its output has {low} triangles of quality below {floor:.3g}"
    return ""


def triangle_quality(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(f,) 4√3 A / (ℓ1² + ℓ2² + ℓ3²) per triangle: 1 for equilateral, 0 for degenerate."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    l2 = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(l2 > 0, 4.0 * np.sqrt(3.0) * face_areas(V, F) / l2, 0.0)
