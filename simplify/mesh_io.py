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
"""

from __future__ import annotations

import os
import re
import struct
import warnings
from typing import BinaryIO

import numpy as np

from simplify.atomic import write_atomic
from simplify.errors import MeshError
from simplify.validation import _coerce_arrays, validate_mesh

__all__ = ["SUPPORTED_EXTENSIONS", "read_mesh", "write_mesh"]

#: File extensions understood by :func:`read_mesh` and :func:`write_mesh` (case-insensitive).
SUPPORTED_EXTENSIONS = (".obj", ".off", ".ply")

_TRIANGULATE_HINT = (
    "only triangle meshes are supported; triangulate the mesh first (e.g. trimesh, MeshLab "
    "'Filters > Polygonal and Quad Mesh > Turn into Pure-Triangular mesh', or Blender's "
    "'Triangulate' modifier)"
)


class _ParseError(Exception):
    """Internal: a parse error at a 1-based line (or None); turned into MeshError with the path."""

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message)
        self.line = line


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Shared text helpers
#
# The text formats are parsed on the raw bytes with numpy: line and token boundaries come from
# byte masks, the wanted lines are gathered with one boolean index, and all numbers of a block
# are converted by a single ``np.fromstring`` call. Python-level work per line happens only on
# error paths (to name the offending line).
# --------------------------------------------------------------------------------------------

_WS = np.zeros(256, dtype=bool)
_WS[[9, 10, 11, 12, 13, 32]] = True
_NL, _SPACE, _HASH, _SLASH = 10, 32, ord("#"), ord("/")


def _check_text(data: bytes, kind: str) -> None:
    # NUL bytes never occur in the text formats: catch e.g. a binary PLY renamed to .obj.
    if b"\x00" in data[:4096]:
        raise _ParseError(f"file looks binary, not a text {kind} file")


def _token_starts(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whitespace mask and token-start mask of the byte array ``a`` (both (len(a),) bool)."""
    ws = _WS[a]
    start = ~ws
    start[1:] &= ws[:-1]
    return ws, start


def _blank_after_mark(a: np.ndarray, mark: np.ndarray, seg_start: np.ndarray,
                      keep: np.ndarray) -> None:
    """In place: replace by spaces every byte from the first ``mark`` of its segment onwards.

    Segments start where ``seg_start`` is True (``seg_start[0]`` must be True); bytes where
    ``keep`` is True are left alone. Used to drop ``#`` comments (segments = lines) and the
    ``/t/n`` part of OBJ face tokens (segments = tokens).
    """
    cs = np.cumsum(mark, dtype=np.int64)
    seg = np.cumsum(seg_start) - 1
    before = (cs - mark)[seg_start]  # marks strictly before each segment
    hit = (cs - before[seg] > 0) & ~keep
    a[hit] = _SPACE


def _fast_numbers(buf: bytes, dtype, expected: int) -> np.ndarray | None:
    """All whitespace-separated numbers of ``buf`` in one C call, or None if any is invalid."""
    try:
        with warnings.catch_warnings():
            # Older numpy only warns (and truncates) on unparsable data; make that an error.
            warnings.simplefilter("error", DeprecationWarning)
            values = np.fromstring(buf, dtype=dtype, sep=" ")
    except (ValueError, DeprecationWarning):
        return None
    return values if len(values) == expected else None


