#!/usr/bin/env python
"""Mirror flips: per-class tables of dataset runs, and the orientation test as a classifier.

``--runs DIR ...``: for each ``fmap-hier run`` results folder (its ``summary.json``), one row
per shape class (the name without its trailing digits) and the total: pairs, mean geodesic
error, mean symmetric-aware error, flipped pairs (direct error > 2 × symmetric), pairs flagged
``suspect`` by the orientation test, pairs whose map the collection stage replaced, mean pair
time (with its collection candidates). Run the folders to compare with the same
pairs, e.g. the defaults and ``--no-symmetry``.

``--classify``: on every pair of a pairs file (default: TOSCA-5K's 134 test pairs), the two
candidates the orientation test must tell apart — the pipeline's fitted initial map and its
composition with the source's self-symmetry — each refined on the proxies with the pipeline's
proxy refinement, lifted and polished as the pipeline does; prints how often the candidate
with the higher fine orientation score is the one with the lower geodesic error (per class and
in all), and the scores of correct and mirrored maps. Shapes come from (and go to) the shape
cache ``--cache-dir``. One BLAS thread.

``--symmetries``: for every shape of the data folder with a mirrored truth
(``corres/NAME.sym.vts``), the cached self-symmetry (``PreparedShape.symmetry``, on the proxy)
against that truth: at ``--evaluated`` seeded truth points x, the geodesic distance on the fine
mesh (over sqrt(area)) from the true mirror point to the symmetry's image of x (the proxy
vertex of x sent through the symmetry, read back at its representative fine vertex); per
class, the mean distance, the share of points farther than 0.15 (a limb or a side mapped
wrongly, typically onto itself) and the number of shapes with more than 10 % of such points.

``--cost SOURCE TARGET``: the search's cost on one pair of meshes (default TOSCA cat0 → cat3
at full resolution, whose vertices correspond one to one), both shapes prepared first (and
cached in ``--cache-dir``): ``match_shapes`` with the defaults, with every candidate refined to
the full size (``k_search=None``) and without the search (``symmetry=False``), in turn,
``--repeat`` times in one process, one BLAS thread; prints each run's seconds, its search's
seconds and choice, the mean geodesic error against the identity truth, and each row's time
over the unsearched run of the same round (the machine's load drifts; the ratio does not).

Examples::

    python scripts/bench_orientation.py --runs /tmp/runs/hier_sym /tmp/runs/hier_nosym
    python scripts/bench_orientation.py --classify --cache-dir /tmp/runs/cache --markdown
    python scripts/bench_orientation.py --symmetries --cache-dir /tmp/runs/cache --markdown
    python scripts/bench_orientation.py --cost --cache-dir /tmp/runs/cache_full --repeat 3
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _report import read_pairs, shape_class, table
from threadpoolctl import threadpool_limits

from fmap_hier.dataset import FLIP_RATIO

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "tosca_5k"
DEFAULT_COST_PAIR = [str(REPO.parent / "shared" / "data" / "tosca_fullres" / f"{name}.off")
                     for name in ("cat0", "cat3")]


def summarise_runs(folders: list[Path], markdown: bool) -> None:
    header = ["run", "class", "pairs", "error", "symmetric", "flipped", "suspect",
              "replaced", "s/pair"]
    rows = []
    for folder in folders:
        summary = json.loads((folder / "summary.json").read_text())
        pairs = [p for p in summary["pairs"] if p["status"] in ("ok", "skipped-existing")]
        groups: dict[str, list[dict]] = {}
        for p in pairs:
            groups.setdefault(shape_class(p["source"]), []).append(p)
        groups["all"] = pairs
        for cls, ps in groups.items():
            err = [p["mean_geodesic_error"] for p in ps]
            sym = [p["mean_symmetric_geodesic_error"] for p in ps]
            flipped = sum(e > FLIP_RATIO * s for e, s in zip(err, sym, strict=True))
            suspect = sum(bool(p.get("suspect")) for p in ps)
            replaced = sum(p.get("collection") == "replaced" for p in ps)
            rows.append([folder.name, cls, str(len(ps)), f"{np.mean(err):.4f}",
                         f"{np.mean(sym):.4f}", str(flipped), str(suspect), str(replaced),
                         f"{np.mean([p['seconds'] for p in ps]):.2f}"])
    print(table(rows, header, markdown))


def classify(args: argparse.Namespace) -> None:
    from fmap_hier.pipeline import (
        PairOptions,
        _fine_initial_map,
        _init_spec,
        evaluate_point_map,
    )
    from fmap_hier.polish import lift_and_polish
    from fmap_hier.shape import prepare_shape
    from matching.api import match_meshes
    from matching.conversions import p2p_to_fmap
    from matching.symmetry import orientation_score

    data = Path(args.data)
    pairs = read_pairs(Path(args.pairs) if args.pairs else data / "test_pairs.txt")
    pairs = pairs[args.offset::args.stride]
    options = PairOptions()
    shapes = {}
    results = []
    for a, b in pairs:
        for name in (a, b):
            if name not in shapes:
                shapes[name] = prepare_shape(data / f"{name}.off", cache_dir=args.cache_dir)
        x, y = shapes[a], shapes[b]
        if x.symmetry is None:
            print(f"{a} -> {b}: the source has no self-symmetry; skipped", flush=True)
            continue
        gt = (data / "corres" / f"{a}.vts", data / "corres" / f"{b}.vts",
              data / "corres" / f"{a}.sym.vts")
        t0 = time.perf_counter()
        # the near-isometric pair's initial map, as the pipeline fits it (TOSCA-5K pairs are)
        C0 = _fine_initial_map(x, y, options, _init_spec(x, options, "near-isometric",
                                                         x.coarse.evecs.shape[1]), {})
        k = options.k_init
        mirror = p2p_to_fmap(x.symmetry.p2p, x.coarse.evecs[:, :k], x.coarse.evecs[:, :k],
                             x.coarse.mass)
        out = {"pair": (a, b)}
        for label, start in (("fitted", C0), ("fitted∘S", C0 @ mirror)):
            res = match_meshes(*x.matched_mesh, *y.matched_mesh, refine="bcicp",
                               k=min(x.coarse.evecs.shape[1], y.coarse.evecs.shape[1],
                                     x.options.k),
                               k_init=k, spectrum1=x.coarse, spectrum2=y.coarse,
                               fmap_init=start, zoomout_final_iterations=0)
            _, p2p, _, _ = lift_and_polish(x, y, res.p2p_21, options, {})
            ev = evaluate_point_map(p2p, x.vertices, x.faces, gt, y.n_vertices,
                                    max_evaluated=args.evaluated)
            score = orientation_score(x.vertices, x.faces, y.vertices, y.faces, p2p).score
            out[label] = (ev.mean_error, ev.mean_symmetric_error, score)
        out["seconds"] = time.perf_counter() - t0
        (ea, _, sa), (eb, _, sb) = out["fitted"], out["fitted∘S"]
        out["right"] = (sa > sb) == (ea < eb)
        results.append(out)
        print(f"{a} -> {b}: fitted err {ea:.4f} score {sa:.3f} | fitted∘S err {eb:.4f} "
              f"score {sb:.3f} | test {'right' if out['right'] else 'WRONG'}", flush=True)
    groups: dict[str, list[dict]] = {}
    for r in results:
        groups.setdefault(shape_class(r["pair"][0]), []).append(r)
    groups["all"] = results
    rows = []
    for cls, rs in groups.items():
        direct = [max(r["fitted"][2], r["fitted∘S"][2]) for r in rs]
        mirrored = [min(r["fitted"][2], r["fitted∘S"][2]) for r in rs]
        rows.append([cls, str(len(rs)), f"{sum(r['right'] for r in rs)}",
                     f"{100 * np.mean([r['right'] for r in rs]):.1f} %",
                     f"{np.min(direct):.3f}–{np.max(direct):.3f}",
                     f"{np.min(mirrored):.3f}–{np.max(mirrored):.3f}"])
    print(table(rows, ["class", "pairs", "test right", "share", "higher score",
                       "lower score"], args.markdown))


def symmetries(args: argparse.Namespace) -> None:
    from fmap_hier.shape import prepare_shape
    from matching.evaluation import read_vts
    from matching.geodesics import geodesic_distance_blocks

    data = Path(args.data)
    names = sorted(p.name[: -len(".sym.vts")] for p in (data / "corres").glob("*.sym.vts")
                   if (data / f"{p.name[: -len('.sym.vts')]}.off").is_file())
    groups: dict[str, list[tuple[float, float]]] = {}
    for name in names:
        x = prepare_shape(data / f"{name}.off", cache_dir=args.cache_dir)
        if x.symmetry is None or x.simplification is None:
            print(f"{name}: {'no self-symmetry' if x.symmetry is None else 'no proxy'}; skipped")
            continue
        truth = read_vts(data / "corres" / f"{name}.vts")
        mirrored = read_vts(data / "corres" / f"{name}.sym.vts")
        keep = np.random.default_rng(0).choice(truth.size, min(args.evaluated, truth.size),
                                               replace=False)
        truth, mirrored = truth[keep], mirrored[keep]
        image = x.proxy_representatives()[x.symmetry.p2p[x.simplification.assignment[truth]]]
        distances = np.concatenate([d[np.arange(d.shape[0]), image[start:start + d.shape[0]]]
                                    for start, d in geodesic_distance_blocks(
                                        x.unit_vertices, x.faces, mirrored, block=256)])
        groups.setdefault(shape_class(name), []).append(
            (float(distances.mean()), float(np.mean(distances > 0.15))))
        print(f"{name}: mean {distances.mean():.3f}, beyond 0.15: {np.mean(distances > 0.15):.2f}",
              flush=True)
    groups["all"] = [v for vs in groups.values() for v in vs]
    rows = [[cls, str(len(v)), f"{np.mean([a for a, _ in v]):.3f}",
             f"{np.mean([b for _, b in v]):.3f}", str(sum(b > 0.1 for _, b in v))]
            for cls, v in groups.items()]
    print(table(rows, ["class", "shapes", "mean distance", "share beyond 0.15",
                       "shapes beyond 10 %"], args.markdown))


def cost(args: argparse.Namespace) -> None:
    import warnings

    from fmap_hier import PairOptions, match_shapes, prepare_shape
    from fmap_hier.evaluation import evaluate_point_map

    source, target = (Path(p) for p in args.cost)
    x = prepare_shape(source, cache_dir=args.cache_dir)
    y = prepare_shape(target, cache_dir=args.cache_dir)
    truth = "identity" if x.n_vertices == y.n_vertices else None
    variants = {"default": PairOptions(), "k_search=None": PairOptions(k_search=None),
                "no search": PairOptions(symmetry=False)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # suspect maps are reported, not warned
        match_shapes(x, y, PairOptions())  # compiled code loaded, caches warm
        rows = []
        for round_ in range(args.repeat):
            seconds = {}
            for name, options in variants.items():
                t0 = time.perf_counter()
                corr = match_shapes(x, y, options)
                seconds[name] = time.perf_counter() - t0
                search = corr.orientation.get("search") or {}
                error = "–"
                if truth is not None:
                    error = evaluate_point_map(corr.p2p, x.vertices, x.faces, truth,
                                               y.n_vertices).mean_error
                    error = f"{1e3 * error:.2f}e-3"
                searched = sum(v for k, v in corr.timings.items()
                               if k.endswith("orientation_search"))
                rows.append([str(round_ + 1), name, f"{seconds[name]:.2f}", f"{searched:.2f}",
                             str(search.get("choice", "–")), error])
            for row in rows[-len(variants):]:
                row.append(f"{seconds[row[1]] / seconds['no search']:.2f}")
    print(f"{source.name} → {target.name}, {x.n_vertices} / {y.n_vertices} vertices")
    print(table(rows, ["round", "run", "seconds", "search s", "choice", "error",
                       "× no search"], args.markdown))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", nargs="+", type=Path, help="results folders of fmap-hier run")
    p.add_argument("--classify", action="store_true", help="the classifier benchmark")
    p.add_argument("--symmetries", action="store_true",
                   help="the cached self-symmetries against the mirrored truth")
    p.add_argument("--cost", nargs="*", metavar="MESH",
                   help="the search's cost on a pair (SOURCE TARGET; default TOSCA cat0 → cat3 "
                        "at full resolution)")
    p.add_argument("--repeat", type=int, default=2, help="rounds of --cost")
    p.add_argument("--data", default=str(DEFAULT_DATA), help="TOSCA-5K folder")
    p.add_argument("--pairs", help="pairs file (default: DATA/test_pairs.txt)")
    p.add_argument("--cache-dir", help="shape cache (default: fmap-hier's)")
    p.add_argument("--stride", type=int, default=1, help="every STRIDE-th pair")
    p.add_argument("--offset", type=int, default=0, help="starting at this pair")
    p.add_argument("--evaluated", type=int, default=300,
                   help="ground-truth points evaluated per map (a fixed seeded subset; enough "
                        "to rank two maps whose errors differ ~10x)")
    p.add_argument("--markdown", action="store_true", help="markdown tables")
    args = p.parse_args()
    if not args.runs and not args.classify and not args.symmetries and args.cost is None:
        p.error("give --runs DIR ..., --classify, --symmetries and/or --cost")
    if args.cost is not None:
        args.cost = args.cost or DEFAULT_COST_PAIR
        if len(args.cost) != 2 or not all(Path(m).is_file() for m in args.cost):
            raise SystemExit(f"--cost needs two mesh files, got {args.cost}")
        with threadpool_limits(1):
            cost(args)
    if args.runs:
        summarise_runs(args.runs, args.markdown)
    if args.classify:
        if not Path(args.data).is_dir():
            raise SystemExit(f"no data at {args.data}; pass --data")
        with threadpool_limits(1):
            classify(args)
    if args.symmetries:
        if not Path(args.data).is_dir():
            raise SystemExit(f"no data at {args.data}; pass --data")
        with threadpool_limits(1):
            symmetries(args)


if __name__ == "__main__":
    main()
