"""``fmap-hier eval``: geodesic errors of the pair files of a results folder, and their curve."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TextIO

import numpy as np

from fmap_hier.commands._common import HelpFormatter
from fmap_hier.dataset import FLIP_RATIO, GT_MODES, DatasetError, evaluate_results
from fmap_hier.plots import plot_error_curves, read_result_errors


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``eval`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "eval",
        help="errors per pair, mean and cumulative error curve of a 'fmap-hier run' folder",
        description=(
            "Print the mean geodesic error (direct and, when known, symmetric) of every pair\n"
            "file in RESULTS_DIR/pairs, their mean, and optionally draw the cumulative error\n"
            "curve (fraction of ground-truth points with error <= t). With --gt, pair files\n"
            "without an evaluation are evaluated now (the source mesh is read from --dataset,\n"
            "checked against the hash stored in the file, or else from the shape cache) and\n"
            "rewritten atomically. Errors are geodesic distances on the source divided by\n"
            "sqrt(source area)."
        ),
        epilog=(
            "examples:\n"
            "  fmap-hier eval results -o curve.png\n"
            "  fmap-hier eval results --gt vts --dataset tosca_5k -o curve.png --json"
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("results", metavar="RESULTS_DIR", help="folder written by 'fmap-hier run'")
    p.add_argument("--gt", choices=GT_MODES,
                   help="evaluate the pair files that have no evaluation yet (or one against "
                        "another truth) against this ground truth ('vts' needs --dataset)")
    p.add_argument("--dataset", metavar="DATASET_DIR",
                   help="dataset folder (meshes, and corres/*.vts for --gt vts)")
    p.add_argument("--cache-dir", metavar="DIR",
                   help="shape cache to take meshes from (default: RESULTS_DIR/cache)")
    p.add_argument("--force", action="store_true",
                   help="with --gt: evaluate every pair file again, even those evaluated")
    p.add_argument("--output", "-o", metavar="CURVE.png",
                   help="draw the cumulative error curve(s) to this PNG (written atomically)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _symmetric_errors(results: Path, rows) -> np.ndarray | None:
    import h5py

    chunks = []
    for row in rows:
        if row.mean_symmetric_geodesic_error is None:
            return None
        with h5py.File(results / row.result_file, "r") as fh:
            chunks.append(np.asarray(fh["symmetric_errors"][()], dtype=np.float64).ravel())
    return np.concatenate(chunks) if chunks else None


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    results = Path(args.results)
    rows = evaluate_results(results, gt=args.gt, dataset_dir=args.dataset,
                            cache_dir=args.cache_dir, force=args.force,
                            progress=not args.quiet)
    if not rows:
        raise DatasetError(f"no pair file in {str(results / 'pairs')!r}")
    done = [r for r in rows if r.mean_geodesic_error is not None]
    mean = float(np.mean([r.mean_geodesic_error for r in done])) if done else None
    sym = [r.mean_symmetric_geodesic_error for r in done]
    mean_sym = float(np.mean(sym)) if done and all(s is not None for s in sym) else None
    curve = None
    if args.output and done:
        errors, _ = read_result_errors(results / "pairs")
        curves = {"direct": errors}
        s = _symmetric_errors(results, done)
        if s is not None:
            curves["symmetric"] = s
        curve = plot_error_curves(curves, args.output,
                                  title=f"{results.name}: {len(done)} pairs")
    failed = [r for r in rows if r.status == "failed"]
    if args.json:
        print(json.dumps({
            "pairs": [r.as_dict() for r in rows], "n_pairs": len(rows),
            "n_evaluated": len(done), "n_failed": len(failed),
            "mean_geodesic_error": mean, "mean_symmetric_geodesic_error": mean_sym,
            "n_flipped": sum(r.flipped for r in rows),
            "curve": None if curve is None else str(curve)}, indent=2), file=out)
        return 1 if failed else 0

    width = max(len(f"{r.source} -> {r.target}") for r in rows)
    print(f"{'pair':<{width}}  {'error':>7}  {'sym.':>7}  status", file=out)
    for r in rows:
        e = "      -" if r.mean_geodesic_error is None else f"{r.mean_geodesic_error:7.4f}"
        s = ("      -" if r.mean_symmetric_geodesic_error is None
             else f"{r.mean_symmetric_geodesic_error:7.4f}")
        note = r.status + (" (flipped)" if r.flipped else "")
        print(f"{r.source + ' -> ' + r.target:<{width}}  {e}  {s}  {note}", file=out)
    if mean is not None:
        line = f"mean error {mean:.4f} over {len(done)} pairs"
        if mean_sym is not None:
            line += (f" (symmetric {mean_sym:.4f}; {sum(r.flipped for r in rows)} flipped: "
                     f"direct > {FLIP_RATIO:g}x symmetric)")
        print(line, file=out)
    else:
        print("no pair file has an evaluation: pass --gt (and --dataset) to evaluate them",
              file=out)
    for r in failed:
        print(f"failed {r.source} -> {r.target}: "
              f"{args.option_spelling.explain(r.reason, r.fixes)}", file=err)
    if curve is not None:
        print(f"curve      {curve}", file=out)
    return 1 if failed else 0
