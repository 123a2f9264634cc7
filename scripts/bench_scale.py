"""Time and peak memory of simplify_mesh vs input size, with and without QEM pre-reduction.

Inputs are Loop subdivisions of a real mesh (default: the Stanford bunny of the research data,
3,485 vertices → 55,730 / 222,914 / 891,650 vertices at levels 2 / 3 / 4; an icosphere when
the data directory is absent). Every configuration runs in a fresh subprocess so that its peak
RSS (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) is its own; one BLAS thread.

For each size: the pre-reduced pipeline (QEM to ``--working`` vertices, then the spectral cost;
the composed C against the fine eigenpairs up to ``--fine-max`` vertices, else against the
working mesh's), and, up to ``--direct-max`` vertices, the direct spectral simplification,
with ‖C‖_L, ‖C‖_D (spectral_report) for both. Ratios are against the smallest size.

    python scripts/bench_scale.py                       # levels 2 3 4 (the 890K run is long)
    python scripts/bench_scale.py --levels 2 3 --k 50   # quick
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def subdivided(data: Path, level: int):
    import igl
    import numpy as np

    path = data / "single" / "bunny.off"
    if path.exists():
        from simplify.mesh_io import read_mesh

        V, F = read_mesh(path)
        name = f"bunny.off, Loop x{level}"
    else:  # no research data: a generated sphere of similar sizes
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "helpers"))
        from meshes import icosphere

        V, F = icosphere(3)
        level += 1
        name = f"icosphere(3), Loop x{level}"
    V, F = igl.loop(V, F, level)
    return np.ascontiguousarray(V), np.ascontiguousarray(F, dtype=np.int64), name


def run_one(args) -> dict:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    from simplify import simplify_mesh
    from simplify.report import spectral_report

    t0 = time.perf_counter()
    V, F, name = subdivided(Path(args.data), args.level)
    t_mesh = time.perf_counter() - t0
    rss_mesh = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    n = len(V)
    pre = None if args.mode == "direct" else args.working
    t0 = time.perf_counter()
    c0 = time.process_time()
    r = simplify_mesh(V, F, args.target, k=args.k, prereduce=pre,
                      fine_spectrum=n <= args.fine_max, progress=args.progress)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0  # robust to other load on a shared machine
    rep = spectral_report(r.fmap, r.fine_eigenvalues, r.coarse_eigenvalues)
    return {"mesh": name, "n": n, "mode": args.mode, "working": r.prereduced_vertices,
            "spectrum_of": r.spectrum_of, "seconds": wall, "cpu_seconds": cpu,
            "mesh_seconds": t_mesh,
            "timings": r.timings, "peak_rss_mb": resource.getrusage(
                resource.RUSAGE_SELF).ru_maxrss / 1024, "rss_after_mesh_mb": rss_mesh,
            "C_L": rep.laplacian_norm, "C_D": rep.orthogonality_norm,
            "eig_err_mean": rep.eigenvalue_error_mean, "m": r.n_coarse}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--levels", type=int, nargs="+", default=[2, 3, 4])
    p.add_argument("--k", type=int, default=50)
    p.add_argument("--target", type=int, default=1000)
    p.add_argument("--working", type=int, default=50_000)
    p.add_argument("--direct-max", type=int, default=250_000,
                   help="also run the direct spectral path up to this many vertices")
    p.add_argument("--fine-max", type=int, default=500_000,
                   help="fine eigenpairs for the composed C up to this many vertices")
    p.add_argument("--json", help="append one JSON line per run to this file")
    p.add_argument("--progress", action="store_true")
    p.add_argument("--modes", nargs="+", default=["prereduced", "direct"],
                   choices=["prereduced", "direct"])
    p.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--level", type=int, help=argparse.SUPPRESS)
    p.add_argument("--mode", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(run_one(args)))
        return 0

    rows = []
    for level in args.levels:
        for mode in args.modes:
            cmd = [sys.executable, __file__, "--one", "--level", str(level), "--mode", mode,
                   "--data", args.data, "--k", str(args.k), "--target", str(args.target),
                   "--working", str(args.working), "--fine-max", str(args.fine_max),
                   "--direct-max", str(args.direct_max)] + (["--progress"] if args.progress
                                                            else [])
            if mode == "direct" and rows and rows[-1]["n"] > args.direct_max:
                continue
            env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
            out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True, env=env)
            row = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(row)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
            print(f"  done: n={row['n']} {mode}: {row['seconds']:.1f} s, "
                  f"{row['peak_rss_mb']:.0f} MB", file=sys.stderr)

    base = next(r for r in rows if r["mode"] == "prereduced")
    for r in rows:  # rows from runs before CPU time was recorded
        r.setdefault("cpu_seconds", float("nan"))
    print(f"mesh: {rows[0]['mesh'].split(',')[0]}; K = {args.k}, target m = {args.target}, "
          f"working size {args.working}; one BLAS thread; ratios vs n = {base['n']}")
    print("| n | path | C against | wall (s) | CPU (s) | × (CPU) | stages, wall (s) "
          "| peak RSS (MB) | × | ‖C‖_L | ‖C‖_D |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        st = ", ".join(f"{k} {v:.1f}" for k, v in r["timings"].items() if k != "total")
        print(f"| {r['n']:,} | {r['mode']} | {r['spectrum_of']} | {r['seconds']:.1f} | "
              f"{r['cpu_seconds']:.1f} | {r['cpu_seconds'] / base['cpu_seconds']:.2f} | {st} | "
              f"{r['peak_rss_mb']:.0f} | "
              f"{r['peak_rss_mb'] / base['peak_rss_mb']:.2f} | {r['C_L']:.4g} | "
              f"{r['C_D']:.4g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
