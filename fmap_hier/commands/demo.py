"""``fmap-hier demo``: the whole job on the bundled Spot mesh and a bent, re-meshed copy."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TextIO

from fmap_hier import demo as demo_meshes  # demo_pair looked up at the call: tests replace it
from fmap_hier.colored_ply import write_correspondence_meshes
from fmap_hier.commands._common import HelpFormatter, write_vts
from fmap_hier.commands.match import add_pair_arguments, report, run_match
from fmap_hier.pipeline import match
from fmap_hier.plots import plot_correspondence
from simplify.errors import StorageError
from simplify.mesh_io import write_mesh


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        "demo",
        help="match the bundled Spot mesh to a bent, re-triangulated copy (known truth)",
        description=(
            "Match the bundled public-domain Spot mesh (Keenan Crane, 2,930 vertices) to a\n"
            "copy that is re-triangulated (2,500 vertices), bent by ~50 degrees and\n"
            "re-ordered, generated on the fly with its ground truth. Prints the mean geodesic\n"
            "error and writes to DIR: source.obj, target.obj, source.vts / target.vts (the\n"
            "truth, 1-based), result.h5 (the correspondence), correspondence.png (colours\n"
            "carried by the map) and spot_source.ply / spot_target.ply (coloured meshes)."
        ),
        epilog="example:\n  fmap-hier demo -o demo_out",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--output-dir", "-o", default="fmap-hier-demo", metavar="DIR",
                   help="folder for the files (created; default: ./%(default)s)")
    p.add_argument("--no-pictures", action="store_true",
                   help="skip the PNG and the coloured PLY files")
    add_pair_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    folder = Path(args.output_dir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot create the output folder {str(folder)!r}: {exc}") from exc
    t0 = time.perf_counter()
    pair = demo_meshes.demo_pair()
    write_mesh(folder / "source.obj", pair.V1, pair.F1)
    write_mesh(folder / "target.obj", pair.V2, pair.F2)
    write_vts(folder / "source.vts", pair.gt_source)
    write_vts(folder / "target.vts", pair.gt_target)
    args.gt = (pair.gt_source, pair.gt_target)
    corr = run_match(match, (pair.V1, pair.F1), (pair.V2, pair.F2), args, err,
                     source_name="spot", target_name="spot_bent_remeshed")
    result = corr.save(folder / "result.h5")
    written = ["source.obj", "target.obj", "source.vts", "target.vts", "result.h5"]
    if not args.no_pictures:
        plot_correspondence(pair.V1, pair.F1, pair.V2, pair.F2, corr.p2p,
                            folder / "correspondence.png")
        write_correspondence_meshes(folder / "spot", pair.V1, pair.F1, pair.V2, pair.F2, corr.p2p)
        written += ["correspondence.png", "spot_source.ply", "spot_target.ply"]
    seconds = time.perf_counter() - t0
    report(corr, args, out, seconds=seconds, output=result)
    if not (args.quiet or args.json):
        print(f"files:        {folder}/ ({', '.join(written)})", file=out)
    return 0
