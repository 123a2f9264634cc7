"""Per-shape preparation of the hierarchical pipeline, cached on disk.

:func:`prepare_shape` does everything that depends on one shape only: load and validate the
mesh (or repair it: ``repair``, :func:`load_mesh`), scale it to unit area, compute its K fine
eigenpairs, simplify it to a spectral proxy of ``coarse`` vertices (the reduced map C_{X,X̃},
the restriction P and the assignment come with it), the proxy's eigenpairs and the descriptors
that the proxy matching starts from. With
``coarse=0`` there is no proxy: the descriptors are the fine mesh's (direct matching, the
baseline).

The result is cached (:mod:`fmap_hier.cache`) under a key made of a content hash of (V, F) and
every parameter that changes the result, so a shape is prepared once and reused across pairs
and runs.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fmap_hier import cache as shape_cache
from fmap_hier.errors import InsufficientMemoryError
from fmap_hier.lift import restrict_fmap
from fmap_hier.memory import check_shape_memory
from fmap_hier.process_pool import LocalPool
from fmap_hier.shape_data import (  # noqa: F401  (re-exported: their historic home)
    FINE_INIT_K,
    FINE_INIT_THREADS,
    FINE_SAMPLES_COUNT,
    FINE_SAMPLES_DIM,
    FINE_SAMPLES_SEED,
    NO_PROXY,
    PIPELINE_VERSION,
    REPAIR,
    SHAPE_THREADS,
    SYMMETRY_K_INIT,
    PreparedShape,
    ShapeOptions,
)
from matching.api import initial_map_terms
from matching.descriptors import descriptors
from matching.fmap_terms import DescriptorTerms
from matching.spectrum import Spectrum, mesh_spectrum
from matching.symmetry import SelfSymmetry, self_symmetry, symmetry_starts
from matching.zoomout import farthest_point_sampling, voronoi_masses
from simplify import mesh_io  # its readers looked up at call time: tests stand in for them
from simplify.api import simplify_mesh
from simplify.errors import MeshError, SimplificationError
from simplify.operators import normalize_area, vertex_masses
from simplify.progress import stage
from simplify.repair import RepairOptions, RepairReport, repair_mesh
from simplify.result import Simplification
from simplify.threads import blas_threads
from simplify.validation import check_count, options_or_default, validate_mesh

__all__ = ["REPAIR", "LoadedMesh", "PreparedShape", "ShapeOptions", "load_mesh", "mesh_hash",
           "prepare_shape"]

def mesh_hash(V: np.ndarray, F: np.ndarray) -> str:
    """Hex SHA-256 of a mesh's content: shapes, float64 positions and int64 faces
    (little-endian, C order), so equal arrays hash equally whatever their dtype was."""
    V = np.ascontiguousarray(V, dtype="<f8")
    F = np.ascontiguousarray(F, dtype="<i8")
    h = hashlib.sha256()
    h.update(f"V{V.shape}F{F.shape}".encode())
    h.update(V.tobytes())
    h.update(F.tobytes())
    return h.hexdigest()


def shape_key(digest: str, options: ShapeOptions) -> str:
    """Cache key of a mesh hash and options (hex SHA-256, first 40 digits)."""
    payload = json.dumps({"mesh": digest, "options": options.as_dict(),
                          "pipeline_version": PIPELINE_VERSION}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:40]


@dataclass(frozen=True)
class LoadedMesh:
    """A mesh read from a file (or given as arrays), validated or repaired (:func:`load_mesh`).

    Attributes:
        vertices: (n, 3) float64 positions in the input's units.
        faces: (f, 3) int64 triangles of an oriented 2-manifold (``validate_mesh`` passes).
        label: the given name, else the file stem ("mesh" for arrays).
        report: what the repair changed (:class:`simplify.repair.RepairReport`), None when
            the mesh was not repaired.
        vertex_map: (n,) int64, the input's vertex of each vertex, when the repair renumbered
            the vertices (removed, merged or split some before others); None when every vertex
            i is input vertex i (the repair changed nothing, or removed only trailing ones).
        timings: wall seconds of "read" (with the validation) and, when repaired, "repair".
    """

    vertices: np.ndarray
    faces: np.ndarray
    label: str
    report: RepairReport | None = None
    vertex_map: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)


def load_mesh(source: Any, *, name: str | None = None, drop_unreferenced: bool = False,
              repair: bool | RepairOptions | None = None) -> LoadedMesh:
    """Read and validate a mesh, or repair it: the one entry of every mesh the pipeline, the
    dataset runs and the command line use.

    Args:
        source: a mesh file path (.obj, .off, .ply) or a (V, F) pair of arrays.
        name: label (default: the file stem, or "mesh").
        drop_unreferenced: without repair, remove vertices no face uses instead of rejecting
            the mesh.
        repair: None or False: the mesh must be valid; True (default options) or
            :class:`simplify.repair.RepairOptions`: :func:`simplify.repair.repair_mesh` it.

    Returns:
        :class:`LoadedMesh`.

    Raises:
        MeshError: missing, unreadable or invalid mesh; an invalid mesh that the repair would
            fix carries the fix :data:`REPAIR`, errors of a file name it.
    """
    t0 = time.perf_counter()
    options = RepairOptions.coerce(repair)
    path = None
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise MeshError(f"input mesh not found (or not a file): {str(path)!r}")
        label = name or path.stem
    else:
        try:
            V, F = source
        except (TypeError, ValueError):
            raise MeshError("a shape must be a mesh file path or a (V, F) pair of arrays, got "
                            f"{type(source).__name__}") from None
        label = name or "mesh"
    if options is None:
        try:
            if path is None:
                V, F = validate_mesh(V, F, drop_unreferenced=drop_unreferenced)
            else:
                V, F = mesh_io.read_mesh(path, drop_unreferenced=drop_unreferenced)
        except MeshError as exc:
            if exc.repairable:
                raise exc.with_fixes(REPAIR) from exc
            raise
        return LoadedMesh(V, F, label, timings={"read": time.perf_counter() - t0})
    if path is not None:
        V, F = mesh_io.read_mesh(path, validate=False)
    t_read, t0 = time.perf_counter() - t0, time.perf_counter()
    try:
        fixed = repair_mesh(V, F, **options.as_dict())
    except MeshError as exc:
        if path is None:
            raise
        raise exc.with_fixes(prefix=f"{path}: ") from exc
    vmap = fixed.vertex_map  # vertex i is still input vertex i unless some moved
    renumbered = not np.array_equal(vmap, np.arange(vmap.size))
    return LoadedMesh(fixed.V, fixed.F, label, report=fixed.report,
                      vertex_map=vmap if renumbered else None,
                      timings={"read": t_read, "repair": time.perf_counter() - t0})


def compute_shape(V: np.ndarray, F: np.ndarray, options: ShapeOptions, *, name: str,
                  digest: str | None = None, progress: bool = False) -> PreparedShape:
    """Run the per-shape stage on a validated mesh (no cache), on :data:`SHAPE_THREADS` BLAS
    threads."""
    with blas_threads(SHAPE_THREADS):
        return _compute_shape(V, F, options, name=name, digest=digest, progress=progress)


def _compute_shape(V: np.ndarray, F: np.ndarray, options: ShapeOptions, *, name: str,
                   digest: str | None, progress: bool) -> PreparedShape:
    digest = digest or mesh_hash(V, F)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    n = V.shape[0]
    if options.k >= n:
        raise SimplificationError(f"{name}: k = {options.k} eigenpairs needs more than "
                                  f"{options.k} vertices (the mesh has {n})")
    if options.coarse == 0:
        t0 = time.perf_counter()
        with stage(f"{name}: eigensolve ({n:,} vertices, k = {options.k})", progress):
            _, fine = mesh_spectrum(V, F, options.k)
        scale = float(normalize_area(V, F)[1])
        timings["eigensolve"] = time.perf_counter() - t0
        simp, coarse = None, None
        matched = fine
    else:
        if options.coarse >= n:
            raise SimplificationError(
                f"{name}: the proxy size {options.coarse} is not below the mesh's {n} "
                "vertices; ask for a smaller proxy", fixes=[NO_PROXY])
        # The lift and the fine point map need the input's own eigenpairs, also for meshes
        # that the simplifier pre-reduces (``fine_spectrum=True``).
        full = simplify_mesh(V, F, options.coarse, cost=options.cost, k=options.k,
                             mass_weight=options.mass_weight, schedule=options.schedule,
                             progress=progress,
                             fine_spectrum=True)
        scale = float(full.scale)
        fine = Spectrum(full.fine_eigenvalues, full.fine_eigenvectors,
                        vertex_masses(V * scale, F))
        cmass = vertex_masses(full.vertices * scale, full.faces)
        coarse = Spectrum(full.coarse_eigenvalues, full.coarse_eigenvectors, cmass)
        simp = _without_fine_basis(full)
        timings["eigensolve"] = full.timings.get("eigensolve", 0.0)
        for part in ("prereduce", "working_eigensolve"):  # meshes above 200K vertices
            if part in full.timings:
                timings[part] = full.timings[part]
        timings["simplify"] = full.timings.get("reduction", 0.0)
        timings["coarse_eigensolve"] = full.timings.get("coarse_eigensolve", 0.0)
        matched = coarse
    # descriptors, self-symmetry, ZoomOut samples and the initial map's terms
    with stage(f"{name}: shape terms", progress):
        t0 = time.perf_counter()
        descr = descriptors(matched.evals, matched.evecs, matched.mass, kind=options.descriptor,
                            n_descr=options.n_descr, subsample=options.descr_subsample)
        timings["descriptors"] = time.perf_counter() - t0
        samples = sample_masses = None
        if n > FINE_SAMPLES_COUNT and fine.evecs.shape[1] >= FINE_SAMPLES_DIM:
            t0 = time.perf_counter()
            samples = farthest_point_sampling(fine.evecs[:, :FINE_SAMPLES_DIM], FINE_SAMPLES_COUNT,
                                              seed=FINE_SAMPLES_SEED)
            sample_masses = voronoi_masses(fine.evecs[:, :FINE_SAMPLES_DIM], samples, fine.mass)
            timings["zoomout_samples"] = time.perf_counter() - t0
        terms = None
        if simp is not None and fine.evecs.shape[1] >= FINE_INIT_K:
            t0 = time.perf_counter()
            terms = initial_map_terms(V, F, fine, k_init=FINE_INIT_K, descriptor=options.descriptor,
                                      n_descr=options.n_descr, subsample=options.descr_subsample,
                                      threads=FINE_INIT_THREADS)
            timings["init_terms"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        symmetry = _self_symmetry(V, F, fine, simp, matched, descr, terms)
        timings["symmetry"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return PreparedShape(name=name, vertices=V, faces=F, mesh_hash=digest, options=options,
                         key=shape_key(digest, options), scale=scale, fine=fine,
                         simplification=simp, coarse=coarse, descriptors=descr,
                         timings=timings, from_cache=False, fine_samples=samples,
                         fine_sample_masses=sample_masses,
                         init_terms=terms, symmetry=symmetry)


def _self_symmetry(V: np.ndarray, F: np.ndarray, fine: Spectrum, simp: Simplification | None,
                   matched: Spectrum, descr: np.ndarray, terms: DescriptorTerms | None
                   ) -> SelfSymmetry | None:
    """The shape's self-symmetry on the mesh the pair stage matches (the proxy, else the fine
    mesh), refined there. With a proxy and the fine init's terms, its starts (the reversing fits
    and the parity starts) are made on the fine mesh and restricted to the proxy, as the pair's
    initial map is: on TOSCA-5K the proxy's own fits left a limb mapped onto itself on most
    shapes (docs/benchmarks.md)."""
    k_sym = min(SYMMETRY_K_INIT, matched.evals.size)
    Vm, Fm = (V, F) if simp is None else (simp.vertices, simp.faces)
    starts = None
    if simp is not None and terms is not None and terms.orientation is not None:
        # every parity split: the refinements run on the proxy, where each costs milliseconds
        starts = [restrict_fmap(C, simp.fmap, simp.fmap, size=(min(len(C), k_sym),) * 2)
                  for C in symmetry_starts(terms, fine.evals, fine.evecs, fine.mass,
                                           threads=FINE_INIT_THREADS)]
    return self_symmetry(Vm, Fm, matched.evals, matched.evecs, matched.mass, descr,
                         k_init=k_sym, threads=FINE_INIT_THREADS, starts=starts)


def _without_fine_basis(s: Simplification) -> Simplification:
    return replace(s, fine_eigenvectors=None)


def prepare_shape(
    source: Any,
    *,
    name: str | None = None,
    k: int = 100,
    coarse: int = 600,
    cost: str = "spectral",
    mass_weight: float | None = None,
    descriptor: str = "wks",
    cache: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
    drop_unreferenced: bool = False,
    repair: bool | RepairOptions | None = None,
    options: ShapeOptions | None = None,
    progress: bool = False,
) -> PreparedShape:
    """Prepare one shape for matching (module docstring), reading or filling the cache.

    Args:
        source: a mesh file path (.obj, .off, .ply) or a (V, F) pair of arrays.
        name: label stored with results (default: the file stem, or "mesh").
        k: fine eigenpairs K. coarse: proxy vertices (0: no proxy). cost, mass_weight: the
            simplifier's (``simplify.simplify_mesh``). descriptor: "wks" or "hks".
        cache: read and write the shape cache. cache_dir: its folder (default
            :func:`fmap_hier.cache.default_cache_dir`).
        drop_unreferenced: drop vertices no face uses instead of rejecting the mesh.
        repair: repair the mesh first (True, or :class:`simplify.repair.RepairOptions`)
            instead of rejecting an invalid one (:func:`load_mesh`; ``ShapeOptions.repair``).
        options: every per-shape option at once (:class:`ShapeOptions`, e.g. its ``n_descr``
            and ``descr_subsample``), instead of ``k`` … ``repair``, which must then be left
            at their defaults.
        progress: progress bar for the simplification.

    Returns:
        :class:`PreparedShape` (``from_cache`` tells whether it was read from the cache).

    Raises:
        MeshError: unreadable or invalid mesh. SimplificationError: bad options.
        StorageError: the cache folder cannot be written.
    """
    fields = {"k": k, "coarse": coarse, "cost": cost, "mass_weight": mass_weight,
              "descriptor": descriptor, "repair": repair}
    if options is None:
        options = ShapeOptions(**fields)
    else:
        options = options_or_default(options, ShapeOptions, "options")
        if fields != {f: getattr(ShapeOptions, f) for f in fields}:
            raise SimplificationError("the shape options are given twice: as a ShapeOptions and "
                                      "as separate keywords; give one or the other, not both")
    mesh = load_mesh(source, name=name, drop_unreferenced=drop_unreferenced,
                     repair=options.repair)
    return _prepare_loaded(mesh, mesh_hash(mesh.vertices, mesh.faces), options, cache=cache,
                           cache_dir=cache_dir, progress=progress)


def _with_load(shape: PreparedShape, mesh: LoadedMesh) -> PreparedShape:
    """``shape`` with what loading its input gave: the read (and repair) time, the repair's
    report and vertex map."""
    shape.timings.update(mesh.timings)
    return replace(shape, repair_report=mesh.report, vertex_map=mesh.vertex_map)


def _prepare_loaded(mesh: LoadedMesh, digest: str, options: ShapeOptions, *, cache: bool,
                    cache_dir: Any, progress: bool) -> PreparedShape:
    """:func:`prepare_shape` after the mesh was loaded (:func:`load_mesh`) and hashed."""

    def compute() -> PreparedShape:
        return compute_shape(mesh.vertices, mesh.faces, options, name=mesh.label,
                             digest=digest, progress=progress)

    if not cache:
        return _with_load(compute(), mesh)
    folder = shape_cache.resolve_cache_dir(cache_dir)
    key = shape_key(digest, options)
    found = shape_cache.load_shape(folder, key, name=mesh.label)
    if found is not None:
        return _with_load(found, mesh)
    with shape_cache.entry_lock(folder, key):
        found = shape_cache.load_shape(folder, key, name=mesh.label)  # another process made it
        if found is not None:
            return _with_load(found, mesh)
        shape = compute()
        shape_cache.save_shape(folder, shape)
    return _with_load(shape, mesh)


#: Smallest mesh for which :func:`prepare_shapes` uses worker processes: starting one costs
#: about 3 s (imports), more than a whole 3,000-vertex shape takes (measured on the demo pair:
#: 5.5 s in one process, 8.1 s with two workers).
PARALLEL_MIN_VERTICES = 10_000


def _prepare_task(spec: dict[str, Any]) -> dict[str, Any]:
    """One shape in a worker process (:class:`fmap_hier.process_pool.LocalPool` task), with
    the warnings it raised, to be raised again in the caller's process (where its filters and
    the command line's formatting apply)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # each shape's own, even where another shape warned
        for hidden in (DeprecationWarning, PendingDeprecationWarning):  # hidden by default
            warnings.filterwarnings("ignore", category=hidden)
        shape = _prepare_loaded(spec["mesh"], spec["digest"], spec["options"],
                                cache=spec["cache"], cache_dir=spec["cache_dir"],
                                progress=False)
    return {"shape": shape, "warnings": [(w.category, str(w.message)) for w in caught]}


