"""OBJ reader and writer, private to :mod:`simplify.mesh_io` (which dispatches on the extension).

:func:`_parse_obj` keeps only the ``v`` and ``f`` statements (faces ``i``, ``i/t``, ``i/t/n``,
``i//n``, negative relative indices) and parses them with the vectorised helpers of
:mod:`simplify._text_rows`; :func:`_write_obj` writes full-precision ``v`` lines (with the
``v x y z r g b`` colour extension when colours are given) and 1-based ``f`` lines.
"""

from __future__ import annotations

from typing import BinaryIO

import numpy as np

from simplify._mesh_colors import _colors_unit
from simplify._text_rows import (
    _HASH,
    _NL,
    _SLASH,
    _SPACE,
    _blank_after_mark,
    _check_text,
    _format_rows,
    _LineTable,
    _ParseError,
    _polygon_error,
    _read_rows,
    _row_starts,
    _token_starts,
)


def _parse_obj(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    _check_text(data, "OBJ")
    data, lt = _obj_lines(data)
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

    # Vertices: the first three columns (an optional w or r g b colour columns may follow).
    values, counts, _ = _read_rows(_block(lt, data, v_lines), nv, v_line_no, np.float64,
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
    fb = _block(lt, data, f_lines)
    if b"/" in data:
        ws, start = _token_starts(fb)
        _blank_after_mark(fb, fb == _SLASH, start | ws, ws)
    idx, counts, _ = _read_rows(fb, nf, f_line_no, np.int64, "face vertex index")
    if (counts != 3).any():
        raise _polygon_error(counts, f_line_no)
    idx = idx.reshape(nf, 3)
    return V, _zero_based(idx, lt, v_lines, f_lines, nv)


def _obj_lines(data: bytes) -> tuple[bytes, _LineTable]:
    """The line table of the file, after joining line continuations and (when a ``v`` or ``f``
    statement is indented) stripping leading blanks; returns (data, line table)."""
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
    return data, lt


def _block(lt: _LineTable, data: bytes, lines: np.ndarray) -> np.ndarray:
    """The bytes of ``lines`` without their ``v`` / ``f`` keyword and comments."""
    blk = lt.gather(lines)
    row_start = np.zeros(len(blk), dtype=bool)
    first_bytes = _row_starts(lt.lengths[lines])
    row_start[first_bytes] = True
    blk[first_bytes] = _SPACE  # drop the "v" / "f" keyword
    if b"#" in data:
        _blank_after_mark(blk, blk == _HASH, row_start, blk == _NL)
    return blk


def _zero_based(idx: np.ndarray, lt: _LineTable, v_lines: np.ndarray, f_lines: np.ndarray,
                nv: int) -> np.ndarray:
    """The face indices (f, 3) as 0-based vertex indices: 1-based and negative (relative)
    indices resolved, and checked against the vertices defined."""
    f_line_no = f_lines + 1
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
    return idx


def _write_obj(fh: BinaryIO, V: np.ndarray, F: np.ndarray, colors: np.ndarray | None) -> None:
    fh.write(b"# written by fmap-hier\n")
    if colors is None:
        # %r of a Python float is the shortest string that reads back to the same double.
        fh.write(_format_rows("v %r %r %r", V))
    else:
        fh.write(_format_rows("v %r %r %r %r %r %r", np.hstack([V, _colors_unit(colors)])))
    fh.write(_format_rows("f %d %d %d", F + 1))
