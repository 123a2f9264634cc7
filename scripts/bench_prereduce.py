"""The QEM pre-reduction: fast-simplification against the collapse engine (issue 19).

For each mesh (default: the research data's bunny Loop-subdivided 3 and 4 times, 222,914 and
891,650 vertices, as in ``bench_scale.py``): the input's K eigenpairs once, then
``simplify_mesh`` (pre-reduction to ``--working`` vertices, the spectral schedule to
``--target``) with each pre-reducer, the functional map of every result composed against the
same fine eigenpairs (C = Φ̃ᵀ M̃ P Φ, P the composed restriction) and its ‖C‖_L, ‖C‖_D
(``spectral_report``). Variants:

* ``engine``: the collapse engine with the QEM cost (P merged with each collapse's placement);
* ``fast``: fast-simplification, P the mass-weighted cluster mean (the default, ``auto``);
* ``replay``: fast-simplification's collapses committed by the engine where its checks
  accept them, then its greedy queue (``auto``'s fallback when ``fast``'s check fails);
* ``engine-mean``: the engine's collapses with the cluster-mean P (separates the P rule from
  the decimation).

Times are wall-clock, one BLAS thread, with the pre-reduction alone reported apart; ratios are
against ``engine`` in the same process.

    python scripts/bench_prereduce.py --levels 3 4 --markdown
    python scripts/bench_prereduce.py --mesh big.ply --working 50000 --target 1000
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time
from pathlib import Path
from unittest import mock

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

VARIANTS = ("engine", "fast", "replay", "engine-mean")


def _meshes(args):
    from bench_scale import subdivided

    from simplify.mesh_io import read_mesh

    for path in args.mesh or []:
        V, F = read_mesh(path)[:2]
        yield Path(path).name, V, F
    for level in args.levels:
        V, F, name = subdivided(Path(args.data), level)
        yield name, V, F


def _run_variant(variant, V, F, args):
    import simplify.api as api
    from simplify import prereduce, simplify_mesh
    from simplify.operators import vertex_masses

    real = prereduce.qem_prereduce

    def engine_with_cluster_mean(Vu, Fu, working, *, method, progress):
        pre = real(Vu, Fu, working, method="engine", progress=progress)
        P = prereduce.cluster_mean_restriction(pre.assignment, vertex_masses(Vu, Fu),
                                               pre.vertices.shape[0])
        return dataclasses.replace(pre, restriction=P)

    patch = (mock.patch.object(api, "qem_prereduce", engine_with_cluster_mean)
             if variant == "engine-mean" else contextlib.nullcontext())
    method = variant if variant in ("fast", "replay") else "engine"
    t0 = time.perf_counter()
    with patch:
        r = simplify_mesh(V, F, args.target, k=args.k, prereduce=args.working,
                          prereducer=method, fine_spectrum=False, progress=args.progress)
    return r, time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=str(HERE.parents[1] / "shared" / "data"))
    p.add_argument("--levels", type=int, nargs="*", default=[3, 4])
    p.add_argument("--mesh", nargs="*", help="mesh files to add to (or, with --levels, "
                   "instead of) the subdivided bunnies")
    p.add_argument("--k", type=int, default=50)
    p.add_argument("--target", type=int, default=1000)
    p.add_argument("--working", type=int, default=50_000)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--json", help="append one JSON line per run to this file")
    p.add_argument("--markdown", action="store_true")
    p.add_argument("--progress", action="store_true")
    args = p.parse_args(argv)

    from threadpoolctl import threadpool_limits

    from simplify.eigen import laplacian_eigenpairs
    from simplify.operators import laplacian_operators, normalize_area, vertex_masses
    from simplify.report import spectral_report

    threadpool_limits(1)
    rows = []
    for name, V, F in _meshes(args):
        Vu, _ = normalize_area(V, F)
        t0 = time.perf_counter()
        L, mass = laplacian_operators(Vu, F)
        evals, evecs = laplacian_eigenpairs(L, mass, args.k)
        t_fine = time.perf_counter() - t0
        base = None
        for variant in args.variants:
            r, wall = _run_variant(variant, V, F, args)
            Vc = r.vertices * r.scale  # back to the input's unit-area frame
            mass_c = vertex_masses(Vc, r.faces)
            C = r.coarse_eigenvectors.T @ (mass_c[:, None] * (r.restriction @ evecs))
            rep = spectral_report(C, evals, r.coarse_eigenvalues)
            row = {"mesh": name, "n": int(V.shape[0]), "variant": variant,
                   "prereducer": r.prereducer, "working": r.prereduced_vertices,
                   "prereduce_s": r.timings["prereduce"], "total_s": wall,
                   "fine_eigensolve_s": t_fine, "C_L": rep.laplacian_norm,
                   "C_D": rep.orthogonality_norm, "m": r.n_coarse}
            if variant == "engine":
                base = row
            if base is not None:
                row["prereduce_vs_engine"] = row["prereduce_s"] / base["prereduce_s"]
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
    if args.markdown:
        print("| mesh | n | variant | working | pre-reduction s | vs engine | total s "
              "(fine eigensolve apart) | ‖C‖_L | ‖C‖_D |")
        print("|---|---:|---|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            ratio = r.get("prereduce_vs_engine")
            print(f"| {r['mesh']} | {r['n']:,} | {r['variant']} | {r['working']:,} | "
                  f"{r['prereduce_s']:.1f} | {'-' if ratio is None else f'{ratio:.2f}'} | "
                  f"{r['total_s']:.1f} | {r['C_L']:.4g} | {r['C_D']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
