"""Reading and writing triangle meshes (.off, .obj, .ply).

:func:`read_mesh` parses the file with vectorised numpy operations on the raw bytes (a
43K-vertex, 4 MB OBJ is read and validated in about 0.2 s) and passes the result through
:func:`simplify.validation.validate_mesh`, so every mesh read is a clean oriented manifold
triangle mesh. Every failure is a :class:`~simplify.errors.MeshError` whose message starts with
the file name, gives the line (text formats) or byte offset (binary PLY) of a parse error, and
says how to fix the problem.

:func:`write_mesh` writes atomically (:func:`simplify.atomic.write_atomic`): the data goes to a
temporary file in the target directory which is then moved over the target with
:func:`os.replace`, so a failed write never leaves a partial file behind nor clobbers an existing
one; a new file gets the permissions of a plain ``open()``, a replaced one keeps its own.

Only triangle meshes are supported; polygon meshes are rejected (never silently triangulated)
with a message saying so.

This module holds the public API and the dispatch on the extension; the formats live in private
modules: :mod:`simplify._obj`, :mod:`simplify._off`, :mod:`simplify._ply` (a reader and a
writer each), on the shared parsing helpers of :mod:`simplify._text_rows` and the colour
checks of :mod:`simplify._mesh_colors`.
"""

from __future__ import annotations

import os

import numpy as np

from simplify._mesh_colors import _check_colors
from simplify._obj import _parse_obj, _write_obj
from simplify._off import _parse_off, _write_off
from simplify._ply import _parse_ply, _write_ply
from simplify._text_rows import _ParseError
from simplify.atomic import write_atomic
from simplify.errors import MeshError
from simplify.validation import _coerce_arrays, validate_mesh

__all__ = ["SUPPORTED_EXTENSIONS", "read_mesh", "write_mesh"]

#: File extensions understood by :func:`read_mesh` and :func:`write_mesh` (case-insensitive).
SUPPORTED_EXTENSIONS = (".obj", ".off", ".ply")


def _extension(path: str) -> str:
    ext = os.path.splitext(path)[1].lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise MeshError(
            f"{path}: unsupported mesh file extension {ext or '(none)'!r}; "
            f"supported extensions are {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    return ext


def read_mesh(
    path: str | os.PathLike, *, drop_unreferenced: bool = False, validate: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh from an .off, .obj or .ply file and validate it.

    Parameters
    ----------
    path : str or path-like
        File to read; the format is chosen from the (case-insensitive) extension.
    drop_unreferenced : bool
        Remove vertices used by no face (and reindex the faces) instead of raising.
    validate : bool
        False: skip :func:`~simplify.validation.validate_mesh` and return the parsed arrays
        as they are (only shapes and the index range are checked; NaN coordinates, duplicate
        or degenerate faces, non-manifold parts are left for :func:`simplify.repair.repair_mesh`).

    Returns
    -------
    V : (n, 3) float64, C-contiguous
        Vertex positions.
    F : (f, 3) int64, C-contiguous
        Triangles, 0-based vertex indices.

    Raises
    ------
    MeshError
        Unknown extension, missing / unreadable / empty file, parse error (with the line),
        polygon faces, or any check of :func:`~simplify.validation.validate_mesh`.

    Notes
    -----
    * OBJ: ``v`` lines (extra ``w`` or colour columns ignored) and ``f`` lines in the forms
      ``i``, ``i/t``, ``i/t/n`` and ``i//n``, with negative (relative) indices; every other
      statement (``vt``, ``vn``, ``g``, ``o``, ``s``, ``usemtl``, ``mtllib``, ``l``, comments,
      ...) is ignored.
    * OFF: ``OFF`` header (also ``COFF``/``NOFF``/``STOFF``..., whose extra vertex columns are
      ignored), counts on the header line or the next one, ``#`` comments, blank lines.
    * PLY: ascii, binary_little_endian and binary_big_endian; vertex ``x``/``y``/``z`` of any
      numeric type (other vertex properties ignored); face list property ``vertex_indices`` or
      ``vertex_index`` with any count/index types; other elements skipped.
    """
    path = os.fspath(path)
    ext = _extension(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise MeshError(f"{path}: file not found; check the path") from None
    except IsADirectoryError:
        raise MeshError(f"{path}: is a directory, not a mesh file") from None
    except OSError as e:
        raise MeshError(f"{path}: cannot read file ({e.strerror or e})") from None
    if not data.strip():
        raise MeshError(f"{path}: file is empty; expected a {ext[1:].upper()} mesh")

    try:
        if ext == ".obj":
            V, F = _parse_obj(data)
        elif ext == ".off":
            V, F = _parse_off(data)
        else:
            V, F = _parse_ply(data)
    except _ParseError as e:
        where = f"line {e.line}: " if e.line is not None else ""
        raise MeshError(f"{path}: {where}{e}") from None

    if not validate:
        V, F = _coerce_arrays(V, F)
        if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
            bad = int(((F < 0) | (F >= V.shape[0])).any(axis=1).sum())
            raise MeshError(f"{path}: {bad} faces have vertex indices outside "
                            f"[0, {V.shape[0] - 1}]; the file is corrupt")
        return (np.ascontiguousarray(V, dtype=np.float64),
                np.ascontiguousarray(F, dtype=np.int64))
    try:
        return validate_mesh(V, F, drop_unreferenced=drop_unreferenced)
    except MeshError as e:
        raise e.with_fixes(prefix=f"{path}: ") from e


def write_mesh(
    path: str | os.PathLike,
    V,
    F,
    *,
    vertex_colors=None,
) -> None:
    """Write a triangle mesh to an .off, .obj or .ply file, atomically.

    Parameters
    ----------
    path : str or path-like
        Target file; the format is chosen from the extension. An existing file is replaced
        only once the new one is completely written.
    V : (n, 3) float array
        Vertex positions (written with full float64 precision: text formats use the shortest
        repr that round-trips, PLY stores doubles).
    F : (f, 3) int array
        Triangles, 0-based vertex indices.
    vertex_colors : (n, 3) uint8 array, or (n, 3) float array in [0, 1], optional
        Per-vertex RGB. PLY: ``red``/``green``/``blue`` uchar properties; OBJ: the common
        ``v x y z r g b`` extension (floats in [0, 1]); OFF: a ``COFF`` file (0-255 integers,
        alpha 255).

    Notes
    -----
    PLY files are written ``binary_little_endian`` with double coordinates and int32 indices.
    Only array shapes, finiteness and index range are checked; write a non-manifold mesh if
    you must, but :func:`read_mesh` will reject it.
    """
    path = os.fspath(path)
    ext = _extension(path)
    V, F = _coerce_arrays(V, F)
    n = V.shape[0]
    if not np.isfinite(V).all():
        raise MeshError(f"{path}: V contains NaN or infinite coordinates; refusing to write")
    if F.size and (F.min() < 0 or F.max() >= n):
        raise MeshError(
            f"{path}: F has vertex indices outside [0, {n - 1}]; indices must be 0-based"
        )
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    colors = None if vertex_colors is None else _check_colors(vertex_colors, n, path)

    writer = {".obj": _write_obj, ".off": _write_off, ".ply": _write_ply}[ext]
    write_atomic(path, lambda fh: writer(fh, V, F, colors), error=MeshError)
