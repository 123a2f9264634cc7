"""The dataset run (:func:`run_dataset`): read and hash the meshes, the shape stage, the pair
stage, the collection stage, the summaries (the evaluation of a finished results folder:
:mod:`fmap_hier.dataset.evaluate`)."""

from __future__ import annotations

import os
import secrets
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from fmap_hier.cache import NO_CACHE, shape_path
from fmap_hier.collection import MAX_INTERMEDIATES, MIN_INTERMEDIATES
from fmap_hier.dataset.collection import COMPLETION_DIR, collection_stage
from fmap_hier.dataset.executors import _executor, _InProcess, _progress
from fmap_hier.dataset.files import _existing_row, _is_current, remove_stale_temporaries
from fmap_hier.dataset.pairs import (
    MESH_EXTENSIONS,
    _normalise_pairs,
    _resolve_mesh,
    pair_file_name,
)
from fmap_hier.dataset.results import (
    DatasetRun,
    PairRow,
    ShapeRow,
    _failure,
    _failures,
    _write_summaries,
)
from fmap_hier.dataset.tasks import (  # noqa: F401 - GT_MODES re-exported (public)
    GT_MODES,
    _ground_truth_spec,
    _pair_task,
    _read_and_hash,
    _shape_task,
    pair_task_spec,
)
from fmap_hier.errors import DatasetError
from fmap_hier.memory import check_shape_memory
from fmap_hier.pair_options import PairOptions
from fmap_hier.pair_records import pair_parameters
from fmap_hier.shape import ShapeOptions, shape_key
from simplify.errors import StorageError
from simplify.resources import peak_memory_mb
from simplify.validation import check_count, options_or_default


