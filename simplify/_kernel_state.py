"""Shared state and constants of the compiled edge-collapse kernels (see ``docs/METHOD.md`` §2–§4).

All state lives in the arrays of a :class:`State` namedtuple so that the Python driver
(:mod:`simplify.engine`) can run the reduction in chunks (for a progress bar) and grow the
adjacency capacity between chunks. Every index that reaches these kernels has been validated by
:func:`simplify.validation.validate_mesh` and by the driver; the kernels do not re-check bounds.

Notation: edge (a, b), a kept and b removed; α ∈ [0, 1] the placement on the segment,
x = (1−α) x_a + α x_b; H = {a, b} ∪ N(a) ∪ N(b) the closed 1-ring of the edge; O the faces
touching a or b (the only faces a collapse changes).

The kernels are split by purpose: :mod:`simplify._heap` (the priority queue),
:mod:`simplify._geometry_kernels` (validity and the edge's neighbourhood),
:mod:`simplify._spectral_cost`, :mod:`simplify._qem`, :mod:`simplify._evaluate` (the cost and
placement of one candidate) and :mod:`simplify._collapse` (committing collapses, the greedy
loop, the restriction weights). This module holds what they share: the cost / placement /
status codes, the counter slots, the rejection reasons, and the :class:`State` and
:class:`Scratch` arrays.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

COST_SPECTRAL = 0
COST_QEM = 1
COST_EDGE_LENGTH = 2

PLACEMENT_OPTIMAL = 0
PLACEMENT_MIDPOINT = 1
PLACEMENT_QUADRIC = 2  # spectral cost only: the parabola samples plus the QEM minimiser (ours)

STATUS_CHUNK_DONE = 0
STATUS_TARGET_REACHED = 1
STATUS_NO_VALID_COLLAPSE = 2
STATUS_NEED_CAPACITY = 3

# Counter slots (State.counters).
C_TIME = 0  # collapse clock: number of collapses so far
C_ALIVE = 1  # number of live vertices
C_HEAP = 2  # heap size
C_REEVAL = 3  # stale candidates re-evaluated on pop
C_REJECT = 4  # evaluations that found no valid placement
C_REJECT_LINK = 5
C_REJECT_BOUNDARY = 6
C_REJECT_GEOMETRY = 7
C_REJECT_COMPONENT = 8
N_COUNTERS = 9

State = namedtuple(
    "State",
    [
        "X",  # (n + 1, 3) positions (unit area); row n holds the candidate position
        "F",  # (f, 3) faces; b is replaced by a in place on collapse
        "face_alive",  # (f,) bool
        "vf",  # (n, capf) incident faces of each vertex
        "vfc",  # (n,) number of incident faces
        "ve",  # (n, cape) incident edges
        "vec",  # (n,)
        "e_uv",  # (E, 2) edge endpoints
        "e_alive",  # (E,) bool
        "e_cost",  # (E,) queue key (inf: invalid)
        "e_alpha",  # (E,) placement on the segment, used for P
        "e_pos",  # (E, 3) placement position
        "e_time",  # (E,) collapse clock when evaluated
        "heap",  # (E,) edge ids, binary min-heap on e_cost
        "hpos",  # (E,) position in heap or -1
        "rev",  # (n,) collapse clock of the last change in the vertex's neighbourhood
        "v_alive",  # (n,) bool
        "boundary",  # (n,) bool
        "comp",  # (n,) connected component label
        "comp_size",  # (c,) live vertices per component
        "PF",  # (n + 1, K) restricted eigenvectors P F; row n: the candidate merged row
        "PZ",  # (n + 1, K) restricted P Z, Z = M⁻¹ L F; row n: the candidate merged row
        "LPF",  # (n, K) current L̃ (P F)
        "mass",  # (n,) current M̃ diagonal
        "Ev",  # (n,) current per-vertex energy E_v
        "rho",  # (n,) fine mass represented by each coarse vertex (Σ M over its cluster)
        "mass_weight",  # (1,) μ of the optional mass-preservation term (0: the paper's cost)
        "Q",  # (n, 10) quadrics (QEM cost)
        "group",  # (n,) merge-tree node of each live vertex
        "tree_child",  # (n, 2) children of internal merge-tree node n + t
        "tree_weight",  # (n, 2) weights (1−α, α) of those children
        "counters",  # (N_COUNTERS,) int64
        "params",  # (4,) int64: cost, placement, min component size, eager radius
    ],
)

Scratch = namedtuple(
    "Scratch",
    [
        "loc",  # (n,) local index in H, or -1 (kept all -1 between calls)
        "H",  # (h,) closed 1-ring vertex ids
        "flag",  # (h,) bit 1: neighbour of a, bit 2: neighbour of b
        "O",  # (o,) faces touching a or b
        "NF",  # (o, 3) new faces (b replaced by a)
        "base",  # (h, K) L̃PF rows with the contributions of O removed
        "bmass",  # (h,)
        "cur",  # (h, K)
        "cmass",  # (h,)
        "acc",  # (K,)
        "prep",  # (4,) int64: nH, nO, nNF, number of faces on the edge
        "tmp",  # (5, 3) geometry work array
        "costs",  # (3,) ΔE at α = 0, ½, 1
        "q",  # (10,) summed quadric
    ],
)

REASON_LINK = -1
REASON_BOUNDARY = -2
REASON_COMPONENT = -3


def make_scratch(n: int, capf: int, k: int) -> Scratch:
    """Work arrays for a mesh of n vertices (plus the candidate row) and K columns."""
    hmax = 2 * capf + 8
    omax = 2 * capf
    return Scratch(
        loc=np.full(n + 1, -1, dtype=np.int64),
        H=np.empty(hmax, dtype=np.int64),
        flag=np.empty(hmax, dtype=np.int64),
        O=np.empty(omax, dtype=np.int64),
        NF=np.empty((omax, 3), dtype=np.int64),
        base=np.empty((hmax, k)),
        bmass=np.empty(hmax),
        cur=np.empty((hmax, k)),
        cmass=np.empty(hmax),
        acc=np.empty(k),
        prep=np.zeros(4, dtype=np.int64),
        tmp=np.zeros((5, 3)),
        costs=np.zeros(3),
        q=np.zeros(10),
    )
