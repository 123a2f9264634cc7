"""``fmap-hier distances``: spectral distances or the HKS of a mesh, on a coarse proxy or not.

Output file (HDF5, readable with h5py alone; format ``"fmap-hier/spectral-values"``, version 1)::

    /values    (r, n) float64   one row per source vertex (distances) or per time (hks)
    /sources   (s,)   int64     source vertices (distance kinds only)
    /times     (T,)   float64   the diffusion time (1 entry) or the HKS times

Root attributes: ``format``, ``format_version``, ``kind``, ``n_vertices``, ``coarse`` (proxy
vertex count, 0 for the fine computation), ``cost``, ``lift``, ``k``, ``input_file``,
``package_version`` and ``timing_<stage>`` (seconds).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path
from typing import TextIO

import numpy as np

from fmap_hier import __version__
from fmap_hier.colored_ply import scalar_colors, write_colored_mesh
from fmap_hier.commands._common import (
    COSTS,
    PROG,
    HelpFormatter,
    example_mesh_path,
    fmt_seconds,
    int_at_least,
    non_negative_int,
)
from fmap_hier.plots import plot_scalar_field
from fmap_hier.proxy_distances import proxy_distances, proxy_hks, proxy_spectrum
from fmap_hier.storage import load_simplification, read_attributes, sha256_file, write_hdf5_atomic
from simplify import mesh_io, simplify_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.errors import FmapHierError, MeshError, SimplificationWarning, StorageError
from simplify.operators import laplacian_operators, normalize_area
from simplify.spectral_distances import (
    default_diffusion_time,
    heat_kernel_signature,
    hks_times,
    spectral_distances,
)

FORMAT = "fmap-hier/spectral-values"
FORMAT_VERSION = 1
KINDS = ("diffusion", "commute", "biharmonic", "hks")
LIFT_CHOICES = ("assignment", "weights", "barycentric")


def _int_list(text: str) -> list[int]:
    try:
        values = [int(tok) for tok in text.split(",") if tok.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected vertex indices separated by commas (e.g. 0,120,4031), got {text!r}"
        ) from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one vertex index")
    if min(values) < 0:
        raise argparse.ArgumentTypeError(f"vertex indices are 0-based and >= 0, got {text!r}")
    return values


def _float_list(text: str) -> list[float]:
    try:
        values = [float(tok) for tok in text.split(",") if tok.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected positive numbers separated by commas, got "
                                         f"{text!r}") from None
    if not values or not all(np.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"times must be positive finite numbers, got {text!r}")
    return values


_k_type = int_at_least(2)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``distances`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "distances",
        help="spectral distances (diffusion, commute-time, biharmonic) or the heat kernel "
             "signature, computed on a coarse proxy and lifted to the mesh",
        description=(
            "Compute spectral distances from source vertices, or the heat kernel signature,\n"
            "from Laplace-Beltrami eigenpairs at unit area:\n"
            "  diffusion   d_t(x,y)^2 = sum_k exp(-2 t l_k) (phi_k(x) - phi_k(y))^2\n"
            "  commute     d(x,y)^2   = sum_{l_k>0} (phi_k(x) - phi_k(y))^2 / l_k\n"
            "  biharmonic  d(x,y)^2   = sum_{l_k>0} (phi_k(x) - phi_k(y))^2 / l_k^2\n"
            "  hks         HKS(x,t)   = sum_k exp(-t l_k) phi_k(x)^2\n"
            "By default the mesh is first simplified to a spectrum-preserving proxy of --coarse\n"
            "vertices; the values are computed there with the proxy's own eigenpairs and lifted\n"
            "back to every vertex of the input (--lift). --coarse 0 computes on the input mesh."
        ),
        epilog=(
            "examples:\n"
            "  fmap-hier distances example --source 0 --kind biharmonic -o d.h5 --png d.png\n"
            "  fmap-hier distances cat0.off --source 10,200 --kind diffusion --t 0.05 "
            "-o d.h5 --ply d.ply --up z\n"
            "  fmap-hier distances scan.ply --kind hks --coarse 0 -o hks.h5\n"
            "  fmap-hier distances scan.ply --source 7 --kind commute --proxy scan_600.h5 "
            "-o d.h5"
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("mesh", metavar="MESH",
                   help="input triangle mesh (.obj, .off, .ply), or 'example' for the bundled "
                        "Spot mesh")
    p.add_argument("--source", "-s", type=_int_list, metavar="V[,V2...]",
                   help="0-based source vertex index, or several separated by commas (required "
                        "for the distance kinds; not used by hks)")
    p.add_argument("--kind", required=True, choices=KINDS,
                   help="what to compute (formulas above)")
    p.add_argument("--t", type=_float_list, metavar="T[,T2...]",
                   help="diffusion time (one value) or HKS times (one or more), at unit area; "
                        "default: diffusion 4 ln10 / sqrt(l_2 l_K), hks 5 times log-spaced in "
                        "[4 ln10 / l_K, 4 ln10 / l_2] (l: the input mesh's eigenvalues)")
    p.add_argument("--coarse", type=non_negative_int, default=None, metavar="M",
                   help="proxy size in vertices; 0 = compute on the input mesh itself "
                        "(default: 600)")
    p.add_argument("--proxy", metavar="SIMPLIFICATION.h5",
                   help="use this proxy (a file from 'fmap-hier simplify' of the same mesh) "
                        "instead of simplifying")
    p.add_argument("--cost", choices=COSTS, default="spectral",
                   help="collapse cost of the proxy (default: %(default)s)")
    p.add_argument("--k", type=_k_type, default=None, metavar="K",
                   help="number of eigenpairs (default: 100, or with --proxy the number stored "
                        "in the file; at most the proxy size)")
    p.add_argument("--lift", choices=LIFT_CHOICES, default="barycentric",
                   help="how sources move to the proxy and values back to the mesh: "
                        "'assignment' (the proxy vertex each vertex was merged into), "
                        "'weights' (row-normalised P^T) or 'barycentric' (closest point on the "
                        "proxy surface; smooth) (default: %(default)s)")
    p.add_argument("--output", "-o", required=True, metavar="OUT.h5",
                   help="HDF5 file to write (replaced atomically)")
    p.add_argument("--ply", metavar="OUT.ply",
                   help="also write the mesh coloured by the first row of values (viridis)")
    p.add_argument("--png", metavar="OUT.png",
                   help="also render the first row of values, with iso-lines, to a PNG")
    p.add_argument("--show", type=non_negative_int, default=None, metavar="J",
                   help="row of values drawn by --ply/--png (default: 0; hks: the middle time)")
    p.add_argument("--up", choices=("x", "y", "z"), default="y",
                   help="up axis of the picture (default: %(default)s; TOSCA meshes: z)")
    p.add_argument("--quiet", "-q", action="store_true", help="no summary")
    p.set_defaults(func=run)


def _check_dest(label: str, dest: str | None, mesh_path: Path) -> None:
    if dest is None:
        return
    d = Path(dest)
    if not d.parent.is_dir():
        raise StorageError(f"{label} directory does not exist: {str(d.parent)!r}")
    if d.is_dir():
        raise StorageError(f"{label} is a directory: {str(d)!r}")
    if d.exists() and d.resolve() == mesh_path.resolve():
        raise StorageError(f"{label} would overwrite the input mesh {str(mesh_path)!r}")


def write_values(path: str | os.PathLike[str], values: np.ndarray, *, sources: np.ndarray | None,
                 times: np.ndarray | None, attrs: dict) -> Path:
    """Write the output file (layout: module docstring) atomically."""

    def fill(fh) -> None:
        fh.create_dataset("values", data=np.asarray(values, dtype=np.float64))
        if sources is not None:
            fh.create_dataset("sources", data=np.asarray(sources, dtype=np.int64))
        if times is not None:
            fh.create_dataset("times", data=np.asarray(times, dtype=np.float64))
        fh.attrs["format"] = FORMAT
        fh.attrs["format_version"] = np.int64(FORMAT_VERSION)
        fh.attrs["package_version"] = __version__
        for key, value in attrs.items():
            fh.attrs[key] = value

    return write_hdf5_atomic(path, fill)


def _load_proxy(path: str, mesh_path: Path, n: int):
    simp = load_simplification(path)
    if simp.n_fine != n:
        raise StorageError(f"--proxy {path!r} simplifies a mesh of {simp.n_fine} vertices, but "
                           f"{str(mesh_path)!r} has {n}: pass the proxy of this mesh")
    digest = read_attributes(path).get("input_sha256")
    if digest and digest != sha256_file(mesh_path):
        raise StorageError(f"--proxy {path!r} was made from a different file than "
                           f"{str(mesh_path)!r} (SHA-256 differs): pass the proxy of this mesh")
    return simp


def run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    t_start = time.perf_counter()
    mesh_path = _check_arguments(args)

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    V, F = mesh_io.read_mesh(mesh_path)
    timings["read"] = time.perf_counter() - t0
    n = V.shape[0]
    sources = None if args.source is None else np.asarray(args.source, dtype=np.int64)
    if sources is not None and sources.max() >= n:
        raise FmapHierError(f"--source {int(sources.max())} is out of range: the mesh has {n} "
                            f"vertices (valid indices 0..{n - 1})")
    coarse = 600 if args.coarse is None and args.proxy is None else args.coarse
    k = 100 if args.k is None else args.k

    proxy, fine_evals, fine_evecs, coarse, cost, k = _spectrum(args, mesh_path, V, F, coarse, k,
                                                               timings, err)

    t0 = time.perf_counter()
    values, times = _values(args, proxy, fine_evals, fine_evecs, sources)
    timings["evaluate"] = time.perf_counter() - t0

    show = args.show if args.show is not None else (
        values.shape[0] // 2 if args.kind == "hks" else 0)
    if show >= values.shape[0]:
        raise FmapHierError(f"--show {show}: there are only {values.shape[0]} rows of values")

    t0 = time.perf_counter()
    attrs = {"kind": args.kind, "n_vertices": np.int64(n), "coarse": np.int64(coarse),
             "cost": cost, "lift": args.lift if coarse else "none", "k": np.int64(k),
             "input_file": mesh_path.name}
    attrs.update({f"timing_{s}": np.float64(v) for s, v in timings.items()})
    write_values(args.output, values, sources=sources, times=times, attrs=attrs)
    if args.ply:
        write_colored_mesh(args.ply, V, F, scalar_colors(values[show]))
    if args.png:
        label = (f"HKS, t = {times[show]:.3g}" if args.kind == "hks"
                 else f"{args.kind} distance from vertex {int(sources[show])}")
        where = "on the mesh" if not coarse else f"on a {coarse}-vertex {cost} proxy"
        plot_scalar_field(V, F, values[show], args.png, title=f"{label} ({where})",
                          marks=None if sources is None else sources[show:show + 1],
                          up=args.up)
    timings["write"] = time.perf_counter() - t0
    timings["command"] = time.perf_counter() - t_start

    if not args.quiet:
        _print_summary(out, args, n, sources, times, coarse, cost, k, values, timings)
    return 0


def _check_arguments(args: argparse.Namespace) -> Path:
    """The input mesh's path, after the checks of the arguments that need no computation."""
    mesh_path = example_mesh_path() if args.mesh == "example" else Path(args.mesh)
    if not mesh_path.is_file():
        raise MeshError(f"input mesh not found: {str(mesh_path)!r}")
    for label, dest in (("output", args.output), ("--ply", args.ply), ("--png", args.png)):
        _check_dest(label, dest, mesh_path)
    dests = [Path(d).resolve() for d in (args.output, args.ply, args.png) if d]
    if len(set(dests)) != len(dests):
        raise StorageError("--output, --ply and --png must name different files")
    if args.kind == "hks":
        if args.source is not None:
            raise FmapHierError("--source is not used by --kind hks (the signature is computed "
                                "at every vertex); drop it")
    else:
        if args.source is None:
            raise FmapHierError(f"--kind {args.kind} needs --source VERTEX[,V2...]")
        if args.kind != "diffusion" and args.t is not None:
            raise FmapHierError(f"--t is a time; the {args.kind} distance has none")
        if args.kind == "diffusion" and args.t is not None and len(args.t) != 1:
            raise FmapHierError("--kind diffusion takes one time --t T")
    if args.proxy is not None and args.coarse is not None:
        raise FmapHierError("give --coarse M or --proxy FILE, not both")
    return mesh_path


