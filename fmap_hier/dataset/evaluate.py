"""The evaluation of a finished results folder (:func:`evaluate_results`, ``fmap-hier eval``):
every pair file scored against a ground truth, those without an evaluation evaluated now."""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fmap_hier.cache import load_shape
from fmap_hier.correspondence import Correspondence
from fmap_hier.dataset.executors import _progress
from fmap_hier.dataset.files import remove_stale_temporaries
from fmap_hier.dataset.pairs import _resolve_mesh
from fmap_hier.dataset.results import PairRow, _failure, orientation_fields
from fmap_hier.dataset.tasks import GT_MODES, _ground_truth_spec
from fmap_hier.errors import DatasetError
from fmap_hier.evaluation import evaluate_correspondence
from fmap_hier.shape import ShapeOptions, load_mesh, mesh_hash, shape_key
from simplify.errors import FmapHierError


def _source_mesh(corr, dataset: Path | None, cache_dir: Path | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The validated source mesh of a result: from the dataset (loaded as the run loaded it,
    repaired when it was, and checked against the stored hash), else from the shape cache;
    DatasetError when neither has it."""
    tried = []
    if dataset is not None:
        path = _resolve_mesh(dataset, corr.source_name)
        if path is not None:
            mesh = load_mesh(path, repair=corr.parameters.get("shape", {}).get("repair"))
            V, F = mesh.vertices, mesh.faces
            if mesh_hash(V, F) == corr.source_hash:
                return V, F
            tried.append(f"{path} differs from the mesh the result was computed on")
        else:
            tried.append(f"no {corr.source_name} mesh in {dataset}")
    if cache_dir is not None and cache_dir.is_dir():
        try:
            options = ShapeOptions(**corr.parameters["shape"])
        except (KeyError, TypeError, FmapHierError):
            options = None
        if options is not None:
            shape = load_shape(cache_dir, shape_key(corr.source_hash, options))
            if shape is not None:
                return shape.vertices, shape.faces
        tried.append(f"not in the shape cache {cache_dir}")
    raise DatasetError(f"cannot find the source mesh {corr.source_name!r} to evaluate: "
                       + "; ".join(tried or ["give --dataset or --cache-dir"]))


def evaluate_results(results_dir: str | os.PathLike[str], *, gt: str | None = None,
                     dataset_dir: str | os.PathLike[str] | None = None,
                     cache_dir: str | os.PathLike[str] | None = None, force: bool = False,
                     progress: bool = False) -> list[PairRow]:
    """Errors of every pair file in ``results_dir/pairs``, evaluating those that have none.

    With ``gt`` ("identity" or "vts", as in :func:`run_dataset`; "vts" needs ``dataset_dir``),
    a pair file without an evaluation (or with one against another truth, or every file with
    ``force``) is evaluated now and rewritten atomically; the source mesh comes from
    ``dataset_dir`` (checked against the stored hash) or else from the shape cache
    (``cache_dir``, default ``results_dir/cache``).

    Returns:
        One :class:`PairRow` per pair file (sorted by file name) with status "ok" (it had an
        evaluation), "evaluated" (evaluated now), "not-evaluated" (no ``gt``) or "failed".
    """
    results = Path(results_dir)
    pairs_dir = results / "pairs"
    if not pairs_dir.is_dir():
        raise DatasetError(f"{str(results)!r} is not a results folder of 'fmap-hier run' (no "
                           "pairs/ folder)")
    if gt is not None and gt not in GT_MODES:
        raise DatasetError(f"unknown ground truth {gt!r}; choose one of {GT_MODES}")
    dataset = None if dataset_dir is None else Path(dataset_dir)
    if gt == "vts" and dataset is None:
        raise DatasetError("--gt vts reads DATASET_DIR/corres/*.vts: give --dataset DATASET_DIR")
    if dataset is not None and not dataset.is_dir():
        raise DatasetError(f"dataset folder not found: {str(dataset)!r}")
    cache_path = Path(cache_dir) if cache_dir is not None else results / "cache"
    remove_stale_temporaries(pairs_dir)
    files = sorted(p for p in pairs_dir.glob("*.h5") if not p.name.startswith("."))
    rows: list[PairRow] = []
    with _progress(len(files), "eval", "pair", progress) as bar:
        for path in files:
            rel = str(path.relative_to(results))
            stem = path.stem
            source, _, target = stem.partition("__")
            t0 = time.perf_counter()
            try:
                corr = Correspondence.load(path)
                source, target = corr.source_name, corr.target_name
                stored_gt = corr.parameters.get("ground_truth")
                status = "ok"
                if gt is not None and (force or corr.evaluation is None or stored_gt != gt):
                    V_src, F_src = _source_mesh(corr, dataset, cache_path)
                    gt_arg, problem = _ground_truth_spec(gt, dataset or results, source, target,
                                                         V_src.shape[0], corr.n_target)
                    if problem:
                        raise DatasetError(problem)
                    corr = evaluate_correspondence(corr, V_src, F_src, gt_arg)
                    corr.timings["evaluate"] = time.perf_counter() - t0
                    corr = replace(corr, parameters={**corr.parameters, "ground_truth": gt})
                    corr.save(path)
                    status = "evaluated"
                elif corr.evaluation is None:
                    status = "not-evaluated"
                ev = corr.evaluation
                rows.append(PairRow(
                    source, target, status,
                    mean_geodesic_error=None if ev is None else ev.mean_geodesic_error,
                    mean_symmetric_geodesic_error=None if ev is None
                    else ev.mean_symmetric_geodesic_error, **orientation_fields(corr.orientation),
                    seconds=time.perf_counter() - t0, n_source=corr.n_source,
                    n_target=corr.n_target, result_file=rel))
            except Exception as exc:
                rows.append(PairRow(source, target, "failed", **_failure(exc),
                                    seconds=time.perf_counter() - t0, result_file=rel))
            bar.update()
    return rows
