"""``fmap-hier repair``: repair a dirty triangle mesh, write it, and report what was changed."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import TextIO

from fmap_hier.commands._common import (
    REPAIR_STEPS,
    HelpFormatter,
    add_repair_arguments,
    check_output,
    fmt_seconds,
    paragraphs,
    repair_options,
    write_vts,
)
from fmap_hier.shape import load_mesh
from simplify.errors import MeshError, StorageError
from simplify.mesh_io import SUPPORTED_EXTENSIONS, write_mesh


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``repair`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "repair",
        help="repair a dirty mesh (non-manifold parts, duplicate or zero-area faces, ...) and "
             "write it",
        description=paragraphs(
            "Repair MESH so that every command accepts it, write the result to OUT and report "
            f"what was changed. The repair {REPAIR_STEPS} (simplify.repair.repair_mesh); a "
            "mesh that needs nothing comes out unchanged.",
            "The same repair runs inside 'simplify', 'match' and 'run' with --repair; this "
            "command keeps the repaired mesh, e.g. to inspect it or to map ground truth onto "
            "it (--vertex-map)."),
        epilog=(
            "examples:\n"
            "  fmap-hier repair scan.ply -o scan_clean.ply\n"
            "  fmap-hier repair scan.obj -o scan_clean.obj --keep-components largest --json"
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("mesh", metavar="MESH", help="input triangle mesh file (.obj, .off or .ply)")
    p.add_argument("--output", "-o", required=True, metavar="OUT",
                   help="repaired mesh file to write (.obj, .off or .ply: the format follows "
                        "the extension); replaced atomically if it exists")
    p.add_argument("--vertex-map", metavar="MAP.vts",
                   help="also write the input vertex of each output vertex, one 1-based index "
                        "per line (the .vts convention of the ground-truth files)")
    add_repair_arguments(p, before=None)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (the counts of every step) instead of the text "
                        "report")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)


def _check_paths(mesh: Path, outputs: list[Path]) -> None:
    """Refuse missing inputs and unusable outputs before any work (nothing is written then).

    Raises:
        MeshError: the input is missing or not a file. StorageError: an output cannot be
            written (folder missing, a folder, the input itself, two outputs the same file, an
            extension that is no mesh format).
    """
    if not mesh.is_file():
        raise MeshError(f"input mesh not found (or not a file): {str(mesh)!r}")
    for path in outputs:
        check_output(path, mesh)
    if outputs[0].suffix.lower() not in SUPPORTED_EXTENSIONS:
        raise StorageError(f"cannot write a mesh to {str(outputs[0])!r}: the extension must be "
                           f"one of {', '.join(SUPPORTED_EXTENSIONS)}")
    if len(outputs) == 2 and outputs[0].resolve() == outputs[1].resolve():
        raise StorageError("--vertex-map and --output name the same file")


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    t0 = time.perf_counter()
    mesh_path, out_path = Path(args.mesh), Path(args.output)
    map_path = Path(args.vertex_map) if args.vertex_map else None
    _check_paths(mesh_path, [out_path] + ([map_path] if map_path else []))
    mesh = load_mesh(mesh_path, repair=repair_options(args))
    write_mesh(out_path, mesh.vertices, mesh.faces)
    if map_path is not None:
        write_vts(map_path, range(len(mesh.vertices)) if mesh.vertex_map is None
                  else mesh.vertex_map)
    seconds = time.perf_counter() - t0
    report = mesh.report
    if args.json:
        print(json.dumps({"input": str(mesh_path), "output": str(out_path),
                          "vertex_map": None if map_path is None else str(map_path),
                          "changed": report.changed,
                          "renumbered": mesh.vertex_map is not None,
                          "report": asdict(report), "seconds": seconds}), file=out)
    elif not args.quiet:
        lines = [f"input:        {mesh_path}", f"output:       {out_path}"
                 + (f"  (vertex map: {map_path})" if map_path else ""), "repair:"]
        lines += ["  " + line for line in report.lines()]
        if mesh.vertex_map is not None:
            lines.append("vertices:     renumbered (ground truth of the input needs the vertex "
                         "map)")
        lines.append(f"time (s):     {fmt_seconds(seconds).strip()}")
        print("\n".join(lines), file=out)
    return 0
