"""Dataset runs: match many pairs of shapes of one folder, resumably and crash-safely.

:func:`run_dataset` runs the hierarchical pipeline over a list of pairs in three stages:

0. **read** (in the calling process): every mesh a pair needs is read, validated (or repaired,
   with ``repair``: :func:`fmap_hier.shape.load_mesh`) and hashed
   (:func:`fmap_hier.shape.mesh_hash`). A pair whose result file already exists with the same
   parameters and the same two mesh hashes is *skipped* (``skipped-existing``), so a rerun only
   does what is missing. A mesh that cannot be read fails its own pairs, with the reason.
1. **shapes** (parallel tasks): every shape a remaining pair needs is prepared once
   (:func:`fmap_hier.shape.prepare_shape`). The shape cache is the hand-off to the next stage:
   tasks return only a small record, never the arrays. It defaults to ``RESULTS_DIR/cache`` so
   a results folder is self-contained (give ``cache_dir`` to share a cache between runs;
   ``cache=False`` uses a private temporary folder inside the results folder, deleted at the
   end).
2. **pairs** (parallel tasks): each pair loads its two shapes from the cache, is matched
   (:func:`fmap_hier.pipeline.match_shapes`), optionally evaluated against ground truth, and
   written to ``RESULTS_DIR/pairs/<source>__<target>.h5``
   (:class:`~fmap_hier.correspondence.Correspondence` layout).

Finally ``RESULTS_DIR/summary.csv`` and ``summary.json`` (one row per pair, see
:data:`SUMMARY_FIELDS`) are written.

Workers: ``jobs`` local processes (``concurrent.futures.ProcessPoolExecutor`` with the *spawn*
start method: numba and BLAS thread pools do not survive ``fork``; each worker is limited to
one BLAS thread and dies with its parent), ``jobs=1`` runs every task in the calling process,
and ``scheduler="tcp://HOST:PORT"`` submits the same task functions to a Dask distributed
cluster (the dataset, results and cache folders must then be visible to every worker at the
same paths).

Guarantees
    * Every file is written atomically (temporary name in the same folder, then
      :func:`os.replace`): a pair file, a cache file and the summary are complete or absent.
      Temporary files of processes that were killed (SIGKILL leaves them behind) are deleted
      at the start and at the end of the next run (those of processes still alive are kept).
    * No two processes write the same pair file: a pair is computed under an exclusive
      ``flock`` of ``RESULTS_DIR/.locks/<source>__<target>.lock`` and skipped if it is already
      there once the lock is held; shapes likewise (:mod:`fmap_hier.cache`). Lock files are
      empty and stay (they are not data).
    * Deterministic: every task uses one BLAS thread and seeded starts, so identical inputs and
      parameters give bit-identical result arrays whatever the worker count or executor
      (timings differ, of course).
    * One bad mesh, or any error of one pair, fails that pair (status ``failed`` and the
      reason in the summary, with the options that would avoid it: ``PairRow.fixes``); the run
      goes on. A local worker process that dies (killed, out of memory, a crash) breaks the
      pool: it is restarted, the tasks it was running are rerun one at a time to find the one
      that kills its worker, which fails after :data:`MAX_ATTEMPTS` deaths; the others are
      done normally.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import secrets
import shutil
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from fmap_hier.cache import NO_CACHE
from fmap_hier.errors import DatasetError
from fmap_hier.pipeline import PairOptions, pair_parameters
from fmap_hier.shape import ShapeOptions
from fmap_hier.storage import attr_text, file_lock, write_text_atomic
from simplify.errors import Fix, FmapHierError, StorageError, describe_fixes, python_spelling
from simplify.repair import RepairOptions
from simplify.validation import check_count

__all__ = [
    "DatasetError",
    "DatasetRun",
    "PairRow",
    "ShapeRow",
    "evaluate_results",
    "find_meshes",
    "pair_file_name",
    "read_pairs_file",
    "remove_stale_temporaries",
    "run_dataset",
]

#: Mesh file extensions looked up for a name, in this order (the first that exists is used).
MESH_EXTENSIONS = (".off", ".obj", ".ply")
#: Ground-truth modes of a dataset run.
GT_MODES = ("identity", "vts")
#: Columns of ``summary.csv`` (and keys of each pair of ``summary.json``).
SUMMARY_FIELDS = ("source", "target", "status", "reason", "mean_geodesic_error",
                  "mean_symmetric_geodesic_error", "orientation_score", "suspect", "collection",
                  "seconds", "n_source", "n_target", "result_file")
#: A pair counts as *flipped* (matched to the mirror image) when its direct mean error exceeds
#: this many times its symmetric mean error.
FLIP_RATIO = 2.0
#: Times a task is submitted again after its local worker process died.
MAX_ATTEMPTS = 3
SUMMARY_FORMAT = "fmap-hier/dataset-summary"
SUMMARY_VERSION = 1

#: Defaults of the per-shape and per-pair options: the pipeline's own, so a dataset run matches
#: like ``fmap_hier.match`` unless told otherwise.
_SHAPE = {f.name: f.default for f in fields(ShapeOptions)}
_PAIR = {f.name: f.default for f in fields(PairOptions)}

_TEMP_FILE = re.compile(r"^\..+\.tmp-(\d+)-[0-9a-f]+$")
_TEMP_DIR = re.compile(r"^\.tmp-cache-(\d+)-[0-9a-f]+$")
_NAME = re.compile(r"^[^/\\\s]+$")


# ---------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairRow:
    """One pair of a dataset run (a row of the summary).

    Attributes:
        source, target: shape names (file stems).
        status: "ok" (computed now), "skipped-existing" (a current result file was there) or
            "failed" (``reason`` says why).
        reason: why it failed ("" otherwise), naming no option: the options that would avoid
            the failure are ``fixes`` (:class:`simplify.errors.Fix`); :meth:`explain` spells
            them after it in Python (the command line spells its own options).
        mean_geodesic_error, mean_symmetric_geodesic_error: the evaluation (None without
            ground truth, or without a mirrored truth for the symmetric one).
        orientation_score, suspect: the map's orientation test and whether it flags the map
            as probably mirrored in part (``Correspondence.orientation``; None for files
            without it).
        collection: what the collection stage did (:mod:`fmap_hier.collection`): "replaced"
            (the file holds the map the collection chose over the pair's own), "kept", or ""
            (not voted on: too few intermediates, or the stage was off).
        seconds: wall time of the pair task and of its collection candidates (for skipped
            pairs: the match and evaluation times recorded in the file when it was computed).
        n_source, n_target: vertex counts (None when the mesh could not be read).
        result_file: path of the pair file, relative to the results folder ("" if failed).
        warnings: warnings the task raised (only in ``summary.json``).
    """

    source: str
    target: str
    status: str
    reason: str = ""
    mean_geodesic_error: float | None = None
    mean_symmetric_geodesic_error: float | None = None
    orientation_score: float | None = None
    suspect: bool | None = None
    collection: str = ""
    seconds: float = 0.0
    n_source: int | None = None
    n_target: int | None = None
    result_file: str = ""
    warnings: tuple[str, ...] = ()
    fixes: tuple[Fix, ...] = ()

    def explain(self) -> str:
        """``reason``, then its ``fixes`` in Python ("" when it did not fail)."""
        return _explain(self.reason, self.fixes)

    @property
    def flipped(self) -> bool:
        """Direct mean error > :data:`FLIP_RATIO` × symmetric mean error (a mirrored map)."""
        e, s = self.mean_geodesic_error, self.mean_symmetric_geodesic_error
        return e is not None and s is not None and e > FLIP_RATIO * s

    def as_dict(self) -> dict[str, Any]:
        """The summary row (``reason`` with its fixes in Python spelling)."""
        out = {name: getattr(self, name) for name in SUMMARY_FIELDS}
        out["reason"] = self.explain()
        out["flipped"] = self.flipped
        out["warnings"] = list(self.warnings)
        return out


@dataclass(frozen=True)
class ShapeRow:
    """One shape of a dataset run.

    Attributes:
        name: file stem. path: its mesh file ("" if none was found).
        status: "computed" (prepared now), "cached" (found in the shape cache), "not-needed"
            (read and hashed only: all its pairs were skipped or failed otherwise) or "failed".
        reason: why it failed, and fixes: what would avoid it (as in :class:`PairRow`).
        seconds: wall time of its preparation task (0 if not needed).
        n_vertices, mesh_hash: of the validated mesh (None / "" when unreadable).
        timings: per-stage seconds of the preparation (as recorded when it was computed).
    """

    name: str
    path: str
    status: str
    reason: str = ""
    seconds: float = 0.0
    n_vertices: int | None = None
    mesh_hash: str = ""
    timings: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    fixes: tuple[Fix, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """Its entry of ``summary.json`` (``reason`` with its fixes in Python spelling)."""
        out = asdict(self)
        del out["fixes"]
        out["reason"] = _explain(self.reason, self.fixes)
        out["warnings"] = list(self.warnings)
        return out


@dataclass(frozen=True)
class DatasetRun:
    """The outcome of :func:`run_dataset`.

    Attributes:
        pairs: one :class:`PairRow` per requested pair, in the requested order.
        shapes: one :class:`ShapeRow` per shape the pairs name.
        seconds: total wall time. stage_seconds: wall time of "read", "shapes", "pairs" and
            "collection".
        results_dir, cache_dir: folders used (``cache_dir`` None when it was a temporary one).
        summary_csv, summary_json: the summary files written.
        parameters: the run's options (as in ``summary.json``).
    """

    pairs: list[PairRow]
    shapes: list[ShapeRow]
    seconds: float
    stage_seconds: dict[str, float]
    results_dir: Path
    cache_dir: Path | None
    summary_csv: Path
    summary_json: Path
    parameters: dict[str, Any]

    @property
    def failures(self) -> list[PairRow]:
        return [r for r in self.pairs if r.status == "failed"]

    @property
    def counts(self) -> dict[str, int]:
        out = {"ok": 0, "skipped-existing": 0, "failed": 0}
        for r in self.pairs:
            out[r.status] += 1
        return out

    @property
    def mean_geodesic_error(self) -> float | None:
        """Mean over the pairs with an evaluation (computed now or skipped) of their mean."""
        return _mean(r.mean_geodesic_error for r in self.pairs)

    @property
    def mean_symmetric_geodesic_error(self) -> float | None:
        return _mean(r.mean_symmetric_geodesic_error for r in self.pairs)

    @property
    def n_flipped(self) -> int:
        return sum(r.flipped for r in self.pairs)

    @property
    def n_suspect(self) -> int:
        """Pairs whose map the orientation test flags as probably mirrored in part."""
        return sum(bool(r.suspect) for r in self.pairs)

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``."""
        computed_shapes = [s.seconds for s in self.shapes if s.status == "computed"]
        computed_pairs = [r.seconds for r in self.pairs if r.status == "ok"]
        return {
            "format": SUMMARY_FORMAT, "format_version": SUMMARY_VERSION,
            "results_dir": str(self.results_dir),
            "cache_dir": None if self.cache_dir is None else str(self.cache_dir),
            "parameters": self.parameters,
            "seconds": self.seconds, "stage_seconds": self.stage_seconds,
            "counts": self.counts,
            "mean_geodesic_error": self.mean_geodesic_error,
            "mean_symmetric_geodesic_error": self.mean_symmetric_geodesic_error,
            "n_flipped": self.n_flipped,
            "n_suspect": self.n_suspect,
            "n_replaced": sum(r.collection == "replaced" for r in self.pairs),
            "flip_rule": f"mean_geodesic_error > {FLIP_RATIO:g} x mean_symmetric_geodesic_error",
            "shape_seconds_mean": _mean(computed_shapes),
            "pair_seconds_mean": _mean(computed_pairs),
            "shapes": [s.as_dict() for s in self.shapes],
            "pairs": [r.as_dict() for r in self.pairs],
        }


def _explain(reason: str, fixes: Sequence[Fix]) -> str:
    """A failure's ``reason`` and its ``fixes`` spelled in Python."""
    fix = describe_fixes(fixes, python_spelling, verb="pass")
    return f"{reason}; {fix}" if reason and fix else reason


def _mean(values: Iterable[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


# ---------------------------------------------------------------------------------------------
# dataset folder, pairs file
# ---------------------------------------------------------------------------------------------


def find_meshes(dataset_dir: str | os.PathLike[str]) -> dict[str, Path]:
    """``{stem: path}`` of the mesh files directly in ``dataset_dir`` (sorted by stem; for a
    stem with several files, the first extension of :data:`MESH_EXTENSIONS`)."""
    folder = Path(dataset_dir)
    found: dict[str, Path] = {}
    for ext in MESH_EXTENSIONS:
        for path in folder.iterdir():
            if path.is_file() and path.suffix.lower() == ext and not path.name.startswith("."):
                found.setdefault(path.stem, path)
    return dict(sorted(found.items()))


def _resolve_mesh(folder: Path, name: str) -> Path | None:
    for ext in MESH_EXTENSIONS:
        for candidate in (folder / f"{name}{ext}", folder / f"{name}{ext.upper()}"):
            if candidate.is_file():
                return candidate
    return None


def read_pairs_file(path: str | os.PathLike[str]) -> list[tuple[str, str]]:
    """The pairs of a pairs file: one pair per line, two names (file stems) separated by
    whitespace or a tab; ``#`` starts a comment; blank lines are ignored.

    Raises:
        DatasetError: unreadable file, a line without exactly two names, or no pair at all.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read the pairs file {str(path)!r}: {exc}") from exc
    pairs = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].split()
        if not tokens:
            continue
        if len(tokens) != 2:
            raise DatasetError(f"{path}, line {lineno}: expected two shape names (SOURCE TARGET),"
                               f" got {len(tokens)} field(s): {line.strip()[:60]!r}")
        pairs.append((tokens[0], tokens[1]))
    if not pairs:
        raise DatasetError(f"the pairs file {str(path)!r} lists no pair")
    return pairs


def pair_file_name(source: str, target: str) -> str:
    """File name of a pair's result: ``<source>__<target>.h5``."""
    return f"{source}__{target}.h5"


def _normalise_pairs(pairs: Any, all_pairs: bool, dataset: Path) -> list[tuple[str, str]]:
    if all_pairs and pairs is not None:
        raise DatasetError("give either a list of pairs or all pairs, not both",
                           fixes=[Fix("all_pairs", False, "match the listed pairs")])
    if all_pairs:
        names = list(find_meshes(dataset))
        if len(names) < 2:
            raise DatasetError(f"all pairs of {str(dataset)!r} need at least two mesh files "
                               f"({', '.join(MESH_EXTENSIONS)}); found {len(names)}")
        out = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    elif pairs is None:
        raise DatasetError("say which pairs to match: a pairs file (--pairs) or all pairs "
                           "(--all-pairs)")
    elif isinstance(pairs, (str, os.PathLike)):
        out = read_pairs_file(pairs)
    else:
        try:
            out = [(str(a), str(b)) for a, b in pairs]
        except (TypeError, ValueError):
            raise DatasetError("pairs must be a pairs file path or a list of (source, target) "
                               "names") from None
        if not out:
            raise DatasetError("the list of pairs is empty")
    for a, b in out:
        for name in (a, b):
            if not _NAME.match(name) or name in (".", ".."):
                raise DatasetError(f"{name!r} is not a shape name (a file stem without a "
                                   "folder or spaces)")
    seen: set[tuple[str, str]] = set()
    unique = []
    for p in out:  # a pair listed twice would be two writers of one file
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique


# ---------------------------------------------------------------------------------------------
# files: atomic text, temporaries, locks
# ---------------------------------------------------------------------------------------------


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # somebody else's live process
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike[str], *,
                             include_own: bool = False) -> list[Path]:
    """Delete the temporary files (``.<name>.tmp-<pid>-<hex>``, left by an atomic write that
    was killed) and temporary cache folders (``.tmp-cache-<pid>-<hex>``) in ``folder`` whose
    process is no longer running on this machine; returns what was deleted.

    ``include_own``: also those of the calling process (when it is not writing any more).
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    me = os.getpid()
    for entry in folder.iterdir():
        m = _TEMP_FILE.match(entry.name) or _TEMP_DIR.match(entry.name)
        if m is None:
            continue
        pid = int(m.group(1))
        if (pid == me and not include_own) or (pid != me and _pid_alive(pid)):
            continue
        try:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
        except FileNotFoundError:
            pass
    return removed


# ---------------------------------------------------------------------------------------------
# existing results
# ---------------------------------------------------------------------------------------------


def _is_current(path: Path, expected: dict[str, Any], source_hash: str, target_hash: str,
                gt_tag: str | None, collection: bool) -> bool:
    """Whether the pair file ``path`` holds the result of these parameters and meshes (and an
    evaluation against ``gt_tag`` when one is asked for); a map the collection stage put there
    counts only for a run with that stage."""
    from fmap_hier.correspondence import read_parameters

    found = read_parameters(path)
    if found is None:
        return False
    params = dict(found["parameters"])
    stored_gt = params.pop("ground_truth", None)
    if params.pop("collection", False) and not collection:
        return False
    if params != expected or found["source_hash"] != source_hash \
            or found["target_hash"] != target_hash:
        return False
    return gt_tag is None or stored_gt == gt_tag


def orientation_fields(record: dict[str, Any] | None) -> dict[str, Any]:
    """The summary's orientation columns from a correspondence's orientation record."""
    if record is None:
        return {"orientation_score": None, "suspect": None}
    return {"orientation_score": record.get("score"), "suspect": record.get("suspect")}


def _existing_row(path: Path, source: str, target: str, results_dir: Path) -> PairRow:
    import h5py

    with h5py.File(path, "r") as fh:
        a = fh.attrs

        def num(key: str) -> float | None:
            return float(a[key]) if key in a else None

        seconds = (num("timing_total") or 0.0) + (num("timing_evaluate") or 0.0)
        return PairRow(source=source, target=target, status="skipped-existing",
                       mean_geodesic_error=num("mean_geodesic_error"),
                       mean_symmetric_geodesic_error=num("mean_symmetric_geodesic_error"),
                       **orientation_fields(
                           json.loads(attr_text(a["orientation"])) if "orientation" in a
                           else None),
                       collection="replaced" if "collection" in a else "", seconds=seconds,
                       n_source=int(a["n_source"]), n_target=int(a["n_target"]),
                       result_file=str(path.relative_to(results_dir)))


# ---------------------------------------------------------------------------------------------
# task functions (run in workers: module level, picklable arguments and results)
# ---------------------------------------------------------------------------------------------


def _failure(exc: BaseException) -> dict[str, Any]:
    """``{"reason": "<Type>: <message>", "fixes": (...)}`` of an exception; a project error's
    fixes are kept as data (:class:`simplify.errors.Fix`), out of the text."""
    if isinstance(exc, FmapHierError):
        text, fixes = exc.message, exc.fixes
    else:
        text, fixes = str(exc), ()
    return {"reason": f"{type(exc).__name__}: {text.strip() or repr(exc)}", "fixes": fixes}


def _failures(parts: Iterable[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The failures of ``(label, {"reason", "fixes"})`` parts as one: the reasons joined, each
    after its label, and their fixes (each once)."""
    parts = list(parts)
    fixes = tuple(dict.fromkeys(f for _, d in parts for f in d.get("fixes", ())))
    return {"reason": "; ".join(f"{label}: {d['reason']}" for label, d in parts),
            "fixes": fixes}


def _warning_texts(caught: list[warnings.WarningMessage]) -> list[str]:
    out: list[str] = []
    for w in caught:
        text = f"{w.category.__name__}: {w.message}"
        if text not in out:
            out.append(text)
    return out


def _shape_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Prepare one shape into the cache; returns a small record (never the arrays)."""
    from fmap_hier.shape import prepare_shape
    from simplify.threads import blas_threads

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with blas_threads(1):
                shape = prepare_shape(spec["path"], name=spec["name"], cache=True,
                                      cache_dir=spec["cache_dir"], **spec["shape"])
        except Exception as exc:
            return {"name": spec["name"], "status": "failed", **_failure(exc),
                    "seconds": time.perf_counter() - t0, "warnings": _warning_texts(caught)}
    return {"name": spec["name"], "status": "cached" if shape.from_cache else "computed",
            "reason": "", "seconds": time.perf_counter() - t0, "n_vertices": shape.n_vertices,
            "mesh_hash": shape.mesh_hash, "timings": dict(shape.timings),
            "warnings": _warning_texts(caught)}


def _pair_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Match one pair and write its result file; returns the summary row as a dict."""
    from fmap_hier.pipeline import match_shapes
    from fmap_hier.shape import prepare_shape
    from simplify.threads import blas_threads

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


def _init_worker(parent_pid: int) -> None:
    """Local worker start: one BLAS thread, and die with the parent (so a killed run leaves
    no orphan computing or writing behind)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - exotic libc
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------

Task = Callable[[dict[str, Any]], dict[str, Any]]
Fail = Callable[[dict[str, Any], str], dict[str, Any]]


class _InProcess:
    def map_unordered(self, fn: Task, specs: Sequence[dict[str, Any]], fail: Fail
                      ) -> Iterator[tuple[int, dict[str, Any]]]:
        for i, spec in enumerate(specs):
            yield i, fn(spec)

    def close(self) -> None:
        pass


class _LocalPool:
    """A spawn-context process pool that survives the death of a worker process.

    When a worker dies (SIGKILL, out of memory, a crash in compiled code) the pool is broken
    and every unfinished task of it errs. The tasks that had been handed to the workers are
    then *suspects*: each runs again alone in a fresh pool, so that a task that kills its
    worker is found and failed after ``max_attempts`` solo deaths, while the innocent tasks
    that merely shared the broken pool are done normally.
    """

    def __init__(self, jobs: int, max_attempts: int = MAX_ATTEMPTS):
        self.jobs = jobs
        self.max_attempts = max_attempts
        self._pool = None

    def _get(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker, initargs=(os.getpid(),))
        return self._pool

    def _discard(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def map_unordered(self, fn: Task, specs: Sequence[dict[str, Any]], fail: Fail
                      ) -> Iterator[tuple[int, dict[str, Any]]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        pending = dict(enumerate(specs))
        deaths = dict.fromkeys(pending, 0)
        suspects: list[int] = []
        breaks = 0
        while pending:
            if suspects:  # one suspect alone: a death is its own
                i = suspects.pop(0)
                fut = self._get().submit(fn, pending[i])
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    self._discard()
                    deaths[i] += 1
                    if deaths[i] < self.max_attempts:
                        suspects.append(i)
                        continue
                    result = fail(pending[i], f"its worker process died {deaths[i]} times "
                                              "(killed, out of memory, or crashed)")
                del pending[i]
                yield i, result
                continue
            pool = self._get()
            futures = {pool.submit(fn, spec): i for i, spec in pending.items()}
            not_done, handed_out, broken = set(futures), set(), False
            while not_done and not broken:
                done, not_done = wait(not_done, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    if isinstance(fut.exception(), BrokenProcessPool):
                        broken = True
                        continue
                    i = futures[fut]
                    del pending[i]
                    yield i, fut.result()
                # "running" = handed to the workers' call queue (≤ jobs + 1 tasks)
                handed_out |= {futures[f] for f in not_done if f.running()}
            if broken:
                self._discard()
                breaks += 1
                suspects = sorted(handed_out & set(pending))
                if not suspects or breaks >= self.max_attempts:  # culprit unknown: all alone
                    suspects = sorted(pending)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class _DaskPool:
    """The same tasks on a Dask distributed cluster."""

    def __init__(self, address: str):
        try:
            from dask.distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise DatasetError("--scheduler needs dask[distributed] installed") from exc
        try:
            self.client = Client(address, set_as_default=False, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise DatasetError(f"cannot connect to the Dask scheduler at {address!r}: {exc}; "
                               "start one (dask scheduler / dask worker) or drop --scheduler"
                               ) from exc

    def map_unordered(self, fn: Task, specs: Sequence[dict[str, Any]], fail: Fail
                      ) -> Iterator[tuple[int, dict[str, Any]]]:
        from dask.distributed import as_completed

        futures = {self.client.submit(fn, spec, pure=False): i for i, spec in enumerate(specs)}
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                i = futures[fut]
                try:
                    result = fut.result()
                except Exception as exc:  # KilledWorker, lost connection, ...
                    result = fail(specs[i], _failure(exc)["reason"])
                yield i, result
        finally:
            self.client.cancel(list(futures))

    def close(self) -> None:
        self.client.close()


def _executor(jobs: int, scheduler: str | None):
    if scheduler is not None:
        if not isinstance(scheduler, str) or not re.match(r"^[a-z+]+://.+", scheduler):
            raise DatasetError(f"scheduler must be an address like tcp://HOST:PORT, got "
                               f"{scheduler!r}")
        return _DaskPool(scheduler)
    return _InProcess() if jobs == 1 else _LocalPool(jobs)


def _progress(total: int, desc: str, unit: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled or total == 0,
                file=sys.stderr, leave=False, dynamic_ncols=True)


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------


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
    from fmap_hier.shape import load_mesh, mesh_hash

    mesh = load_mesh(path, repair=repair)
    return int(mesh.vertices.shape[0]), mesh_hash(mesh.vertices, mesh.faces)


def run_dataset(
    dataset_dir: str | os.PathLike[str],
    results_dir: str | os.PathLike[str],
    *,
    pairs: str | os.PathLike[str] | Sequence[tuple[str, str]] | None = None,
    all_pairs: bool = False,
    gt: str | None = None,
    jobs: int = 2,
    scheduler: str | None = None,
    cache: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
    k: int = _SHAPE["k"],
    coarse: int = _SHAPE["coarse"],
    cost: str = _SHAPE["cost"],
    mass_weight: float | None = _SHAPE["mass_weight"],
    descriptor: str = _SHAPE["descriptor"],
    repair: bool | RepairOptions | None = _SHAPE["repair"],
    refine: str | None = _PAIR["refine"],
    fine_refine: str = _PAIR["fine_refine"],
    lift: str = _PAIR["lift"],
    k_init: int = _PAIR["k_init"],
    k_lift: int = _PAIR["k_lift"],
    regularization: float = _PAIR["regularization"],
    zoomout_samples: int | None = _PAIR["zoomout_samples"],
    zoomout_final_iterations: int = _PAIR["zoomout_final_iterations"],
    init: str = _PAIR["init"],
    symmetry: bool = _PAIR["symmetry"],
    pair_kind: str = _PAIR["pair_kind"],
    collection: bool = True,
    progress: bool = True,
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
        jobs: local worker processes (1: everything in this process).
        scheduler: address ``tcp://HOST:PORT`` of a Dask scheduler to run the tasks on instead.
        cache: keep prepared shapes in ``cache_dir`` (False: a temporary folder in the results
            folder, deleted at the end). cache_dir: default ``results_dir/cache``.
        k, coarse, cost, mass_weight, descriptor, repair: per-shape options
            (:func:`fmap_hier.shape.prepare_shape`); with ``repair`` every mesh is repaired
            before use (recorded in each pair file's parameters, and in the cache key).
        refine, fine_refine, lift, k_init, k_lift, regularization, zoomout_samples,
            zoomout_final_iterations, init, symmetry, pair_kind: per-pair
            options (:class:`fmap_hier.pipeline.PairOptions`; one BLAS thread per task).
            Every default is the pipeline's (``ShapeOptions`` / ``PairOptions``).
        collection: after the pairs, repair the maps that the run's other maps outvote
            (:mod:`fmap_hier.collection`; pairs with fewer than two intermediate shapes are
            left alone).
        progress: tqdm bars on stderr for each stage.

    Returns:
        :class:`DatasetRun`.

    Raises:
        DatasetError: missing dataset folder, bad pairs, bad option, unreachable scheduler.
        StorageError: the results folder cannot be written.
        Errors of single shapes or pairs are never raised: they fail their pairs.
    """
    t_start = time.perf_counter()
    dataset = Path(dataset_dir)
    if not dataset.is_dir():
        raise DatasetError(f"dataset folder not found: {str(dataset)!r}")
    if gt is not None and gt not in GT_MODES:
        raise DatasetError(f"unknown ground truth {gt!r}; choose one of {GT_MODES} (or none)")
    check_count("jobs", jobs, error=DatasetError)
    if not isinstance(collection, bool):
        raise DatasetError(f"collection must be True or False, got {collection!r}")
    shape_opts = ShapeOptions(k=k, coarse=coarse, cost=cost, mass_weight=mass_weight,
                              descriptor=descriptor, repair=repair)
    pair_opts = PairOptions(refine=refine, k_init=k_init, k_lift=k_lift, lift=lift,
                            regularization=regularization, fine_refine=fine_refine,
                            zoomout_samples=zoomout_samples,
                            zoomout_final_iterations=zoomout_final_iterations, init=init,
                            symmetry=symmetry, pair_kind=pair_kind, threads=1)
    pair_list = _normalise_pairs(pairs, all_pairs, dataset)

    results = Path(results_dir)
    pairs_dir, locks_dir = results / "pairs", results / ".locks"
    try:
        for folder in (results, pairs_dir, locks_dir):
            folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot create the results folder {str(results)!r}: {exc}") from exc
    results = results.resolve()
    pairs_dir, locks_dir = results / "pairs", results / ".locks"
    temporary_cache = None
    if not cache:
        temporary_cache = results / f".tmp-cache-{os.getpid()}-{secrets.token_hex(4)}"
        temporary_cache.mkdir()
        cache_path = temporary_cache
    else:
        cache_path = Path(cache_dir).resolve() if cache_dir is not None else results / "cache"
        try:
            cache_path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"cannot create the cache folder {str(cache_path)!r}: {exc}",
                               fixes=[NO_CACHE]) from exc
    cleaned = [results, pairs_dir, cache_path]
    for folder in cleaned:
        remove_stale_temporaries(folder)

    parameters = {"dataset_dir": str(dataset.resolve()), "gt": gt, "jobs": jobs,
                  "scheduler": scheduler, "shape": shape_opts.as_dict(),
                  "pair": asdict(pair_opts), "collection": collection}
    expected = pair_parameters(shape_opts, pair_opts)
    shape_kwargs = {"k": k, "coarse": coarse, "cost": cost, "mass_weight": mass_weight,
                    "descriptor": descriptor, "repair": shape_opts.repair}
    stage_seconds: dict[str, float] = {}

    try:
        # --- stage 0: read + hash every named mesh; decide what is left to do -----------------
        t0 = time.perf_counter()
        names = list(dict.fromkeys(name for pair in pair_list for name in pair))
        info: dict[str, dict[str, Any]] = {}
        with _progress(len(names), "read", "mesh", progress) as bar:
            for name in names:
                path = _resolve_mesh(dataset, name)
                entry: dict[str, Any] = {"path": path}
                if path is None:
                    entry["reason"] = (f"no mesh file {name}{{{','.join(MESH_EXTENSIONS)}}} in "
                                       f"{dataset}")
                else:
                    try:
                        entry["n"], entry["hash"] = _read_and_hash(path, shape_opts.repair)
                    except Exception as exc:
                        entry.update(_failure(exc))
                info[name] = entry
                bar.update()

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
            out = pairs_dir / pair_file_name(a, b)
            gt_tag = gt
            if _is_current(out, expected, ia["hash"], ib["hash"], gt_tag, collection):
                try:
                    rows[i] = _existing_row(out, a, b, results)
                    continue
                except (OSError, KeyError, ValueError):
                    pass  # unreadable after all: redo it
            gt_arg, problem = _ground_truth_spec(gt, dataset, a, b, ia["n"], ib["n"])
            if problem:
                rows[i] = PairRow(a, b, "failed", reason=problem, n_source=ia["n"],
                                  n_target=ib["n"])
                continue
            todo.append((i, {
                "source": a, "target": b, "source_path": str(ia["path"]),
                "target_path": str(ib["path"]), "source_hash": ia["hash"],
                "target_hash": ib["hash"], "n_source": ia["n"], "n_target": ib["n"],
                "shape": shape_kwargs, "pair": asdict(pair_opts), "expected": expected,
                "gt": gt_arg, "gt_tag": gt_tag, "out": str(out), "collection": collection,
                "lock": str(locks_dir / f"{pair_file_name(a, b)[:-3]}.lock"),
                "cache_dir": str(cache_path), "results_dir": str(results)}))
        stage_seconds["read"] = time.perf_counter() - t0

        executor = _executor(jobs, scheduler) if todo or collection else _InProcess()
        try:
            # --- stage 1: shapes ----------------------------------------------------------
            t0 = time.perf_counter()
            needed = list(dict.fromkeys(n for _, s in todo for n in (s["source"], s["target"])))
            shape_specs = [{"name": n, "path": str(info[n]["path"]), "shape": shape_kwargs,
                            "cache_dir": str(cache_path)} for n in needed]
            shape_records: dict[str, dict[str, Any]] = {}

            def shape_fail(spec: dict[str, Any], reason: str) -> dict[str, Any]:
                return {"name": spec["name"], "status": "failed", "reason": reason,
                        "seconds": 0.0, "warnings": []}

            with _progress(len(shape_specs), "shapes", "shape", progress) as bar:
                for i, rec in executor.map_unordered(_shape_task, shape_specs, shape_fail):
                    shape_records[shape_specs[i]["name"]] = rec
                    bar.update()
            stage_seconds["shapes"] = time.perf_counter() - t0

            # --- stage 2: pairs -----------------------------------------------------------
            t0 = time.perf_counter()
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

            def pair_fail(spec: dict[str, Any], reason: str) -> dict[str, Any]:
                return {"source": spec["source"], "target": spec["target"], "status": "failed",
                        "reason": reason, "n_source": spec["n_source"],
                        "n_target": spec["n_target"]}

            with _progress(len(specs), "pairs", "pair", progress) as bar:
                for j, rec in executor.map_unordered(_pair_task, [s for _, s in specs],
                                                     pair_fail):
                    rec = {key: rec[key] for key in rec if key != "flipped"}
                    rec["warnings"] = tuple(rec.get("warnings", ()))
                    rows[specs[j][0]] = PairRow(**rec)
                    bar.update()
            stage_seconds["pairs"] = time.perf_counter() - t0

            # --- stage 3: collection --------------------------------------------------------
            if collection:
                t0 = time.perf_counter()
                from fmap_hier.dataset_collection import collection_stage

                rows = collection_stage(rows, {
                    "info": info, "repair": shape_opts.repair, "shape": shape_kwargs,
                    "pair": asdict(pair_opts), "gt": gt, "dataset": dataset, "results": results,
                    "cache_dir": cache_path, "locks_dir": locks_dir}, executor, progress)
                stage_seconds["collection"] = time.perf_counter() - t0
        finally:
            executor.close()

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
    finally:
        if temporary_cache is not None:
            shutil.rmtree(temporary_cache, ignore_errors=True)

    run = DatasetRun(pairs=[r for r in rows if r is not None], shapes=shape_rows,
                     seconds=time.perf_counter() - t_start, stage_seconds=stage_seconds,
                     results_dir=results, cache_dir=None if temporary_cache else cache_path,
                     summary_csv=results / "summary.csv", summary_json=results / "summary.json",
                     parameters=parameters)
    _write_summaries(run)
    for folder in cleaned:
        if folder.is_dir():
            remove_stale_temporaries(folder, include_own=True)
    return run


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return value


def _write_summaries(run: DatasetRun) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(SUMMARY_FIELDS)
    for r in run.pairs:
        row = r.as_dict()
        writer.writerow([_csv_value(row[name]) for name in SUMMARY_FIELDS])
    write_text_atomic(run.summary_csv, buf.getvalue())
    write_text_atomic(run.summary_json,
                       json.dumps(run.summary(), indent=2, allow_nan=False) + "\n")


# ---------------------------------------------------------------------------------------------
# evaluation of a results folder
# ---------------------------------------------------------------------------------------------


def _source_mesh(corr, dataset: Path | None, cache_dir: Path | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The validated source mesh of a result: from the dataset (loaded as the run loaded it,
    repaired when it was, and checked against the stored hash), else from the shape cache;
    DatasetError when neither has it."""
    from fmap_hier.shape import load_mesh, mesh_hash, shape_key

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
        from fmap_hier.cache import load_shape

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
    from fmap_hier.correspondence import Correspondence
    from fmap_hier.pipeline import evaluate_correspondence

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