@dataclass(frozen=True)
class RunOptions:
    """How a dataset run is carried out (what each shape and pair computes is
    :class:`~fmap_hier.shape.ShapeOptions` / :class:`~fmap_hier.pipeline.PairOptions`).

    Attributes:
        jobs: local worker processes (1: everything in the calling process).
        scheduler: address ``tcp://HOST:PORT`` of a Dask scheduler to run the tasks on instead.
        cache: keep prepared shapes in ``cache_dir`` (False: a temporary folder in the results
            folder, deleted at the end). cache_dir: default ``RESULTS_DIR/cache``.
        collection: after the pairs, repair the maps that the run's other maps outvote
            (:mod:`fmap_hier.collection`).
        intermediates: with the collection, a pair with fewer intermediates than this (shapes
            matched to both of its shapes) gets extra matches first, each between one of its
            shapes and a shape the run pairs with the other (:func:`~fmap_hier.collection.
            completion_pairs`; kept in ``RESULTS_DIR/collection/``, reused by reruns, not in
            the summary). Two is the fewest the vote can use; non-isometric pairs (recorded
            in their pair files) get :data:`~fmap_hier.collection.MAX_INTERMEDIATES`, since
            their single maps, and so the compositions through them, are often wrong.
            0: only the listed pairs vote.
        progress: tqdm bars on stderr for each stage.
    """

    jobs: int = 2
    scheduler: str | None = None
    cache: bool = True
    cache_dir: str | os.PathLike[str] | None = None
    collection: bool = True
    intermediates: int = MIN_INTERMEDIATES
    progress: bool = True

    def __post_init__(self) -> None:
        check_count("jobs", self.jobs, error=DatasetError)
        check_count("intermediates", self.intermediates, 0, MAX_INTERMEDIATES,
                    error=DatasetError)
        for name in ("cache", "collection", "progress"):
            if not isinstance(getattr(self, name), bool):
                raise DatasetError(f"{name} must be True or False, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class _RunContext:
    """What the stages of one :func:`run_dataset` call read: its options and folders."""

    dataset: Path
    gt: str | None
    shape_opts: ShapeOptions
    pair_opts: PairOptions
    run: RunOptions
    results: Path
    pairs_dir: Path
    locks_dir: Path
    cache_path: Path
    temporary_cache: Path | None
    expected: dict[str, Any]
    shape_kwargs: dict[str, Any]

    @property
    def cleaned(self) -> list[Path]:
        """The folders whose stale temporary files the run removes, at its start and end."""
        return [self.results, self.pairs_dir, self.results / COMPLETION_DIR, self.cache_path]


def run_dataset(
    dataset_dir: str | os.PathLike[str],
    results_dir: str | os.PathLike[str],
    *,
    pairs: str | os.PathLike[str] | Sequence[tuple[str, str]] | None = None,
    all_pairs: bool = False,
    gt: str | None = None,
    shape: ShapeOptions | None = None,
    pair: PairOptions | None = None,
    run: RunOptions | None = None,
) -> DatasetRun:
    """Match the pairs of a dataset folder (module docstring: stages, files, guarantees).

    Args:
        dataset_dir: folder of meshes ``<name>.off|.obj|.ply`` (and ``corres/`` for ``gt="vts"``).
        results_dir: output folder (created): ``pairs/``, ``summary.csv``, ``summary.json`` and,
            by default, ``cache/``.
        pairs: a pairs file (:func:`read_pairs_file`) or a list of (source, target) names.
        all_pairs: instead, every unordered pair of the folder's meshes, (a, b) with a < b.
        gt: None, "identity" (vertex i ↔ i) or "vts" (TOSCA layout: ``corres/<name>.vts`` and,
            when present, the source's mirrored truth ``corres/<source>.sym.vts``).
        shape: per-shape options (:class:`~fmap_hier.shape.ShapeOptions`; with ``repair``
            every mesh is repaired before use, recorded in each pair file's parameters and in
            the cache key). pair: per-pair options (:class:`~fmap_hier.pipeline.PairOptions`;
            each task runs on one BLAS thread whatever its ``threads``). run: how the run is
            carried out (:class:`RunOptions`). The defaults when None: a run matches like
            ``fmap_hier.match``.

    Returns:
        :class:`DatasetRun`.

    Raises:
        DatasetError: missing dataset folder, bad pairs, bad option, unreachable scheduler.
        StorageError: the results folder cannot be written.
        Errors of single shapes or pairs are never raised: they fail their pairs.
    """
    t_start = time.perf_counter()
    ctx, pair_list, parameters = _start_run(dataset_dir, results_dir, pairs, all_pairs, gt,
                                            shape, pair, run)
    run, collection = ctx.run, ctx.run.collection
    stage_seconds: dict[str, float] = {}
    completion: list[tuple[str, str]] = []

    try:
        # --- stage 0: read + hash every named mesh; decide what is left to do -----------------
        t0 = time.perf_counter()
        names, info = _read_meshes(ctx, pair_list)
        rows, todo = _plan_pairs(ctx, pair_list, info)
        stage_seconds["read"] = time.perf_counter() - t0

        executor = _executor(run.jobs, run.scheduler) if todo or collection else _InProcess()
        try:
            # --- stage 1: shapes ----------------------------------------------------------
            t0 = time.perf_counter()
            shape_records = _shape_stage(ctx, todo, info, executor)
            stage_seconds["shapes"] = time.perf_counter() - t0

            # --- stage 2: pairs -----------------------------------------------------------
            t0 = time.perf_counter()
            _pair_stage(ctx, todo, shape_records, rows, executor)
            stage_seconds["pairs"] = time.perf_counter() - t0

            # --- stage 3: collection --------------------------------------------------------
            if collection:
                t0 = time.perf_counter()
                rows, completion = _collection_stage(ctx, rows, info, executor)
                stage_seconds["collection"] = time.perf_counter() - t0
        finally:
            executor.close()

        shape_rows = _shape_rows(names, info, shape_records)
    finally:
        if ctx.temporary_cache is not None:
            shutil.rmtree(ctx.temporary_cache, ignore_errors=True)

    return _finish_run(ctx, rows, shape_rows, t_start, stage_seconds, parameters, completion)


def _start_run(dataset_dir: str | os.PathLike[str], results_dir: str | os.PathLike[str],
               pairs: str | os.PathLike[str] | Sequence[tuple[str, str]] | None,
               all_pairs: bool, gt: str | None, shape: ShapeOptions | None,
               pair: PairOptions | None, run: RunOptions | None
               ) -> tuple[_RunContext, list[tuple[str, str]], dict[str, Any]]:
    """The checks and set-up of :func:`run_dataset` (its arguments): its context, the pair
    list and the summary's ``parameters``; the folders made and their stale temporaries
    removed."""
    dataset = Path(dataset_dir)
    if not dataset.is_dir():
        raise DatasetError(f"dataset folder not found: {str(dataset)!r}")
    if gt is not None and gt not in GT_MODES:
        raise DatasetError(f"unknown ground truth {gt!r}; choose one of {GT_MODES} (or none)")
    shape_opts = options_or_default(shape, ShapeOptions, "shape", error=DatasetError)
    pair_opts = replace(options_or_default(pair, PairOptions, "pair", error=DatasetError),
                        threads=1)
    run = options_or_default(run, RunOptions, "run", error=DatasetError)
    pair_list = _normalise_pairs(pairs, all_pairs, dataset)

    results, temporary_cache, cache_path = _results_folders(Path(results_dir), run)
    ctx = _RunContext(dataset, gt, shape_opts, pair_opts, run, results, results / "pairs",
                      results / ".locks", cache_path, temporary_cache,
                      expected=pair_parameters(shape_opts, pair_opts),
                      shape_kwargs={"options": shape_opts})  # prepare_shape's keywords (tasks)
    for folder in ctx.cleaned:
        remove_stale_temporaries(folder)

    collection = run.collection
    parameters = {"dataset_dir": str(dataset.resolve()), "gt": gt, "jobs": run.jobs,
                  "scheduler": run.scheduler, "shape": shape_opts.as_dict(),
                  "pair": asdict(pair_opts), "collection": collection,
                  "intermediates": run.intermediates if collection else 0}
    return ctx, pair_list, parameters


def _finish_run(ctx: _RunContext, rows: list[PairRow | None], shape_rows: list[ShapeRow],
                t_start: float, stage_seconds: dict[str, float], parameters: dict[str, Any],
                completion: list[tuple[str, str]]) -> DatasetRun:
    """The run's :class:`DatasetRun` (started at ``t_start``), its summaries written and the
    temporary files left in its folders removed."""
    results, temporary_cache, cache_path = ctx.results, ctx.temporary_cache, ctx.cache_path
    run = DatasetRun(pairs=[r for r in rows if r is not None], shapes=shape_rows,
                     seconds=time.perf_counter() - t_start, stage_seconds=stage_seconds,
                     results_dir=results, cache_dir=None if temporary_cache else cache_path,
                     summary_csv=results / "summary.csv", summary_json=results / "summary.json",
                     parameters=parameters, completion_pairs=completion,
                     peak_memory_mb=peak_memory_mb())
    _write_summaries(run)
    for folder in ctx.cleaned:
        if folder.is_dir():
            remove_stale_temporaries(folder, include_own=True)
    return run


def _results_folders(results: Path, run: RunOptions) -> tuple[Path, Path | None, Path]:
    """Create the results folder (``pairs/``, ``.locks/``) and the shape cache's; returns
    ``(results folder, resolved; the temporary cache folder or None; the cache folder)``."""
    pairs_dir, locks_dir = results / "pairs", results / ".locks"
    try:
        for folder in (results, pairs_dir, locks_dir):
            folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot create the results folder {str(results)!r}: {exc}") from exc
    results = results.resolve()
    temporary_cache = None
    if not run.cache:
        temporary_cache = results / f".tmp-cache-{os.getpid()}-{secrets.token_hex(4)}"
        temporary_cache.mkdir()
        cache_path = temporary_cache
    else:
        cache_dir = run.cache_dir
        cache_path = Path(cache_dir).resolve() if cache_dir is not None else results / "cache"
        try:
            cache_path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"cannot create the cache folder {str(cache_path)!r}: {exc}",
                               fixes=[NO_CACHE]) from exc
    return results, temporary_cache, cache_path


