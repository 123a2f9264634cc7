"""The collection stage of a dataset run (:func:`fmap_hier.dataset.run_dataset`, stage 3).

After the pair stage, the maps of the run vote on each other (:mod:`fmap_hier.collection`):
the stage reads every pair's point map and the meshes, has the run's executor refine the
composed maps that the collection prefers (:func:`_candidate_task`: like a pair task, from
the composition as initial map, without evaluation, into a temporary file beside the pair
file), and puts each chosen alternative in place of the pair's file (:func:`_promote_task`:
evaluated against the run's ground truth, the choice recorded in its ``collection`` attribute
and ``parameters["collection"]``, written atomically under the pair's lock). Candidates that
were not chosen are deleted; a killed run leaves only temporaries, which the next run removes.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fmap_hier.collection import (
    MAX_INTERMEDIATES,
    CollectionChoice,
    collection_repair,
    completion_pairs,
    voted_pairs,
)
from fmap_hier.correspondence import Correspondence
from fmap_hier.dataset.executors import _progress
from fmap_hier.dataset.files import _is_current
from fmap_hier.dataset.pairs import pair_file_name
from fmap_hier.dataset.results import _guarded, orientation_fields
from fmap_hier.dataset.tasks import _ground_truth_spec, _pair_task, pair_task_spec
from fmap_hier.evaluation import evaluate_correspondence
from fmap_hier.pair_options import PairOptions
from fmap_hier.pipeline import match_shapes
from fmap_hier.shape import load_mesh, prepare_shape
from fmap_hier.storage import attr_text, file_lock
from simplify.atomic import temporary_name
from simplify.threads import blas_threads

__all__ = ["COMPLETION_DIR", "collection_stage"]

#: Folder of the results folder that keeps the extra pairs matched for the vote
#: (:func:`fmap_hier.collection.completion_pairs`), in the pair file format, not evaluated.
COMPLETION_DIR = "collection"


def _candidate_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Refine one composed initial map into a candidate file; returns its point map."""

    def work() -> dict[str, Any]:
        with blas_threads(1):
            x, y = (prepare_shape(spec[f"{role}_path"], name=spec[role], cache=True,
                                  cache_dir=spec["cache_dir"], **spec["shape"])
                    for role in ("source", "target"))
            corr = match_shapes(x, y, PairOptions(**spec["pair"]),
                                initial_map=spec["initial_map"])
        corr.save(spec["out"])
        return {"status": "ok", "p2p": corr.p2p}

    return _guarded(work, {})


