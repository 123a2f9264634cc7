#!/usr/bin/env python
"""Non-isometric pairs: our matching against the original BCICP, stage by stage.

On every pair ``S T`` of ``tosca_noniso_5k/test_pairs.txt`` (the 35 gorilla → man pairs of Ren
et al. 2018's TOSCA non-isometric benchmark; ``../shared/data`` by default), all maps are
point maps sending **S's vertices to T** — the direction of the original's files
(``maps/<kind>/S_T.map``: line i holds the 1-based vertex of T for vertex i of S) — scored the
same way: mean geodesic error on T of the 900 truth points (``corres/T.vts`` ↔ ``S.vts``),
normalised by sqrt(area of T), direct and symmetric-aware (``T.sym.vts``), with the project's
evaluator (``fmap_hier.pipeline.evaluate_point_map``, heat-method geodesics). In the project's
convention (a map of Y's vertices into X) that is the pair source X = T, target Y = S.

Methods (``--methods``, comma-separated; all by default):

* ``original_init``: the original's WKS + orientation initial map (``maps/wks_init``), read;
* ``original_bcicp``: the original's BCICP result (``maps/bcicp``), read;
* ``hierarchy``: ``fmap_hier.match_shapes`` with the default options on 600-vertex proxies;
* ``direct``: the same on the fine meshes (no proxy);
* ``hierarchy_from_original_init``: our pipeline started from the original's initial point
  map instead of our own (``match_shapes(..., initial_map=)``): projected on the proxies,
  refined, lifted and polished as the defaults do — initialisation and refinement apart;
* ``direct_from_original_init``: the same on the fine meshes (no proxy): the fine-level BCICP
  refines the original's initial point map itself;
* ``original_code`` (not run by default): **the authors' own code** refining the same initial
  map — their MATLAB ``bcicp_refine`` run in GNU Octave from a checkout of
  ``llorz/SGA18_orientation_BCICP_code`` given as ``--original-code`` (k = 50, 10 iterations,
  their TOSCA non-isometric example's settings; heat-method geodesics in place of their
  MATLAB-only fast marching; :mod:`_original_bcicp`). It tells whether the stored
  ``maps/bcicp`` results are what that code gives from ``maps/wks_init``. ~6 minutes per pair
  on one core; cached in ``--original-cache``.

``--stages S T``: the stage-by-stage table of one pair instead: the initial maps (the
original's; ours from the shapes' own 20 narrow-band descriptors at 20 × 20, and from the
non-isometric wide-band ones at ``k_init_nonisometric``), each as its fine point map; the
original's BCICP result, carried onto the proxies and lifted back (as a point map, and as a
20 × 20 functional map); and ZoomOut on the fine meshes from that result's 20 × 20 map up to
30, 50 and 100 — where the pipeline loses accuracy on such a pair when its refinement is
perfect.

Shapes are prepared once (the shape cache, ``--cache-dir``) and their preparation is not timed;
the time column is the pair stage (``match_shapes``), evaluation excluded. One BLAS thread.
Per pair and mean, per method; ``--json`` writes every number.

Examples::

    python scripts/bench_noniso.py
    python scripts/bench_noniso.py --methods hierarchy,original_bcicp --stride 5 --markdown
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from _report import read_pairs, table
from threadpoolctl import threadpool_limits

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "tosca_noniso_5k"
METHODS = ("original_init", "original_bcicp", "hierarchy", "direct",
           "hierarchy_from_original_init", "direct_from_original_init")
#: Methods that need more than this project (``--original-code`` and GNU Octave).
EXTERNAL_METHODS = ("original_code",)


def read_original_map(path: Path, n_source: int, n_target: int) -> np.ndarray:
    """A map file of the original code: (n_source,) 0-based vertices of the target."""
    m = np.loadtxt(path, dtype=np.int64).reshape(-1) - 1
    if m.shape != (n_source,) or m.min() < 0 or m.max() >= n_target:
        raise SystemExit(f"{path}: expected {n_source} 1-based indices into {n_target} "
                         f"vertices, got {m.shape[0]} in [{m.min() + 1}, {m.max() + 1}]")
    return m



def run(args: argparse.Namespace) -> dict:
    from fmap_hier.pipeline import PairOptions, evaluate_point_map, match_shapes
    from fmap_hier.shape import prepare_shape

    data = Path(args.data)
    pairs = read_pairs(Path(args.pairs) if args.pairs else data / "test_pairs.txt")
    pairs = pairs[args.offset::args.stride]
    methods = args.methods.split(",")
    unknown = sorted(set(methods) - set(METHODS) - set(EXTERNAL_METHODS))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; choose from "
                         f"{', '.join(METHODS + EXTERNAL_METHODS)}")
    if "original_code" in methods:
        from _original_bcicp import check_original_code, run_original_bcicp

        if not args.original_code:
            raise SystemExit("--methods original_code needs --original-code DIR (a checkout "
                             "of llorz/SGA18_orientation_BCICP_code)")
        check_original_code(Path(args.original_code), args.octave)
    options = PairOptions(**json.loads(args.options))
    shapes: dict[tuple[str, int], object] = {}

    def shape(name: str, coarse: int):
        if (name, coarse) not in shapes:
            shapes[name, coarse] = prepare_shape(data / f"{name}.off", coarse=coarse,
                                                 cache_dir=args.cache_dir)
        return shapes[name, coarse]

    results = []
    for s_name, t_name in pairs:
        x, y = shape(t_name, 600), shape(s_name, 600)  # maps of S's vertices into T
        gt = (data / "corres" / f"{t_name}.vts", data / "corres" / f"{s_name}.vts",
              data / "corres" / f"{t_name}.sym.vts")
        row = {"source": s_name, "target": t_name}
        for method in methods:
            seconds = None
            if method == "original_code":
                initial = read_original_map(
                    data / "maps" / "wks_init" / f"{s_name}_{t_name}.map", y.n_vertices,
                    x.n_vertices)
                p2p, seconds = run_original_bcicp(
                    Path(args.original_code), Path(args.original_cache), (s_name, t_name),
                    ((y.vertices, y.faces), (x.vertices, x.faces)), initial,
                    octave=args.octave)
            elif method.startswith("original_"):
                kind = "wks_init" if method == "original_init" else "bcicp"
                p2p = read_original_map(data / "maps" / kind / f"{s_name}_{t_name}.map",
                                        y.n_vertices, x.n_vertices)
            else:
                xs, ys = (x, y) if not method.startswith("direct") else (shape(t_name, 0),
                                                                        shape(s_name, 0))
                initial = None
                if method.endswith("_from_original_init"):
                    initial = read_original_map(
                        data / "maps" / "wks_init" / f"{s_name}_{t_name}.map", y.n_vertices,
                        x.n_vertices)
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # suspect maps are reported, not warned
                    corr = match_shapes(xs, ys, options, initial_map=initial)
                seconds = time.perf_counter() - t0
                p2p = corr.p2p
            ev = evaluate_point_map(p2p, x.vertices, x.faces, gt, y.n_vertices,
                                    max_evaluated=args.evaluated)
            row[method] = {"error": ev.mean_error, "symmetric": ev.mean_symmetric_error,
                           "seconds": seconds}
        results.append(row)
        print(f"{s_name} -> {t_name}: " + "  ".join(
            f"{m} {row[m]['error']:.3f}/{row[m]['symmetric']:.3f}" for m in methods),
            flush=True)
    return {"methods": methods, "pairs": results}


def stages(args: argparse.Namespace) -> None:
    from fmap_hier.lift import lift_point_map
    from fmap_hier.pipeline import (
        NONISOMETRIC_DESCRIPTORS,
        PairOptions,
        evaluate_point_map,
    )
    from fmap_hier.polish import lift_and_polish
    from fmap_hier.shape import prepare_shape
    from matching.api import fit_initial_map
    from matching.conversions import fmap_to_p2p, p2p_to_fmap
    from matching.zoomout import zoomout

    data = Path(args.data)
    s_name, t_name = args.stages
    x = prepare_shape(data / f"{t_name}.off", cache_dir=args.cache_dir)
    y = prepare_shape(data / f"{s_name}.off", cache_dir=args.cache_dir)
    gt = (data / "corres" / f"{t_name}.vts", data / "corres" / f"{s_name}.vts",
          data / "corres" / f"{t_name}.sym.vts")
    rows = []

    def score(label: str, p2p: np.ndarray) -> None:
        ev = evaluate_point_map(p2p, x.vertices, x.faces, gt, y.n_vertices,
                                max_evaluated=args.evaluated)
        rows.append([label, f"{ev.mean_error:.3f}", f"{ev.mean_symmetric_error:.3f}"])
        print(f"{label}: {ev.mean_error:.4f} / {ev.mean_symmetric_error:.4f}", flush=True)

    def original(kind: str) -> np.ndarray:
        return read_original_map(data / "maps" / kind / f"{s_name}_{t_name}.map",
                                 y.n_vertices, x.n_vertices)

    score("original: WKS initial map (maps/wks_init)", original("wks_init"))
    k_wide = PairOptions().k_init_nonisometric
    for label, k, descr in (("shapes' descriptors (20 narrow bands)", 20,
                             {"n_descr": x.options.n_descr,
                              "subsample": x.options.descr_subsample}),
                            ("wide-band descriptors (5 bands)", k_wide,
                             NONISOMETRIC_DESCRIPTORS)):
        C, _ = fit_initial_map(x.vertices, x.faces, x.fine, y.vertices, y.faces, y.fine,
                               k_init=k, **descr)
        score(f"ours: initial map {k}×{k}, {label}",
              fmap_to_p2p(C, x.fine.evecs[:, :k], y.fine.evecs[:, :k]))
    best = original("bcicp")
    score("original: BCICP result (maps/bcicp)", best)
    proxy = x.simplification.assignment[best[y.proxy_representatives()]]
    score("  … on the proxies, lifted back as a point map",
          lift_point_map(proxy, y.simplification.assignment, x.proxy_representatives()))
    _, p2p, _, _ = lift_and_polish(x, y, proxy, PairOptions(fine_refine="none"), {})
    score("  … on the proxies, lifted back as a 20×20 functional map", p2p)
    C20 = p2p_to_fmap(best, x.fine.evecs[:, :20], y.fine.evecs[:, :20], y.fine.mass)
    for k_final in (30, 50, 100):
        r = zoomout(C20, x.fine.evecs, y.fine.evecs, y.fine.mass, k_final=k_final, step=2,
                    subsample=2500)
        score(f"  … its 20×20 map, fine ZoomOut to {k_final}", r.p2p_21)
    print(table(rows, ["stage", "error", "symmetric"], args.markdown))


def summarise(out: dict, markdown: bool) -> str:
    methods = out["methods"]
    rows = []
    reference = "original_bcicp" if "original_bcicp" in methods else None
    for m in methods:
        err = np.array([r[m]["error"] for r in out["pairs"]])
        sym = np.array([r[m]["symmetric"] for r in out["pairs"]])
        secs = [r[m]["seconds"] for r in out["pairs"] if r[m]["seconds"] is not None]
        ratio = ""
        if reference:
            ref = np.mean([r[reference]["error"] for r in out["pairs"]])
            ratio = f"{err.mean() / ref:.2f}×"
        rows.append([m, str(err.size), f"{err.mean():.3f}", f"{np.median(err):.3f}",
                     f"{sym.mean():.3f}", ratio, f"{np.mean(secs):.2f}" if secs else "–"])
    return table(rows, ["method", "pairs", "mean error", "median", "symmetric",
                        "vs original BCICP", "s/pair"], markdown)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=str(DEFAULT_DATA), help="tosca_noniso_5k folder")
    p.add_argument("--pairs", help="pairs file (default: DATA/test_pairs.txt)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    p.add_argument("--cache-dir", help="shape cache (default: fmap-hier's)")
    p.add_argument("--stride", type=int, default=1, help="every STRIDE-th pair")
    p.add_argument("--offset", type=int, default=0, help="starting at this pair")
    p.add_argument("--evaluated", type=int, default=900,
                   help="truth points evaluated per map (900: all of them)")
    p.add_argument("--options", default="{}",
                   help="PairOptions fields as JSON for our methods, e.g. '{\"k_lift\": 30}'")
    p.add_argument("--stages", nargs=2, metavar=("S", "T"),
                   help="the stage-by-stage table of the pair S -> T instead")
    p.add_argument("--original-code", metavar="DIR",
                   help="checkout of llorz/SGA18_orientation_BCICP_code (method original_code)")
    p.add_argument("--octave", default="octave-cli", help="GNU Octave's command-line program")
    p.add_argument("--original-cache", default=str(Path(tempfile.gettempdir())
                                                   / "fmap_hier_original_bcicp"),
                   help="work and cache folder of method original_code (outside the repository)")
    p.add_argument("--json", type=Path, help="write every number to this file")
    p.add_argument("--markdown", action="store_true", help="markdown table")
    args = p.parse_args()
    if not Path(args.data).is_dir():
        raise SystemExit(f"no data at {args.data}; pass --data")
    with threadpool_limits(1):
        if args.stages:
            stages(args)
            return
        out = run(args)
    print(summarise(out, args.markdown))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