def _read_meshes(ctx: _RunContext, pair_list: list[tuple[str, str]]
                 ) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """Stage 0, first part: the names of the run's meshes (first use order) and, per name, its
    ``path`` and either ``n`` and ``hash`` or the ``reason`` (and fixes) it cannot be read."""
    names = list(dict.fromkeys(name for pair in pair_list for name in pair))
    info: dict[str, dict[str, Any]] = {}
    with _progress(len(names), "read", "mesh", ctx.run.progress) as bar:
        for name in names:
            path = _resolve_mesh(ctx.dataset, name)
            entry: dict[str, Any] = {"path": path}
            if path is None:
                entry["reason"] = (f"no mesh file {name}{{{','.join(MESH_EXTENSIONS)}}} in "
                                   f"{ctx.dataset}")
            else:
                try:
                    entry["n"], entry["hash"] = _read_and_hash(path, ctx.shape_opts.repair)
                except Exception as exc:
                    entry.update(_failure(exc))
            info[name] = entry
            bar.update()
    return names, info


def _plan_pairs(ctx: _RunContext, pair_list: list[tuple[str, str]],
                info: dict[str, dict[str, Any]]
                ) -> tuple[list[PairRow | None], list[tuple[int, dict[str, Any]]]]:
    """Stage 0, second part: the row of each pair that is decided already (failed mesh or
    ground truth, current pair file), None for the others, and the others' pair task specs
    (with their index in ``pair_list``)."""
    gt, collection, results = ctx.gt, ctx.run.collection, ctx.results
    rows: list[PairRow | None] = [None] * len(pair_list)
    todo: list[tuple[int, dict[str, Any]]] = []
    for i, (a, b) in enumerate(pair_list):
        ia, ib = info[a], info[b]
        bad = [(f"{role} {name}", e) for role, name, e in
               (("source", a, ia), ("target", b, ib)) if "reason" in e]
        if bad:
            rows[i] = PairRow(a, b, "failed", **_failures(bad),
                              n_source=ia.get("n"), n_target=ib.get("n"))
            continue
        out = ctx.pairs_dir / pair_file_name(a, b)
        gt_tag = gt
        if _is_current(out, ctx.expected, ia["hash"], ib["hash"], gt_tag, collection):
            try:
                rows[i] = _existing_row(out, a, b, results)
                continue
            except (OSError, KeyError, ValueError):
                pass  # unreadable after all: redo it
        gt_arg, problem = _ground_truth_spec(gt, ctx.dataset, a, b, ia["n"], ib["n"])
        if problem:
            rows[i] = PairRow(a, b, "failed", reason=problem, n_source=ia["n"],
                              n_target=ib["n"])
            continue
        todo.append((i, pair_task_spec(
            a, b, ia, ib, out=out, lock=ctx.locks_dir / f"{pair_file_name(a, b)[:-3]}.lock",
            shape=ctx.shape_kwargs, pair=asdict(ctx.pair_opts), expected=ctx.expected,
            gt=gt_arg, gt_tag=gt_tag, collection=collection, cache_dir=ctx.cache_path,
            results_dir=results)))
    return rows, todo


