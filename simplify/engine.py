"""Greedy edge-collapse engine: state construction, the chunked run loop, and output extraction.

The hot loop lives in the numba kernels (``cache=True``): the greedy loop in
:mod:`simplify._collapse`, the state it runs on in :mod:`simplify._kernel_state` (whose
docstring lists the other kernel modules). This module builds the
kernel state from a validated mesh, drives the kernels chunk by chunk (so a tqdm bar can show
progress and adjacency capacity can grow), and turns the final state into the coarse mesh, the
sparse restriction P and the binary assignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from simplify import _collapse, _evaluate, _heap, _qem, _spectral_cost
from simplify import _kernel_state as kstate
from simplify.operators import mesh_edges
from simplify.schedule import SINGLE_RADIUS

#: The collapse costs: name → kernel code. The one registry of cost names (the API, the
#: command line and the pictures read it); a new cost gets its kernel branch and a name here.
COSTS = {"spectral": kstate.COST_SPECTRAL, "qem": kstate.COST_QEM,
         "edge_length": kstate.COST_EDGE_LENGTH}
#: The cost names, in the registry's order.
COST_NAMES: tuple[str, ...] = tuple(COSTS)
PLACEMENTS = {"optimal": kstate.PLACEMENT_OPTIMAL, "midpoint": kstate.PLACEMENT_MIDPOINT,
              "quadric": kstate.PLACEMENT_QUADRIC}
MIN_COMPONENT_VERTICES = 4


def _incidence(items: np.ndarray, n: int, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, capacity) lists of the row ids of ``items`` ((r, c) vertex ids) at each vertex."""
    owner = items.ravel()
    row = np.repeat(np.arange(items.shape[0], dtype=np.int64), items.shape[1])
    order = np.argsort(owner, kind="stable")
    owner = owner[order]
    row = row[order]
    counts = np.bincount(owner, minlength=n).astype(np.int64)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(owner.size) - start[owner]
    table = np.full((n, capacity), -1, dtype=np.int64)
    table[owner, slot] = row
    return table, counts


@dataclass
class EngineOutput:
    """Raw result of a reduction, at unit area."""

    vertices: np.ndarray  # (m, 3)
    faces: np.ndarray  # (g, 3)
    restriction: sp.csr_matrix  # (m, n)
    assignment: np.ndarray  # (n,)
    restricted_basis: np.ndarray | None  # (m, K) P F kept incrementally (spectral cost only)
    reached_target: bool
    n_collapses: int
    n_rejections: int
    n_reevaluations: int
    rejections: dict[str, int]