def _promote_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Evaluate a chosen candidate and put it in place of the pair file; returns its row."""

    def work() -> dict[str, Any]:
        corr = Correspondence.load(spec["candidate"])
        if spec["gt"] is not None:
            t0 = time.perf_counter()
            mesh = load_mesh(spec["source_path"], repair=spec["repair"])
            with blas_threads(1):
                corr = evaluate_correspondence(corr, mesh.vertices, mesh.faces, spec["gt"])
            corr.timings["evaluate"] = time.perf_counter() - t0
        corr = replace(corr, collection=spec["record"], parameters={
            **corr.parameters, "ground_truth": spec["gt_tag"], "collection": True})
        with file_lock(Path(spec["lock"])):
            corr.save(spec["out"])
        ev = corr.evaluation
        return {"status": "ok",
                "mean_geodesic_error": None if ev is None else ev.mean_geodesic_error,
                "mean_symmetric_geodesic_error": None if ev is None
                else ev.mean_symmetric_geodesic_error, **orientation_fields(corr.orientation)}

    try:
        return _guarded(work, {})
    finally:
        Path(spec["candidate"]).unlink(missing_ok=True)


def _read_pair(path: Path) -> tuple[np.ndarray, bool] | None:
    """A pair file's point map and whether it says its pair was matched as non-isometric
    (False when it does not say), or None when the map cannot be read."""
    try:
        with h5py.File(path, "r") as fh:
            p2p = fh["p2p"][()].astype(np.int64)
            record = fh.attrs.get("isometry")
    except (OSError, KeyError, ValueError):
        return None
    return p2p, _says_nonisometric(record)


def _read_map(path: Path) -> np.ndarray | None:
    read = _read_pair(path)
    return None if read is None else read[0]


def _says_nonisometric(record: Any) -> bool:
    try:
        return json.loads(attr_text(record)).get("kind") == "non-isometric"
    except (ValueError, TypeError, AttributeError):
        return False


def _fail(spec: dict[str, Any], reason: str) -> dict[str, Any]:
    return {"status": "failed", "reason": reason, "seconds": 0.0}


def _completion(maps: dict, nonisometric: set, run: dict[str, Any], executor: Any,
                progress: bool) -> dict[tuple[str, str], np.ndarray]:
    """The maps of the extra pairs that complete the intermediates of the pairs of ``maps``
    (those in ``nonisometric`` were matched as such): read from ``RESULTS_DIR/collection/``
    when current, else matched now (the pair task, no evaluation). Extra pairs that fail are
    left out."""
    results: Path = run["results"]
    info = run["info"]
    folder = results / COMPLETION_DIR
    found: dict[tuple[str, str], np.ndarray] = {}
    specs = []
    # Non-isometric pairs' own maps are often wrong, and every composition through another
    # such map carries its error: their vote needs as many intermediates as a pair uses.
    want = {p: MAX_INTERMEDIATES if p in nonisometric else run["intermediates"] for p in maps}
    for a, b in completion_pairs(list(maps), want=want):
        ia, ib = info[a], info[b]
        out = folder / pair_file_name(a, b)
        if _is_current(out, run["expected"], ia["hash"], ib["hash"], None, False) \
                and (m := _read_map(out)) is not None:
            found[(a, b)] = m
            continue
        specs.append(pair_task_spec(
            a, b, ia, ib, out=out,
            lock=run["locks_dir"] / f"{COMPLETION_DIR}-{pair_file_name(a, b)[:-3]}.lock",
            shape=run["shape"], pair=run["pair"], expected=run["expected"], gt=None,
            gt_tag=None, collection=False, cache_dir=run["cache_dir"], results_dir=results))
    if specs:
        folder.mkdir(exist_ok=True)
    with _progress(len(specs), "completion", "pair", progress) as bar:
        for j, rec in executor.map_unordered(_pair_task, specs, _fail):
            if rec["status"] == "ok":
                m = _read_map(Path(specs[j]["out"]))
                if m is not None:
                    found[(specs[j]["source"], specs[j]["target"])] = m
            bar.update()
    return found


def collection_stage(rows: list, run: dict[str, Any], executor: Any, progress: bool
                     ) -> tuple[list, list[tuple[str, str]]]:
    """Stage 3 of a dataset run: ``rows`` (the run's :class:`~fmap_hier.dataset.PairRow`
    list, None for none) after the collection's repairs (module docstring), and the extra pairs
    that took part in the vote (:func:`_completion`).

    ``run`` carries the run's settings: ``info`` (per shape: ``path``, ``hash``, ``n``),
    ``repair``, ``shape`` (prepare_shape keywords), ``pair`` (PairOptions fields),
    ``expected`` (their pair file parameters), ``gt``, ``dataset``, ``results``,
    ``cache_dir``, ``locks_dir``, ``intermediates``.
    """
    results: Path = run["results"]
    done = {(r.source, r.target): i for i, r in enumerate(rows)
            if r is not None and r.status in ("ok", "skipped-existing")}
    read = {p: r for p, i in done.items()
            if (r := _read_pair(results / rows[i].result_file)) is not None}
    maps = {p: p2p for p, (p2p, _) in read.items()}
    nonisometric = {p for p, (_, flag) in read.items() if flag}
    extra = (_completion(maps, nonisometric, run, executor, progress)
             if run["intermediates"] else {})
    maps.update(extra)
    if not voted_pairs(list(maps)):
        return rows, list(extra)
    info = run["info"]
    meshes = {}
    for name in {n for p in maps for n in p}:
        mesh = load_mesh(info[name]["path"], repair=run["repair"])
        meshes[name] = (mesh.vertices, mesh.faces)
    files: dict[tuple[str, str], list[Path]] = {}
    cost = dict.fromkeys(maps, 0.0)  # seconds of each pair's candidates

    def refine(requests):
        specs = []
        for a, b, init in requests:
            out = temporary_name(results / "pairs" / pair_file_name(a, b))
            specs.append({"source": a, "target": b, "source_path": str(info[a]["path"]),
                          "target_path": str(info[b]["path"]), "shape": run["shape"],
                          "pair": run["pair"], "cache_dir": str(run["cache_dir"]),
                          "initial_map": init, "out": str(out)})
        refined: list[np.ndarray | None] = [None] * len(specs)
        with _progress(len(specs), "collection", "pair", progress) as bar:
            for j, rec in executor.map_unordered(_candidate_task, specs, _fail):
                if rec["status"] == "ok":
                    refined[j] = rec["p2p"]
                cost[requests[j][:2]] += rec["seconds"]
                bar.update()
        for (a, b, _), spec, p2p in zip(requests, specs, refined, strict=True):
            if p2p is not None:
                files.setdefault((a, b), []).append(Path(spec["out"]))
        return refined

    try:
        _, choices = collection_repair(maps, meshes, refine)
        _keep_choices(rows, done, choices, files, cost, run, executor)
    finally:
        # the promote tasks deleted the chosen candidates; every other one goes now
        for paths in files.values():
            for path in paths:
                path.unlink(missing_ok=True)
    return rows, list(extra)


def _keep_choices(rows: list, done: dict[tuple[str, str], int],
                  choices: dict[tuple[str, str], CollectionChoice],
                  files: dict[tuple[str, str], list[Path]], cost: dict[tuple[str, str], float],
                  run: dict[str, Any], executor: Any) -> None:
    """Record the collection's choice in the ``rows`` of the run's pairs (``done``: their
    index), and put each chosen candidate (of ``files``) in place of its pair file."""
    results, info = run["results"], run["info"]
    promote, targets = [], []
    for p, choice in choices.items():
        if p not in done:
            continue  # an extra pair: it voted, and its choice is not kept
        row = rows[done[p]]
        rows[done[p]] = row = replace(row, collection=row.collection or "kept",
                                      seconds=row.seconds + cost[p])
        if not choice.replaced:
            continue
        a, b = p
        gt_arg, _ = _ground_truth_spec(run["gt"], run["dataset"], a, b, row.n_source,
                                       row.n_target)
        name = pair_file_name(a, b)
        promote.append({"candidate": str(files[p][choice.candidate - 1]),
                        "out": str(results / "pairs" / name), "gt": gt_arg,
                        "gt_tag": run["gt"], "source_path": str(info[a]["path"]),
                        "repair": run["repair"], "record": choice.as_record(),
                        "lock": str(run["locks_dir"] / f"{name[:-3]}.lock")})
        targets.append(done[p])
    for j, rec in executor.map_unordered(_promote_task, promote, _fail):
        row = rows[targets[j]]
        if rec["status"] == "ok":
            fields = {k: rec[k] for k in ("mean_geodesic_error", "orientation_score",
                                          "mean_symmetric_geodesic_error", "suspect")}
            rows[targets[j]] = replace(row, status="ok", collection="replaced",
                                       seconds=row.seconds + rec["seconds"], **fields)
        else:
            rows[targets[j]] = replace(row, warnings=(
                *row.warnings, f"collection: the chosen map was not saved: {rec['reason']}"))
