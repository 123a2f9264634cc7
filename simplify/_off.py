"""OFF reader and writer, private to :mod:`simplify.mesh_io` (which dispatches on the extension).

:func:`_parse_off` reads ascii ``OFF`` files (also ``COFF``/``NOFF``/``STOFF``..., whose extra
vertex columns are ignored; counts on the header line or the next one; ``#`` comments) with the
vectorised helpers of :mod:`simplify._text_rows` and rejects wrong counts, polygons, 4-D and
binary OFF; :func:`_write_off` writes ``OFF``, or ``COFF`` with 0-255 colours.
"""

from __future__ import annotations

import re
from typing import BinaryIO

import numpy as np

from simplify._mesh_colors import _colors_uint8
from simplify._text_rows import (
    _HASH,
    _NL,
    _blank_after_mark,
    _check_integral,
    _check_text,
    _format_rows,
    _LineTable,
    _ParseError,
    _polygon_error,
    _read_rows,
    _row_starts,
    _token_starts,
)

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

    nv, nf, pos = _header_counts(lt, content)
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


def _header_counts(lt: _LineTable, content: np.ndarray) -> tuple[int, int, int]:
    """The header (``[ST][C][N]OFF``) and counts of the file, on the first content line or the
    next one; returns (n_vertices, n_faces, index in ``content`` of the first body line)."""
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
    return nv, nf, pos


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
