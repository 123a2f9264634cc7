"""PLY reader and writer, private to :mod:`simplify.mesh_io` (which dispatches on the extension).

:func:`_parse_ply` parses the header, then reads the elements with :class:`_PlyBinaryReader`
(little or big endian: whole elements as numpy structured arrays, one record at a time only
for ragged lists) or :class:`_PlyAsciiReader` (the body as one stream of numbers, through
:mod:`simplify._text_rows`), keeping vertex ``x``/``y``/``z`` and the face index lists;
:func:`_write_ply` writes ``binary_little_endian`` with double coordinates, int32 indices and
optional uchar colours.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

import numpy as np

from simplify._mesh_colors import _colors_uint8
from simplify._text_rows import _NL, _check_integral, _ParseError, _polygon_error, _read_rows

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
