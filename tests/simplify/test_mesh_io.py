"""Tests of simplify.mesh_io: parsing, round trips, error messages and atomic writes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from meshes import SHARED_DATA, SPOT, icosphere, tetrahedron

from simplify import _obj, _off, _ply, atomic, mesh_io
from simplify.errors import MeshError
from simplify.mesh_io import read_mesh, write_mesh

ARMADILLO = SHARED_DATA / "single" / "armadillo.obj"


# --------------------------------------------------------------------------------------------
# Meshes and helpers
# --------------------------------------------------------------------------------------------


def noisy_sphere(level: int = 2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere with random full-precision coordinates (to test exact float round trips)."""
    V, F = icosphere(level)
    rng = np.random.default_rng(seed)
    return V * (1 + 0.01 * rng.standard_normal((len(V), 1))) * np.pi, F


QUAD_PLANE = (np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
              np.array([[0, 1, 2], [0, 2, 3]]))


def write_text(path: Path, text: str) -> Path:
    path.write_bytes(text.encode())
    return path


def ply_header(fmt: str, vertex_props: list[str], n: int, nf: int,
               face_prop: str = "property list uchar int vertex_indices",
               extra: str = "") -> bytes:
    lines = ["ply", f"format {fmt} 1.0", "comment test file", f"element vertex {n}",
             *vertex_props, f"element face {nf}", face_prop]
    if extra:
        lines.append(extra)
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode()


def leftover_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# --------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply"])
def test_round_trip_is_exact(tmp_path, ext):
    V, F = noisy_sphere()
    path = tmp_path / f"mesh{ext}"
    write_mesh(path, V, F)
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2, V)  # bit-exact: shortest repr / doubles
    np.testing.assert_array_equal(F2, F)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert V2.flags.c_contiguous and F2.flags.c_contiguous
    assert leftover_files(tmp_path) == [f"mesh{ext}"]


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply"])
def test_round_trip_with_colors(tmp_path, ext):
    V, F = icosphere(1)
    colors = np.random.default_rng(1).integers(0, 256, (len(V), 3)).astype(np.uint8)
    path = tmp_path / f"mesh{ext}"
    write_mesh(path, V, F, vertex_colors=colors)
    V2, F2 = read_mesh(path)  # colours are ignored on reading
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_ply_is_binary_little_endian_with_color_properties(tmp_path):
    V, F = tetrahedron()
    colors = np.array([[0, 0.5, 1.0], [1, 1, 1], [0, 0, 0], [0.2, 0.4, 0.6]])
    path = tmp_path / "c.ply"
    write_mesh(path, V, F, vertex_colors=colors)
    data = path.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in header
    for c in (b"red", b"green", b"blue"):
        assert b"property uchar " + c in header
    vdt = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                    ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rec = np.frombuffer(body, vdt, len(V))
    np.testing.assert_array_equal(np.stack([rec["r"], rec["g"], rec["b"]], 1),
                                  [[0, 128, 255], [255, 255, 255], [0, 0, 0], [51, 102, 153]])
    np.testing.assert_array_equal(np.stack([rec["x"], rec["y"], rec["z"]], 1), V)
    fdt = np.dtype([("n", "u1"), ("v", "<i4", (3,))])
    frec = np.frombuffer(body, fdt, len(F), len(V) * vdt.itemsize)
    assert (frec["n"] == 3).all()
    np.testing.assert_array_equal(frec["v"], F)


def test_write_obj_and_off_text_format(tmp_path):
    V, F = tetrahedron()
    write_mesh(tmp_path / "t.obj", V, F)
    lines = (tmp_path / "t.obj").read_text().splitlines()
    assert "v 1.0 0.0 0.0" in lines and "f 1 3 2" in lines
    write_mesh(tmp_path / "t.off", V, F)
    lines = (tmp_path / "t.off").read_text().splitlines()
    assert lines[:2] == ["OFF", "4 4 0"] and lines[-1] == "3 1 2 3"


