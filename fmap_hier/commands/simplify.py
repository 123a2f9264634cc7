"""``fmap-hier simplify``: build a spectrum-preserving coarse proxy of a mesh, store it as HDF5."""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path
from typing import TextIO

import simplify  # simplify.simplify_mesh looked up at the call: the CLI tests stub it
from fmap_hier.commands._common import (
    COSTS,
    PROG,
    HelpFormatter,
    add_repair_arguments,
    example_mesh_path,
    fmt_seconds,
    non_negative_float,
    open_ratio,
    positive_int,
    repair_options,
)
from fmap_hier.shape import load_mesh
from fmap_hier.storage import save_simplification, sha256_file
from simplify import mesh_io
from simplify.errors import MeshError, SimplificationError, SimplificationWarning, StorageError
from simplify.prereduce import PREREDUCERS
from simplify.report import spectral_report
from simplify.result import Simplification
from simplify.schedule import SCHEDULES

PLACEMENTS = ("optimal", "midpoint", "quadric")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``simplify`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "simplify",
        help="simplify a mesh to a spectrum-preserving coarse proxy and save it as HDF5",
        description=(
            "Simplify a triangle mesh by greedy edge collapses to a coarse proxy, compute the\n"
            "restriction operator P, the coarse spectrum and the reduced functional map\n"
            "C = Phi~^T M~ P Phi, and save everything to an HDF5 file. Prints a summary with the\n"
            "sizes, the time of each stage, the spectral quality ||C||_L = ||C L - L~ C||_F and\n"
            "||C||_D = ||C^T C - I||_F (L, L~: diagonal fine and coarse eigenvalues), the\n"
            "relative eigenvalue error and the final energy.\n"
            "Spectra are computed at unit total surface area, whatever the input's units."
        ),
        epilog=(
            "examples:\n"
            "  fmap-hier simplify bunny.obj --vertices 500 -o bunny_500.h5\n"
            "  fmap-hier simplify scan.ply --ratio 0.05 --cost qem -o scan.h5 "
            "--mesh-out scan_coarse.ply\n"
            "  fmap-hier simplify dirty_scan.ply --repair --keep-components largest -n 2000 "
            "-o scan.h5"
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("mesh", metavar="MESH",
                   help="input triangle mesh file (.obj, .off or .ply), or the word 'example' "
                        "for the bundled public-domain Spot mesh (Keenan Crane, 2,930 vertices)")
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--vertices", "-n", type=positive_int, metavar="N",
                        help="target number of coarse vertices (a count, N < number of input "
                             "vertices); exactly one of --vertices / --ratio is required")
    target.add_argument("--ratio", "-r", type=open_ratio, metavar="R",
                        help="target size as a fraction of the input vertex count, 0 < R < 1: "
                             "N = round(R * input vertices)")
    _add_collapse_arguments(p)
    p.add_argument("--output", "-o", required=True, metavar="OUT.h5",
                   help="HDF5 result file to write (required); replaced atomically if it exists")
    p.add_argument("--mesh-out", metavar="COARSE_MESH",
                   help="also write the coarse mesh to this file, in the input's units (format "
                        "chosen from the extension by simplify.mesh_io.write_mesh)")
    p.add_argument("--drop-unreferenced", action="store_true",
                   help="drop input vertices that no triangle uses instead of rejecting the mesh")
    add_repair_arguments(p, before="simplifying it",
                         note="; the report of what changed is printed")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bars and no summary (errors and a warning when the target "
                        "size is not reached still go to stderr)")
    p.set_defaults(func=run)


def _add_collapse_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the simplification itself: cost, K, placement, mass weight, schedule and
    pre-reduction (the keywords of :func:`simplify.simplify_mesh`)."""
    p.add_argument("--cost", choices=COSTS, default="spectral",
                   help="collapse cost: 'spectral' (spectrum-preserving, Lescoat et al. 2020), "
                        "'qem' (quadric error metric, Garland & Heckbert 1997) or 'edge_length' "
                        "(shortest edge first) (default: %(default)s)")
    p.add_argument("--k", type=positive_int, default=100, metavar="K",
                   help="number K of Laplace-Beltrami eigenpairs of the input mesh (lowest "
                        "frequencies) that the spectral cost preserves and that the functional "
                        "map C spans; the coarse mesh gets min(K, N) (default: %(default)s)")
    p.add_argument("--placement", choices=PLACEMENTS, default="optimal",
                   help="where the vertex that replaces a collapsed edge goes: 'optimal' (the "
                        "cost's own optimal position: for the spectral cost the best point of a "
                        "3-point parabola on the edge), 'midpoint' (the edge midpoint), or "
                        "'quadric' (spectral cost only: also try the QEM minimiser off the edge) "
                        "(default: %(default)s)")
    p.add_argument("--mass-weight", type=non_negative_float, default=None, metavar="W",
                   help="weight of the mass-preservation term added to the spectral cost "
                        "(0 = exactly the paper's cost; default 1 for the spectral cost, which "
                        "measured lower ||C||_L and ||C||_D than the paper's cost, see the "
                        "README; not used by the other costs)")
    p.add_argument("--schedule", choices=SCHEDULES, default="auto",
                   help="spectral cost only: 'auto' collapses with QEM while the mesh has more "
                        "than 80 K vertices, then with the spectral cost (lazily re-evaluated "
                        "down to 50 K), carrying the input's eigenvectors throughout; 'single' "
                        "uses the spectral cost for every collapse, as the paper does (slower; "
                        "see the README) (default: %(default)s)")
    p.add_argument("--prereduce", type=_prereduce_arg, default="auto", metavar="W",
                   help="for big meshes, first reduce with the QEM cost to W vertices, then "
                        "simplify that working mesh; P and C are composed back to the input. "
                        "'auto' does it above 200,000 vertices (W = max(50,000, 2 N)); 'none' "
                        "never (default: %(default)s)")
    p.add_argument("--prereducer", choices=PREREDUCERS, default="auto",
                   help="the pre-reduction's implementation: 'fast' (fast-simplification), "
                        "'replay' (its collapses committed by this package's collapse engine "
                        "where its checks accept them), 'engine' (the engine alone, slower), "
                        "'auto' the fast one with its output checked and 'replay' when the "
                        "check fails (default: %(default)s)")


def _prereduce_arg(text: str) -> str | int | None:
    if text == "auto":
        return text
    if text == "none":
        return None
    try:
        return positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected 'auto', 'none' or a positive vertex count, got {text!r}") from None


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    t_start = time.perf_counter()
    mesh_path = example_mesh_path() if args.mesh == "example" else Path(args.mesh)
    out_path = Path(args.output)
    if not mesh_path.exists():
        raise MeshError(f"input mesh not found: {str(mesh_path)!r}")
    if not mesh_path.is_file():
        raise MeshError(f"input mesh is not a file: {str(mesh_path)!r}")
    for label, dest in (("output", out_path),
                        ("--mesh-out", Path(args.mesh_out) if args.mesh_out else None)):
        if dest is None:
            continue
        if not dest.parent.is_dir():
            raise StorageError(f"{label} directory does not exist: {str(dest.parent)!r}")
        if dest.is_dir():
            raise StorageError(f"{label} is a directory: {str(dest)!r}")
        if dest.exists() and dest.resolve() == mesh_path.resolve():
            raise StorageError(f"{label} would overwrite the input mesh {str(mesh_path)!r}")
    if args.mesh_out and Path(args.mesh_out).resolve() == out_path.resolve():
        raise StorageError("--mesh-out and --output name the same file")

    repair = repair_options(args)
    t0 = time.perf_counter()
    digest = sha256_file(mesh_path)
    mesh = load_mesh(mesh_path, drop_unreferenced=args.drop_unreferenced, repair=repair)
    V, F = mesh.vertices, mesh.faces
    repair_seconds = mesh.timings.get("repair")
    timings = {"read": time.perf_counter() - t0 - (repair_seconds or 0.0)}  # + the hash
    if repair_seconds is not None:
        timings["repair"] = repair_seconds
    if mesh.report is not None and not args.quiet:
        print("repair:", file=out)
        print("\n".join("  " + line for line in mesh.report.lines()), file=out)
    n_fine = int(V.shape[0])

    if args.ratio is not None:
        n_target = int(round(args.ratio * n_fine))
        if n_target < 1:
            raise SimplificationError(
                f"--ratio {args.ratio} of {n_fine} vertices gives {n_target} vertices; "
                "use a larger ratio"
            )
    else:
        n_target = int(args.vertices)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SimplificationWarning)
        result = simplify.simplify_mesh(V, F, n_target, cost=args.cost, k=args.k,
                               placement=args.placement, mass_weight=args.mass_weight,
                               schedule=args.schedule, progress=not args.quiet,
                               **({} if getattr(args, "prereduce", "auto") == "auto"
                                  else {"prereduce": args.prereduce}),
                               **({} if getattr(args, "prereducer", "auto") == "auto"
                                  else {"prereducer": args.prereducer}))
    for w in caught:  # the engine's own warnings, as one clean line each
        if issubclass(w.category, SimplificationWarning):
            print(f"{PROG}: warning: {w.message}", file=err)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)

    t0 = time.perf_counter()
    save_simplification(out_path, result, input_path=mesh_path, input_sha256=digest)
    if args.mesh_out:
        mesh_io.write_mesh(args.mesh_out, result.vertices, result.faces)
    timings["write"] = time.perf_counter() - t0
    timings["command"] = time.perf_counter() - t_start

    if not args.quiet:
        _print_summary(out, args, result, n_fine=n_fine, n_fine_faces=int(F.shape[0]),
                       n_target=n_target, io_timings=timings)
    if not result.reached_target:
        print(f"{PROG}: warning: target of {n_target} vertices NOT reached: stopped at "
              f"{result.n_coarse} vertices (no valid collapse left)", file=err)
    return 0


def _print_summary(out: TextIO, args: argparse.Namespace, result: Simplification, *, n_fine: int,
                   n_fine_faces: int, n_target: int, io_timings: dict[str, float]) -> None:
    rep = spectral_report(result.fmap, result.fine_eigenvalues, result.coarse_eigenvalues)
    lines = [
        f"input:        {args.mesh}",
        f"output:       {args.output}" + (f"  (coarse mesh: {args.mesh_out})"
                                           if args.mesh_out else ""),
        f"fine mesh:    {n_fine} vertices, {n_fine_faces} faces",
        f"coarse mesh:  {result.n_coarse} vertices, {int(result.faces.shape[0])} faces "
        f"(target {n_target})",
        f"settings:     cost={result.cost}, placement={result.placement}, "
        f"mass_weight={result.mass_weight:g}, schedule={result.schedule}, K={rep.k_fine}, "
        f"coarse K={rep.k_coarse}",
        *([f"pre-reduce:   QEM ({getattr(result, 'prereducer', '')}) to "
           f"{result.prereduced_vertices} vertices first; C against the "
           + ("input's eigenpairs" if result.spectrum_of == "input"
              else "pre-reduced mesh's eigenpairs (input too big for its own)")]
          if getattr(result, "prereduced_vertices", 0) else []),
        f"collapses:    {result.n_collapses} done, {result.n_rejections} rejected, "
        f"{result.n_reevaluations} re-evaluated",
        f"energy E:     {result.energy:.6g}",
        f"||C||_L:      {rep.laplacian_norm:.6g}   (||C Lambda - Lambda~ C||_F)",
        f"||C||_D:      {rep.orthogonality_norm:.6g}   (||C^T C - I||_F)",
        f"eigenvalues:  relative error mean {rep.eigenvalue_error_mean:.3g}, "
        f"max {rep.eigenvalue_error_max:.3g} (over {rep.n_compared} non-constant modes)",
        "timings (s):",
    ]
    stages = {"read": io_timings.get("read", 0.0)}
    if "repair" in io_timings:
        stages["repair"] = io_timings["repair"]
    stages.update((k, v) for k, v in result.timings.items() if k != "total")
    stages["write"] = io_timings.get("write", 0.0)
    if "total" in result.timings:
        stages["total (simplify_mesh)"] = result.timings["total"]
    stages["total (command)"] = io_timings.get("command", 0.0)
    width = max(len(s) for s in stages)
    lines += [f"  {stage:<{width}}  {fmt_seconds(float(sec))}" for stage, sec in stages.items()]
    if result.reached_target:
        lines.append("target:       reached")
    else:
        lines.append(f"target:       NOT REACHED: {result.n_coarse} vertices instead of "
                     f"{n_target} (the engine ran out of valid collapses)")
    print("\n".join(lines), file=out)


