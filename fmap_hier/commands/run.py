"""``fmap-hier run``: match the pairs of a dataset folder (shapes once, then pairs), resumably."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TextIO

from fmap_hier.collection import MAX_INTERMEDIATES
from fmap_hier.commands._common import (
    HelpFormatter,
    add_cache_arguments,
    add_repair_arguments,
    add_shape_pair_arguments,
    fmt_seconds,
    pair_options,
    positive_int,
    repair_options,
    shape_options,
)
from fmap_hier.dataset import GT_MODES, RunOptions, run_dataset


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "run",
        help="match many pairs of a dataset folder (parallel, resumable, summary table)",
        description=(
            "Match the pairs of a folder of meshes (NAME.off|.obj|.ply) in two stages: every\n"
            "shape a pair needs is prepared once (eigenpairs, spectral proxy, descriptors; kept\n"
            "in the shape cache), then the pairs are matched. Writes RESULTS_DIR/pairs/\n"
            "SOURCE__TARGET.h5 (one pair file each), RESULTS_DIR/summary.csv and summary.json.\n"
            "Resumable: a rerun skips the pairs whose file exists with the same parameters and\n"
            "meshes, and does the rest. Every file is written atomically; a killed run can be\n"
            "rerun. A bad mesh fails its own pairs (reason in the summary), not the run.\n"
            "Exit status: 0 when every pair is ok or skipped, 1 when some pair failed."
        ),
        epilog=(
            "examples:\n"
            "  fmap-hier run tosca_5k --pairs tosca_5k/test_pairs.txt --gt vts -o results\n"
            "  fmap-hier run meshes/ --all-pairs -o results --jobs 4 --coarse 400\n"
            "  fmap-hier run meshes/ --all-pairs -o results --scheduler tcp://10.0.0.1:8786\n"
            "pairs file: one pair per line, two names (file stems) separated by spaces or a\n"
            "tab; '#' starts a comment."
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("dataset", metavar="DATASET_DIR", help="folder of meshes")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--pairs", metavar="PAIRS.txt", help="pairs file (SOURCE TARGET per line)")
    which.add_argument("--all-pairs", action="store_true",
                       help="every unordered pair of the folder's meshes (A, B), A < B by name")
    p.add_argument("--output", "-o", required=True, metavar="RESULTS_DIR",
                   help="results folder (created; reused by a rerun)")
    p.add_argument("--jobs", "-j", type=positive_int, default=2, metavar="N",
                   help="local worker processes, one BLAS thread each (1: no worker "
                        "processes) (default: %(default)s)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the tasks on this Dask distributed scheduler instead (the folders "
                        "must be visible to the workers at the same paths)")
    p.add_argument("--gt", choices=GT_MODES,
                   help="evaluate against ground truth: 'identity' (vertex i <-> i) or 'vts' "
                        "(DATASET_DIR/corres/NAME.vts and, when present, SOURCE.sym.vts for the "
                        "symmetric error)")
    add_shape_pair_arguments(p)
    p.add_argument("--no-collection", dest="collection", action="store_false",
                   help="keep every pair's own map: by default, after the pairs, a map that the "
                        "run's other maps outvote (its compositions through shapes matched to "
                        "both of its shapes disagree with it) is replaced by the refined "
                        "composition they agree on (needs two such shapes)")
    p.add_argument("--collection-intermediates", dest="intermediates", type=int,
                   choices=range(MAX_INTERMEDIATES + 1), default=RunOptions.intermediates,
                   metavar="N",
                   help="before the vote, a pair with fewer than N shapes matched to both of its "
                        "shapes gets extra matches (one of its shapes with a shape the run pairs "
                        "with the other), kept in RESULTS_DIR/collection/; non-isometric pairs "
                        f"get {MAX_INTERMEDIATES}; 0: only the listed pairs vote "
                        f"(0-{MAX_INTERMEDIATES}; default: %(default)s)")
    add_repair_arguments(p, before="matching them",
                         note="; the options and what changed are recorded in each pair file")
    add_cache_arguments(p, default="RESULTS_DIR/cache, so the results folder is self-contained",
                        none="keep no shape cache (a temporary one, deleted at the end)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true",
                   help="print summary.json's content instead of the text summary")
    p.set_defaults(func=run)


def _fmt_error(value: float | None) -> str:
    return "      -" if value is None else f"{value:7.4f}"


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    result = run_dataset(
        args.dataset, args.output, pairs=args.pairs, all_pairs=args.all_pairs, gt=args.gt,
        shape=shape_options(args, repair_options(args)), pair=pair_options(args),
        run=RunOptions(jobs=args.jobs, scheduler=args.scheduler, cache=args.cache,
                       cache_dir=args.cache_dir, collection=args.collection,
                       intermediates=args.intermediates, progress=not args.quiet))
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, indent=2), file=out)
        return 1 if result.failures else 0

    c = result.counts
    print(f"pairs        {len(result.pairs)}: {c['ok']} done, {c['skipped-existing']} skipped "
          f"(existing), {c['failed']} failed", file=out)
    computed = [s for s in result.shapes if s.status == "computed"]
    cached = sum(s.status == "cached" for s in result.shapes)
    print(f"shapes       {len(result.shapes)}: {len(computed)} prepared, {cached} from the "
          "cache", file=out)
    if result.mean_geodesic_error is not None:
        line = f"mean error   {result.mean_geodesic_error:.4f}"
        if result.mean_symmetric_geodesic_error is not None:
            line += (f" (symmetric {result.mean_symmetric_geodesic_error:.4f}; "
                     f"{result.n_flipped} flipped: direct > 2x symmetric)")
        print(line, file=out)
    voted = [r for r in result.pairs if r.collection]
    if voted:
        replaced = [r for r in voted if r.collection == "replaced"]
        print(f"collection   {len(voted)} pair(s) checked against the others' maps, "
              f"{len(replaced)} replaced by the map the collection agrees on"
              + (": " + ", ".join(f"{r.source} -> {r.target}" for r in replaced[:8])
                 + (", ..." if len(replaced) > 8 else "") if replaced else ""), file=out)
    if result.completion_pairs:
        print(f"             with {len(result.completion_pairs)} extra pair(s) matched for the "
              "vote (RESULTS_DIR/collection/)", file=out)
    suspects = [r for r in result.pairs if r.suspect]
    if suspects:
        print(f"suspect      {len(suspects)} pair(s) whose map the orientation test flags as "
              "probably mirrored in part: "
              + ", ".join(f"{r.source} -> {r.target}" for r in suspects), file=out)
    print("time (s)", file=out)
    st = result.stage_seconds
    for stage in ("read", "shapes", "pairs", "collection"):
        if stage in st:
            print(f"  {stage:<22}{fmt_seconds(st[stage])}", file=out)
    print(f"  {'total':<22}{fmt_seconds(result.seconds)}", file=out)
    if summary["shape_seconds_mean"] is not None:
        print(f"  {'per shape (mean)':<22}{fmt_seconds(summary['shape_seconds_mean'])}  "
              f"({len(computed)} prepared)", file=out)
    if summary["pair_seconds_mean"] is not None:
        print(f"  {'per pair (mean)':<22}{fmt_seconds(summary['pair_seconds_mean'])}  "
              f"({c['ok']} matched)", file=out)
    mem = result.peak_memory_mb
    if mem:
        print(f"peak memory  {mem['process']:,.0f} MB in this process, {mem['children']:,.0f} MB "
              "in the largest worker", file=out)
    for row in result.failures:
        print(f"failed       {row.source} -> {row.target}: "
              f"{args.option_spelling.explain(row.reason, row.fixes)}", file=err)
    print(f"results      {Path(result.results_dir) / 'pairs'}", file=out)
    print(f"summary      {result.summary_csv}, {result.summary_json.name}", file=out)
    return 1 if result.failures else 0
