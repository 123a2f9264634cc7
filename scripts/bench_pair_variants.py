#!/usr/bin/env python
"""Pair-stage variants on a dataset's pairs, side by side: error, flips, time per pair.

For every pair of a pairs file (default: every 4th of TOSCA-5K's 134 test pairs), the shapes
are prepared once (shape cache ``--cache-dir``, options of ``--schedule``) and matched with
each variant of :class:`fmap_hier.pipeline.PairOptions` in turn (``--variants`` as JSON,
``{"name": {option: value}}``; ``{}`` is the default), interleaved pair by pair so that machine
load hits every variant alike. Per variant and shape class: mean geodesic error, mean
symmetric-aware error (against ``SOURCE.sym.vts``), flipped pairs (error > 2 × symmetric) and
the mean pair-stage time (evaluation excluded). One BLAS thread.

Examples::

    python scripts/bench_pair_variants.py --variants '{"default": {}, "step4": {"zoomout_step": 4}}'
    python scripts/bench_pair_variants.py --schedule single --cache-dir /tmp/cache_single
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
from _report import read_pairs, shape_class, table
from threadpoolctl import threadpool_limits

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "tosca_5k"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--pairs", type=Path, default=None,
                    help="pairs file (default: every 4th line of DATA/test_pairs.txt)")
    ap.add_argument("--variants", default='{"default": {}}')
    ap.add_argument("--schedule", default="auto", help="ShapeOptions.schedule (default auto)")
    ap.add_argument("--cache-dir", type=Path, default=None)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    if not (args.data / "test_pairs.txt").is_file() and args.pairs is None:
        print(f"{args.data} has no test_pairs.txt; nothing to benchmark (pass --data)")
        return 0
    pairs = (read_pairs(args.pairs) if args.pairs
             else read_pairs(args.data / "test_pairs.txt")[::4])
    variants = json.loads(args.variants)
    from fmap_hier.dataset import FLIP_RATIO
    from fmap_hier.pipeline import PairOptions, evaluate_point_map, match_shapes
    from fmap_hier.shape import ShapeOptions, prepare_shape

    warnings.simplefilter("ignore")
    options = ShapeOptions(schedule=args.schedule)
    shapes: dict = {}
    rows: dict[str, list[tuple[str, float, float, float]]] = {v: [] for v in variants}
    with threadpool_limits(limits=1):
        for source, target in pairs:
            for name in (source, target):
                if name not in shapes:
                    shapes[name] = prepare_shape(args.data / f"{name}.off", options=options,
                                                 cache_dir=args.cache_dir)
            x, y = shapes[source], shapes[target]
            corres = args.data / "corres"
            gt = [str(corres / f"{source}.vts"), str(corres / f"{target}.vts"),
                  str(corres / f"{source}.sym.vts")]
            for label, opts in variants.items():
                t0 = time.perf_counter()
                corr = match_shapes(x, y, PairOptions(**opts))
                seconds = time.perf_counter() - t0
                ev = evaluate_point_map(corr.p2p, x.vertices, x.faces, gt, y.n_vertices)
                rows[label].append((shape_class(source), ev.mean_error,
                                    ev.mean_symmetric_error, seconds))
                print(f"  {source} -> {target} {label}: {ev.mean_error:.4f} "
                      f"(symmetric {ev.mean_symmetric_error:.4f}), {seconds:.2f} s", flush=True)
    out = []
    for label, rs in rows.items():
        classes = sorted({r[0] for r in rs}) + ["all"]
        for cls in classes:
            sel = [r for r in rs if cls in ("all", r[0])]
            err = np.array([r[1] for r in sel])
            sym = np.array([r[2] for r in sel])
            out.append([label, cls, str(len(sel)), f"{err.mean():.4f}", f"{sym.mean():.4f}",
                        str(int((err > FLIP_RATIO * sym).sum())),
                        f"{np.mean([r[3] for r in sel]):.2f}"])
    print(table(out, ["variant", "class", "pairs", "error", "symmetric", "flipped", "s/pair"],
                args.markdown))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
