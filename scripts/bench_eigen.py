#!/usr/bin/env python
"""Benchmark the eigensolver methods of :func:`simplify.eigen.laplacian_eigenpairs`.

Solves ``L φ = λ M φ`` (cotangent stiffness, lumped mass, mesh normalised to unit area) for the
``k`` smallest eigenpairs with every method and BLAS thread setting in the same process and
prints a markdown table: wall time (min and median over ``--repeat`` runs), ratio to the fastest,
max relative eigenvalue deviation from a reference solve (ARPACK/CHOLMOD at ``tol=0``, the most
accurate at the bottom of the spectrum), max residual ``‖Lφ − λMφ‖ / ‖λMφ‖`` over the non-zero
eigenpairs and the M-orthonormality error ``max |ΦᵀMΦ − I|``.

Examples::

    python scripts/bench_eigen.py                                   # TOSCA cat0, 27,894 V
    python scripts/bench_eigen.py ../shared/data/tosca_5k/cat0.off
    python scripts/bench_eigen.py ../shared/data/tosca_5k/cat0.off --target-vertices 600
    python scripts/bench_eigen.py --load                            # one core kept busy

``eigsh_builtin`` is scipy's ``eigsh(L, k, M, sigma)`` with its internal factorisation (SuperLU
``splu`` of ``L − σM`` with scipy's default COLAMD ordering), for comparison only.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import igl
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from threadpoolctl import threadpool_limits

from simplify.eigen import DENSE_MAX_N, laplacian_eigenpairs
from simplify.errors import EigenSolverError
from simplify.operators import cotangent_stiffness, normalize_area, vertex_masses

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MESH = "../shared/data/tosca_fullres/cat0.off"
METHODS = ("arpack_cholmod", "arpack_superlu", "lobpcg_cholmod", "dense", "eigsh_builtin")


def resolve_mesh(arg: str) -> Path | None:
    p = Path(arg).expanduser()
    for cand in (p, REPO / p):
        if cand.is_file():
            return cand.resolve()
    return None


def eigsh_builtin(L, m, k, sigma, threads):
    with threadpool_limits(limits=threads, user_api="blas"):
        w, X = sla.eigsh(L, k=k, M=sp.diags(m, format="csr"), sigma=sigma, which="LM",
                         v0=np.random.default_rng(0).standard_normal(m.shape[0]))
    return w, X


def metrics(L, m, w, X, ref):
    k = len(w)
    Mx = m[:, None] * X
    orth = float(np.max(np.abs(X.T @ Mx - np.eye(k))))
    nz = np.abs(ref) > 1e-8 * np.max(np.abs(ref))
    if np.any(nz):
        res = np.linalg.norm(L @ X - Mx * w, axis=0) / np.linalg.norm(Mx * w, axis=0)
        resid = float(np.max(res[nz]))
        floor = float(np.min(ref[nz]))
    else:
        resid, floor = float("nan"), 1.0
    dev = float(np.max(np.abs(w - ref) / np.maximum(np.abs(ref), floor)))
    return dev, resid, orth


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", nargs="?", default=DEFAULT_MESH,
                    help=f"triangle mesh (default {DEFAULT_MESH}, relative to the repo root)")
    ap.add_argument("--k", type=int, default=100, help="number of eigenpairs (default 100)")
    ap.add_argument("--threads", default="1,2", help="BLAS thread settings (default 1,2)")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"comma-separated subset of {','.join(METHODS)}")
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration (default 3)")
    ap.add_argument("--tol", type=float, default=1e-10, help="solver tol (default 1e-10)")
    ap.add_argument("--dense-max", type=int, default=6000,
                    help="skip the dense method above this many vertices (default 6000)")
    ap.add_argument("--target-vertices", type=int, default=0,
                    help="first decimate the mesh with igl.qslim to about this many vertices")
    ap.add_argument("--load", action="store_true",
                    help="keep one core busy with a spinning subprocess while timing")
    args = ap.parse_args(argv)

    path = resolve_mesh(args.mesh)
    if path is None:
        print(f"mesh {args.mesh!r} not found (research data lives in ../shared/data); "
              "nothing to benchmark")
        return 0
    V, F = igl.read_triangle_mesh(str(path))
    if args.target_vertices:
        ratio = args.target_vertices / V.shape[0]
        V, F, _, _ = igl.qslim(V, F, int(round(F.shape[0] * ratio)))
        used = np.unique(F)
        remap = np.full(V.shape[0], -1)
        remap[used] = np.arange(used.size)
        V, F = V[used], remap[F]
    V, _ = normalize_area(V, F)
    L = cotangent_stiffness(V, F)
    m = vertex_masses(V, F)
    n, k = m.shape[0], args.k
    sigma = -1e-3 / float(m.sum())
    threads = [int(t) for t in args.threads.split(",")]
    methods = [s for s in args.methods.split(",") if s]

    print(f"mesh {path.name}: n = {n}, faces = {F.shape[0]}, k = {k}, tol = {args.tol:g}, "
          f"sigma = {sigma:.3g}, repeat = {args.repeat}, load = {args.load}")
    spinner = None
    if args.load:
        spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        ref_w, _ = laplacian_eigenpairs(L, m, k, method="arpack_cholmod", tol=0.0, threads=1)
        rows = []
        for meth in methods:
            if meth == "dense" and (n > args.dense_max or n > DENSE_MAX_N):
                continue
            for thr in threads:
                times, out, err = [], None, None
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    try:
                        if meth == "eigsh_builtin":
                            out = eigsh_builtin(L, m, k, sigma, thr)
                        else:
                            out = laplacian_eigenpairs(L, m, k, method=meth, tol=args.tol,
                                                       threads=thr)
                    except EigenSolverError as exc:
                        err = str(exc)
                        break
                    times.append(time.perf_counter() - t0)
                if err is not None:
                    rows.append((meth, thr, None, None, err))
                    print(f"  {meth} threads={thr}: FAILED {err}", flush=True)
                    continue
                dev, resid, orth = metrics(L, m, out[0], out[1], ref_w)
                rows.append((meth, thr, min(times), statistics.median(times),
                             (dev, resid, orth)))
                print(f"  {meth} threads={thr}: min {min(times):.3f} s", flush=True)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()

    fastest = min(r[2] for r in rows if r[2] is not None)
    print()
    print("| method | threads | time min (s) | median (s) | × fastest | max rel Δλ | "
          "max residual | ortho error |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for meth, thr, tmin, tmed, info in rows:
        if tmin is None:
            print(f"| {meth} | {thr} | failed | | | | | |")
            continue
        dev, resid, orth = info
        print(f"| {meth} | {thr} | {tmin:.3f} | {tmed:.3f} | {tmin / fastest:.2f} | {dev:.1e} | "
              f"{resid:.1e} | {orth:.1e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
