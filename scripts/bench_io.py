#!/usr/bin/env python
"""Benchmark mesh reading (:func:`simplify.read_mesh`) and validation (:func:`validate_mesh`).

The timings the unit tests used to assert (reading the shared armadillo in < 1 s, a generated
40,962-vertex OBJ in < 1.5 s, validating that mesh in < 2 s) live here instead: a shared
2-core machine makes wall-clock asserts flaky, and a fixed threshold says nothing on another
machine. Every time is the best of ``--repeat`` runs, after one untimed warm-up call (numba
JIT cache, page cache), and is divided by a yardstick timed on the same file in the same
process:

* reading: libigl's C++ reader ``igl.read_triangle_mesh`` (a core dependency; it parses but
  does not validate), and our own ``read_mesh(..., validate=False)`` to separate parsing from
  validation;
* validation: libigl's ``is_edge_manifold`` + ``is_vertex_manifold`` on the same faces (a
  subset of our checks: ours also tests finiteness, index range, repeated vertices, duplicate
  and degenerate faces, unreferenced vertices and orientation).

Meshes: the generated icosphere of level 6 (40,962 vertices, 81,920 faces) written as OBJ, OFF
and binary PLY into a temporary folder, and the shared ``single/armadillo.obj`` (43,243
vertices) from ``--data`` (default ``../shared/data`` beside the checkout) when present.

    python scripts/bench_io.py [--repeat 5] [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import igl
import numpy as np

from simplify import read_mesh
from simplify.mesh_io import write_mesh
from simplify.validation import validate_mesh

# The test suite's generated meshes (public domain by construction), as bench_scale uses them.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "helpers"))
from meshes import icosphere  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"


def best_of(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up: numba's JIT cache, the page cache
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def igl_manifold_checks(F: np.ndarray) -> None:
    igl.is_edge_manifold(F)
    igl.is_vertex_manifold(F)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per entry (default 5)")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA,
                    help="shared research data (default: ../shared/data beside the checkout)")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        V, F = icosphere(6)
        files = []
        for ext in (".obj", ".off", ".ply"):
            path = Path(tmp) / f"icosphere6{ext}"
            write_mesh(path, V, F)
            files.append(path)
        armadillo = args.data / "single" / "armadillo.obj"
        if armadillo.is_file():
            files.append(armadillo)
        else:
            print(f"({armadillo} not found: the shared armadillo is skipped)")

        print(f"best of {args.repeat} runs after one warm-up; ratios to libigl in this process")
        print("| file | vertices | faces | read_mesh s | parse only s | igl read s | "
              "read / igl | validate s | igl manifold s | validate / igl |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for path in files:
            Vr, Fr = read_mesh(path)
            t_read = best_of(lambda p=path: read_mesh(p), args.repeat)
            t_parse = best_of(lambda p=path: read_mesh(p, validate=False), args.repeat)
            try:
                t_igl = best_of(lambda p=path: igl.read_triangle_mesh(str(p)), args.repeat)
            except Exception as exc:  # libigl's reader is the yardstick, not the subject
                print(f"(igl.read_triangle_mesh failed on {path.name}: {exc})")
                t_igl = np.nan
            t_val = best_of(lambda V=Vr, F=Fr: validate_mesh(V, F), args.repeat)
            t_man = best_of(lambda F=Fr: igl_manifold_checks(F), args.repeat)
            print(f"| {path.name} | {len(Vr):,} | {len(Fr):,} | {t_read:.3f} | {t_parse:.3f} | "
                  f"{t_igl:.3f} | {t_read / t_igl:.2f} | {t_val:.3f} | {t_man:.3f} | "
                  f"{t_val / t_man:.2f} |")


if __name__ == "__main__":
    main()
