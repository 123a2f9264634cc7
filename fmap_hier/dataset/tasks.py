"""The task functions of a dataset run (module level, picklable arguments and results: they run in
workers)."""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

from fmap_hier.dataset.files import _existing_row, _is_current
from fmap_hier.dataset.results import _failure, _guarded, _warning_texts, orientation_fields
from fmap_hier.pair_options import PairOptions
from fmap_hier.pipeline import match_shapes
from fmap_hier.shape import load_mesh, mesh_hash, prepare_shape
from fmap_hier.storage import file_lock
from simplify.repair import RepairOptions
from simplify.threads import blas_threads


def _shape_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Prepare one shape into the cache; returns a small record (never the arrays)."""

    def work() -> dict[str, Any]:
        with blas_threads(1):
            shape = prepare_shape(spec["path"], name=spec["name"], cache=True,
                                  cache_dir=spec["cache_dir"], **spec["shape"])
        return {"name": spec["name"], "status": "cached" if shape.from_cache else "computed",
                "reason": "", "n_vertices": shape.n_vertices, "mesh_hash": shape.mesh_hash,
                "timings": dict(shape.timings)}

    return _guarded(work, {"name": spec["name"]})


def pair_task_spec(source: str, target: str, source_info: dict[str, Any],
                   target_info: dict[str, Any], *, out: Path, lock: Path,
                   shape: dict[str, Any], pair: dict[str, Any], expected: dict[str, Any],
                   gt: Any, gt_tag: str | None, collection: bool, cache_dir: Path,
                   results_dir: Path) -> dict[str, Any]:
    """The argument of :func:`_pair_task` (picklable): the pair's names, its shapes' ``path``,
    ``hash`` and ``n`` (as stage 0 read them), the result file and its lock, the shape and
    pair options with the file parameters they give, the ground truth (``gt``: the
    ``match_shapes`` argument, ``gt_tag``: the run's mode), whether the run has the collection
    stage, the cache and results folders."""
    return {"source": source, "target": target, "source_path": str(source_info["path"]),
            "target_path": str(target_info["path"]), "source_hash": source_info["hash"],
            "target_hash": target_info["hash"], "n_source": source_info["n"],
            "n_target": target_info["n"], "shape": shape, "pair": pair, "expected": expected,
            "gt": gt, "gt_tag": gt_tag, "out": str(out), "collection": collection,
            "lock": str(lock), "cache_dir": str(cache_dir), "results_dir": str(results_dir)}


def _pair_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Match one pair and write its result file; returns the summary row as a dict."""
    t0 = time.perf_counter()
    out = Path(spec["out"])
    row = {"source": spec["source"], "target": spec["target"], "n_source": spec["n_source"],
           "n_target": spec["n_target"]}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with file_lock(Path(spec["lock"])):
                if _is_current(out, spec["expected"], spec["source_hash"], spec["target_hash"],
                               spec["gt_tag"], spec["collection"]):
                    # another process wrote it meanwhile
                    existing = _existing_row(out, spec["source"], spec["target"],
                                             Path(spec["results_dir"]))
                    return {**existing.as_dict(), "warnings": _warning_texts(caught)}
                with blas_threads(1):
                    shapes = [prepare_shape(spec[f"{role}_path"], name=spec[role], cache=True,
                                            cache_dir=spec["cache_dir"], **spec["shape"])
                              for role in ("source", "target")]
                    corr = match_shapes(shapes[0], shapes[1], PairOptions(**spec["pair"]),
                                        gt=spec["gt"])
                corr = replace(corr, parameters={**corr.parameters,
                                                 "ground_truth": spec["gt_tag"]})
                corr.save(out)
        except Exception as exc:
            return {**row, "status": "failed", **_failure(exc),
                    "seconds": time.perf_counter() - t0, "warnings": _warning_texts(caught)}
    ev = corr.evaluation
    return {**row, "status": "ok", "reason": "",
            "mean_geodesic_error": None if ev is None else ev.mean_geodesic_error,
            "mean_symmetric_geodesic_error": None if ev is None
            else ev.mean_symmetric_geodesic_error, **orientation_fields(corr.orientation),
            "seconds": time.perf_counter() - t0, "n_source": corr.n_source,
            "n_target": corr.n_target, "result_file": str(out.relative_to(spec["results_dir"])),
            "warnings": _warning_texts(caught)}


#: Ground-truth modes of a dataset run (``--gt``): "identity" (vertex i ↔ i) or "vts" (TOSCA
#: layout, :func:`_ground_truth_spec`).
GT_MODES = ("identity", "vts")


def _ground_truth_spec(gt: str | None, dataset: Path, source: str, target: str,
                       n_source: int, n_target: int) -> tuple[Any, str | None]:
    """(the ``gt`` argument of match_shapes, or None) and a reason it cannot be used, or ""."""
    if gt is None:
        return None, ""
    if gt == "identity":
        if n_source != n_target:
            return None, (f"identity ground truth needs meshes of equal size ({source}: "
                          f"{n_source}, {target}: {n_target} vertices)")
        return "identity", ""
    corres = dataset / "corres"
    files = [corres / f"{source}.vts", corres / f"{target}.vts"]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        return None, "ground truth file(s) not found: " + ", ".join(missing)
    sym = corres / f"{source}.sym.vts"
    if sym.is_file():
        files.append(sym)
    return [str(f) for f in files], ""


def _read_and_hash(path: Path, repair: RepairOptions | None) -> tuple[int, str]:
    """Vertex count and hash of the mesh that a shape task prepares from ``path``."""
    mesh = load_mesh(path, repair=repair)
    return int(mesh.vertices.shape[0]), mesh_hash(mesh.vertices, mesh.faces)
