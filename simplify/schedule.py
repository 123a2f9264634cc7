"""The collapse schedule: which cost and which re-evaluation radius the engine uses when.

The spectral cost pays for its K-wide rows at every candidate it evaluates (~10 µs at K = 100
against ~2 µs for QEM), and with the default eager radius 2 it re-evaluates ~40 candidates per
collapse. Most collapses of a fine mesh happen while the mesh holds far more vertices than its
K eigenvectors need, where ΔE is tiny for every candidate and the greedy order among them is
decided by noise. The ``"auto"`` schedule (ours) therefore runs three phases on one engine,
which carries the fine basis (PF, PZ) through all of them, so the spectral phases see the true
restriction of the input's eigenfunctions (no working-mesh eigensolve):

1. **QEM** (Garland–Heckbert, radius 1: a QEM cost depends only on the edge's two endpoints, so
   this is nearly radius 2's greedy order) while the mesh has more than
   ``QEM_VERTICES_PER_EIGENVECTOR · K`` vertices;
2. the **spectral cost with lazy re-evaluation** (radius 1: stale candidates are re-evaluated
   when popped) while it has more than ``LAZY_VERTICES_PER_EIGENVECTOR · K``;
3. the **spectral cost**, radius 2, down to the target.

Each boundary is also kept at least ``TARGET_MARGIN`` × the target, so that the spectral cost
always decides the last collapses. The boundaries 80·K and 50·K are the lowest that kept
‖C‖_L, ‖C‖_D and the matching error of the spectral cost alone (lower ones cost both; the
measurements: docs/benchmarks.md, "Fast shape stage (issue 18)"); meshes of up to 50·K
vertices are reduced exactly as with ``"single"``.
``"single"`` runs the requested cost from the first collapse to the last (radius 2 for the
spectral cost, 1 for the others), as the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass

from simplify.errors import Fix, SimplificationError

#: The schedules :func:`collapse_schedule` knows.
SCHEDULES = ("auto", "single")
#: Phase 1 (QEM) runs while the mesh has more than this many vertices per eigenvector.
QEM_VERTICES_PER_EIGENVECTOR = 80
#: Phase 2 (lazy spectral) runs while the mesh has more than this many vertices per eigenvector.
LAZY_VERTICES_PER_EIGENVECTOR = 50
#: Both phase boundaries stay at least this factor above the target.
TARGET_MARGIN = 2
#: Eager re-evaluation radius of each cost when it runs alone (see ``CollapseEngine``).
SINGLE_RADIUS = {"spectral": 2, "qem": 1, "edge_length": 1}


def check_schedule(schedule: str) -> str:
    """``schedule`` if it is one of :data:`SCHEDULES`, else SimplificationError (the one check
    of the option: ``simplify_mesh``, ``ShapeOptions`` and :func:`collapse_schedule`)."""
    if schedule not in SCHEDULES:
        raise SimplificationError(f"unknown schedule {schedule!r}; choose one of {SCHEDULES}",
                                  fixes=[Fix("schedule", "auto")])
    return schedule


@dataclass(frozen=True)
class CollapsePhase:
    """One phase of a reduction: collapse with ``cost`` until ``until`` vertices remain.

    Attributes:
        cost: "spectral", "qem" or "edge_length".
        eager_radius: the engine's eager re-evaluation radius in this phase (1 or 2).
        until: vertex count at which the phase ends (the target for the last phase).
    """

    cost: str
    eager_radius: int
    until: int


def collapse_schedule(n: int, target: int, k: int, *, cost: str = "spectral",
                      schedule: str = "auto") -> tuple[CollapsePhase, ...]:
    """The phases that take an n-vertex mesh to ``target`` vertices (see the module docstring).

    Args:
        n: vertices of the mesh to reduce. target: vertices to reach (target < n).
        k: eigenvectors K carried by the spectral cost.
        cost: the requested cost; only "spectral" has more than one phase.
        schedule: "auto" or "single".

    Returns:
        A non-empty tuple of phases with strictly decreasing ``until``, the last one at
        ``target`` with the requested cost; phases that would not collapse anything are left out.
    """
    check_schedule(schedule)
    last = CollapsePhase(cost, SINGLE_RADIUS[cost], target)
    if schedule == "single" or cost != "spectral":
        return (last,)
    floor = TARGET_MARGIN * target
    qem_until = max(QEM_VERTICES_PER_EIGENVECTOR * k, floor)
    lazy_until = max(LAZY_VERTICES_PER_EIGENVECTOR * k, floor)
    phases = []
    if qem_until < n:
        phases.append(CollapsePhase("qem", 1, qem_until))
    if lazy_until < min(n, qem_until):
        phases.append(CollapsePhase("spectral", 1, lazy_until))
    phases.append(last)
    return tuple(phases)