def _shape_fail(spec: dict[str, Any], reason: str) -> dict[str, Any]:
    return {"name": spec["name"], "status": "failed", "reason": reason,
            "seconds": 0.0, "warnings": []}


def _shape_stage(ctx: _RunContext, todo: list[tuple[int, dict[str, Any]]],
                 info: dict[str, dict[str, Any]], executor: Any) -> dict[str, dict[str, Any]]:
    """Stage 1: prepare (or read from the cache) the shapes of the pairs to do; their records
    by name."""
    shape_opts, cache_path, jobs = ctx.shape_opts, ctx.cache_path, ctx.run.jobs
    needed = list(dict.fromkeys(n for _, s in todo for n in (s["source"], s["target"])))
    if ctx.run.scheduler is None:
        # shapes without a cache file are prepared `jobs` at a time on this machine
        uncached = [info[n]["n"] for n in needed if not shape_path(
            cache_path, shape_key(info[n]["hash"], shape_opts)).is_file()]
        if uncached:
            check_shape_memory(uncached, shape_opts.k, concurrent=jobs,
                               error=DatasetError)
    shape_specs = [{"name": n, "path": str(info[n]["path"]), "shape": ctx.shape_kwargs,
                    "cache_dir": str(cache_path)} for n in needed]
    shape_records: dict[str, dict[str, Any]] = {}
    with _progress(len(shape_specs), "shapes", "shape", ctx.run.progress) as bar:
        for i, rec in executor.map_unordered(_shape_task, shape_specs, _shape_fail):
            shape_records[shape_specs[i]["name"]] = rec
            bar.update()
    return shape_records


