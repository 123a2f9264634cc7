"""``fmap-hier plot``: pictures (PNG) of maps, spectral quality, errors and correspondences."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

import numpy as np

from fmap_hier.colored_ply import write_correspondence_meshes
from fmap_hier.commands._common import HelpFormatter, example_mesh_path, positive_int
from fmap_hier.plots import (
    plot_correspondence,
    plot_error_curves,
    plot_fmap,
    plot_quality_curves,
    quality_curves,
    read_result_errors,
)
from simplify.engine import COST_NAMES
from simplify.errors import FmapHierError, MeshError, StorageError
from simplify.mesh_io import read_mesh


def _sizes(text: str) -> list[float]:
    try:
        values = [float(tok) for tok in text.split(",") if tok.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected sizes separated by commas (vertex counts or "
                                         f"fractions in (0, 1)), got {text!r}") from None
    if not values or not all(v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return values


def _names(text: str) -> list[str]:
    return [tok.strip() for tok in text.split(",") if tok.strip()]


def _add_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--output", "-o", required=True, metavar="OUT.png",
                   help="PNG file to write (replaced atomically)")
    p.add_argument("--title", help="picture title (default: a description)")


def _add_camera(p: argparse.ArgumentParser) -> None:
    p.add_argument("--up", choices=("x", "y", "z"), default="y",
                   help="up axis (default: %(default)s; TOSCA meshes: z)")
    p.add_argument("--elev", type=float, default=15.0,
                   help="camera elevation in degrees (default: %(default)s)")
    p.add_argument("--azim", type=float, default=30.0,
                   help="camera turn about the up axis in degrees, from the side where the "
                        "mesh looks widest (default: %(default)s)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plot`` subcommand (with its pictures as sub-subcommands) to ``sub``."""
    p = sub.add_parser(
        "plot",
        help="draw pictures: |C| of a functional map, spectral quality vs size, cumulative "
             "error curves, correspondence by colour transfer",
        description="Draw a picture to a PNG file (headless; written atomically).",
        epilog=(
            "examples:\n"
            "  fmap-hier plot fmap bunny_500.h5 -o fmap.png\n"
            "  fmap-hier plot quality example --sizes 0.5,0.2,0.1,0.05 --k 50 -o quality.png\n"
            "  fmap-hier plot errors results/hier results/zoomout -o errors.png\n"
            "  fmap-hier plot correspondence cat0.off cat1.off results/cat0_cat1.h5 -o c.png "
            "--up z --ply-prefix cat0_cat1"
        ),
        formatter_class=HelpFormatter,
    )
    psub = p.add_subparsers(dest="picture", metavar="PICTURE", required=True)

    q = psub.add_parser("fmap", help="|C| heat map of a functional map stored in an HDF5 file",
                        description="Heat map of |C| for the dataset 'fmap' of a file from "
                                    "'fmap-hier simplify' (C_{X,X~}) or of a pair result file "
                                    "(C_{X,Y}); --dataset picks another one (e.g. coarse/fmap).",
                        formatter_class=HelpFormatter)
    q.add_argument("file", metavar="FILE.h5")
    q.add_argument("--dataset", default="fmap", help="dataset to draw (default: %(default)s)")
    _add_output(q)
    q.set_defaults(func=run_fmap)

    q = psub.add_parser("quality", help="||C||_L and ||C||_D against the output size, per cost",
                        description="Simplify MESH to each size with each cost and plot the "
                                    "spectral quality ||C||_L and ||C||_D against |V~|/|V| (the "
                                    "paper's Figure 8). Runs costs x sizes simplifications.",
                        formatter_class=HelpFormatter)
    q.add_argument("mesh", metavar="MESH", help="input mesh, or 'example'")
    q.add_argument("--sizes", type=_sizes, required=True, metavar="S[,S2...]",
                   help="output sizes: vertex counts, or fractions of the input in (0, 1)")
    q.add_argument("--costs", type=_names, default=list(COST_NAMES),
                   metavar="C[,C2...]",
                   help=f"costs to compare (default: {','.join(COST_NAMES)})")
    q.add_argument("--k", type=positive_int, default=100, metavar="K",
                   help="eigenpairs K (default: %(default)s)")
    _add_output(q)
    q.set_defaults(func=run_quality)

    q = psub.add_parser("errors", help="cumulative geodesic error curves of results folders",
                        description="One curve per results folder from 'fmap-hier run': the "
                                    "per-vertex errors (dataset 'errors') of all its pair files "
                                    "together; pair files without errors are skipped.",
                        formatter_class=HelpFormatter)
    q.add_argument("dirs", nargs="+", metavar="RESULTS_DIR")
    q.add_argument("--labels", type=_names, metavar="L[,L2...]",
                   help="curve labels, one per folder (default: folder names)")
    q.add_argument("--max-error", type=float, default=0.25, metavar="E",
                   help="right end of the error axis (default: %(default)s)")
    _add_output(q)
    q.set_defaults(func=run_errors)

    q = psub.add_parser("correspondence", help="source and target side by side, colours "
                                               "carried by the point map",
                        description="Colour SOURCE smoothly by its normalised coordinates and "
                                    "give every TARGET vertex the colour of its source vertex "
                                    "under the point map p2p (dataset 'p2p' of RESULT.h5: for "
                                    "each target vertex a source vertex).",
                        formatter_class=HelpFormatter)
    q.add_argument("source", metavar="SOURCE", help="source mesh (shape 1)")
    q.add_argument("target", metavar="TARGET", help="target mesh (shape 2)")
    q.add_argument("result", metavar="RESULT.h5", help="pair result file")
    q.add_argument("--dataset", default="p2p", help="point map dataset (default: %(default)s)")
    q.add_argument("--ply-prefix", metavar="P",
                   help="also write P_source.ply and P_target.ply with the colours")
    _add_camera(q)
    _add_output(q)
    q.set_defaults(func=run_correspondence)


