"""The options, report and result types of the mesh repair (:func:`simplify.repair.repair_mesh`).

:class:`RepairOptions` holds the repair's options, validated on construction, with
:meth:`RepairOptions.as_dict` as their JSON form (recorded with results, part of the shape cache
key); :class:`RepairReport` counts what each step changed (vertices and faces in and out,
non-finite vertices, merged duplicates, removed faces, non-manifold edges cut or resolved by
removal, flipped faces, split vertices, dropped components); :class:`RepairResult` is the output:
``V`` (n', 3) float64, ``F`` (f', 3) int64, the output → input maps ``vertex_map`` (n',) and
``face_map`` (f',), and the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from simplify.errors import MeshError
from simplify.validation import is_count

__all__ = ["NONMANIFOLD_EDGE_MODES", "RepairOptions", "RepairReport", "RepairResult"]

#: Ways of resolving an edge shared by three or more faces (see
#: :func:`simplify.repair.repair_mesh`).
NONMANIFOLD_EDGE_MODES = ("cut", "remove")


@dataclass
class RepairReport:
    """What :func:`simplify.repair.repair_mesh` changed; every count refers to the step that
    made the change."""

    n_vertices_in: int = 0
    n_faces_in: int = 0
    nonfinite_vertices: int = 0  # vertices with NaN/inf coordinates (removed)
    faces_with_nonfinite_vertices: int = 0  # faces removed because they used such a vertex
    duplicate_vertices_merged: int = 0  # vertices merged into an identical earlier one
    collapsed_faces: int = 0  # faces repeating a vertex (after merging), removed
    duplicate_faces: int = 0  # faces with the same three vertices as an earlier one, removed
    degenerate_faces: int = 0  # zero-area faces, removed
    nonmanifold_edges: int = 0  # distinct edges found with three or more faces (all rounds)
    nonmanifold_edge_mode: str = "remove"
    nonmanifold_edges_cut: int = 0  # ... separated into boundary edges of each sheet
    faces_removed_at_nonmanifold_edges: int = 0  # ... faces deleted ("remove" mode / fallback)
    faces_flipped: int = 0  # faces reversed to make the orientation consistent
    nonorientable_edges_cut: int = 0  # edges cut because no consistent orientation exists
    nonmanifold_vertices_split: int = 0  # vertices with several fans
    vertex_copies_added: int = 0  # extra vertices created by splitting them
    components_in: int = 0  # connected pieces before the component filter
    components_dropped: int = 0
    vertices_in_dropped_components: int = 0
    faces_in_dropped_components: int = 0
    unreferenced_vertices_removed: int = 0  # input vertices used by no face (after step 3)
    orphaned_vertices_removed: int = 0  # vertices whose every face the later steps removed
    rounds: int = 0  # topology rounds run
    n_vertices_out: int = 0
    n_faces_out: int = 0
    components_out: int = 0

    @property
    def changed(self) -> bool:
        """True when the output differs from the input (other than by dtype)."""
        return (self.n_vertices_out != self.n_vertices_in or self.n_faces_out != self.n_faces_in
                or self.faces_flipped > 0 or self.duplicate_vertices_merged > 0
                or self.vertex_copies_added > 0)

    def lines(self) -> list[str]:
        """Human-readable summary: one line per step that changed something."""
        out = [f"input:  {self.n_vertices_in} vertices, {self.n_faces_in} faces"]

        def add(count: int, text: str) -> None:
            if count:
                out.append(f"  {text}")

        add(self.nonfinite_vertices,
            f"removed {self.nonfinite_vertices} vertices with NaN/inf coordinates and "
            f"{self.faces_with_nonfinite_vertices} faces using them")
        add(self.duplicate_vertices_merged,
            f"merged {self.duplicate_vertices_merged} duplicate vertices (identical positions)")
        add(self.collapsed_faces, f"removed {self.collapsed_faces} faces repeating a vertex")
        add(self.duplicate_faces, f"removed {self.duplicate_faces} duplicate faces")
        add(self.degenerate_faces, f"removed {self.degenerate_faces} zero-area faces")
        if self.nonmanifold_edges:
            how = []
            if self.nonmanifold_edges_cut:
                how.append(f"{self.nonmanifold_edges_cut} cut into boundary edges of each sheet")
            if self.faces_removed_at_nonmanifold_edges:
                how.append(f"{self.faces_removed_at_nonmanifold_edges} extra faces removed")
            out.append(f"  resolved {self.nonmanifold_edges} non-manifold edges "
                       f"(mode {self.nonmanifold_edge_mode!r}: {'; '.join(how)})")
        add(self.faces_flipped, f"flipped {self.faces_flipped} faces to a consistent orientation")
        add(self.nonorientable_edges_cut,
            f"cut {self.nonorientable_edges_cut} edges where no consistent orientation exists")
        add(self.nonmanifold_vertices_split,
            f"split {self.nonmanifold_vertices_split} non-manifold vertices "
            f"({self.vertex_copies_added} copies added, one per extra fan)")
        add(self.components_dropped,
            f"dropped {self.components_dropped} of {self.components_in} components "
            f"({self.vertices_in_dropped_components} vertices, "
            f"{self.faces_in_dropped_components} faces)")
        add(self.unreferenced_vertices_removed,
            f"removed {self.unreferenced_vertices_removed} unreferenced vertices")
        add(self.orphaned_vertices_removed,
            f"removed {self.orphaned_vertices_removed} vertices used only by removed faces")
        if len(out) == 1:
            out.append("  nothing to repair")
        out.append(f"output: {self.n_vertices_out} vertices, {self.n_faces_out} faces, "
                   f"{self.components_out} components")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclass
class RepairResult:
    """Output of :func:`simplify.repair.repair_mesh`.

    Attributes:
        V: (n', 3) float64 repaired positions (a subset of the input's, possibly repeated).
        F: (f', 3) int64 triangles; ``validate_mesh(V, F)`` passes.
        vertex_map: (n',) int64, the input vertex of each output vertex.
        face_map: (f',) int64, the input face of each output face (possibly flipped).
        report: what changed (:class:`RepairReport`).
    """

    V: np.ndarray
    F: np.ndarray
    vertex_map: np.ndarray
    face_map: np.ndarray
    report: RepairReport = field(default_factory=RepairReport)


@dataclass(frozen=True)
class RepairOptions:
    """The options of :func:`simplify.repair.repair_mesh` (its docstring says what each does),
    validated.

    Callers that repair on request (``prepare_shape(repair=...)``, the ``--repair`` option of
    the command line) take one of these; :meth:`as_dict` is its JSON form, which is recorded
    with the results and enters the shape cache key.
    """

    merge_duplicate_vertices: bool = True
    nonmanifold_edges: str = "remove"
    orient: bool = True
    min_component_vertices: int = 4
    keep_components: str | int = "all"
    max_rounds: int = 4

    def __post_init__(self) -> None:
        if self.nonmanifold_edges not in NONMANIFOLD_EDGE_MODES:
            raise MeshError(f"nonmanifold_edges must be one of {NONMANIFOLD_EDGE_MODES}, "
                            f"got {self.nonmanifold_edges!r}")
        keep = self.keep_components
        if keep != "all" and keep != "largest" and not is_count(keep):
            raise MeshError(f"keep_components must be 'all', 'largest' or a positive integer, "
                            f"got {keep!r}")
        if not is_count(self.min_component_vertices, 0):
            raise MeshError(f"min_component_vertices must be an integer >= 0, got "
                            f"{self.min_component_vertices!r}")
        if not is_count(self.max_rounds, 1):
            raise MeshError(f"max_rounds must be a positive integer, got {self.max_rounds!r}")
        for name in ("merge_duplicate_vertices", "orient"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise MeshError(f"{name} must be True or False, got {getattr(self, name)!r}")

    @classmethod
    def coerce(cls, value: Any) -> RepairOptions | None:
        """The options a ``repair=`` argument asks for: None for ``None`` / ``False`` (no
        repair), the defaults for ``True``, ``value`` itself for options, and options from a
        dict (:meth:`as_dict`'s form, e.g. read back from a result file)."""
        if value is None or value is False:
            return None
        if value is True:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            try:
                return cls(**value)
            except TypeError as exc:
                raise MeshError(f"unknown repair option in {value!r} ({exc})") from None
        raise MeshError(f"repair must be True, False, None or RepairOptions, got {value!r}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready ``{option: value}`` (the keyword arguments of
        :func:`simplify.repair.repair_mesh`)."""
        keep = self.keep_components
        return {"merge_duplicate_vertices": bool(self.merge_duplicate_vertices),
                "nonmanifold_edges": str(self.nonmanifold_edges), "orient": bool(self.orient),
                "min_component_vertices": int(self.min_component_vertices),
                "keep_components": keep if isinstance(keep, str) else int(keep),
                "max_rounds": int(self.max_rounds)}

