"""Per-vertex colours for meshes, and coloured PLY export (MeshLab, Blender, CloudCompare).

The files are written by :func:`simplify.mesh_io.write_mesh` (atomic; its ``vertex_colors``
keyword stores ``red``/``green``/``blue`` uchar vertex properties in binary PLY), so this module
only turns data into colours:

* :func:`coordinate_colors`: a smooth RGB field from the normalised coordinates, the usual way to
  show a correspondence (carry the source's colours to the target through the point map);
* :func:`scalar_colors`: a scalar field (a distance, a signature) through a matplotlib colormap.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from simplify.errors import FmapHierError
from simplify.mesh_io import write_mesh

__all__ = [
    "coordinate_colors",
    "scalar_colors",
    "transfer_colors",
    "write_colored_mesh",
    "write_correspondence_meshes",
]


def coordinate_colors(V: np.ndarray) -> np.ndarray:
    """(n, 3) float RGB in [0, 1]: each coordinate rescaled to [0.1, 0.9] over the bounding box.

    The margin keeps colours away from pure black/white so shading stays visible; a flat axis
    (zero extent) gets the middle value 0.5.
    """
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise FmapHierError(f"V must have shape (n, 3), got {V.shape}")
    lo, hi = V.min(axis=0), V.max(axis=0)
    ext = hi - lo
    out = np.full_like(V, 0.5)
    ok = ext > 0
    out[:, ok] = 0.1 + 0.8 * (V[:, ok] - lo[ok]) / ext[ok]
    return out


def scalar_colors(values: np.ndarray, *, cmap: str = "viridis", vmin: float | None = None,
                  vmax: float | None = None) -> np.ndarray:
    """(n, 3) float RGB in [0, 1] of a scalar field through a matplotlib colormap.

    ``vmin`` / ``vmax`` default to the finite minimum / maximum; non-finite values are grey.
    """
    from matplotlib import colormaps

    values = np.asarray(values, dtype=np.float64).ravel()
    finite = np.isfinite(values)
    if not finite.any():
        raise FmapHierError("scalar_colors: no finite value to colour")
    lo = float(values[finite].min()) if vmin is None else float(vmin)
    hi = float(values[finite].max()) if vmax is None else float(vmax)
    scaled = np.zeros_like(values) if hi <= lo else np.clip((values - lo) / (hi - lo), 0, 1)
    try:
        cm = colormaps[cmap]
    except KeyError:
        raise FmapHierError(f"unknown matplotlib colormap {cmap!r}") from None
    rgb = cm(np.where(finite, scaled, 0.0))[:, :3]
    rgb[~finite] = 0.5
    return rgb


def transfer_colors(colors_1: np.ndarray, p2p_21: np.ndarray) -> np.ndarray:
    """Colours of shape 2 pulled from shape 1 through a point map: ``colors_1[p2p_21]``."""
    colors_1 = np.asarray(colors_1)
    p2p_21 = np.asarray(p2p_21)
    if p2p_21.ndim != 1 or p2p_21.dtype.kind not in "iu":
        raise FmapHierError("p2p_21 must be a 1-D integer array (a vertex of shape 1 for each "
                            "vertex of shape 2)")
    if p2p_21.size and (p2p_21.min() < 0 or p2p_21.max() >= colors_1.shape[0]):
        raise FmapHierError(f"p2p_21 has values outside [0, {colors_1.shape[0] - 1}]: it does "
                            "not point into the source mesh given")
    return colors_1[p2p_21]


def write_colored_mesh(path: str | os.PathLike[str], V: np.ndarray, F: np.ndarray,
                       colors: np.ndarray) -> Path:
    """Write a mesh with per-vertex colours ((n, 3) uint8, or float in [0, 1]), atomically.

    The format follows the extension (.ply recommended: every viewer reads its vertex colours;
    .off becomes COFF, .obj uses the ``v x y z r g b`` extension).
    """
    write_mesh(path, V, F, vertex_colors=colors)
    return Path(path)


def write_correspondence_meshes(prefix: str | os.PathLike[str], V1: np.ndarray, F1: np.ndarray,
                                V2: np.ndarray, F2: np.ndarray, p2p_21: np.ndarray, *,
                                colors_1: np.ndarray | None = None) -> tuple[Path, Path]:
    """``PREFIX_source.ply`` coloured by :func:`coordinate_colors` (or ``colors_1``) and
    ``PREFIX_target.ply`` with those colours carried by ``p2p_21``; returns both paths."""
    c1 = coordinate_colors(V1) if colors_1 is None else np.asarray(colors_1)
    if c1.shape != (np.shape(V1)[0], 3):
        raise FmapHierError(f"colors_1 must have shape ({np.shape(V1)[0]}, 3), got {c1.shape}")
    if np.shape(p2p_21) != (np.shape(V2)[0],):
        raise FmapHierError(f"p2p_21 must have one entry per target vertex ({np.shape(V2)[0]}),"
                            f" got shape {np.shape(p2p_21)}")
    c2 = transfer_colors(c1, p2p_21)
    prefix = os.fspath(prefix)
    p1, p2 = Path(prefix + "_source.ply"), Path(prefix + "_target.ply")
    write_colored_mesh(p1, V1, F1, c1)
    write_colored_mesh(p2, V2, F2, c2)
    return p1, p2