def _check_png(path: str) -> None:
    d = Path(path)
    if not d.parent.is_dir():
        raise StorageError(f"output directory does not exist: {str(d.parent)!r}")
    if d.is_dir():
        raise StorageError(f"output is a directory: {str(d)!r}")


def _read_dataset(path: str, name: str) -> tuple[np.ndarray, dict]:
    import h5py

    p = Path(path)
    if not p.is_file():
        raise StorageError(f"no such file: {path!r}")
    try:
        with h5py.File(p, "r") as fh:
            if name not in fh or not isinstance(fh[name], h5py.Dataset):
                have = []
                fh.visititems(lambda k, v: have.append(k) if isinstance(v, h5py.Dataset)
                              else None)
                raise StorageError(f"{path!r} has no dataset {name!r} (it has: "
                                   f"{', '.join(have) or 'none'})")
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in fh.attrs.items()}
            return fh[name][()], attrs
    except OSError as exc:
        raise StorageError(f"cannot read {path!r} as HDF5: {exc}") from exc


def _mesh(arg: str):
    path = example_mesh_path() if arg == "example" else Path(arg)
    if not path.is_file():
        raise MeshError(f"mesh not found: {arg!r}")
    return read_mesh(path)


def run_fmap(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    _check_png(args.output)
    C, attrs = _read_dataset(args.file, args.dataset)
    if C.ndim != 2:
        raise StorageError(f"dataset {args.dataset!r} of {args.file!r} has shape {C.shape}; a "
                           "functional map is a 2-D matrix")
    title = args.title or f"|C| of {Path(args.file).name}:{args.dataset} ({C.shape[0]}×" \
                          f"{C.shape[1]})"
    plot_fmap(C, args.output, title=title)
    print(f"wrote {args.output}", file=out)
    return 0


def run_quality(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    _check_png(args.output)
    bad = [c for c in args.costs if c not in COST_NAMES]
    if bad or not args.costs:
        raise FmapHierError(f"unknown cost(s) {', '.join(bad)}; choose among "
                            f"{', '.join(COST_NAMES)}")
    V, F = _mesh(args.mesh)
    curves = quality_curves(V, F, args.sizes, costs=args.costs, k=args.k)
    plot_quality_curves(curves, args.output, title=args.title)
    print(f"{'cost':<12} {'vertices':>9} {'ratio':>7} {'||C||_L':>11} {'||C||_D':>11}",
          file=out)
    for i, cost in enumerate(curves.costs):
        for j in range(curves.sizes.size):
            print(f"{cost:<12} {curves.n_coarse[i, j]:>9d} {curves.ratios[i, j]:>7.4f} "
                  f"{curves.laplacian[i, j]:>11.5g} {curves.orthogonality[i, j]:>11.5g}",
                  file=out)
    print(f"wrote {args.output}", file=out)
    return 0


def run_errors(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    _check_png(args.output)
    if args.labels is not None and len(args.labels) != len(args.dirs):
        raise FmapHierError(f"--labels gives {len(args.labels)} labels for {len(args.dirs)} "
                            "folders")
    if not (args.max_error > 0 and np.isfinite(args.max_error)):
        raise FmapHierError("--max-error must be a positive number")
    labels = args.labels or [Path(d).resolve().name or str(d) for d in args.dirs]
    if len(set(labels)) != len(labels):
        labels = [str(d) for d in args.dirs]
    curves = {}
    for label, d in zip(labels, args.dirs, strict=True):
        errors, used = read_result_errors(d)
        curves[label] = errors
        print(f"{label}: {len(used)} pair file(s), {errors.size} errors, mean "
              f"{errors.mean():.5f}", file=out)
    plot_error_curves(curves, args.output, thresholds=np.linspace(0.0, args.max_error, 101),
                      title=args.title)
    print(f"wrote {args.output}", file=out)
    return 0


def run_correspondence(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    _check_png(args.output)
    V1, F1 = _mesh(args.source)
    V2, F2 = _mesh(args.target)
    p2p, attrs = _read_dataset(args.result, args.dataset)
    if p2p.ndim != 1 or p2p.dtype.kind not in "iu":
        raise StorageError(f"dataset {args.dataset!r} of {args.result!r} is not a 1-D integer "
                           "point map")
    if p2p.shape[0] != V2.shape[0] or (p2p.size and p2p.max() >= V1.shape[0]):
        raise FmapHierError(
            f"the point map of {args.result!r} has {p2p.shape[0]} entries with values up to "
            f"{int(p2p.max()) if p2p.size else 0}, but TARGET has {V2.shape[0]} vertices and "
            f"SOURCE {V1.shape[0]}: is the result for another pair, or are SOURCE and TARGET "
            "swapped?")
    names = (str(attrs.get("source_name") or Path(args.source).stem),
             str(attrs.get("target_name") or Path(args.target).stem))
    if args.ply_prefix:
        prefix = Path(args.ply_prefix)
        if not prefix.parent.is_dir():
            raise StorageError(f"--ply-prefix directory does not exist: {str(prefix.parent)!r}")
        p1, p2 = write_correspondence_meshes(prefix, V1, F1, V2, F2, p2p.astype(np.int64))
        print(f"wrote {p1} and {p2}", file=out)
    plot_correspondence(V1, F1, V2, F2, p2p.astype(np.int64), args.output, names=names,
                        title=args.title, up=args.up, elev=args.elev, azim=args.azim)
    print(f"wrote {args.output}", file=out)
    return 0
