"""Fuzz suite: broken and weird inputs end in success or in the project's own error, never worse.

Every case must end either in a correct result or in a :class:`~simplify.errors.FmapHierError`
whose message names the problem — never a crash, a hang (each case runs under an alarm), another
exception type, a numpy RuntimeWarning (they signal overflow / invalid casts, i.e. possibly
wrong numbers; turned into errors here) or a wrong result (successes are re-checked against an
independent pure-Python manifold check).

Inputs: the hand-made corpus ``tests/data/broken/`` (one file per kind of damage, with the
expected message), byte-level mutations of valid OBJ / OFF / ASCII PLY / binary PLY files,
files written from random arrays (NaN / inf / huge or negative indices / wrong header counts),
random index arrays for :func:`validate_mesh`, topological damage to valid meshes, and
valid-but-weird meshes (0–3 vertices, tiny or huge scales, flat, disconnected, with holes) for
:func:`simplify_mesh`, the compiled engine and ``fmap-hier simplify``.

Hypothesis runs derandomised (the same cases on every run, so CI cannot flake); set
``FMAP_FUZZ_SCALE=10`` (say) to run ten times more, fresh cases locally.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import struct
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context
from meshes import (
    grid,
    icosphere,
    icosphere_with_cap_removed,
    octahedron,
    tetrahedron,
    two_tetrahedra,
    wavy_grid,
)

from simplify import simplify_mesh
from simplify.errors import (
    EigenSolverError,
    FmapHierError,
    MeshError,
    SimplificationError,
    SimplificationWarning,
)
from simplify.mesh_io import read_mesh, write_mesh
from simplify.validation import connected_components, validate_mesh

BROKEN = Path(__file__).resolve().parents[1] / "data" / "broken"
SCALE = max(1, int(os.environ.get("FMAP_FUZZ_SCALE", "1")))


def fuzz_settings(n: int) -> settings:
    return settings(max_examples=n * SCALE, deadline=None, derandomize=SCALE == 1,
                    database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


class Hang(Exception):
    pass


@contextlib.contextmanager
def guarded(seconds: int = 20):
    """Fail on a hang (SIGALRM) and on numpy RuntimeWarnings (overflow, invalid casts)."""
    def on_alarm(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        with warnings.catch_warnings(), np.errstate(all="raise"):
            warnings.simplefilter("error", RuntimeWarning)
            warnings.simplefilter("ignore", SimplificationWarning)
            yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def outcome(fn, *args, **kwargs):
    """Run ``fn``; return its result, or the project error it raised (any other error fails)."""
    with guarded():
        try:
            return fn(*args, **kwargs)
        except FmapHierError as e:
            assert str(e).strip(), "an error must say what is wrong"
            return e


# --------------------------------------------------------------------------------------------
# Independent reference check (pure Python, deliberately unlike validate_mesh's vectorised one)
# --------------------------------------------------------------------------------------------


def is_valid_reference(V, F) -> bool:
    V = np.asarray(V, dtype=float)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        return False
    n = len(V)
    if n == 0 or len(F) == 0 or not np.isfinite(V).all():
        return False
    faces = [tuple(int(x) for x in f) for f in F]
    if any(not (0 <= x < n) for f in faces for x in f):
        return False
    if any(len(set(f)) < 3 for f in faces):
        return False
    if len({frozenset(f) for f in faces}) < len(faces):
        return False
    if len({x for f in faces for x in f}) < n:
        return False
    directed = Counter((f[i], f[(i + 1) % 3]) for f in faces for i in range(3))
    if max(directed.values()) > 1:  # inconsistent orientation or non-manifold edge
        return False
    undirected = Counter(frozenset(e) for e in directed)
    if max(undirected.values()) > 2:
        return False
    # One fan per vertex: link the faces around v that share an edge (v, w).
    around: dict[int, list[int]] = {}
    for k, f in enumerate(faces):
        for x in f:
            around.setdefault(x, []).append(k)
    for v, ks in around.items():
        parent = {k: k for k in ks}

        def find(k, parent=parent):
            while parent[k] != k:
                k = parent[k]
            return k

        by_edge: dict[int, list[int]] = {}
        for k in ks:
            for x in faces[k]:
                if x != v:
                    by_edge.setdefault(x, []).append(k)
        for pair in by_edge.values():
            if len(pair) == 2:
                parent[find(pair[0])] = find(pair[1])
        if len({find(k) for k in ks}) != 1:
            return False
    s = max(float(np.abs(V).max()), 1e-300)
    lo, hi = V[F.ravel()].min(axis=0) / s, V[F.ravel()].max(axis=0) / s
    diag = float(np.sqrt(((hi - lo) ** 2).sum()))
    if diag * s != 0 and not 1e-100 <= diag * s <= 1e100:  # float64 area range
        return False
    P = V[F] / s
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    return bool((area > 1e-14 * diag**2).all())


def check_read_result(path, res, V_true=None, F_true=None):
    """A successful read returns a valid mesh; an error names the file."""
    if currently_in_test_context():  # statistics (pytest --hypothesis-show-statistics)
        event("read: error" if isinstance(res, FmapHierError) else "read: success")
    if isinstance(res, FmapHierError):
        assert isinstance(res, MeshError)
        assert str(res).startswith(str(path)), res
        return
    V, F = res
    assert V.dtype == np.float64 and F.dtype == np.int64
    assert is_valid_reference(V, F), "read_mesh returned a mesh that is not valid"
    if V_true is not None:
        np.testing.assert_array_equal(V, V_true)
        np.testing.assert_array_equal(F, F_true)


# --------------------------------------------------------------------------------------------
# 1. The hand-made corpus
# --------------------------------------------------------------------------------------------

#: file → regex the error message must contain (None: the file must read successfully).
CORPUS = {
    "obj_binary_garbage.obj": "looks binary",
    "obj_bowtie.obj": "non-manifold vertices",
    "obj_duplicate_faces.obj": "duplicate faces: 1",
    "obj_face_repeats_vertex.obj": "same vertex twice",
    "obj_flipped_patch.obj": "inconsistent face orientation",
    "obj_garbled_vertex.obj": "line 2: invalid vertex coordinate 'zero'",
    "obj_isolated_vertex.obj": "not used by any face: 1 of 5",
    "obj_mobius.obj": "inconsistent face orientation",
    "obj_no_vertices.obj": "no vertices",
    "obj_nonmanifold_edge.obj": "non-manifold edges",
    "obj_overflowing_index.obj": "line 4: face vertex index out of range",
    "obj_polygon.obj": "polygons of size 4",
    "obj_relative_index_before_start.obj": "line 3: relative",
    "obj_short_vertex.obj": "line 2: vertex line has 2 coordinates",
    "obj_two_vertices.obj": "empty.*point cloud",
    "obj_zero_area.obj": "degenerate",
    "obj_zero_index.obj": "index 0 is invalid",
    "off_bad_header.off": "missing OFF header",
    "off_empty.off": "empty",
    "off_face_count_mismatch.off": "face 2 announces 3 vertices but lists 2",
    "off_garbled_counts.off": "invalid counts",
    "off_huge_index.off": "too large",
    "off_index_past_end.off": r"outside \[0, 3\]",
    "off_inf.off": "NaN or infinite",
    "off_nan.off": "NaN or infinite",
    "off_negative_index.off": r"outside \[0, 3\]",
    "off_point_cloud.off": "point cloud",
    "off_quad.off": "polygons of size 4",
    "off_too_few_faces_announced.off": "wrong counts",
    "off_truncated.off": "truncated",
    "ply_bad_format.ply": "invalid format line",
    "ply_binary_truncated.ply": "truncated",
    "ply_float_index.ply": "expected an integer",
    "ply_huge_count.ply": "truncated",
    "ply_missing_z.ply": "no scalar 'z'",
    "ply_nan.ply": "NaN or infinite",
    "ply_no_end_header.ply": "end_header",
    "ply_not_ply.ply": "not a PLY file",
    "ply_too_few_faces_announced.ply": "wrong counts",
    "ply_truncated_ascii.ply": "truncated",
    "valid_single_triangle.obj": None,
    "valid_two_tetrahedra.off": None,
}


def test_corpus_is_complete():
    assert sorted(p.name for p in BROKEN.iterdir()) == sorted(CORPUS)


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_corpus_file(name):
    path = BROKEN / name
    res = outcome(read_mesh, path)
    check_read_result(path, res)
    if CORPUS[name] is None:
        assert not isinstance(res, FmapHierError), res
    else:
        assert isinstance(res, MeshError), f"{name} was accepted"
        assert re.search(CORPUS[name], str(res)), str(res)


@pytest.mark.parametrize("name", ["valid_single_triangle.obj", "obj_bowtie.obj",
                                  "off_nan.off", "ply_too_few_faces_announced.ply",
                                  "obj_nonmanifold_edge.obj"])
def test_cli_on_corpus_reports_error(name, tmp_path, capsys):
    from fmap_hier.cli import main

    code = main(["simplify", str(BROKEN / name), "-n", "3", "-o", str(tmp_path / "o.h5"), "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("fmap-hier: error:") and "Traceback" not in err
    assert not (tmp_path / "o.h5").exists()


# --------------------------------------------------------------------------------------------
# 2. Byte-level mutations of valid files
# --------------------------------------------------------------------------------------------


def ascii_ply(V, F) -> bytes:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(V)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(F)}\n"
            "property list uchar int vertex_indices\nend_header\n")
    body = "".join(f"{a!r} {b!r} {c!r}\n" for a, b, c in V.tolist())
    body += "".join(f"3 {a} {b} {c}\n" for a, b, c in F.tolist())
    return (head + body).encode()


def binary_ply(V, F, *, endian="<", nv=None, nf=None, count_type=("uchar", "B"),
               index_type=("int", "i")) -> bytes:
    nv = len(V) if nv is None else nv
    nf = len(F) if nf is None else nf
    fmt = "binary_little_endian" if endian == "<" else "binary_big_endian"
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {nf}\nproperty list {count_type[0]} "
            f"{index_type[0]} vertex_indices\nend_header\n").encode()
    with np.errstate(over="ignore"):  # 1e300 → inf in float32 is intended
        body = np.asarray(V, dtype=endian + "f4").tobytes()
    for f in np.asarray(F).tolist():
        body += struct.pack(endian + count_type[1], 3)
        body += b"".join(struct.pack(endian + index_type[1],
                                     int(x) % (2 ** (8 * struct.calcsize(index_type[1]))))
                         if index_type[1].isupper() else struct.pack(endian + index_type[1], x)
                         for x in f)
    return head + body


def _seed_files() -> dict[str, tuple[str, bytes]]:
    V, F = icosphere(1)
    V = V.astype(np.float32).astype(np.float64)  # exact in float32 PLY too
    out = {}
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        for ext in (".obj", ".off"):
            p = os.path.join(d, "s" + ext)
            write_mesh(p, V, F)
            out[ext] = (ext, Path(p).read_bytes())
    out["ply-ascii"] = (".ply", ascii_ply(V, F))
    out["ply-le"] = (".ply", binary_ply(V, F))
    out["ply-be"] = (".ply", binary_ply(V, F, endian=">", count_type=("uint", "I")))
    return out


SEEDS = _seed_files()
TOKENS = [b"-1", b"nan", b"inf", b"-inf", b"99999999999999999999", b"1e308", b"-0", b" ",
          b"\n", b"#", b"/", b"\x00", b"4294967295", b"3", b"f 1 2 3\n", b"v 0 0 0\n",
          b"element face 2\n", b"property float w\n", b"end_header\n", b"\r\n", b"0.5",
          b"-9223372036854775808"]

mutation = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0, 1)),
    st.tuples(st.just("overwrite"), st.floats(0, 1), st.binary(min_size=1, max_size=4)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.sampled_from(TOKENS)),
    st.tuples(st.just("delete"), st.floats(0, 1), st.integers(1, 60)),
    st.tuples(st.just("duplicate"), st.floats(0, 1), st.floats(0, 1), st.integers(1, 80)),
)


def mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op in ops:
        if not b:
            break
        i = min(int(op[1] * len(b)), len(b) - 1)
        if op[0] == "truncate":
            b = b[:i]
        elif op[0] == "overwrite":
            b[i:i + len(op[2])] = op[2]
        elif op[0] == "insert":
            b[i:i] = op[2]
        elif op[0] == "delete":
            del b[i:i + op[2]]
        else:
            j = min(int(op[2] * len(b)), len(b) - 1)
            b[i:i] = b[j:j + op[3]]
    return bytes(b)


@fuzz_settings(450)
@given(seed=st.sampled_from(sorted(SEEDS)), ops=st.lists(mutation, min_size=1, max_size=4))
def test_read_mesh_survives_mutated_bytes(tmp_path_factory, seed, ops):
    ext, data = SEEDS[seed]
    path = tmp_path_factory.mktemp("mut") / f"m{ext}"
    path.write_bytes(mutate(data, ops))
    check_read_result(path, outcome(read_mesh, path))


# --------------------------------------------------------------------------------------------
# 3. Files written from random arrays (NaN/inf, bad indices, wrong counts)
# --------------------------------------------------------------------------------------------

special = st.sampled_from([0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 1e-300, 1e300, 1e150,
                           -0.0, 0.5])
index = st.one_of(st.integers(-3, 8), st.sampled_from([2**31 - 1, 2**31, 2**32 - 1, -2**31,
                                                       2**40]))


@st.composite
def raw_arrays(draw):
    if draw(st.integers(0, 3)) == 0:
        # A valid mesh with its faces shuffled and their corners rotated: must be accepted.
        V, F = draw(st.sampled_from([tetrahedron, octahedron, two_tetrahedra, grid]))()
        perm = np.asarray(draw(st.permutations(range(len(F)))), dtype=np.int64)
        shift = draw(st.integers(0, 2))
        return V.astype(float), np.roll(F[perm], shift, axis=1)
    n = draw(st.integers(0, 7))
    if draw(st.booleans()):
        V = np.asarray(draw(st.lists(st.tuples(special, special, special), min_size=n,
                                     max_size=n)), dtype=float).reshape(n, 3)
    else:
        V = draw(st.sampled_from([tetrahedron, octahedron, two_tetrahedra]))()[0][:n]
    f = draw(st.integers(0, 8))
    F = np.asarray(draw(st.lists(st.tuples(index, index, index), min_size=f, max_size=f)),
                   dtype=np.int64).reshape(f, 3)
    return V, F


def text_file(fmt: str, V, F, dv: int, df: int) -> bytes:
    if fmt == "obj":
        lines = [f"v {a!r} {b!r} {c!r}" for a, b, c in V.tolist()]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F.tolist()]
        return ("\n".join(lines) + "\n").encode()
    if fmt == "off":
        lines = ["OFF", f"{len(V) + dv} {len(F) + df} 0"]
        lines += [f"{a!r} {b!r} {c!r}" for a, b, c in V.tolist()]
        lines += [f"3 {a} {b} {c}" for a, b, c in F.tolist()]
        return ("\n".join(lines) + "\n").encode()
    head = ascii_ply(V, F).split(b"end_header\n")
    text = head[0].decode().replace(f"element vertex {len(V)}", f"element vertex {len(V) + dv}")
    text = text.replace(f"element face {len(F)}", f"element face {len(F) + df}")
    return text.encode() + b"end_header\n" + head[1]


@fuzz_settings(250)
@given(arrays=raw_arrays(), fmt=st.sampled_from(["obj", "off", "ply", "ply-le", "ply-be"]),
       dv=st.sampled_from([0, 0, 0, -1, 1, 10**12]), df=st.sampled_from([0, 0, 0, -1, 1, 7]))
def test_read_mesh_on_written_arrays(tmp_path_factory, arrays, fmt, dv, df):
    V, F = arrays
    if fmt.startswith("ply-"):
        if (F < -2**31).any() or (F >= 2**31).any():
            F = F % 2**31
        data = binary_ply(V, F, endian="<" if fmt == "ply-le" else ">", nv=len(V) + dv,
                          nf=len(F) + df)
        ext = ".ply"
    else:
        data = text_file(fmt, V, F, dv, df)
        ext = "." + fmt
    path = tmp_path_factory.mktemp("arr") / f"a{ext}"
    path.write_bytes(data)
    res = outcome(read_mesh, path)
    check_read_result(path, res)
    if fmt == "obj" or (dv, df) == (0, 0):  # the file holds exactly these arrays
        with np.errstate(over="ignore"):
            V_file = V.astype(np.float32).astype(float) if fmt.startswith("ply-") else V
        if is_valid_reference(V_file, F):
            assert not isinstance(res, FmapHierError), f"a valid mesh was rejected: {res}"
            np.testing.assert_array_equal(res[0], V_file)
            np.testing.assert_array_equal(res[1], F)
        else:
            assert isinstance(res, MeshError), "an invalid mesh was accepted"
    elif fmt in ("off", "ply"):  # text with wrong counts: always detected
        assert isinstance(res, MeshError), "wrong counts were not detected"


# --------------------------------------------------------------------------------------------
# 4. validate_mesh on random index arrays and on damaged valid meshes
# --------------------------------------------------------------------------------------------


@fuzz_settings(300)
@given(arrays=raw_arrays())
def test_validate_mesh_agrees_with_reference(arrays):
    V, F = arrays
    res = outcome(validate_mesh, V, F)
    if is_valid_reference(V, F):
        assert not isinstance(res, FmapHierError), f"valid mesh rejected: {res}"
        np.testing.assert_array_equal(res[0], V)
        np.testing.assert_array_equal(res[1], F)
    else:
        assert isinstance(res, MeshError), "invalid mesh accepted"


BASES = {"tetrahedron": tetrahedron, "octahedron": octahedron, "icosphere1": icosphere,
         "grid4": lambda: grid(4), "two_tetrahedra": two_tetrahedra,
         "capped": lambda: icosphere_with_cap_removed(2, 0.3)}

#: damage → the message validate_mesh must give.
DAMAGE = {
    "duplicate_face": "duplicate faces",
    "flip_face": "inconsistent face orientation|non-manifold",
    "fin": "non-manifold edges|inconsistent face orientation",  # (on a boundary edge)
    "bowtie": "non-manifold vertices",
    "isolated_vertex": "not used by any face",
    "zero_area": "degenerate",
    "repeat_vertex": "same vertex twice",
    "nan": "NaN or infinite",
    "huge_index": "outside",
    "negative_index": "outside",
}


def damage(V, F, kind, k):
    V, F = V.copy(), F.copy()
    f = k % len(F)
    if kind == "duplicate_face":
        F = np.vstack([F, np.roll(F[f], k)])
    elif kind == "flip_face":
        F[f] = F[f][::-1]
    elif kind == "fin":  # a third face on an edge
        V = np.vstack([V, V[F[f]].mean(axis=0) + 0.3])
        F = np.vstack([F, [F[f, 0], F[f, 1], len(V) - 1]])
    elif kind == "bowtie":  # a separate triangle glued at one vertex
        v = F[f, 0]
        V = np.vstack([V, V[v] + [[2.0, 0.5, 0.1], [2.0, -0.5, 0.2]]])
        F = np.vstack([F, [v, len(V) - 2, len(V) - 1]])
    elif kind == "isolated_vertex":
        V = np.vstack([V, [[9.0, 9.0, 9.0]]])
    elif kind == "zero_area":  # a sliver face over a new collinear vertex
        a, b = F[f, 0], F[f, 1]
        V = np.vstack([V, 0.5 * (V[a] + V[b]), 0.25 * V[a] + 0.75 * V[b]])
        F = np.vstack([F, [len(V) - 2, len(V) - 1, a]])
    elif kind == "repeat_vertex":
        F[f, 1] = F[f, 0]
    elif kind == "nan":
        V[F[f, 0], k % 3] = np.nan
    elif kind == "huge_index":
        F[f, k % 3] = len(V) + 10**k
    else:
        F[f, k % 3] = -1 - k
    return V, F


@fuzz_settings(120)
@given(base=st.sampled_from(sorted(BASES)), kind=st.sampled_from(sorted(DAMAGE)),
       k=st.integers(0, 12))
def test_validate_mesh_names_the_damage(base, kind, k):
    V, F = damage(*BASES[base](), kind, k)
    res = outcome(validate_mesh, V, F)
    assert isinstance(res, MeshError), f"{kind} on {base} was accepted"
    assert re.search(DAMAGE[kind], str(res)), str(res)


# --------------------------------------------------------------------------------------------
# 5. simplify_mesh and the compiled engine on valid-but-weird meshes
# --------------------------------------------------------------------------------------------


#: ops of ``weird_valid_mesh`` that push the floating-point range (coordinates up to 1e±90,
#: surfaces squashed to 1e-12 of their width): the cotangent Laplacian may overflow or be too
#: ill-conditioned for the eigensolver's checks. Only there may a feasible request fail, and only
#: with one of these eigensolver errors.
EXTREME_OPS = {"scale", "flatten"}
EIGEN_RANGE_ERRORS = ("L has non-finite entries|masses must be finite|negative eigenvalue"
                      "|eigenpairs not accurate")
#: the only ways a request that is not feasible may be refused.
INFEASIBLE_ERRORS = ("is below 4 per connected component|is not below the input's"
                     "|eigenpairs needs a mesh with more than")


@st.composite
def weird_valid_mesh(draw):
    name = draw(st.sampled_from(sorted(BASES) + ["wavy", "single_triangle", "two_triangles"]))
    if name == "wavy":
        V, F = wavy_grid(6)
    elif name == "single_triangle":
        V, F = np.eye(3), np.array([[0, 1, 2]])
    elif name == "two_triangles":
        V, F = grid(2)
    else:
        V, F = BASES[name]()
    V = V.astype(float)
    op = draw(st.sampled_from(["none", "holes", "scale", "flatten", "copies", "noise"]))
    if op == "holes" and len(F) > 2:
        keep = np.asarray(draw(st.lists(st.booleans(), min_size=len(F), max_size=len(F))))
        if keep.any():
            F = F[keep]
            used = np.unique(F)
            remap = np.full(len(V), -1)
            remap[used] = np.arange(len(used))
            V, F = V[used], remap[F]
    elif op == "scale":
        V = V * 10.0 ** draw(st.integers(-90, 90))
    elif op == "flatten":
        V[:, draw(st.integers(0, 2))] *= 10.0 ** draw(st.integers(-12, 0))
    elif op == "copies":
        V, F = np.vstack([V, V + 3.0]), np.vstack([F, F + len(V)])
    elif op == "noise":
        rng = np.random.default_rng(draw(st.integers(0, 2**16)))
        V = V + 0.2 * rng.standard_normal(V.shape) * np.abs(V).max()
    return V, F, op


@fuzz_settings(80)
@given(mesh=weird_valid_mesh(), frac=st.floats(0, 1), k=st.integers(1, 12),
       cost=st.sampled_from(["spectral", "qem", "edge_length"]),
       feasible=st.sampled_from([True, True, True, False]))
def test_simplify_mesh_on_weird_meshes(mesh, frac, k, cost, feasible):
    V, F, op = mesh
    valid = outcome(validate_mesh, V, F)
    if isinstance(valid, FmapHierError):
        event("invalid after the weird-making step")
        return  # e.g. noise made a face degenerate or flipped: not this test's business
    n = len(V)
    n_comp = len(np.unique(connected_components(F, n)))
    feasible = feasible and 4 * n_comp < n - 1
    if feasible:  # a target and k the simplifier must honour
        target = 4 * n_comp + int(frac * (n - 1 - 4 * n_comp))
        k = min(k, n - 1)
    else:  # anything, including impossible requests (must be a clean SimplificationError)
        target = max(1, int(frac * n))
    res = outcome(simplify_mesh, V, F, target, k=k, cost=cost)
    event(f"simplify_mesh: {type(res).__name__}")
    if isinstance(res, FmapHierError):
        msg = f"{type(res).__name__}: {res} (op {op!r}, n {n}, target {target}, k {k})"
        if isinstance(res, EigenSolverError):
            # The numerical range, never the request: only on the extreme ops.
            assert op in EXTREME_OPS and re.search(EIGEN_RANGE_ERRORS, str(res)), msg
        else:
            assert not feasible, f"a feasible request was refused: {msg}"
            assert isinstance(res, SimplificationError), msg
            assert re.search(INFEASIBLE_ERRORS, str(res)), msg
        return
    m = res.n_coarse
    # When no valid collapse is left the result is larger than asked (with a warning).
    assert (m == target) if res.reached_target else (target < m <= n)
    assert res.vertices.shape == (m, 3) and np.isfinite(res.vertices).all()
    assert is_valid_reference(res.vertices, res.faces)
    P = res.restriction.tocsr()
    assert P.shape == (m, n) and (P.data >= 0).all()
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert res.assignment.shape == (n,)
    assert res.assignment.min() >= 0 and res.assignment.max() < m
    assert np.bincount(res.assignment, minlength=m).min() >= 1  # every coarse vertex has one
    assert np.isfinite(res.fmap).all() and np.isfinite(res.coarse_eigenvalues).all()
    assert res.fmap.shape == (min(k, m), k)


# --------------------------------------------------------------------------------------------
# 6. The CLI on mutated files
# --------------------------------------------------------------------------------------------


@fuzz_settings(40)
@given(seed=st.sampled_from(sorted(SEEDS)), ops=st.lists(mutation, min_size=0, max_size=2),
       target=st.integers(1, 60), repair=st.booleans())
def test_cli_simplify_survives_mutated_files(tmp_path_factory, seed, ops, target, repair):
    from fmap_hier.cli import main

    ext, data = SEEDS[seed]
    d = tmp_path_factory.mktemp("cli")
    path = d / f"m{ext}"
    path.write_bytes(mutate(data, ops))
    out = d / "out.h5"
    stderr = io.StringIO()
    args = ["simplify", str(path), "-n", str(target), "--k", "6", "-o", str(out), "-q"]
    with guarded(60), contextlib.redirect_stderr(stderr), \
            contextlib.redirect_stdout(io.StringIO()):
        code = main(args + (["--repair"] if repair else []))
    err = stderr.getvalue()
    assert code in (0, 2), err
    assert "Traceback" not in err
    if code == 2:
        assert err.startswith("fmap-hier: error:") and not out.exists()
    else:
        assert out.exists()