class CollapseEngine:
    """Greedy edge collapse on a validated, manifold, consistently oriented mesh.

    Args:
        V: (n, 3) float64 positions (unit area for the spectral cost).
        F: (f, 3) int64 triangles.
        cost: "spectral", "qem" or "edge_length".
        placement: "optimal" (spectral: parabola on the segment; qem: quadric minimiser),
            "midpoint", or "quadric" (spectral only: the parabola's samples plus the quadric
            minimiser as an off-segment candidate).
        basis: (n, K) M-orthonormal eigenvectors F (required for the spectral cost).
        eager_radius: after a collapse, re-evaluate at once the edges at the merged vertex (1),
            every edge with an endpoint in its closed 1-ring (2), in its 2-ring (3: exactly
            the edges whose spectral cost changed), or only the link edges (4: both ends in
            the merged vertex's closed 1-ring). Other queued edges are re-evaluated lazily
            when popped (revision stamps). None (default): 2 for the spectral cost (the exact
            order, 3, was not better and 3× slower; docs/benchmarks.md), 1 for the others,
            whose cost depends only on the edge's two endpoints (``simplify.schedule``).
            :meth:`set_phase` changes the cost and radius between runs (a schedule's phases).
        mass_weight: μ ≥ 0 of the optional mass-preservation term μ Σ_v (M̃_v − ρ_v)² ‖PF_v‖⁴
            added to the spectral cost (ours; 0 is the paper's cost). ρ_v is the fine mass merged
            into v; the term is a local surrogate of ‖C‖_D² (see ``_spectral_cost._mass_term``).
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, *, cost: str = "spectral",
                 placement: str = "optimal", basis: np.ndarray | None = None,
                 eager_radius: int | None = None, mass_weight: float = 0.0) -> None:
        F = np.ascontiguousarray(F, dtype=np.int64).copy()
        n = V.shape[0]
        # Row n of X, PF and PZ is the kernels' scratch row for a candidate collapse.
        X = np.zeros((n + 1, 3))
        X[:n] = V
        if cost not in COSTS:
            raise ValueError(f"unknown cost {cost!r}")
        spectral = cost == "spectral"
        if spectral:
            if basis is None or basis.shape[0] != n:
                raise ValueError("the spectral cost needs an (n, K) basis")
            PF = np.zeros((n + 1, basis.shape[1]))
            PF[:n] = basis
        else:
            PF = np.zeros((n + 1, 1))
        K = PF.shape[1]
        if eager_radius is None:
            eager_radius = SINGLE_RADIUS[cost]
        edges, face_count = mesh_edges(F, return_counts=True)
        n_edges = edges.shape[0]
        vf_count = np.bincount(F.ravel(), minlength=n)
        capf = int(max(16, 2 * vf_count.max()))
        vf, vfc = _incidence(F, n, capf)
        ve, vec = _incidence(edges, n, capf + 2)
        boundary = np.zeros(n, dtype=bool)
        boundary[edges[face_count == 1].ravel()] = True
        adj = sp.coo_matrix((np.ones(n_edges), (edges[:, 0], edges[:, 1])), shape=(n, n))
        n_comp, comp = connected_components(adj, directed=False)
        comp = comp.astype(np.int64)
        self.n_components = int(n_comp)
        self.state = kstate.State(
            X=X, F=F, face_alive=np.ones(F.shape[0], dtype=bool), vf=vf, vfc=vfc, ve=ve, vec=vec,
            e_uv=edges.copy(), e_alive=np.ones(n_edges, dtype=bool),
            e_cost=np.full(n_edges, np.inf), e_alpha=np.full(n_edges, 0.5),
            e_pos=np.zeros((n_edges, 3)), e_time=np.zeros(n_edges, dtype=np.int64),
            heap=np.zeros(n_edges, dtype=np.int64), hpos=np.full(n_edges, -1, dtype=np.int64),
            rev=np.zeros(n, dtype=np.int64), v_alive=np.ones(n, dtype=bool), boundary=boundary,
            comp=comp, comp_size=np.bincount(comp).astype(np.int64),
            PF=PF, PZ=np.zeros_like(PF), LPF=np.zeros((n, K)), mass=np.zeros(n),
            Ev=np.zeros(n), rho=np.zeros(n), mass_weight=np.array([float(mass_weight)]),
            Q=np.zeros((n, 10)), group=np.arange(n, dtype=np.int64),
            tree_child=np.full((max(n - 1, 1), 2), -1, dtype=np.int64),
            tree_weight=np.zeros((max(n - 1, 1), 2)),
            counters=np.zeros(kstate.N_COUNTERS, dtype=np.int64),
            params=np.array([COSTS[cost], PLACEMENTS[placement], MIN_COMPONENT_VERTICES,
                             eager_radius],
                            dtype=np.int64),
        )
        self.state.counters[kstate.C_ALIVE] = n
        self.cost = cost
        self.placement = placement
        self.active_cost = cost
        self._scratch = kstate.make_scratch(n, capf, K)
        if spectral:
            _spectral_cost.init_spectral(self.state)
            self.state.rho[:] = self.state.mass
        self._quadrics = cost == "qem" or placement == "quadric"
        if self._quadrics:
            _qem.init_quadrics(self.state)
        self._queued = False

    def set_phase(self, cost: str, *, eager_radius: int) -> None:
        """Collapse with ``cost`` and ``eager_radius`` from now on (one phase of a schedule).

        An engine built for the spectral cost keeps merging PF and PZ through phases of another
        cost; switching back recomputes every live vertex's L̃PF row, mass and E_v from the
        current mesh (``_spectral_cost.refresh_spectral``), so ΔE stays exact. Switching to QEM
        adds the quadrics of the current faces (once). The queue, if built, is re-evaluated
        with the new cost. The spectral cost needs an engine built with its basis.
        """
        if cost not in COSTS:
            raise ValueError(f"unknown cost {cost!r}")
        if cost == "spectral" and self.cost != "spectral":
            raise ValueError("the spectral cost needs an engine built for it, with its basis")
        if eager_radius not in (1, 2, 3, 4):
            raise ValueError(f"eager_radius must be 1, 2, 3 or 4, got {eager_radius!r}")
        S = self.state
        changed = cost != self.active_cost
        if cost == "qem" and not self._quadrics:
            _qem.init_quadrics(S)
            self._quadrics = True
        if cost == "spectral" and changed:
            _spectral_cost.refresh_spectral(S)
        # The quadric placement is the spectral cost's option; QEM's own optimum stands in.
        placement = self.placement if cost == "spectral" else (
            "midpoint" if self.placement == "midpoint" else "optimal")
        S.params[0] = COSTS[cost]
        S.params[1] = PLACEMENTS[placement]
        S.params[3] = eager_radius
        self.active_cost = cost
        if changed and self._queued:
            _evaluate.evaluate_all(S, self._scratch)
            _heap.heap_build_from(S.heap, S.hpos, S.e_cost, S.counters[kstate.C_HEAP])

    # -- queue ---------------------------------------------------------------------------
    def _build_queue(self) -> None:
        S = self.state
        _evaluate.evaluate_all(S, self._scratch)
        # The live edges (all of them, unless :meth:`replay` ran), in id order.
        live = np.flatnonzero(S.e_alive)
        S.heap[: live.size] = live
        S.hpos[:] = -1
        S.hpos[live] = np.arange(live.size)
        S.counters[kstate.C_HEAP] = live.size
        _heap.heap_build_from(S.heap, S.hpos, S.e_cost, live.size)
        self._queued = True

    def _grow(self) -> None:
        """Double the per-vertex adjacency capacity (rare: only around very high degrees)."""
        S = self.state
        n = S.vf.shape[0]
        capf = 2 * S.vf.shape[1]
        vf = np.full((n, capf), -1, dtype=np.int64)
        vf[:, : S.vf.shape[1]] = S.vf
        ve = np.full((n, capf + 2), -1, dtype=np.int64)
        ve[:, : S.ve.shape[1]] = S.ve
        self.state = S._replace(vf=vf, ve=ve)
        self._scratch = kstate.make_scratch(n, capf, S.PF.shape[1])

    @property
    def n_alive(self) -> int:
        return int(self.state.counters[kstate.C_ALIVE])

    def run(self, target: int, *, progress: bool = False, desc: str = "collapsing") -> bool:
        """Collapse until ``target`` vertices remain; False if no valid collapse was left."""
        if not self._queued:
            self._build_queue()
        total = max(self.n_alive - target, 0)
        chunk = max(total // 200, 64)
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=total, desc=desc, unit="collapse", leave=False)
        try:
            while True:
                before = self.n_alive
                status = _collapse.run(self.state, self._scratch, target, chunk)
                if bar is not None:
                    bar.update(before - self.n_alive)
                if status == kstate.STATUS_NEED_CAPACITY:
                    self._grow()
                elif status != kstate.STATUS_CHUNK_DONE:
                    return status == kstate.STATUS_TARGET_REACHED
        finally:
            if bar is not None:
                bar.close()

    def replay(self, collapses: np.ndarray, target: int, *, progress: bool = False,
               desc: str = "replaying") -> int:
        """Commit another decimator's collapses in their order, each where this engine accepts
        it (``_collapse.replay``: link, boundary and component rules, a valid placement with
        this engine's cost, P's weights by its rule), until ``target`` vertices remain.

        Args:
            collapses: (c, 2) int input vertex ids, row (a, b): b was merged into a.
            target: stop at this many live vertices.
        Returns:
            the number of records skipped (rejected, or no longer an edge). Only before the
            queue is built (the first :meth:`run`); :meth:`run` continues from the result.
        """
        if self._queued:
            raise ValueError("replay() must come before run(): the queue is already built")
        collapses = np.ascontiguousarray(collapses, dtype=np.int64)
        if collapses.ndim != 2 or collapses.shape[1] != 2:
            raise ValueError(f"collapses must be (c, 2), got {collapses.shape}")
        before_alive = self.n_alive
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=max(before_alive - target, 0), desc=desc, unit="collapse",
                       leave=False)
        start = 0
        chunk = max(collapses.shape[0] // 200, 64)
        try:
            while True:
                alive = self.n_alive
                stop = min(start + chunk, collapses.shape[0])
                start, status = _collapse.replay(self.state, self._scratch, collapses[:stop],
                                                 start, target)
                if bar is not None:
                    bar.update(alive - self.n_alive)
                if status == kstate.STATUS_NEED_CAPACITY:
                    self._grow()
                elif status == kstate.STATUS_TARGET_REACHED or start >= collapses.shape[0]:
                    break
        finally:
            if bar is not None:
                bar.close()
        return start - (before_alive - self.n_alive)

    # -- single operations (tests, diagnostics) ---------------------------------------------
    def find_edge(self, a: int, b: int) -> int:
        S = self.state
        for e in S.ve[a, : S.vec[a]]:
            if b in S.e_uv[e]:
                return int(e)
        raise KeyError(f"({a}, {b}) is not an edge")

    def delta_energy(self, a: int, b: int, alpha: float) -> float:
        """Local spectral ΔE of collapsing b into a at placement α (inf when invalid)."""
        return float(_evaluate.delta_at(self.state, self._scratch, a, b, float(alpha)))

    def delta_energy_or_cost(self, a: int, b: int) -> float:
        """Queue key of collapsing b into a with this engine's cost (inf when invalid)."""
        S = self.state
        e = self.find_edge(a, b)
        if S.e_uv[e, 0] != a:
            S.e_uv[e] = (a, b)
        _evaluate.evaluate_edge(S, self._scratch, e)
        if S.hpos[e] >= 0:
            _heap._heap_fix(S.heap, S.hpos, S.e_cost, S.counters[kstate.C_HEAP], e)
        return float(S.e_cost[e])

    def collapse_edge(self, a: int, b: int, alpha: float) -> None:
        """Collapse b into a at x = (1−α)x_a + αx_b, without consulting the queue."""
        S = self.state
        e = self.find_edge(a, b)
        if S.e_uv[e, 0] != a:
            S.e_uv[e] = (a, b)
        if not _collapse.capacity_ok(S, a, b):
            self._grow()
            S = self.state
        x = (1 - alpha) * S.X[a] + alpha * S.X[b]
        _collapse.collapse(S, self._scratch, e, float(alpha), x)

    # -- output ------------------------------------------------------------------------------
    def current_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices (m, 3), faces (g, 3), alive vertex ids (m,)) of the current mesh."""
        S = self.state
        alive = np.flatnonzero(S.v_alive)
        new_id = np.full(S.vf.shape[0], -1, dtype=np.int64)
        new_id[alive] = np.arange(alive.size)
        faces = new_id[S.F[S.face_alive]]
        return S.X[alive].copy(), faces, alive

    @property
    def energy(self) -> float:
        """Current E = Σ E_v as tracked by the engine (spectral cost only)."""
        return float(self.state.Ev.sum())

    def output(self, reached_target: bool) -> EngineOutput:
        S = self.state
        n = S.vf.shape[0]
        vertices, faces, alive = self.current_mesh()
        n_coll = int(S.counters[kstate.C_TIME])
        roots = S.group[alive]
        weight, root = _collapse.restriction_weights(S.tree_child, S.tree_weight, n, n_coll, roots)
        row_of_root = np.full(n + n_coll, -1, dtype=np.int64)
        row_of_root[roots] = np.arange(alive.size)
        rows = row_of_root[root]
        assignment = rows.copy()
        keep = weight > 0.0
        P = sp.csr_matrix((weight[keep], (rows[keep], np.flatnonzero(keep))),
                          shape=(alive.size, n))
        P.sort_indices()
        c = S.counters
        return EngineOutput(
            vertices=vertices, faces=faces, restriction=P, assignment=assignment,
            restricted_basis=S.PF[alive].copy() if self.cost == "spectral" else None,
            reached_target=reached_target, n_collapses=n_coll,
            n_rejections=int(c[kstate.C_REJECT]), n_reevaluations=int(c[kstate.C_REEVAL]),
            rejections={"link": int(c[kstate.C_REJECT_LINK]),
                        "boundary": int(c[kstate.C_REJECT_BOUNDARY]),
                        "geometry": int(c[kstate.C_REJECT_GEOMETRY]),
                        "component": int(c[kstate.C_REJECT_COMPONENT])},
        )