def _read_rows(a: np.ndarray, n_rows: int, row_lines: np.ndarray, dtype,
               what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parse the numbers of a block of text rows.

    Parameters
    ----------
    a : (bytes,) uint8
        ``n_rows`` rows, each terminated by ``\\n``.
    row_lines : (n_rows,) int
        1-based file line of each row, for error messages.
    dtype : float64 or int64
    what : str
        Name of the values, for error messages.

    Returns
    -------
    values : (t,) all numbers of the block, in order
    counts : (n_rows,) int64, number of values on each row
    tok_row : (t,) int64, row of each value
    """
    _, start = _token_starts(a)
    tok_pos = np.flatnonzero(start)
    tok_row = np.searchsorted(np.flatnonzero(a == _NL), tok_pos)
    counts = np.bincount(tok_row, minlength=n_rows)
    buf = a.tobytes()
    values = _fast_numbers(buf, dtype, len(tok_pos))
    if values is None:
        # Slow path, only to name the first bad token and its line.
        conv = float if np.dtype(dtype).kind == "f" else int
        tokens = buf.split()
        for k, tok in enumerate(tokens):
            try:
                conv(tok)
            except (ValueError, OverflowError):
                kind = "a number" if conv is float else "an integer"
                raise _ParseError(
                    f"invalid {what} {tok.decode('latin-1')!r}: expected {kind}",
                    int(row_lines[tok_row[k]])) from None
        values = np.array(tokens, dtype=dtype)
    return values, counts, tok_row


def _row_starts(counts: np.ndarray) -> np.ndarray:
    """Index of the first value of each row in the flat values array."""
    return np.cumsum(counts) - counts


def _check_integral(values: np.ndarray, rows: np.ndarray, row_lines: np.ndarray,
                    what: str) -> np.ndarray:
    """int64 copy of float ``values`` (any shape), or raise naming the line of a non-integer."""
    # Beyond 2**53 a float no longer holds every integer (and beyond 2**63 the int64 cast
    # wraps around silently): such a value is never a valid count or index.
    bad = ~np.isfinite(values) | (values != np.round(values)) | (np.abs(values) > 2.0**53)
    if bad.any():
        k = np.unravel_index(int(np.flatnonzero(bad.ravel())[0]), values.shape)
        raise _ParseError(f"invalid {what} {float(values[k])!r}: expected an integer"
                          + (" (too large)" if np.isfinite(values[k])
                             and values[k] == np.round(values[k]) else ""),
                          int(row_lines[rows[k[0]]]))
    return values.astype(np.int64)


def _polygon_error(sizes: np.ndarray, linenos) -> _ParseError:
    """Error for faces that are not triangles; ``sizes`` (f,) vertex counts per face."""
    small = np.flatnonzero(sizes < 3)
    if len(small):
        k = small[0]
        line = None if linenos is None else int(linenos[k])
        return _ParseError(
            f"face {k} has only {sizes[k]} vertex indices ({len(small)} such faces); every "
            "face needs 3", line)
    big = sizes[sizes > 3]
    values, counts = np.unique(big, return_counts=True)
    desc = ", ".join(f"{c} of size {v}" for v, c in zip(values, counts, strict=True))
    k = int(np.flatnonzero(sizes > 3)[0])
    first = f"first: face {k}" + ("" if linenos is None else f", line {int(linenos[k])}")
    size_list = "/".join(str(v) for v in values)
    return _ParseError(
        f"the mesh has polygons of size {size_list} ({desc}; {first}); {_TRIANGULATE_HINT}")


class _LineTable:
    """Line boundaries of a byte buffer that ends with a newline."""

    def __init__(self, a: np.ndarray):
        self.a = a
        self.ends = np.flatnonzero(a == _NL)  # position of each line's newline
        self.starts = np.empty_like(self.ends)
        self.starts[:1] = 0
        self.starts[1:] = self.ends[:-1] + 1
        self.lengths = self.ends - self.starts + 1  # including the newline

    def gather(self, lines: np.ndarray) -> np.ndarray:
        """Bytes of the given (sorted) lines, newline-terminated, as a new uint8 array."""
        select = np.zeros(len(self.ends), dtype=bool)
        select[lines] = True
        return self.a[np.repeat(select, self.lengths)]

    def text(self, k: int) -> str:
        return self.a[self.starts[k]:self.ends[k]].tobytes().decode("latin-1").strip()


# --------------------------------------------------------------------------------------------
# OBJ
# --------------------------------------------------------------------------------------------


def _parse_obj(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    _check_text(data, "OBJ")
    if b"\\\n" in data or b"\\\r\n" in data:
        # Line continuations (rare); joining them shifts later line numbers slightly.
        data = data.replace(b"\\\r\n", b"   ").replace(b"\\\n", b"  ")
    lt = _LineTable(np.frombuffer(data + b"\n", dtype=np.uint8))
    a = lt.a
    b0 = a[lt.starts]
    indented = np.flatnonzero((b0 == _SPACE) | (b0 == 9))
    if len(indented) and any(
        a[lt.starts[k]:lt.ends[k]].tobytes().lstrip()[:2] in (b"v ", b"v\t", b"f ", b"f\t")
        for k in indented
    ):
        # Indented statements (rare): strip leading blanks once, then parse as usual.
        data = b"\n".join(line.lstrip(b" \t") for line in data.split(b"\n"))
        lt = _LineTable(np.frombuffer(data + b"\n", dtype=np.uint8))
        a = lt.a
        b0 = a[lt.starts]
    b1 = a[np.minimum(lt.starts + 1, len(a) - 1)]
    sep = (b1 == _SPACE) | (b1 == 9)
    # Only "v" and "f" statements matter; vt, vn, g, o, s, usemtl, mtllib, l, # ... are skipped.
    v_lines = np.flatnonzero((b0 == ord("v")) & sep)
    f_lines = np.flatnonzero((b0 == ord("f")) & sep)
    nv, nf = len(v_lines), len(f_lines)
    if nv == 0:
        raise _ParseError("no vertices ('v x y z' lines) found; is this an OBJ mesh file?")
    v_line_no, f_line_no = v_lines + 1, f_lines + 1

    def block(lines: np.ndarray) -> np.ndarray:
        blk = lt.gather(lines)
        row_start = np.zeros(len(blk), dtype=bool)
        first_bytes = _row_starts(lt.lengths[lines])
        row_start[first_bytes] = True
        blk[first_bytes] = _SPACE  # drop the "v" / "f" keyword
        if b"#" in data:
            _blank_after_mark(blk, blk == _HASH, row_start, blk == _NL)
        return blk

    # Vertices: the first three columns (an optional w or r g b colour columns may follow).
    values, counts, _ = _read_rows(block(v_lines), nv, v_line_no, np.float64,
                                   "vertex coordinate")
    if (counts < 3).any():
        k = int(np.flatnonzero(counts < 3)[0])
        raise _ParseError(
            f"vertex line has {counts[k]} coordinates; expected 'v x y z'", int(v_line_no[k]))
    if (counts == 3).all():
        V = values.reshape(nv, 3)
    else:
        V = values[_row_starts(counts)[:, None] + np.arange(3)]
    if nf == 0:
        return V, np.zeros((0, 3), dtype=np.int64)

    # Faces: keep the vertex index of each "i", "i/t", "i/t/n" or "i//n" token.
    fb = block(f_lines)
    if b"/" in data:
        ws, start = _token_starts(fb)
        _blank_after_mark(fb, fb == _SLASH, start | ws, ws)
    idx, counts, _ = _read_rows(fb, nf, f_line_no, np.int64, "face vertex index")
    if (counts != 3).any():
        raise _polygon_error(counts, f_line_no)
    idx = idx.reshape(nf, 3)

    # np.fromstring saturates integers outside int64 (even negative ones) to 2**63 - 1 instead
    # of failing: no real index comes near 2**53, so name the token rather than a wrong value.
    huge = (np.abs(idx) > 2**53).any(axis=1)
    if huge.any():
        k = int(np.flatnonzero(huge)[0])
        raise _ParseError(
            f"face vertex index out of range on this line ({lt.text(int(f_lines[k]))!r}): "
            "indices must be between 1 and the number of vertices", int(f_line_no[k]))

    if (idx == 0).any():
        k = int(np.flatnonzero((idx == 0).any(axis=1))[0])
        raise _ParseError("face vertex index 0 is invalid: OBJ indices start at 1",
                          int(f_line_no[k]))
    # Negative indices count back from the last vertex defined *before* the face line.
    neg = idx < 0
    if neg.any():
        nv_before = np.searchsorted(v_lines, f_lines)[:, None]
        idx = np.where(neg, nv_before + idx, idx - 1)
        bad = (idx < 0).any(axis=1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise _ParseError(
                "relative (negative) face index points before the first vertex "
                f"(only {int(nv_before[k, 0])} vertices are defined above this line)",
                int(f_line_no[k]))
    else:
        idx -= 1
    bad = (idx >= nv).any(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise _ParseError(
            f"face index {int(idx[k].max()) + 1} is larger than the number of vertices ({nv}) "
            f"(faces affected: {int(bad.sum())})", int(f_line_no[k]))
    return V, idx


# --------------------------------------------------------------------------------------------
# OFF
# --------------------------------------------------------------------------------------------

# [ST][C][N][4][n]OFF, optionally followed (without space, as in some ModelNet files) by counts.
_OFF_HEADER_RE = re.compile(r"^(ST)?(C)?(N)?(4)?(n)?OFF(?![A-Za-z])(.*)$")


def _parse_off(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    _check_text(data, "OFF")
    lt = _LineTable(np.frombuffer(data + b"\n", dtype=np.uint8).copy())
    a = lt.a
    if b"#" in data:
        row_start = np.zeros(len(a), dtype=bool)
        row_start[lt.starts] = True
        _blank_after_mark(a, a == _HASH, row_start, a == _NL)
    _, start = _token_starts(a)
    tok_line = np.searchsorted(lt.ends, np.flatnonzero(start))
    content = np.unique(tok_line)  # lines with at least one token, in order
    if len(content) == 0:
        raise _ParseError("file has no content")

    k = int(content[0])
    header = lt.text(k)
    m = _OFF_HEADER_RE.match(header)
    if m is None:
        raise _ParseError(
            f"missing OFF header: first line is {header[:40]!r}, expected 'OFF'", k + 1)
    if m.group(4) or m.group(5):
        raise _ParseError("only 3-D OFF files are supported (found a 4OFF/nOFF header)", k + 1)
    rest = m.group(6).split()
    pos = 1
    if rest and rest[0].upper() == "BINARY":
        raise _ParseError("binary OFF is not supported; convert the file to ASCII OFF", k + 1)
    if not rest:
        if len(content) < 2:
            raise _ParseError("missing the 'n_vertices n_faces n_edges' line after OFF", k + 1)
        k = int(content[1])
        rest = lt.text(k).split()
        pos = 2
    try:
        nv, nf = int(rest[0]), int(rest[1])
        if nv < 0 or nf < 0:
            raise ValueError
    except (ValueError, IndexError):
        raise _ParseError(
            f"invalid counts {' '.join(rest)!r}: expected 'n_vertices n_faces n_edges'",
            k + 1) from None

    body = content[pos:]
    if len(body) < nv + nf:
        raise _ParseError(
            f"file is truncated: the header announces {nv} vertices and {nf} faces "
            f"({nv + nf} lines), but only {len(body)} lines follow", int(content[-1]) + 1)
    if len(body) > nv + nf:
        # Too small counts would otherwise silently drop the trailing faces (a wrong mesh).
        raise _ParseError(
            f"wrong counts: the header announces {nv} vertices and {nf} faces "
            f"({nv + nf} lines), but {len(body)} non-empty lines follow; fix the counts line",
            int(body[nv + nf]) + 1)

    # Vertices: first three columns (COFF/NOFF/STOFF add colour, normal, texture columns).
    v_lines = body[:nv]
    v_line_no = v_lines + 1
    values, counts, _ = _read_rows(lt.gather(v_lines), nv, v_line_no, np.float64,
                                   "vertex coordinate")
    if (counts < 3).any():
        j = int(np.flatnonzero(counts < 3)[0])
        raise _ParseError(f"vertex {j} has {counts[j]} coordinates; expected 'x y z'",
                          int(v_line_no[j]))
    if (counts == 3).all():
        V = values.reshape(nv, 3)
    else:
        V = values[_row_starts(counts)[:, None] + np.arange(3)]

    # Faces: "k i_1 ... i_k [colour]" (colours may be floats, hence the float parse).
    f_lines = body[nv:nv + nf]
    f_line_no = f_lines + 1
    values, counts, _ = _read_rows(lt.gather(f_lines), nf, f_line_no, np.float64,
                                   "face entry")
    rows = np.arange(nf)
    first = _row_starts(counts)
    sizes = _check_integral(values[first], rows, f_line_no, "face vertex count")
    if (sizes != 3).any():
        raise _polygon_error(sizes, f_line_no)
    if (counts < 4).any():
        j = int(np.flatnonzero(counts < 4)[0])
        raise _ParseError(f"face {j} announces 3 vertices but lists {counts[j] - 1}",
                          int(f_line_no[j]))
    F = _check_integral(values[first[:, None] + 1 + np.arange(3)], rows, f_line_no,
                        "face vertex index")
    return V, F


# --------------------------------------------------------------------------------------------
# PLY
# --------------------------------------------------------------------------------------------

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_FACE_LIST_NAMES = ("vertex_indices", "vertex_index")


class _PlyProperty:
    __slots__ = ("name", "dtype", "count_dtype")

    def __init__(self, name: str, dtype: str, count_dtype: str | None = None):
        self.name = name
        self.dtype = dtype              # value type (list item type for lists)
        self.count_dtype = count_dtype  # None for a scalar property


class _PlyElement:
    __slots__ = ("name", "count", "props", "line")

    def __init__(self, name: str, count: int, line: int):
        self.name = name
        self.count = count
        self.props: list[_PlyProperty] = []
        self.line = line


def _parse_ply_header(data: bytes) -> tuple[str | None, list[_PlyElement], int, int]:
    """Return ``(endianness or None for ascii, elements, body byte offset, header lines)``."""
    if not data.startswith(b"ply"):
        raise _ParseError("not a PLY file: the first line must be 'ply'", 1)
    fmt: str | None = None
    have_format = False
    elements: list[_PlyElement] = []
    pos, lineno = 0, 0
    while True:
        nl = data.find(b"\n", pos)
        if nl < 0:
            raise _ParseError("PLY header has no 'end_header' line (file truncated?)")
        line = data[pos:nl].decode("latin-1").strip()
        pos = nl + 1
        lineno += 1
        toks = line.split()
        if not toks or (lineno == 1 and toks == ["ply"]):
            continue
        kw = toks[0]
        if kw == "end_header":
            break
        if kw in ("comment", "obj_info"):
            continue
        if kw == "format":
            if len(toks) != 3 or toks[1] not in _PLY_FORMATS:
                raise _ParseError(
                    f"invalid format line {line!r}; expected 'format ascii|binary_little_endian"
                    "|binary_big_endian 1.0'", lineno)
            fmt = _PLY_FORMATS[toks[1]]
            have_format = True
        elif kw == "element":
            try:
                count = int(toks[2])
                if len(toks) != 3 or count < 0:
                    raise ValueError
            except (ValueError, IndexError):
                raise _ParseError(
                    f"invalid element line {line!r}; expected 'element NAME COUNT'",
                    lineno) from None
            elements.append(_PlyElement(toks[1], count, lineno))
        elif kw == "property":
            if not elements:
                raise _ParseError("'property' line before any 'element' line", lineno)
            if len(toks) == 5 and toks[1] == "list":
                ct, it = _PLY_TYPES.get(toks[2]), _PLY_TYPES.get(toks[3])
                if ct is None or it is None or ct[0] == "f":
                    raise _ParseError(
                        f"invalid list property {line!r}: unknown or non-integer count type",
                        lineno)
                elements[-1].props.append(_PlyProperty(toks[4], it, ct))
            elif len(toks) == 3 and toks[1] in _PLY_TYPES:
                elements[-1].props.append(_PlyProperty(toks[2], _PLY_TYPES[toks[1]]))
            else:
                raise _ParseError(
                    f"invalid property line {line!r}; expected 'property TYPE NAME' or "
                    f"'property list COUNT_TYPE ITEM_TYPE NAME' with TYPE one of "
                    f"{', '.join(sorted(set(_PLY_TYPES)))}", lineno)
        else:
            raise _ParseError(f"unknown PLY header keyword {kw!r}", lineno)
    if not have_format:
        raise _ParseError("PLY header has no 'format' line")
    return fmt, elements, pos, lineno


def _parse_ply(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    endian, elements, offset, header_lines = _parse_ply_header(data)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    face = next((e for e in elements if e.name == "face"), None)
    if vertex is None:
        raise _ParseError("PLY file has no 'vertex' element")
    names = [p.name for p in vertex.props]
    for c in "xyz":
        if c not in names or vertex.props[names.index(c)].count_dtype is not None:
            raise _ParseError(
                f"the vertex element has no scalar '{c}' property (properties: "
                f"{', '.join(names) or 'none'})", vertex.line)
    list_name = None
    if face is not None:
        fnames = [p.name for p in face.props if p.count_dtype is not None]
        list_name = next((nm for nm in _FACE_LIST_NAMES if nm in fnames), None)
        if list_name is None:
            raise _ParseError(
                "the face element has no 'vertex_indices' (or 'vertex_index') list property "
                f"(properties: {', '.join(p.name for p in face.props) or 'none'})", face.line)

    reader = _PlyBinaryReader(data, offset, endian) if endian else _PlyAsciiReader(
        data, offset, header_lines)
    V = F = None
    for elem in elements:
        if elem is vertex:
            cols = reader.read(elem, {"x", "y", "z"})
            V = np.stack([cols[c].astype(np.float64) for c in "xyz"], axis=1)
        elif elem is face:
            F = _ply_faces(reader.read(elem, {list_name})[list_name], reader, elem)
        else:
            reader.read(elem, set())
        if endian and V is not None and (F is not None or face is None):
            break  # binary: trailing bytes (padding, unknown data) are not an error
    if not endian and reader.pos < len(reader.values):
        # ascii: values left over mean the header's element counts are too small, which would
        # otherwise silently drop records (a wrong mesh).
        k = reader.pos
        raise _ParseError(
            f"wrong counts: {len(reader.values) - k} values remain after the last element "
            f"('{elements[-1].name}', {elements[-1].count} records); fix the 'element' counts "
            "in the header", int(reader.value_line[k]))
    if F is None:
        F = np.zeros((0, 3), dtype=np.int64)
    return V, F


def _ply_faces(lists, reader, elem: _PlyElement) -> np.ndarray:
    """(f, 3) int64 faces from the parsed list property (2-D array or list of 1-D arrays)."""
    if isinstance(lists, np.ndarray):
        if lists.shape[1] == 3:
            return lists.astype(np.int64)
        sizes = np.full(lists.shape[0], lists.shape[1], dtype=np.int64)
    else:
        sizes = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
    raise _polygon_error(sizes, reader.record_lines(elem, sizes))


class _PlyBinaryReader:
    """Sequential reader of binary PLY element data."""

    def __init__(self, data: bytes, offset: int, endian: str):
        self.data = data
        self.offset = offset
        self.endian = endian

    def record_lines(self, elem, sizes):  # binary files have no lines
        return None

    def _truncated(self, elem: _PlyElement, needed: int) -> _ParseError:
        return _ParseError(
            f"file is truncated: element '{elem.name}' ({elem.count} records) needs "
            f"{needed} bytes from byte offset {self.offset}, but only "
            f"{len(self.data) - self.offset} remain")

    def read(self, elem: _PlyElement, wanted: set[str]) -> dict[str, object]:
        """Read all records of ``elem``; return the ``wanted`` properties.

        Scalars come back as (count,) arrays, lists as (count, k) arrays when every record has
        the same length k, else as a list of 1-D arrays.
        """
        e = self.endian
        if elem.count == 0 or not elem.props:
            return {p.name: np.zeros((0, 3) if p.count_dtype else 0) for p in elem.props}
        # Smallest possible record (empty lists): reject an impossible count before allocating.
        min_size = sum(np.dtype(p.count_dtype or p.dtype).itemsize for p in elem.props)
        if elem.count * min_size > len(self.data) - self.offset:
            raise self._truncated(elem, elem.count * min_size)
        lens: list[int] = []
        if any(p.count_dtype for p in elem.props):
            # Fast path: assume every record has the list lengths of the first one; then the
            # element is a fixed-size structured array (checked after reading).
            pos = self.offset
            for p in elem.props:
                if p.count_dtype is None:
                    pos += np.dtype(p.dtype).itemsize
                    continue
                cdt = np.dtype(e + p.count_dtype)
                if pos + cdt.itemsize > len(self.data):
                    raise self._truncated(elem, pos + cdt.itemsize - self.offset)
                k = int(np.frombuffer(self.data, cdt, 1, pos)[0])
                pos += cdt.itemsize + k * np.dtype(p.dtype).itemsize
                if pos > len(self.data):
                    # A list longer than the file (garbled count): never build a dtype that
                    # large (numpy rejects shapes past a C int with a ValueError).
                    raise self._truncated(elem, pos - self.offset)
                lens.append(k)
        fields = []
        li = 0
        for i, p in enumerate(elem.props):
            if p.count_dtype is None:
                fields.append((f"p{i}", e + p.dtype))
            else:
                fields.append((f"c{i}", e + p.count_dtype))
                if lens[li]:
                    fields.append((f"p{i}", e + p.dtype, (lens[li],)))
                li += 1
        dt = np.dtype(fields)
        size = elem.count * dt.itemsize
        if self.offset + size <= len(self.data):
            rec = np.frombuffer(self.data, dt, elem.count, self.offset)
            li = 0
            uniform = True
            for i, p in enumerate(elem.props):
                if p.count_dtype is not None:
                    uniform &= bool((rec[f"c{i}"] == lens[li]).all())
                    li += 1
            if uniform:
                self.offset += size
                out = {}
                li = 0
                for i, p in enumerate(elem.props):
                    if p.count_dtype is not None:
                        if p.name in wanted:
                            out[p.name] = (rec[f"p{i}"] if lens[li]
                                           else np.zeros((elem.count, 0), dtype=p.dtype))
                        li += 1
                    elif p.name in wanted:
                        out[p.name] = rec[f"p{i}"]
                return out
        if not lens:
            raise self._truncated(elem, size)
        return self._read_ragged(elem, wanted)

    def _read_ragged(self, elem: _PlyElement, wanted: set[str]) -> dict[str, object]:
        # Slow path (variable-length lists, i.e. polygon meshes): one record at a time.
        e = self.endian
        data, pos = self.data, self.offset
        steps = []
        for p in elem.props:
            if p.count_dtype is None:
                steps.append((None, np.dtype(p.dtype).itemsize, None))
            else:
                cdt = np.dtype(e + p.count_dtype)
                fmt = struct.Struct(e + cdt.char)
                steps.append((fmt, cdt.itemsize, np.dtype(e + p.dtype)))
        out: dict[str, list] = {p.name: [] for p in elem.props if p.name in wanted}
        for _ in range(elem.count):
            for p, (fmt, csize, idt) in zip(elem.props, steps, strict=True):
                if fmt is None:
                    if p.name in wanted:
                        if pos + csize > len(data):
                            raise self._truncated(elem, pos + csize - self.offset)
                        out[p.name].append(np.frombuffer(data, e + p.dtype, 1, pos)[0])
                    pos += csize
                    continue
                if pos + csize > len(data):
                    raise self._truncated(elem, pos + csize - self.offset)
                k = fmt.unpack_from(data, pos)[0]
                pos += csize
                if pos + k * idt.itemsize > len(data):
                    raise self._truncated(elem, pos + k * idt.itemsize - self.offset)
                if p.name in wanted:
                    out[p.name].append(np.frombuffer(data, idt, k, pos))
                pos += k * idt.itemsize
        self.offset = pos
        return {nm: (vals if any(p.name == nm and p.count_dtype for p in elem.props)
                     else np.array(vals)) for nm, vals in out.items()}


class _PlyAsciiReader:
    """Sequential reader of ascii PLY element data, parsed as one stream of numbers.

    The whole body is converted at once (an ascii PLY body contains only numbers); elements are
    then strided slices of that float64 array. Integers are exact up to 2**53.
    """

    def __init__(self, data: bytes, offset: int, header_lines: int):
        body = data[offset:]
        if not body.endswith(b"\n"):
            body += b"\n"
        a = np.frombuffer(body, dtype=np.uint8)
        n_lines = int(np.count_nonzero(a == _NL))
        row_lines = header_lines + 1 + np.arange(n_lines)
        self.values, _, tok_row = _read_rows(a, n_lines, row_lines, np.float64, "value")
        self.value_line = row_lines[tok_row]  # file line of each value
        self.pos = 0
        self._record_starts: dict[str, np.ndarray] = {}

    def record_lines(self, elem: _PlyElement, sizes) -> np.ndarray:
        return self.value_line[self._record_starts[elem.name]]

    def _need(self, elem: _PlyElement, n: int) -> None:
        if self.pos + n > len(self.values):
            line = int(self.value_line[-1]) if len(self.values) else None
            raise _ParseError(
                f"file is truncated: element '{elem.name}' ({elem.count} records) needs "
                f"{n} more values, but only {len(self.values) - self.pos} remain", line)

    def _typed(self, vals: np.ndarray, dtype: str, where: np.ndarray, what: str) -> np.ndarray:
        """Values of an int-typed property as int64 (checked), of a float one as float64."""
        if np.dtype(dtype).kind == "f":
            return vals
        return _check_integral(vals, where, self.value_line, what)

    def _list_length(self, k: int) -> int:
        c = self.values[k]
        if not (np.isfinite(c) and c == round(c) and c >= 0):
            raise _ParseError(f"invalid list length {float(c)!r}", int(self.value_line[k]))
        return int(c)

    def read(self, elem: _PlyElement, wanted: set[str]) -> dict[str, object]:
        """Read all records of ``elem``; return the ``wanted`` properties.

        Scalars come back as (count,) arrays, lists as (count, k) int64 arrays when every
        record has the same length k, else as a list of 1-D arrays.
        """
        vals, first = self.values, self.pos
        if elem.count == 0 or not elem.props:
            # An element without properties has no data whatever its (possibly huge) count.
            self._record_starts[elem.name] = np.zeros(0, dtype=np.int64)
            return {p.name: np.zeros((0, 3) if p.count_dtype else 0) for p in elem.props}
        # Every record holds at least one value per property: reject an impossible count before
        # allocating anything of that size.
        self._need(elem, elem.count * len(elem.props))
        # Layout of the first record: offset of each property and list lengths. When every
        # record has this layout (checked), the element is a (count, rec_len) reshape.
        offsets, lens = [], []
        k = first
        for p in elem.props:
            offsets.append(k - first)
            if p.count_dtype is None:
                k += 1
            else:
                self._need(elem, k - first + 1)
                lens.append(self._list_length(k))
                k += 1 + lens[-1]
        rec_len = k - first
        total = rec_len * elem.count
        if first + total > len(vals):
            if not lens:
                self._need(elem, total)
            return self._read_ragged(elem, wanted)
        block = vals[first:first + total].reshape(elem.count, rec_len)
        list_offsets = [off for p, off in zip(elem.props, offsets, strict=True)
                        if p.count_dtype is not None]
        if any((block[:, off] != c).any() for off, c in zip(list_offsets, lens, strict=True)):
            return self._read_ragged(elem, wanted)

        self.pos += total
        starts = first + rec_len * np.arange(elem.count)
        self._record_starts[elem.name] = starts
        out = {}
        li = 0
        for p, off in zip(elem.props, offsets, strict=True):
            what = f"'{elem.name}' property '{p.name}' value"
            if p.count_dtype is None:
                if p.name in wanted:
                    out[p.name] = self._typed(block[:, off], p.dtype, starts, what)
                continue
            c = lens[li]
            li += 1
            if p.name in wanted:
                out[p.name] = self._typed(block[:, off + 1:off + 1 + c], p.dtype, starts, what)
        return out

    def _read_ragged(self, elem: _PlyElement, wanted: set[str]) -> dict[str, object]:
        # Slow path (variable-length lists, i.e. polygon meshes): one record at a time.
        vals = self.values
        out: dict[str, list] = {p.name: [] for p in elem.props if p.name in wanted}
        starts = np.empty(elem.count, dtype=np.int64)
        for r in range(elem.count):
            starts[r] = self.pos
            for p in elem.props:
                self._need(elem, 1)
                if p.count_dtype is None:
                    if p.name in wanted:
                        out[p.name].append(vals[self.pos])
                    self.pos += 1
                    continue
                c = self._list_length(self.pos)
                self._need(elem, 1 + c)
                if p.name in wanted:
                    out[p.name].append(vals[self.pos + 1:self.pos + 1 + c])
                self.pos += 1 + c
        self._record_starts[elem.name] = starts
        return {p.name: (out[p.name] if p.count_dtype else np.array(out[p.name]))
                for p in elem.props if p.name in wanted}


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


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


def _format_rows(fmt: str, A: np.ndarray) -> bytes:
    """Format each row of the 2-D array ``A`` with ``fmt`` (one line per row), in one call."""
    if A.shape[0] == 0:
        return b""
    return ((fmt + "\n") * A.shape[0] % tuple(A.ravel().tolist())).encode("ascii")


def _write_obj(fh: BinaryIO, V: np.ndarray, F: np.ndarray, colors: np.ndarray | None) -> None:
    fh.write(b"# written by fmap-hier\n")
    if colors is None:
        # %r of a Python float is the shortest string that reads back to the same double.
        fh.write(_format_rows("v %r %r %r", V))
    else:
        fh.write(_format_rows("v %r %r %r %r %r %r", np.hstack([V, _colors_unit(colors)])))
    fh.write(_format_rows("f %d %d %d", F + 1))


def _write_off(fh: BinaryIO, V: np.ndarray, F: np.ndarray, colors: np.ndarray | None) -> None:
    if colors is None:
        fh.write(f"OFF\n{V.shape[0]} {F.shape[0]} 0\n".encode("ascii"))
        fh.write(_format_rows("%r %r %r", V))
    else:
        fh.write(f"COFF\n{V.shape[0]} {F.shape[0]} 0\n".encode("ascii"))
        # x y z r g b a with 0-255 integer colours (%d formats the float-stored bytes exactly).
        rgba = np.hstack([_colors_uint8(colors), np.full((len(V), 1), 255, dtype=np.uint8)])
        fh.write(_format_rows("%r %r %r %d %d %d %d", np.hstack([V, rgba.astype(np.float64)])))
    fh.write(_format_rows("3 %d %d %d", F))


def _write_ply(fh: BinaryIO, V: np.ndarray, F: np.ndarray, colors: np.ndarray | None) -> None:
    n, nf = V.shape[0], F.shape[0]
    index_type, index_dt = ("int", "<i4") if n <= np.iinfo(np.int32).max else ("uint", "<u4")
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment written by fmap-hier",
        f"element vertex {n}",
        "property double x",
        "property double y",
        "property double z",
    ]
    vfields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
        vfields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    header += [f"element face {nf}", f"property list uchar {index_type} vertex_indices",
               "end_header"]
    fh.write(("\n".join(header) + "\n").encode("ascii"))

    vrec = np.empty(n, dtype=np.dtype(vfields))  # packed structured records, no padding
    vrec["x"], vrec["y"], vrec["z"] = V[:, 0], V[:, 1], V[:, 2]
    if colors is not None:
        c8 = _colors_uint8(colors)
        vrec["red"], vrec["green"], vrec["blue"] = c8[:, 0], c8[:, 1], c8[:, 2]
    fh.write(vrec.tobytes())

    frec = np.empty(nf, dtype=np.dtype([("n", "u1"), ("v", index_dt, (3,))]))
    frec["n"] = 3
    frec["v"] = F
    fh.write(frec.tobytes())