def _pair_fail(spec: dict[str, Any], reason: str) -> dict[str, Any]:
    return {"source": spec["source"], "target": spec["target"], "status": "failed",
            "reason": reason, "n_source": spec["n_source"],
            "n_target": spec["n_target"]}


def _pair_stage(ctx: _RunContext, todo: list[tuple[int, dict[str, Any]]],
                shape_records: dict[str, dict[str, Any]], rows: list[PairRow | None],
                executor: Any) -> None:
    """Stage 2: match the pairs to do whose shapes were prepared, filling their ``rows`` (and
    those of the pairs whose shapes failed)."""
    specs = []
    for i, spec in todo:
        a, b = spec["source"], spec["target"]
        bad = [(f"{role} {name}", shape_records[name])
               for role, name in (("source", a), ("target", b))
               if shape_records[name]["status"] == "failed"]
        if bad:
            rows[i] = PairRow(a, b, "failed", **_failures(bad),
                              n_source=spec["n_source"], n_target=spec["n_target"])
        else:
            specs.append((i, spec))
    with _progress(len(specs), "pairs", "pair", ctx.run.progress) as bar:
        for j, rec in executor.map_unordered(_pair_task, [s for _, s in specs],
                                             _pair_fail):
            rec = {key: rec[key] for key in rec if key != "flipped"}
            rec["warnings"] = tuple(rec.get("warnings", ()))
            rows[specs[j][0]] = PairRow(**rec)
            bar.update()


def _collection_stage(ctx: _RunContext, rows: list[PairRow | None],
                      info: dict[str, dict[str, Any]], executor: Any
                      ) -> tuple[list[PairRow | None], list[tuple[str, str]]]:
    """Stage 3: :func:`fmap_hier.dataset.collection.collection_stage` with the run's
    settings."""
    run = ctx.run
    return collection_stage(rows, {
        "info": info, "repair": ctx.shape_opts.repair, "shape": ctx.shape_kwargs,
        "pair": asdict(ctx.pair_opts), "expected": ctx.expected, "gt": ctx.gt,
        "dataset": ctx.dataset, "results": ctx.results, "cache_dir": ctx.cache_path,
        "locks_dir": ctx.locks_dir, "intermediates": run.intermediates},
        executor, run.progress)


def _shape_rows(names: list[str], info: dict[str, dict[str, Any]],
                shape_records: dict[str, dict[str, Any]]) -> list[ShapeRow]:
    """The summary's row of each mesh: unreadable, not needed (every pair of it was decided
    in stage 0) or as stage 1 prepared it."""
    shape_rows = []
    for name in names:
        e, rec = info[name], shape_records.get(name)
        if "reason" in e:
            shape_rows.append(ShapeRow(name, str(e["path"] or ""), "failed", e["reason"],
                                       fixes=tuple(e.get("fixes", ()))))
        elif rec is None:
            shape_rows.append(ShapeRow(name, str(e["path"]), "not-needed",
                                       n_vertices=e["n"], mesh_hash=e["hash"]))
        else:
            shape_rows.append(ShapeRow(
                name, str(e["path"]), rec["status"], rec["reason"], rec["seconds"],
                rec.get("n_vertices", e["n"]), rec.get("mesh_hash", e["hash"]),
                rec.get("timings", {}), tuple(rec.get("warnings", ())),
                tuple(rec.get("fixes", ()))))
    return shape_rows
