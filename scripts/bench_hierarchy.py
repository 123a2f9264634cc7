#!/usr/bin/env python
"""Benchmark the hierarchical pipeline against direct ZoomOut on the fine meshes.

On one pair with identity ground truth (default: TOSCA full-res cat0 → cat3, 27,894 vertices
each, ``../shared/data/tosca_fullres``), in one process:

* **direct**: ``fmap_hier.match(shape=ShapeOptions(coarse=0))`` from scratch (empty cache) —
  both fine eigensolves, descriptors, the 20 × 20 init with the orientation term, ZoomOut
  20 → K (our sampled variant). This is the baseline; every ratio is against its time,
  measured in the same run. Then the same with both fine spectra cached (the per-pair cost
  of direct matching);
* the same from scratch without the orientation search (``symmetry=off``; its shape stage
  still computes the fine self-symmetries), and with cached shapes;
* **hierarchy (scratch)**: ``fmap_hier.match`` with an empty cache — both shapes' eigenpairs
  and spectral simplification included;
* **hierarchy (cached)**: the same call again, both shapes read from the cache;
* the same hierarchy with proxies simplified by the spectral cost alone (``schedule="single"``,
  the paper's; the default ``"auto"`` collapses with QEM first, :mod:`simplify.schedule`);
* the same hierarchy with ``qem`` proxies (the paper's claim: spectral proxies match better),
  and pair-stage variants on the cached shapes (``--variants``): lift by point map, no fine
  polish, ICP polish;
* with ``--oracle`` (identity truth only), reference runs from the truth on the cached
  spectral shapes: the true map projected on the K fine eigenvectors and read back by nearest
  neighbours (no refinement), and the pipeline's own fine ZoomOut polish (its default step,
  samples, proxy-cell search) started from the *true* k0 × k0 map instead of the lifted one
  (k0 = the lift size and 50; without and with 3 final iterations): where that polish ends
  when the proxy matching and the lift are perfect. (Not a strict bound: ZoomOut is no descent
  method, and a lifted start can end slightly lower.)

Errors: mean geodesic error on the source normalised by sqrt(area), heat-method geodesics, on
a fixed seeded subset of ``fmap_hier.pipeline.MAX_EVALUATED`` ground-truth vertices (the same
subset for every method). Evaluation time is not counted. One BLAS thread throughout.

Examples::

    python scripts/bench_hierarchy.py
    python scripts/bench_hierarchy.py --source cat0 --target cat3 --markdown
    python scripts/bench_hierarchy.py --data ../shared/data --variants none
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

from threadpoolctl import threadpool_limits

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
VARIANTS = {
    "symmetry=off": {"symmetry": False},
    "zoomout_samples=proxy": {"zoomout_samples": "proxy"},
    "lift=p2p": {"lift": "p2p"},
    "fine_refine=none": {"fine_refine": "none"},
    "fine_refine=icp": {"fine_refine": "icp"},
    "refine=icp": {"refine": "icp"},
    "init=proxy": {"init": "proxy"},
    "zoomout_final_iterations=2": {"zoomout_final_iterations": 2},
}


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA,
                   help="data folder holding tosca_fullres/ (default: %(default)s)")
    p.add_argument("--source", default="cat0")
    p.add_argument("--target", default="cat3")
    p.add_argument("--k", type=int, default=100)
    p.add_argument("--coarse", type=int, default=600)
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help="comma-separated pair-stage variants on cached shapes, or 'none' "
                        f"(available: {', '.join(VARIANTS)})")
    p.add_argument("--no-qem", action="store_true", help="skip the QEM-proxy hierarchy")
    p.add_argument("--no-single", action="store_true",
                   help="skip the hierarchy with the spectral cost alone (schedule='single')")
    p.add_argument("--oracle", action="store_true",
                   help="add the polish-from-the-truth bounds (identity truth)")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    folder = args.data / "tosca_fullres"
    src, tgt = folder / f"{args.source}.off", folder / f"{args.target}.off"
    if not (src.is_file() and tgt.is_file()):
        print(f"{src} / {tgt} not found; nothing to benchmark (pass --data)")
        return 0
    import fmap_hier
    from fmap_hier.pipeline import MAX_EVALUATED, PairOptions
    from fmap_hier.shape import ShapeOptions

    warnings.simplefilter("ignore")
    rows: list[tuple[str, float | None, float, str]] = []
    with threadpool_limits(limits=1), tempfile.TemporaryDirectory() as tmp:
        # Compile the numba kernels first (engine, knn, BCICP) so no row pays for it.
        from fmap_hier.demo import demo_pair

        d = demo_pair()
        fmap_hier.match((d.V1, d.F1), (d.V2, d.F2), shape=ShapeOptions(k=30, coarse=200),
                        cache=False)

        def run(label: str, *, coarse: int, cache_dir: Path, cost: str = "spectral",
                schedule: str = "auto", **pair) -> fmap_hier.Correspondence:
            t0 = time.perf_counter()
            corr = fmap_hier.match(src, tgt, shape=ShapeOptions(k=args.k, coarse=coarse,
                                                                cost=cost, schedule=schedule),
                                   pair=PairOptions(**pair), gt="identity",
                                   cache_dir=cache_dir)
            seconds = time.perf_counter() - t0 - corr.timings.get("evaluate", 0.0)
            stages = {k: v for k, v in corr.timings.items() if k not in ("total", "evaluate")}
            top = max(stages, key=stages.get)
            rows.append((label, corr.mean_geodesic_error, seconds,
                         f"{top} {stages[top]:.1f} s"))
            print(f"  {label}: error {corr.mean_geodesic_error * 1e3:.1f}e-3, {seconds:.1f} s; "
                  + ", ".join(f"{k} {v:.2f}" for k, v in stages.items()), flush=True)
            return corr

        print(f"pair {args.source} -> {args.target}, K = {args.k}, proxies {args.coarse} V, "
              f"{MAX_EVALUATED} evaluated vertices, 1 BLAS thread")
        cache = Path(tmp) / "cache"
        run("direct ZoomOut (fine, scratch)", coarse=0, cache_dir=cache)
        run("direct ZoomOut (fine, cached eigenpairs)", coarse=0, cache_dir=cache)
        run("direct ZoomOut (cached), symmetry=off", coarse=0, cache_dir=cache, symmetry=False)
        # Plain ZoomOut from scratch (its shape stage still computes the fine self-symmetries
        # that the search would use: the shape cache does not depend on pair options).
        run("direct ZoomOut (fine, scratch), symmetry=off", coarse=0,
            cache_dir=Path(tmp) / "cache_plain", symmetry=False)
        run("hierarchy spectral (scratch)", coarse=args.coarse, cache_dir=cache)
        run("hierarchy spectral (cached)", coarse=args.coarse, cache_dir=cache)
        if not args.no_single:
            run("hierarchy spectral, schedule=single (scratch)", coarse=args.coarse,
                cache_dir=cache, schedule="single")
            run("hierarchy spectral, schedule=single (cached)", coarse=args.coarse,
                cache_dir=cache, schedule="single")
        if not args.no_qem:
            run("hierarchy qem (scratch)", coarse=args.coarse, cost="qem", cache_dir=cache)
            run("hierarchy qem (cached)", coarse=args.coarse, cost="qem", cache_dir=cache)
            run("qem cached, fine_refine=none", coarse=args.coarse, cost="qem",
                cache_dir=cache, fine_refine="none")
        names = [] if args.variants == "none" else [v for v in args.variants.split(",") if v]
        for name in names:
            run(f"spectral cached, {name}", coarse=args.coarse, cache_dir=cache,
                **VARIANTS[name])
        if args.oracle:
            oracle_rows(src, tgt, args, cache, rows)

    base_err, base_t = rows[0][1], rows[0][2]
    header = ("method", "error ×1e-3", "error ratio", "seconds", "speed-up", "largest stage")
    table = [(r[0], f"{r[1] * 1e3:.1f}", f"{r[1] / base_err:.2f}", f"{r[2]:.1f}",
              f"{base_t / r[2]:.1f}×", r[3]) for r in rows]
    if args.markdown:
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for r in table:
            print("| " + " | ".join(r) + " |")
    else:
        widths = [max(len(h), *(len(r[i]) for r in table)) for i, h in enumerate(header)]
        print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
        for r in table:
            print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    return 0


def oracle_rows(src: Path, tgt: Path, args: argparse.Namespace, cache: Path,
                rows: list) -> None:
    """Append the --oracle rows (see the module docstring) for an identity-truth pair."""
    import numpy as np

    from fmap_hier.pipeline import PairOptions, evaluate_point_map
    from fmap_hier.polish import fine_zoomout_samples
    from fmap_hier.shape import prepare_shape
    from matching.conversions import fmap_to_p2p, p2p_to_fmap
    from matching.zoomout import zoomout

    x = prepare_shape(src, k=args.k, coarse=args.coarse, cache_dir=cache)
    y = prepare_shape(tgt, k=args.k, coarse=args.coarse, cache_dir=cache)
    if x.n_vertices != y.n_vertices:
        print("  --oracle needs an identity truth (equal vertex counts); skipped")
        return
    opts = PairOptions()
    truth = np.arange(y.n_vertices)  # p2p_21 of the identity truth
    phx, phy, my, K = x.fine.evecs, y.fine.evecs, y.fine.mass, x.options.k

    def add(label: str, p2p: np.ndarray, seconds: float) -> None:
        err = evaluate_point_map(p2p, x.vertices, x.faces, "identity", y.n_vertices).mean_error
        rows.append((label, err, seconds, "–"))
        print(f"  {label}: error {err * 1e3:.1f}e-3, {seconds:.1f} s", flush=True)

    t0 = time.perf_counter()
    p2p = fmap_to_p2p(p2p_to_fmap(truth, phx, phy, my), phx, phy)
    add(f"oracle: true map on {K} eigenvectors, read back", p2p, time.perf_counter() - t0)
    count = opts.zoomout_samples
    for k0 in (opts.k_lift, 50):
        samples = None if count is None else fine_zoomout_samples(x, y, k0, count)
        C0 = p2p_to_fmap(truth, phx[:, :k0], phy[:, :k0], my)
        for final in (0, 3):
            t0 = time.perf_counter()
            r = zoomout(C0, phx, phy, my, k_final=K, step=opts.zoomout_step, subsample=samples,
                        final_cells=x.simplification.assignment if opts.n_probe else None,
                        n_probe=opts.n_probe,
                        final_iterations=final)
            extra = f", {final} final iterations" if final else ""
            add(f"oracle: fine polish from the true {k0} × {k0} map{extra}", r.p2p_21,
                time.perf_counter() - t0)


if __name__ == "__main__":
    raise SystemExit(main())