def _worker_lost(spec: dict[str, Any], reason: str) -> dict[str, Any]:
    return {"lost": reason}


def _prepare_in_workers(todo: list, out: list, seconds: list[float], options: ShapeOptions,
                        jobs: int, cache: bool, cache_dir: Any, progress: bool) -> list:
    """Prepare the ``todo`` shapes (index, mesh, digest, load seconds) in ``jobs`` spawned
    workers, filling ``out`` and ``seconds``; returns the items left to prepare in this
    process when the pool broke (a worker died, or none could start: typically a script
    without an ``if __name__ == "__main__":`` guard, which spawned workers cannot import;
    warned): every shape not finished by then, as before the pool was shared."""
    t0 = time.perf_counter()
    specs = [{"mesh": mesh, "digest": digest, "options": options, "cache": cache,
              "cache_dir": cache_dir} for _, mesh, digest, _ in todo]
    pool = LocalPool(min(jobs, len(todo)), retry_alone=False)
    lost = []
    try:
        # the workers show no bars of their own (two processes would garble them)
        with stage(f"preparing {len(todo)} shapes in {min(jobs, len(todo))} workers",
                   progress):
            for j, result in pool.map_unordered(_prepare_task, specs, _worker_lost):
                if "lost" in result:
                    lost.append(todo[j])
                else:
                    out[todo[j][0]] = result["shape"]
                    for category, message in result["warnings"]:
                        warnings.warn(message, category, stacklevel=3)
    finally:
        pool.close()
    done = [item for item in todo if out[item[0]] is not None]
    share = (time.perf_counter() - t0) / max(len(done), 1)
    for i, *_, t_load in done:
        seconds[i] = t_load + share
    if lost:
        warnings.warn("worker processes could not start or died (guard the calling script "
                      "with `if __name__ == \"__main__\":`, or prepare with one job); "
                      f"preparing {len(lost)} shape(s) in this process", RuntimeWarning,
                      stacklevel=3)
    return sorted(lost, key=lambda item: item[0])


