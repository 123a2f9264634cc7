"""Which pre-reducer runs on other meshings (issue 19): fast-simplification or the fallback.

Every mesh of the research data's ``single/`` folder, Loop-subdivided until it has more than
200,000 vertices (so ``simplify_mesh`` would pre-reduce it), then the largest also with
Gaussian noise of ``--noise`` × its mean edge length on every coordinate (a scan-like
surface), each pre-reduced to 50,000 vertices by ``qem_prereduce(method="auto")``: prints the
size reached, the implementation that ran, the seconds and, on a fallback, why.

    python scripts/check_prereduce.py
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=HERE.parents[1] / "shared" / "data")
    p.add_argument("--working", type=int, default=50_000)
    p.add_argument("--noise", type=float, nargs="*", default=[0.3, 1.0, 3.0])
    p.add_argument("--noisy-mesh", default="armadillo.obj")
    args = p.parse_args(argv)

    import igl

    from simplify.mesh_io import read_mesh
    from simplify.operators import mesh_edges, normalize_area
    from simplify.prereduce import qem_prereduce
    from simplify.repair import repair_mesh
    from simplify.validation import validate_mesh

    def run(label, V, F):
        Vu = normalize_area(V, F)[0]
        t0 = time.perf_counter()
        r = qem_prereduce(Vu, F, args.working)
        print(f"| {label} | {V.shape[0]:,} | {r.vertices.shape[0]:,} | {r.method} | "
              f"{time.perf_counter() - t0:.1f} | {r.note[:120]} |", flush=True)

    print("| mesh | n | working | pre-reducer | s | why the fallback |")
    print("|---|---:|---:|---|---:|---|")
    noisy = None
    for path in sorted((args.data / "single").iterdir()):
        V, F = read_mesh(path)[:2]
        try:
            V, F = validate_mesh(V, F)
        except Exception:  # the research data's dirty meshes: repaired as the CLI would
            r = repair_mesh(V, F)
            V, F = r.vertices, r.faces
        levels = 0
        while V.shape[0] * 4 ** levels <= 200_000:
            levels += 1
        V2, F2 = igl.loop(V, F, levels) if levels else (V, F)
        run(f"{path.name}, Loop ×{levels}", V2, F2)
        if path.name == args.noisy_mesh:
            noisy = (path.name, levels, V2, F2)
    if noisy is not None:
        name, levels, V2, F2 = noisy
        E = mesh_edges(F2)
        h = float(np.linalg.norm(V2[E[:, 0]] - V2[E[:, 1]], axis=1).mean())
        rng = np.random.default_rng(0)
        for sigma in args.noise:
            run(f"{name}, Loop ×{levels}, noise {sigma:g} × edge",
                V2 + rng.normal(size=V2.shape) * sigma * h, F2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
