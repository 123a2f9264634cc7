#!/usr/bin/env python
"""Benchmark the spectral simplifier :func:`simplify.simplify_mesh` against ``igl.qslim``.

For every mesh, ``igl.qslim`` (libigl's edge-collapse decimation, C++) is first timed down to
about the same vertex count in the same process, as a yardstick of the machine's speed; then
``simplify_mesh`` runs once per collapse cost. The table reports the stage timings, the spectral
quality of the reduced functional map C (``‖C‖_L = ‖CΛ − Λ̃C‖_F``, ``‖C‖_D = ‖CᵀC − I‖_F``,
relative eigenvalue error, see :mod:`simplify.report`) and the reduction / total times divided by
the qslim time: machines (shared, 2 cores) are noisy, so the ratios are the numbers to compare
across runs. A second table gives the number of collapses and the reduction time per 1000
collapses, which should stay roughly flat across input sizes (linear scaling).

Numba kernels are compiled beforehand on the bundled ``fmap_hier/data/spot.obj`` (500 vertices,
k = 10, every cost), so compile time is not counted.

Examples::

    python scripts/bench_simplify.py                          # TOSCA cat0, 27,894 V
    python scripts/bench_simplify.py ../shared/data/tosca_5k/cat0.off --k 30
    python scripts/bench_simplify.py a.off b.obj --costs spectral,qem --markdown
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path

import igl
import numpy as np
from threadpoolctl import threadpool_limits

from fmap_hier.demo import example_mesh_path
from simplify import read_mesh, simplify_mesh, spectral_report

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MESHES = (REPO.parent / "shared" / "data" / "tosca_fullres" / "cat0.off",)
WARMUP_MESH = example_mesh_path()
#: Benchmarked variants: the default spectral cost (with the mass-preservation term and the
#: QEM-first schedule of simplify.schedule), the same cost at every collapse
#: (schedule="single"), the paper's cost and algorithm exactly (mass_weight = 0 at every
#: collapse), and the same engine's baselines.
VARIANTS = {
    "spectral": {"cost": "spectral"},
    "spectral-single": {"cost": "spectral", "schedule": "single"},
    "spectral-paper": {"cost": "spectral", "mass_weight": 0.0, "schedule": "single"},
    "qem": {"cost": "qem"},
    "edge_length": {"cost": "edge_length"},
}
ALL_COSTS = tuple(VARIANTS)
TEXT_COLS = (0, 2)


def time_qslim(V: np.ndarray, F: np.ndarray, target: int, repeat: int) -> tuple[float, int]:
    """Best-of-``repeat`` wall time of ``igl.qslim`` and the vertex count it reached.

    qslim's target is a face count; ``round(target · f / n)`` faces keeps the input's
    face/vertex ratio (≈ 2 for a closed mesh), so it lands near ``target`` vertices.
    """
    max_m = int(round(target * F.shape[0] / V.shape[0]))
    Vf = np.asfortranarray(V, dtype=np.float64)
    Ff = np.asfortranarray(F, dtype=np.int32)
    best, reached = math.inf, -1
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        _, G, _, _ = igl.qslim(Vf, Ff, max_m=max_m)
        best = min(best, time.perf_counter() - t0)
        reached = int(np.unique(G).size)
    return best, reached


def warm_up(costs: list[str]) -> None:
    """Compile the numba kernels of every cost on a small mesh (not timed)."""
    if not WARMUP_MESH.is_file():
        print(f"warm-up mesh {WARMUP_MESH} not found; compile time will be counted")
        return
    V, F = read_mesh(WARMUP_MESH)
    target = min(500, V.shape[0] - 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for cost in costs:
            simplify_mesh(V, F, target, k=10, progress=False, **VARIANTS[cost])


def fmt(x: float | None, spec: str) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return format(x, spec)


def print_table(header: list[str], rows: list[list[str]], markdown: bool) -> None:
    """Columns 0 (mesh) and 2 (cost) are text, left-aligned; the others are right-aligned."""
    if markdown:
        print("| " + " | ".join(header) + " |")
        print("|" + "|".join("---" if i in TEXT_COLS else "---:" for i in range(len(header)))
              + "|")
        for r in rows:
            print("| " + " | ".join(r) + " |")
        return
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) if i in TEXT_COLS else h.rjust(w)
                    for i, (h, w) in enumerate(zip(header, widths, strict=True))))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) if i in TEXT_COLS else c.rjust(w)
                        for i, (c, w) in enumerate(zip(r, widths, strict=True))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("meshes", nargs="*",
                    help=f"triangle meshes (.off/.obj/.ply); default {DEFAULT_MESHES[0]}")
    ap.add_argument("--vertices", type=int, default=600,
                    help="target vertex count of the coarse mesh (default 600)")
    ap.add_argument("--k", type=int, default=100, help="number of fine eigenpairs (default 100)")
    ap.add_argument("--costs", default=",".join(ALL_COSTS),
                    help=f"comma-separated subset of {','.join(ALL_COSTS)} (default all)")
    ap.add_argument("--no-qslim", action="store_true",
                    help="do not time igl.qslim (the ratio columns are then left empty)")
    ap.add_argument("--qslim-repeat", type=int, default=3,
                    help="qslim runs per mesh, best time kept (default 3)")
    ap.add_argument("--markdown", action="store_true",
                    help="print the tables as markdown (for the README)")
    # One BLAS thread by default: the benchmark machines are shared 2-core boxes, and one thread
    # measured faster than two there (no oversubscription against the other tenant; the
    # eigensolver itself also defaults to 1 thread, see simplify.eigen.DEFAULT_THREADS).
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS threads (threadpoolctl) for the whole run (default 1)")
    args = ap.parse_args(argv)

    costs = [c.strip() for c in args.costs.split(",") if c.strip()]
    bad = [c for c in costs if c not in ALL_COSTS]
    if bad or not costs:
        ap.error(f"--costs must be a non-empty subset of {','.join(ALL_COSTS)}, got {args.costs!r}")

    if args.meshes:
        paths, missing = [], []
        for m in args.meshes:
            p = Path(m).expanduser()
            (paths if p.is_file() else missing).append(p)
        for p in missing:
            print(f"mesh {p} not found; skipped")
        if not paths:
            return 1
    else:
        paths = [p for p in DEFAULT_MESHES if p.is_file()]
        if not paths:
            print(f"default mesh {DEFAULT_MESHES[0]} not found (research data lives in "
                  "../shared/data next to the repo); pass mesh paths to benchmark; nothing done")
            return 0

    with threadpool_limits(limits=args.threads, user_api="blas"):
        t0 = time.perf_counter()
        warm_up(costs)
        print(f"numba warm-up: {time.perf_counter() - t0:.1f} s (not counted)", flush=True)

        rows, scaling = [], []
        for path in paths:
            V, F = read_mesh(path)
            n = V.shape[0]
            name = f"{path.parent.name}/{path.name}" if path.parent.name else path.name
            if args.vertices >= n:
                print(f"{name}: {n} vertices, not above the target {args.vertices}; skipped")
                continue
            t_q = reached_q = None
            if not args.no_qslim:
                t_q, reached_q = time_qslim(V, F, args.vertices, args.qslim_repeat)
                print(f"{name}: n = {n}, faces = {F.shape[0]}; qslim → {reached_q} V in "
                      f"{t_q:.3f} s", flush=True)
            else:
                print(f"{name}: n = {n}, faces = {F.shape[0]}", flush=True)
            for cost in costs:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    res = simplify_mesh(V, F, args.vertices, k=args.k, progress=False,
                                        **VARIANTS[cost])
                for w in caught:
                    print(f"  warning ({cost}): {w.message}")
                rep = spectral_report(res.fmap, res.fine_eigenvalues, res.coarse_eigenvalues)
                tm = res.timings
                m = f"{res.n_coarse}" + ("" if res.reached_target else "*")
                print(f"  {cost}: eig {tm['eigensolve']:.2f} s, reduction {tm['reduction']:.2f} s,"
                      f" coarse eig {tm['coarse_eigensolve']:.2f} s, total {tm['total']:.2f} s",
                      flush=True)
                rows.append([
                    name, str(n), cost, m,
                    fmt(tm["eigensolve"], ".2f"), fmt(tm["reduction"], ".2f"),
                    fmt(tm["total"], ".2f"),
                    fmt(rep.laplacian_norm, ".4g"), fmt(rep.orthogonality_norm, ".3g"),
                    fmt(100 * rep.eigenvalue_error_mean, ".2f"),
                    fmt(100 * rep.eigenvalue_error_max, ".2f"),
                    fmt(tm["reduction"] / t_q if t_q else None, ".1f"),
                    fmt(tm["total"] / t_q if t_q else None, ".1f"),
                ])
                per_k = 1000 * tm["reduction"] / res.n_collapses if res.n_collapses else None
                scaling.append([
                    name, str(n), cost, str(res.n_collapses), fmt(tm["reduction"], ".2f"),
                    fmt(per_k, ".3f"),
                ])

    if not rows:
        return 1
    qs = "" if args.no_qslim else f", qslim best of {args.qslim_repeat}"
    print()
    print(f"target {args.vertices} vertices, k = {args.k}, BLAS threads = {args.threads}{qs}"
          " (m: coarse vertices, * = target not reached)")
    print()
    print_table(["mesh", "n", "cost", "m", "eigensolve s", "reduction s", "total s", "‖C‖_L",
                 "‖C‖_D", "eig err mean %", "eig err max %", "reduction/qslim",
                 "total/qslim"], rows, args.markdown)
    print()
    print_table(["mesh", "n", "cost", "collapses", "reduction s", "reduction s / 1000 collapses"],
                scaling, args.markdown)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
