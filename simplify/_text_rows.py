"""Shared helpers of the text mesh formats (OBJ, OFF, ascii PLY), private to ``mesh_io``.

The text formats are parsed on the raw bytes with numpy: line and token boundaries come from
byte masks, the wanted lines are gathered with one boolean index, and all numbers of a block
are converted by a single ``np.fromstring`` call; Python-level work per line happens only on
error paths (to name the offending line). The module also holds what every reader shares, text
or binary: the internal :class:`_ParseError` (turned into a :class:`~simplify.errors.MeshError`
by :func:`simplify.mesh_io.read_mesh`) and the polygon-face error; and what the text writers
share: :func:`_format_rows`.
"""

from __future__ import annotations

import warnings

import numpy as np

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



def _format_rows(fmt: str, A: np.ndarray) -> bytes:
    """Format each row of the 2-D array ``A`` with ``fmt`` (one line per row), in one call."""
    if A.shape[0] == 0:
        return b""
    return ((fmt + "\n") * A.shape[0] % tuple(A.ravel().tolist())).encode("ascii")
