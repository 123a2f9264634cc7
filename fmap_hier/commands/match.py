"""``fmap-hier match``: match two meshes hierarchically and store the correspondence as HDF5."""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import Any, TextIO

from fmap_hier.commands._common import (
    PROG,
    HelpFormatter,
    add_cache_arguments,
    add_repair_arguments,
    add_shape_pair_arguments,
    check_output,
    fmt_seconds,
    non_negative_float,
    pair_options,
    positive_int,
    repair_options,
    shape_options,
)
from fmap_hier.errors import CacheWarning
from fmap_hier.pipeline import match
from matching.errors import MirroredMapWarning
from simplify.errors import MeshError
from simplify.repair import RepairReport
from simplify.resources import peak_memory_mb


def gt_spec(text: str) -> Any:
    """``identity`` or ``SOURCE.vts,TARGET.vts[,SOURCE.sym.vts]``."""
    if text == "identity":
        return "identity"
    parts = [p for p in text.split(",") if p]
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(
            "expected 'identity' or SOURCE.vts,TARGET.vts[,SOURCE.sym.vts], got " + repr(text))
    return tuple(parts)


def _samples(text: str):
    if text == "proxy":
        return "proxy"
    if text == "all":
        return None
    return positive_int(text)


def add_pair_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``match`` and ``demo``: shape stage, pair stage, cache."""
    add_shape_pair_arguments(p)
    p.add_argument("--zoomout-samples", type=_samples, default=2500, metavar="N|proxy|all",
                   help="samples of the ZoomOut iterations: a count of farthest-point samples, "
                        "'proxy' (one fine vertex per proxy vertex: faster, slightly less "
                        "accurate, see the README) or 'all' (default: %(default)s)")
    p.add_argument("--regularization", type=non_negative_float, default=0.0, metavar="A",
                   help="weight of the lift's Laplacian-commutativity regulariser "
                        "(default: %(default)s)")
    add_cache_arguments(p, default="$FMAP_HIER_CACHE_DIR, else $XDG_CACHE_HOME/fmap-hier, "
                                   "else ~/.cache/fmap-hier",
                        none="neither read nor write the shape cache")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the text summary")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bars and no summary")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``match`` subcommand."""
    p = sub.add_parser(
        "match",
        help="match two meshes through spectral proxies and save the correspondence as HDF5",
        description=(
            "Match SOURCE to TARGET: both meshes are prepared once (unit area, K eigenpairs,\n"
            "spectral proxy of --coarse vertices; cached), the proxies are matched with\n"
            "functional maps (descriptor init with the orientation term, then --refine), the\n"
            "result is lifted to the fine meshes and polished (--fine-refine). Writes the\n"
            "functional map C (k_target x k_source, pyFM convention) and the point map p2p\n"
            "(for each target vertex a source vertex) with the proxy results to OUT.h5."
        ),
        epilog=(
            "examples:\n"
            "  fmap-hier match cat0.off cat3.off -o cat0_cat3.h5 --gt identity\n"
            "  fmap-hier match a.obj b.obj -o ab.h5 --gt a.vts,b.vts --json\n"
            "  fmap-hier match a.obj b.obj -o direct.h5 --coarse 0   # the baseline\n"
            "  fmap-hier match scan1.ply scan2.ply -o scans.h5 --repair   # dirty scans"
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("source", metavar="SOURCE", help="source mesh file (.obj, .off, .ply)")
    p.add_argument("target", metavar="TARGET", help="target mesh file")
    p.add_argument("--output", "-o", required=True, metavar="OUT.h5",
                   help="result file (replaced atomically)")
    p.add_argument("--gt", type=gt_spec, default=None, metavar="SPEC",
                   help="evaluate against ground truth: 'identity' (same vertex order) or "
                        "SOURCE.vts,TARGET.vts[,SOURCE.sym.vts] (1-based rows, row j <-> row j)")
    add_pair_arguments(p)
    p.add_argument("--jobs", "-j", type=positive_int, default=2, metavar="N",
                   help="worker processes preparing the two shapes when neither is cached and "
                        "both have 10,000 vertices or more (1: one after the other, in half the "
                        "memory) (default: %(default)s)")
    add_repair_arguments(p, before="matching them",
                         note="; the options and what changed are recorded in OUT.h5")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    out_path = Path(args.output)
    src, tgt = Path(args.source), Path(args.target)
    for path in (src, tgt):
        if not path.is_file():
            raise MeshError(f"input mesh not found (or not a file): {str(path)!r}")
    check_output(out_path, src, tgt)
    repair = repair_options(args)
    t0 = time.perf_counter()
    corr = run_match(match, src, tgt, args, err, repair=repair)
    corr.save(out_path)
    seconds = time.perf_counter() - t0
    report(corr, args, out, seconds=seconds, output=out_path)
    return 0


def run_match(match_fn, source, target, args: argparse.Namespace, err: TextIO, *,
              repair=None, **extra):
    """Call :func:`fmap_hier.pipeline.match` with the command-line options; the cache's
    warnings (a stale or corrupt file being rebuilt) and a suspect map's warning go to ``err``
    as one line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CacheWarning)
        corr = match_fn(source, target, shape=shape_options(args, repair),
                        pair=pair_options(args), gt=getattr(args, "gt", None),
                        cache=args.cache, cache_dir=args.cache_dir,
                        jobs=getattr(args, "jobs", 2), progress=not (args.quiet or args.json),
                        **extra)
    for w in caught:
        if issubclass(w.category, (CacheWarning, MirroredMapWarning)):
            print(f"{PROG}: warning: {w.message}", file=err)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return corr


def repair_summary(report: dict[str, Any]) -> str:
    """One line of what a repair changed (a :class:`simplify.repair.RepairReport` as a dict,
    as a result file records it)."""
    return "; ".join(line.strip() for line in RepairReport(**report).lines()[1:-1])


def summary_dict(corr, *, seconds: float, output: Path) -> dict[str, Any]:
    d: dict[str, Any] = {
        "seconds": seconds, "output": str(output), "source": corr.source_name,
        "target": corr.target_name, "n_source": corr.n_source, "n_target": corr.n_target,
        "n_coarse_target": None if corr.coarse_p2p is None else int(corr.coarse_p2p.shape[0]),
        "fmap_shape": list(corr.fmap.shape), "timings": corr.timings,
        "parameters": corr.parameters, "source_repair": corr.source_repair,
        "target_repair": corr.target_repair, "orientation": corr.orientation,
        "isometry": corr.isometry,
        # the high-water marks so far: this process, and its largest shape worker
        "peak_memory_mb": peak_memory_mb(),
    }
    if corr.evaluation is not None:
        d["mean_geodesic_error"] = corr.evaluation.mean_geodesic_error
        d["mean_symmetric_geodesic_error"] = corr.evaluation.mean_symmetric_geodesic_error
        d["n_evaluated"] = int(corr.evaluation.errors.size)
    return d


def isometry_summary(record: dict[str, Any], parameters: dict[str, Any]) -> str:
    """One line of a correspondence's isometry record (``Correspondence.isometry``)."""
    how = "set by --pair-kind" if record["forced"] else "told by the spectra"
    text = (f"{record['kind']} ({how}; spectral distortion "
            f"{record['spectral_distortion']:.3f})")
    if record["kind"] == "non-isometric":
        k = parameters.get("pair", {}).get("k_init_nonisometric")
        text += f": wide-band initial map {k} x {k}"
        if record.get("fine_refine") is not None:
            text += f", fine polish {record['fine_refine']}"
    return text


def orientation_summary(record: dict[str, Any]) -> str:
    """One line of a correspondence's orientation record (``Correspondence.orientation``)."""
    text = f"score {record['score']:.3f} (share of the target whose image keeps its orientation)"
    search = record.get("search")
    if search is not None:
        which = ("both shapes' symmetries" if record.get("target_symmetry")
                 else "the source's symmetry")
        text += (f"; searched {len(search['scores'])} candidates with {which}, "
                 f"chose {search['choice']} (reversed share {search['reversed_before']:.3f} -> "
                 f"{search['reversed_after']:.3f})")
    elif not record.get("source_symmetry"):
        text += "; the source has no self-symmetry, no search"
    check = record.get("mirror_check")
    if check is not None:
        text += f"; mirror check: its mirror image scores {check['mirror_score']:.3f}"
        if check["candidate_score"] is not None:
            text += (f", the refined mirrored candidate {check['candidate_score']:.3f}, "
                     f"kept the {check['choice']} map")
    if record.get("suspect"):
        text += "; SUSPECT: probably mirrored in part"
    return text


def report(corr, args: argparse.Namespace, out: TextIO, *, seconds: float,
           output: Path) -> None:
    if args.json:
        print(json.dumps(summary_dict(corr, seconds=seconds, output=output)), file=out)
        return
    if args.quiet:
        return
    refine = corr.parameters.get("refine_used")
    lines = [
        f"source:       {corr.source_name}  ({corr.n_source} vertices)",
        f"target:       {corr.target_name}  ({corr.n_target} vertices)",
        f"output:       {output}",
    ]
    # the polish that ran: a non-isometric pair's own (Correspondence.isometry)
    polish = (corr.isometry or {}).get("fine_refine", args.fine_refine)
    if corr.coarse_p2p is None:
        lines.append(f"method:       direct matching on the fine meshes, refine={refine}")
    else:
        lines.append(f"method:       proxies of {args.coarse} vertices ({args.cost}), "
                     f"refine={refine}, lift={args.lift} (k={args.k_lift}), "
                     f"fine-refine={polish}")
    lines.append(f"fmap:         {corr.fmap.shape[0]} x {corr.fmap.shape[1]}")
    if corr.isometry is not None:
        lines.append(f"pair:         {isometry_summary(corr.isometry, corr.parameters)}")
    for role, rep in (("source", corr.source_repair), ("target", corr.target_repair)):
        if rep is not None:
            lines.append(f"repair:       {role}: {repair_summary(rep)}")
    if corr.orientation is not None:
        lines.append(f"orientation:  {orientation_summary(corr.orientation)}")
    if corr.evaluation is not None:
        ev = corr.evaluation
        text = f"error:        mean geodesic {ev.mean_geodesic_error:.4f}"
        if ev.mean_symmetric_geodesic_error is not None:
            text += f", symmetric {ev.mean_symmetric_geodesic_error:.4f}"
        lines.append(text + f" (x sqrt(area); {ev.errors.size} ground-truth pairs, "
                            f"{ev.method} geodesics)")
    lines.append("timings (s):")
    stages = dict(corr.timings)
    stages["command"] = seconds
    width = max(len(s) for s in stages)
    lines += [f"  {s:<{width}}  {fmt_seconds(v)}" for s, v in stages.items()]
    mem = peak_memory_mb()
    lines.append(f"peak memory:  {mem['process']:,.0f} MB"
                 + (f" (largest child process {mem['children']:,.0f} MB)" if mem["children"]
                    else ""))
    print("\n".join(lines), file=out)
