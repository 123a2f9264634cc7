"""The demo pair: the bundled Spot mesh and a bent, re-triangulated, re-ordered copy of it.

Spot (Keenan Crane, public domain / CC0) ships with the package. The target is made on the fly
with a known ground truth:

1. **re-triangulation** — Spot is subdivided once (midpoints) and simplified back with the QEM
   cost to ``n_target`` vertices, so no triangle of the target is one of the source's;
2. **ground truth** — each target vertex corresponds to the source vertex nearest to it
   before the deformation (the re-triangulated surface lies within a fraction of an edge of
   Spot's);
3. **non-rigid deformation** — a bend of the body around a horizontal axis (the "bend"
   deformer: the long axis is wrapped on a circle of radius R), which is nearly isometric, so
   intrinsic matching should recover the map; then the vertex order is shuffled (seeded).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simplify.engine import CollapseEngine
from simplify.mesh_io import read_mesh
from simplify.operators import normalize_area

__all__ = ["DemoPair", "bend", "demo_pair", "example_mesh_path"]


def example_mesh_path() -> Path:
    """Path of the bundled public-domain example mesh (Spot, Keenan Crane; 2,930 vertices)."""
    return Path(__file__).resolve().parent / "data" / "spot.obj"


@dataclass(frozen=True)
class DemoPair:
    """Source (V1, F1), target (V2, F2) and the truth: target vertex j ↔ source vertex
    ``gt_source[j]`` (so ``gt_target = arange(n2)``)."""

    V1: np.ndarray
    F1: np.ndarray
    V2: np.ndarray
    F2: np.ndarray
    gt_source: np.ndarray

    @property
    def gt_target(self) -> np.ndarray:
        return np.arange(self.V2.shape[0], dtype=np.int64)


def bend(V: np.ndarray, *, angle: float, axis: int = 2, up: int = 1) -> np.ndarray:
    """Bend a shape: its extent along ``axis`` is wrapped on a circle in the (axis, up) plane
    so that the two ends turn by ``angle`` radians in total; the centre stays in place.

    Points at height h (along ``up``, from the centre) move on the circle of radius R − h,
    R = extent / angle, which stretches them by (R − h)/R: nearly isometric when R is large.
    """
    V = np.asarray(V, dtype=np.float64)
    out = V.copy()
    c = V.mean(axis=0)
    s = V[:, axis] - c[axis]
    h = V[:, up] - c[up]
    extent = float(np.ptp(V[:, axis]))
    if angle == 0 or extent == 0:
        return out
    R = extent / angle
    theta = s / R
    out[:, axis] = c[axis] + (R - h) * np.sin(theta)
    out[:, up] = c[up] + R - (R - h) * np.cos(theta)
    return out


def demo_pair(*, n_target: int = 2500, angle: float = 0.9, seed: int = 0) -> DemoPair:
    """Make the demo pair (module docstring); deterministic for a given seed."""
    import igl
    from scipy.spatial import cKDTree

    V1, F1 = read_mesh(example_mesh_path())
    Vs, Fs = igl.upsample(V1, F1)
    # The target's triangulation is pinned to QEM at eager radius 2, the order in which the
    # demo's results were measured: QEM alone now re-evaluates at radius 1, which moves 13 of
    # the 2,500 vertices and, with some non-default options, the matching error (0.0146 →
    # 0.025 at --k 60 --coarse 300 --init proxy).
    Vu, scale = normalize_area(Vs, Fs)
    engine = CollapseEngine(Vu, Fs, cost="qem", eager_radius=2)
    engine.run(n_target)
    V2, F2, _ = engine.current_mesh()
    V2 = V2 / scale
    gt = cKDTree(V1).query(V2)[1].astype(np.int64)
    V2 = bend(V2, angle=angle)
    order = np.random.default_rng(seed).permutation(V2.shape[0])
    # new vertex i is old vertex order[i]
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    return DemoPair(V1=V1, F1=F1, V2=np.ascontiguousarray(V2[order]),
                    F2=inverse[F2].astype(np.int64), gt_source=gt[order])