def test_write_accepts_lists_and_path_strings(tmp_path):
    V, F = tetrahedron()
    write_mesh(str(tmp_path / "t.OBJ"), V.tolist(), F.astype(np.int32).tolist())
    V2, F2 = read_mesh(str(tmp_path / "t.OBJ"))
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_written_file_has_default_permissions(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    V, F = tetrahedron()
    write_mesh(tmp_path / "t.ply", V, F)
    assert (tmp_path / "t.ply").stat().st_mode & 0o777 == 0o666 & ~umask


def test_overwrite_keeps_permissions(tmp_path):
    V, F = tetrahedron()
    path = tmp_path / "t.off"
    path.write_text("old")
    path.chmod(0o640)
    write_mesh(path, V, F)
    assert path.stat().st_mode & 0o777 == 0o640
    np.testing.assert_array_equal(read_mesh(path)[0], V)


# --------------------------------------------------------------------------------------------
# Bundled and shared data
# --------------------------------------------------------------------------------------------


def test_bundled_spot_passes_validation():
    V, F = read_mesh(SPOT)
    assert V.shape == (2930, 3) and F.shape == (5856, 3)


# Reading speed is measured by scripts/bench_io.py, not asserted here.


@pytest.mark.skipif(not ARMADILLO.is_file(), reason=f"shared research data not at {ARMADILLO}")
def test_armadillo_reads():
    V, F = read_mesh(ARMADILLO)
    assert V.shape == (43243, 3) and F.shape == (86482, 3)
    assert np.isfinite(V).all() and F.min() == 0 and F.max() == len(V) - 1


def test_large_obj_round_trip(tmp_path):
    V, F = icosphere(6)  # 40962 vertices, 81920 faces
    path = tmp_path / "big.obj"
    write_mesh(path, V, F)
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


# --------------------------------------------------------------------------------------------
# OBJ parsing
# --------------------------------------------------------------------------------------------


def test_obj_slash_forms_negative_indices_and_ignored_statements(tmp_path):
    text = """# comment
mtllib tetra.mtl
o tetra
v 0 0 0 1.0
v 1 0 0 0.5 0.5 0.5
vt 0 0
vt 1 0
vn 0 0 1
v 0 1 0
g side
usemtl red
s off
f 1/1 3/2 2/1
v 0 0 1   # inline comment
f 1//1 2//1 4//1
f -4/1/1 -1/2/1 -2/1/1
s 1
f 2 3 4
"""
    V, F = read_mesh(write_text(tmp_path / "t.obj", text))
    Vt, Ft = tetrahedron()
    np.testing.assert_array_equal(V, Vt)
    np.testing.assert_array_equal(F, Ft)


def test_obj_negative_indices_are_relative_to_the_line(tmp_path):
    # Each face refers to the three vertices just above it.
    V, F = tetrahedron()
    lines = []
    for f in F:
        lines += [f"v {V[i, 0]} {V[i, 1]} {V[i, 2]}" for i in f] + ["f -3 -2 -1"]
    V2, F2 = read_mesh(write_text(tmp_path / "t.obj", "\n".join(lines)),
                       drop_unreferenced=True)
    assert F2.shape == (4, 3)
    np.testing.assert_array_equal(F2, np.arange(12).reshape(4, 3))
    np.testing.assert_array_equal(V2, V[F.ravel()])


def test_obj_crlf_tabs_and_indentation(tmp_path):
    text = "v\t0 0 0\r\n  v 1 0 0\r\nv 0 1 0\r\n\tv 0 0 1\r\n" \
           "f 1 3 2\r\nf\t1 2 4\r\n   f 1 4 3\r\nf 2 3 4"  # no final newline
    V, F = read_mesh(write_text(tmp_path / "t.obj", text))
    np.testing.assert_array_equal(F, tetrahedron()[1])


def test_obj_line_continuation(tmp_path):
    text = "v 0 0 0\nv 1 0 \\\n 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 \\\n3 4\n"
    V, F = read_mesh(write_text(tmp_path / "t.obj", text))
    np.testing.assert_array_equal(V, tetrahedron()[0])


def test_obj_quads_rejected(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1/1 2/2 3/3 4/4\n" \
           "f 1 2 3 4 5\nf 1 2 3 4\n"
    with pytest.raises(MeshError, match="polygons of size 4/5") as info:
        read_mesh(write_text(tmp_path / "q.obj", text))
    msg = str(info.value)
    assert "q.obj" in msg and "polygons of size 4/5" in msg
    assert "2 of size 4, 1 of size 5" in msg and "line 7" in msg
    assert "only triangle meshes are supported" in msg and "triangulate" in msg


def test_obj_face_with_two_vertices(tmp_path):
    with pytest.raises(MeshError, match=r"line 4: face 0 has only 2 vertex indices"):
        read_mesh(write_text(tmp_path / "e.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n"))


def test_obj_parse_error_names_line(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 abc 0\nv 0 0 1\nf 1 2 3\n"
    with pytest.raises(MeshError, match=r"bad\.obj: line 3: invalid vertex coordinate 'abc'"):
        read_mesh(write_text(tmp_path / "bad.obj", text))


def test_obj_too_few_coordinates(tmp_path):
    with pytest.raises(MeshError, match=r"line 2: vertex line has 2 coordinates"):
        read_mesh(write_text(tmp_path / "bad.obj", "v 0 0 0\nv 1 0\nf 1 2 1\n"))


def test_obj_bad_face_index(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n"
    with pytest.raises(MeshError, match=r"line 4: invalid face vertex index 'x'.*integer"):
        read_mesh(write_text(tmp_path / "bad.obj", text))


def test_obj_zero_index(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"
    with pytest.raises(MeshError, match=r"line 4: face vertex index 0 is invalid.*start at 1"):
        read_mesh(write_text(tmp_path / "bad.obj", text))


def test_obj_index_out_of_range(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 3\nf 1 2 7\n"
    with pytest.raises(MeshError, match=r"line 6: face index 7 is larger than the number of "
                                        r"vertices \(3\)"):
        read_mesh(write_text(tmp_path / "bad.obj", text))


def test_obj_negative_index_before_first_vertex(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n"
    with pytest.raises(MeshError, match=r"line 3: relative \(negative\) face index points "
                                        r"before the first vertex"):
        read_mesh(write_text(tmp_path / "bad.obj", text))


def test_obj_without_vertices(tmp_path):
    with pytest.raises(MeshError, match="no vertices"):
        read_mesh(write_text(tmp_path / "n.obj", "# nothing\ng group\n"))


def test_obj_that_is_binary(tmp_path):
    path = tmp_path / "b.obj"
    path.write_bytes(b"v 0 0 0\n\x00\x01\x02")
    with pytest.raises(MeshError, match="looks binary"):
        read_mesh(path)


def test_obj_validation_errors_name_the_file(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nf 1 2 3\n"
    path = write_text(tmp_path / "u.obj", text)
    with pytest.raises(MeshError, match=r"u\.obj: vertices not used by any face: 1 of 4.*"
                                        r"drop_unreferenced=True"):
        read_mesh(path)
    V, F = read_mesh(path, drop_unreferenced=True)
    assert V.shape == (3, 3) and F.tolist() == [[0, 1, 2]]


# --------------------------------------------------------------------------------------------
# OFF parsing
# --------------------------------------------------------------------------------------------


def test_off_with_comments_blank_lines_and_counts_on_header(tmp_path):
    text = """OFF 4 4 6
# a comment

0 0 0
1 0 0   # trailing comment
0 1 0

0 0 1
3 0 2 1
3 0 1 3
# between faces
3 0 3 2
3 1 2 3
"""
    V, F = read_mesh(write_text(tmp_path / "t.off", text))
    Vt, Ft = tetrahedron()
    np.testing.assert_array_equal(V, Vt)
    np.testing.assert_array_equal(F, Ft)


def test_off_counts_on_next_line_crlf_and_colored_faces(tmp_path):
    text = "# header comment\r\nOFF\r\n4 4 0\r\n0 0 0\r\n1 0 0\r\n0 1 0\r\n0 0 1\r\n" \
           "3 0 2 1 255 0 0\r\n3 0 1 3 0.5 0.5 0.5 1.0\r\n3 0 3 2\r\n3 1 2 3"
    V, F = read_mesh(write_text(tmp_path / "t.off", text))
    np.testing.assert_array_equal(F, tetrahedron()[1])


def test_coff_vertex_colors_ignored(tmp_path):
    V, F = tetrahedron()
    rows = "\n".join(f"{x} {y} {z} 255 0 0 255" for x, y, z in V)
    faces = "\n".join(f"3 {a} {b} {c}" for a, b, c in F)
    V2, F2 = read_mesh(write_text(tmp_path / "c.off", f"COFF\n4 4 0\n{rows}\n{faces}\n"))
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_off_quads_rejected(tmp_path):
    text = "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"
    with pytest.raises(MeshError, match=r"q\.off: the mesh has polygons of size 4 \(1 of size "
                                        r"4; first: face 0, line 7\).*only triangle meshes"):
        read_mesh(write_text(tmp_path / "q.off", text))


def test_off_missing_header(tmp_path):
    with pytest.raises(MeshError, match=r"line 1: missing OFF header.*expected 'OFF'"):
        read_mesh(write_text(tmp_path / "h.off", "4 4 0\n0 0 0\n"))


def test_off_bad_counts(tmp_path):
    with pytest.raises(MeshError, match=r"line 2: invalid counts 'four 4 0'"):
        read_mesh(write_text(tmp_path / "h.off", "OFF\nfour 4 0\n0 0 0\n"))


def test_off_truncated(tmp_path):
    text = "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n"
    with pytest.raises(MeshError, match=r"t\.off: line 7: file is truncated.*4 vertices and "
                                        r"4 faces"):
        read_mesh(write_text(tmp_path / "t.off", text))


def test_off_bad_number_names_line(tmp_path):
    text = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 zero\n3 0 1 2\n"
    with pytest.raises(MeshError, match=r"line 5: invalid vertex coordinate 'zero'"):
        read_mesh(write_text(tmp_path / "b.off", text))


def test_off_non_integer_face_index(tmp_path):
    text = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n"
    with pytest.raises(MeshError, match=r"line 6: invalid face vertex index 1\.5"):
        read_mesh(write_text(tmp_path / "b.off", text))


def test_binary_off_rejected(tmp_path):
    with pytest.raises(MeshError, match="binary OFF is not supported"):
        read_mesh(write_text(tmp_path / "b.off", "OFF BINARY\n"))


# --------------------------------------------------------------------------------------------
# PLY parsing
# --------------------------------------------------------------------------------------------


def test_ply_ascii_with_extra_properties_and_elements(tmp_path):
    V, F = tetrahedron()
    header = ply_header(
        "ascii",
        ["property float x", "property float y", "property float z",
         "property float nx", "property float ny", "property float nz",
         "property uchar red", "property uchar green", "property uchar blue"],
        4, 4,
        face_prop="property list uchar int vertex_index\nproperty uchar flags",
        extra="element edge 1\nproperty int vertex1\nproperty int vertex2",
    )
    rows = "".join(f"{x} {y} {z} 0 0 1 10 20 30\n" for x, y, z in V)
    faces = "".join(f"3 {a} {b} {c} 7\n" for a, b, c in F)
    path = tmp_path / "a.ply"
    path.write_bytes(header + (rows + faces + "0 1\n").encode())
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


@pytest.mark.parametrize("fmt,endian", [("binary_little_endian", "<"),
                                        ("binary_big_endian", ">")])
def test_ply_binary_types_and_extra_properties(tmp_path, fmt, endian):
    V, F = noisy_sphere(1)
    header = ply_header(
        fmt,
        ["property short flag", "property float x", "property double y", "property float z",
         "property uchar red", "property uchar green", "property uchar blue",
         "property uchar alpha"],
        len(V), len(F),
        face_prop="property list int ushort vertex_indices\nproperty float quality",
    )
    # Element before the vertices that must be skipped.
    header = header.replace(b"element vertex",
                            b"element material 2\nproperty list uchar float rgb\n"
                            b"element vertex")
    e = endian
    material = np.array([(3, [1, 2, 3]), (3, [4, 5, 6])],
                        dtype=[("n", "u1"), ("rgb", e + "f4", (3,))]).tobytes()
    vdt = np.dtype([("flag", e + "i2"), ("x", e + "f4"), ("y", e + "f8"), ("z", e + "f4"),
                    ("rgba", "u1", (4,))])
    vrec = np.zeros(len(V), vdt)
    vrec["x"], vrec["y"], vrec["z"] = V[:, 0], V[:, 1], V[:, 2]
    fdt = np.dtype([("n", e + "i4"), ("v", e + "u2", (3,)), ("q", e + "f4")])
    frec = np.zeros(len(F), fdt)
    frec["n"], frec["v"] = 3, F
    path = tmp_path / "b.ply"
    path.write_bytes(header + material + vrec.tobytes() + frec.tobytes())
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2[:, 0], V[:, 0].astype(np.float32))
    np.testing.assert_array_equal(V2[:, 1], V[:, 1])  # double stays exact
    np.testing.assert_array_equal(F2, F)


def test_ply_binary_quads_rejected(tmp_path):
    V, _ = QUAD_PLANE
    header = ply_header("binary_little_endian",
                        ["property float x", "property float y", "property float z"], 4, 2)
    faces = (np.array([3, 0, 1, 2], "<i4").astype("u1")[:1].tobytes()
             + np.array([0, 1, 2], "<i4").tobytes()
             + np.array([4], "u1").tobytes() + np.array([0, 1, 2, 3], "<i4").tobytes())
    path = tmp_path / "q.ply"
    path.write_bytes(header + V.astype("<f4").tobytes() + faces)
    with pytest.raises(MeshError, match=r"q\.ply: the mesh has polygons of size 4 \(1 of size 4; "
                                        r"first: face 1\).*triangulate"):
        read_mesh(path)


def test_ply_ascii_quads_rejected_with_line(tmp_path):
    header = ply_header("ascii", ["property float x", "property float y", "property float z"],
                        4, 1)
    path = tmp_path / "q.ply"
    path.write_bytes(header + b"0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    with pytest.raises(MeshError, match=r"polygons of size 4 \(1 of size 4; first: face 0, "
                                        r"line 15\)"):
        read_mesh(path)


def test_ply_binary_truncated(tmp_path):
    V, F = tetrahedron()
    write_mesh(tmp_path / "t.ply", V, F)
    data = (tmp_path / "t.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(data[:-5])
    with pytest.raises(MeshError, match=r"t\.ply: file is truncated: element 'face'"):
        read_mesh(tmp_path / "t.ply")


def test_ply_ascii_truncated(tmp_path):
    header = ply_header("ascii", ["property float x", "property float y", "property float z"],
                        4, 4)
    path = tmp_path / "t.ply"
    path.write_bytes(header + b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n")
    with pytest.raises(MeshError, match=r"file is truncated: element 'face'"):
        read_mesh(path)


def test_ply_ascii_bad_value_names_line(tmp_path):
    header = ply_header("ascii", ["property float x", "property float y", "property float z"],
                        3, 1)
    path = tmp_path / "t.ply"
    path.write_bytes(header + b"0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n")
    with pytest.raises(MeshError, match=r"line 13: invalid value 'one'"):
        read_mesh(path)


def test_ply_missing_coordinate(tmp_path):
    header = ply_header("ascii", ["property float x", "property float y"], 3, 1)
    path = tmp_path / "t.ply"
    path.write_bytes(header + b"0 0\n1 0\n0 1\n3 0 1 2\n")
    with pytest.raises(MeshError, match=r"line 4: the vertex element has no scalar 'z'"):
        read_mesh(path)


def test_ply_missing_face_list(tmp_path):
    header = ply_header("ascii", ["property float x", "property float y", "property float z"],
                        3, 1, face_prop="property list uchar int indices")
    path = tmp_path / "t.ply"
    path.write_bytes(header + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(MeshError, match="no 'vertex_indices'.*properties: indices"):
        read_mesh(path)


def test_ply_point_cloud(tmp_path):
    path = tmp_path / "p.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                     b"property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(MeshError, match="empty.*0 faces.*point cloud"):
        read_mesh(path)


@pytest.mark.parametrize("header,message", [
    (b"plx\n", "not a PLY file"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\n", "no 'end_header'"),
    (b"ply\nformat text 1.0\nend_header\n", r"line 2: invalid format line"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float128 x\nend_header\n",
     r"line 4: invalid property line"),
    (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "before any 'element'"),
    (b"ply\nformat ascii 1.0\nfoo bar\nend_header\n", "unknown PLY header keyword 'foo'"),
    (b"ply\nelement vertex 0\nend_header\n", "no 'format' line"),
])
def test_ply_bad_headers(tmp_path, header, message):
    path = tmp_path / "h.ply"
    path.write_bytes(header)
    with pytest.raises(MeshError, match=message):
        read_mesh(path)


# --------------------------------------------------------------------------------------------
# File-level errors
# --------------------------------------------------------------------------------------------


def test_unknown_extension(tmp_path):
    path = write_text(tmp_path / "mesh.stl", "solid x\n")
    with pytest.raises(MeshError, match=r"unsupported mesh file extension '\.stl'.*"
                                        r"\.obj, \.off, \.ply"):
        read_mesh(path)
    V, F = tetrahedron()
    with pytest.raises(MeshError, match="supported extensions"):
        write_mesh(tmp_path / "mesh", V, F)
    assert leftover_files(tmp_path) == ["mesh.stl"]


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match=r"nope\.obj: file not found"):
        read_mesh(tmp_path / "nope.obj")


def test_directory_instead_of_file(tmp_path):
    (tmp_path / "dir.ply").mkdir()
    with pytest.raises(MeshError, match="is a directory"):
        read_mesh(tmp_path / "dir.ply")


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply"])
@pytest.mark.parametrize("content", [b"", b"  \n\n\t\n"])
def test_empty_file(tmp_path, ext, content):
    path = tmp_path / f"empty{ext}"
    path.write_bytes(content)
    with pytest.raises(MeshError, match=r"empty\.\w+: file is empty"):
        read_mesh(path)


# --------------------------------------------------------------------------------------------
# Writing: argument checks and atomicity
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("V,F,message", [
    (np.zeros((4, 2)), np.array([[0, 1, 2]]), r"V must have shape \(n, 3\)"),
    (tetrahedron()[0], np.array([[0, 1, 2, 3]]), "polygons of size 4"),
    (tetrahedron()[0], np.array([[0.0, 1.0, 2.0]]), "integer"),
    (tetrahedron()[0], np.array([[0, 1, 4]]), r"outside \[0, 3\]"),
    (tetrahedron()[0], np.array([[-1, 1, 2]]), r"outside \[0, 3\]"),
    (np.full((3, 3), np.nan), np.array([[0, 1, 2]]), "NaN"),
])
def test_write_validates_arguments(tmp_path, V, F, message):
    with pytest.raises(MeshError, match=message):
        write_mesh(tmp_path / "bad.ply", V, F)
    assert leftover_files(tmp_path) == []


@pytest.mark.parametrize("colors,message", [
    (np.zeros((3, 3), np.uint8), r"shape \(n, 3\) = \(4, 3\)"),
    (np.full((4, 3), 1.5), r"\[0, 1\]"),
    (np.full((4, 3), 200, dtype=np.int64), "uint8"),
])
def test_write_validates_colors(tmp_path, colors, message):
    V, F = tetrahedron()
    with pytest.raises(MeshError, match=message):
        write_mesh(tmp_path / "bad.ply", V, F, vertex_colors=colors)
    assert leftover_files(tmp_path) == []


def test_write_into_missing_directory(tmp_path):
    V, F = tetrahedron()
    with pytest.raises(MeshError, match="does not exist"):
        write_mesh(tmp_path / "no" / "such" / "dir.obj", V, F)


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply"])
def test_failed_write_leaves_no_file(tmp_path, monkeypatch, ext):
    V, F = icosphere(2)
    calls = []

    def failing_format_rows(fmt, A):  # the vertices get written, then the faces blow up
        calls.append(fmt)
        if len(calls) > 1:
            raise OSError("disk full")
        return real_format_rows(fmt, A)

    if ext == ".ply":  # the PLY writer does not format text: fail inside the writer instead
        real_write_ply = _ply._write_ply

        def failing_write_ply(fh, V, F, colors):
            real_write_ply(fh, V, F, colors)
            raise OSError("disk full")

        # write_mesh looks the writer up in mesh_io (its dispatch) at call time
        monkeypatch.setattr(mesh_io, "_write_ply", failing_write_ply)
    else:  # each text writer calls the _format_rows it imported
        writer_module = {".obj": _obj, ".off": _off}[ext]
        real_format_rows = writer_module._format_rows
        monkeypatch.setattr(writer_module, "_format_rows", failing_format_rows)
    with pytest.raises(OSError, match="disk full"):
        write_mesh(tmp_path / f"m{ext}", V, F)
    assert leftover_files(tmp_path) == []


@pytest.mark.parametrize("exc", [OSError("fsync failed"), KeyboardInterrupt("simulated interrupt")])
def test_failed_write_does_not_clobber_existing_file(tmp_path, monkeypatch, exc):
    V, F = tetrahedron()
    path = tmp_path / "keep.off"
    write_mesh(path, V, F)
    before = path.read_bytes()

    def failing_fsync(fd):
        raise exc

    monkeypatch.setattr(atomic.os, "fsync", failing_fsync)
    with pytest.raises(type(exc), match=str(exc)):
        write_mesh(path, V * 2, F)
    assert path.read_bytes() == before
    assert leftover_files(tmp_path) == ["keep.off"]


def test_failed_replace_cleans_up(tmp_path, monkeypatch):
    V, F = tetrahedron()

    def failing_replace(src, dst):
        raise PermissionError("denied")

    monkeypatch.setattr(atomic.os, "replace", failing_replace)
    with pytest.raises(PermissionError, match="denied"):
        write_mesh(tmp_path / "m.obj", V, F)
    assert leftover_files(tmp_path) == []


def test_write_through_symlink(tmp_path):
    V, F = tetrahedron()
    target = tmp_path / "real.obj"
    target.write_text("old")
    link = tmp_path / "link.obj"
    link.symlink_to(target)
    write_mesh(link, V, F)
    assert link.is_symlink()
    np.testing.assert_array_equal(read_mesh(target)[0], V)
