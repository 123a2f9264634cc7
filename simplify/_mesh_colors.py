"""Per-vertex colours of :func:`simplify.mesh_io.write_mesh`: validation and the two encodings.

:func:`_check_colors` accepts (n, 3) uint8 or float colours in [0, 1] and raises a
:class:`~simplify.errors.MeshError` naming the file otherwise; the writers convert with
:func:`_colors_uint8` (0-255, for OFF and PLY) or :func:`_colors_unit` (floats in [0, 1], for
OBJ).
"""

from __future__ import annotations

import numpy as np

from simplify.errors import MeshError


def _check_colors(colors, n: int, path: str) -> np.ndarray:
    """Validated (n, 3) colours: uint8, or float64 in [0, 1]."""
    C = np.asarray(colors)
    if C.shape != (n, 3):
        raise MeshError(
            f"{path}: vertex_colors must have shape (n, 3) = ({n}, 3), got {C.shape}")
    if C.dtype == np.uint8:
        return C
    if C.dtype.kind == "f":
        if not (np.isfinite(C).all() and C.min() >= 0.0 and C.max() <= 1.0):
            raise MeshError(
                f"{path}: float vertex_colors must lie in [0, 1]; pass uint8 for 0-255 values")
        return C.astype(np.float64)
    raise MeshError(
        f"{path}: vertex_colors must be uint8 (0-255) or float in [0, 1], got dtype {C.dtype}")


def _colors_uint8(C: np.ndarray) -> np.ndarray:
    return C if C.dtype == np.uint8 else np.round(C * 255.0).astype(np.uint8)


def _colors_unit(C: np.ndarray) -> np.ndarray:
    return C.astype(np.float64) / 255.0 if C.dtype == np.uint8 else C