def prepare_shapes(sources: list[Any], *, names: list[str | None] | None = None,
                   options: ShapeOptions | None = None, jobs: int = 2, cache: bool = True,
                   cache_dir: str | os.PathLike[str] | None = None,
                   drop_unreferenced: bool = False,
                   progress: bool = False) -> tuple[list[PreparedShape], list[float]]:
    """:func:`prepare_shape` for several shapes (the same ``options``, the defaults when None:
    :class:`ShapeOptions`, taken whole); the ones missing from the
    cache are computed in ``jobs`` worker processes at once (each on one BLAS thread) when
    there are several and they have at least :data:`PARALLEL_MIN_VERTICES` vertices. Each mesh
    is loaded (validated or repaired) and hashed once, here.

    Returns:
        The shapes, and the wall seconds each took (its own preparation, or its share of the
        parallel batch).
    """
    names = list(names) if names is not None else [None] * len(sources)
    check_count("jobs", jobs)
    options = options_or_default(options, ShapeOptions, "options")
    folder = shape_cache.resolve_cache_dir(cache_dir) if cache else None
    out: list[PreparedShape | None] = [None] * len(sources)
    seconds = [0.0] * len(sources)
    todo = []
    for i, (src, name) in enumerate(zip(sources, names, strict=True)):
        t0 = time.perf_counter()
        mesh = load_mesh(src, name=name, drop_unreferenced=drop_unreferenced,
                         repair=options.repair)
        digest = mesh_hash(mesh.vertices, mesh.faces)
        if folder is not None:
            found = shape_cache.load_shape(folder, shape_key(digest, options), name=mesh.label)
            if found is not None:
                out[i] = _with_load(found, mesh)
                seconds[i] = time.perf_counter() - t0
                continue
        todo.append((i, mesh, digest, time.perf_counter() - t0))
    parallel = len(todo) > 1 and jobs > 1 and \
        min(item[1].vertices.shape[0] for item in todo) >= PARALLEL_MIN_VERTICES
    if todo:
        check_shape_memory([mesh.vertices.shape[0] for _, mesh, *_ in todo], options.k,
                           concurrent=min(jobs, len(todo)) if parallel else 1,
                           error=InsufficientMemoryError)
    if parallel:
        todo = _prepare_in_workers(todo, out, seconds, options, jobs, cache, cache_dir,
                                   progress)
    for i, mesh, digest, t_load in todo:
        t0 = time.perf_counter()
        out[i] = _prepare_loaded(mesh, digest, options, cache=cache, cache_dir=cache_dir,
                                 progress=progress)
        seconds[i] = t_load + time.perf_counter() - t0
    return out, seconds  # type: ignore[return-value]
