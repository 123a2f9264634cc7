"""The results of a dataset run: the summary rows (:class:`PairRow`, :class:`ShapeRow`), the run
(:class:`DatasetRun`), failures as data, the summary files."""

from __future__ import annotations

import csv
import io
import json
import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fmap_hier.storage import write_text_atomic
from simplify.errors import Fix, FmapHierError, describe_fixes, python_spelling

#: Columns of ``summary.csv`` (and keys of each pair of ``summary.json``).
SUMMARY_FIELDS = ("source", "target", "status", "reason", "mean_geodesic_error",
                  "mean_symmetric_geodesic_error", "orientation_score", "suspect", "collection",
                  "seconds", "n_source", "n_target", "result_file")


#: A pair counts as *flipped* (matched to the mirror image) when its direct mean error exceeds
#: this many times its symmetric mean error.
FLIP_RATIO = 2.0


SUMMARY_FORMAT = "fmap-hier/dataset-summary"


SUMMARY_VERSION = 1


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
        completion_pairs: the extra (source, target) pairs matched (or reused) for the
            collection's vote (:func:`fmap_hier.collection.completion_pairs`), in
            ``RESULTS_DIR/collection/``.
        peak_memory_mb: {"process": the calling process's peak RSS, "children": its largest
            local worker's} in MB at the end of the run (:func:`simplify.resources.
            peak_memory_mb`; workers of a Dask scheduler are not counted).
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
    completion_pairs: list[tuple[str, str]] = field(default_factory=list)
    peak_memory_mb: dict[str, float] = field(default_factory=dict)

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
            "completion_pairs": [list(p) for p in self.completion_pairs],
            "peak_memory_mb": self.peak_memory_mb,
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


def orientation_fields(record: dict[str, Any] | None) -> dict[str, Any]:
    """The summary's orientation columns from a correspondence's orientation record."""
    if record is None:
        return {"orientation_score": None, "suspect": None}
    return {"orientation_score": record.get("score"), "suspect": record.get("suspect")}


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


def _guarded(work: Callable[[], dict[str, Any]], failed: dict[str, Any]) -> dict[str, Any]:
    """A task's record: ``work()``, or ``failed`` with the exception's reason and fixes
    (:func:`_failure`) when it raises; either way with its ``seconds`` and the texts of the
    warnings it raised (workers cannot show them: they go into the summary)."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            record = work()
        except Exception as exc:
            record = {**failed, "status": "failed", **_failure(exc)}
    return {**record, "seconds": time.perf_counter() - t0, "warnings": _warning_texts(caught)}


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