def _spectrum(args: argparse.Namespace, mesh_path: Path, V: np.ndarray, F: np.ndarray,
              coarse: int, k: int, timings: dict[str, float], err: TextIO):
    """What the values are computed from: ``(proxy, fine_evals, fine_evecs, coarse, cost,
    k)``, the proxy's spectrum (:func:`~fmap_hier.proxy_distances.proxy_spectrum`; read with
    ``--proxy``, else simplified) or, with ``--coarse 0``, None and the mesh's eigenpairs."""
    n = V.shape[0]
    t0 = time.perf_counter()
    proxy = fine_evecs = None
    if args.proxy is not None:
        simp = _load_proxy(args.proxy, mesh_path, n)
        fine_evals = simp.fine_eigenvalues
        if args.k is None:
            k = simp.coarse_eigenvalues.size
        elif k > simp.n_coarse:
            raise FmapHierError(f"--k {k} is larger than the proxy of {args.proxy!r} "
                                f"({simp.n_coarse} vertices); lower --k")
        proxy = proxy_spectrum(simp, k=k, fine_vertices=V if args.lift == "barycentric"
                               else None)
        timings["proxy"] = time.perf_counter() - t0
        coarse, cost = simp.n_coarse, simp.cost
    elif coarse == 0:
        if k >= n:
            raise FmapHierError(f"--k {k} needs a mesh with more than {k} vertices (this one "
                                f"has {n})")
        Vu, _ = normalize_area(V, F)
        L, mass = laplacian_operators(Vu, F)
        fine_evals, fine_evecs = laplacian_eigenpairs(L, mass, k)
        timings["eigensolve"] = time.perf_counter() - t0
        cost = "none"
    else:
        if coarse >= n:
            raise FmapHierError(f"--coarse {coarse} is not below the mesh's {n} vertices; use "
                                "a smaller proxy, or --coarse 0 to compute on the mesh itself")
        if k > coarse:
            raise FmapHierError(f"--k {k} is larger than the proxy (--coarse {coarse}); lower "
                                "--k or raise --coarse")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SimplificationWarning)
            simp = simplify_mesh(V, F, coarse, cost=args.cost, k=k)
        for w in caught:
            if issubclass(w.category, SimplificationWarning):
                print(f"{PROG}: warning: {w.message}", file=err)
        fine_evals = simp.fine_eigenvalues
        timings["simplify"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        proxy = proxy_spectrum(simp, fine_vertices=V if args.lift == "barycentric" else None)
        timings["proxy"] = time.perf_counter() - t1
        coarse, cost = simp.n_coarse, simp.cost
    return proxy, fine_evals, fine_evecs, coarse, cost, k


def _values(args: argparse.Namespace, proxy, fine_evals: np.ndarray,
            fine_evecs: np.ndarray | None, sources: np.ndarray | None
            ) -> tuple[np.ndarray, np.ndarray | None]:
    """The values (one row per source or HKS time) and the times (None: the commute and
    biharmonic distances have none)."""
    if args.kind == "hks":
        times = np.asarray(args.t) if args.t is not None else hks_times(fine_evals, 5)
        if proxy is None:
            values = heat_kernel_signature(fine_evals, fine_evecs, times=times).T
        else:
            values = proxy_hks(proxy, times=times, lift=args.lift).T
    else:
        t = None
        if args.kind == "diffusion":
            t = args.t[0] if args.t is not None else default_diffusion_time(fine_evals)
        times = None if t is None else np.asarray([t])
        if proxy is None:
            values = spectral_distances(fine_evals, fine_evecs, sources, kind=args.kind, t=t)
        else:
            values = proxy_distances(proxy, sources, kind=args.kind, t=t,
                                     source_map=args.lift, lift=args.lift)
    return np.ascontiguousarray(values), times


def _print_summary(out: TextIO, args: argparse.Namespace, n: int, sources: np.ndarray | None,
                   times: np.ndarray | None, coarse: int, cost: str, k: int,
                   values: np.ndarray, timings: dict[str, float]) -> None:
    lines = [
        f"input:      {args.mesh} ({n} vertices)",
        f"computed:   {args.kind} " + (f"from {sources.size} source(s)" if sources is not None
                                       else f"at {times.size} time(s)")
        + (f", t = {', '.join(f'{x:.4g}' for x in times)}" if times is not None else ""),
        "where:      " + ("on the input mesh" if not coarse else
                          f"on a {coarse}-vertex {cost} proxy, lifted by {args.lift}"),
        f"eigenpairs: K = {k}",
        f"values:     {values.shape[0]} x {values.shape[1]}, range "
        f"[{values.min():.4g}, {values.max():.4g}]",
        f"output:     {args.output}" + "".join(f", {x}" for x in (args.ply, args.png) if x),
        "timings (s):",
    ]
    width = max(len(s) for s in timings)
    lines += [f"  {s:<{width}}  {fmt_seconds(v)}" for s, v in timings.items()]
    print("\n".join(lines), file=out)
