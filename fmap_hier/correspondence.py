"""The result of matching a source shape X to a target shape Y, and its HDF5 file.

Conventions (pyFM's): ``fmap`` is C_{X,Y} (k_Y × k_X), mapping coefficients of functions on
the source to the target in M-orthonormal eigenbases at unit area; ``p2p`` has one entry per
target vertex, the source vertex it corresponds to.

File layout (format ``"fmap-hier/correspondence"``, version 1; readable with h5py alone)::

    /fmap            (k_Y, k_X)  float64  C_{X,Y}
    /p2p             (n_Y,)      int64    source vertex of each target vertex
    /coarse/fmap     (k̃, k̃)      float64  C_{X̃,Ỹ} between the proxies (absent without proxies)
    /coarse/p2p      (m_Y,)      int64    proxy point map (absent without proxies)
    /errors          (r,)        float64  per-correspondence geodesic errors (with evaluation)
    /symmetric_errors (r,)       float64  the same against the mirrored truth (when given)

Root attributes: ``format``, ``format_version``, ``source_name``, ``target_name``,
``source_hash``, ``target_hash`` (hex SHA-256 of each mesh's content), ``n_source``,
``n_target``, ``parameters`` (JSON object of every option of the run), ``package_version``,
``timing_<stage>`` (seconds), ``source_repair`` / ``target_repair`` (JSON: what the repair of
each input changed, only for repaired inputs), ``orientation`` (JSON: the map's orientation
score, the ``suspect`` flag and the orientation search's candidates and choice;
:func:`fmap_hier.pair_records.orientation_record`), ``collection`` (JSON, only for a map a dataset
run's collection stage put in place of the pair's own: :mod:`fmap_hier.collection`), and
with an evaluation ``mean_geodesic_error``, ``mean_symmetric_geodesic_error`` (when a mirrored
truth was given), ``n_evaluated`` and ``geodesic_method``. Written atomically (temporary
file + rename).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fmap_hier.storage import _package_version, attr_text, read_hdf5, write_hdf5_atomic
from simplify.errors import StorageError

FORMAT = "fmap-hier/correspondence"
FORMAT_VERSION = 1
TIMING_PREFIX = "timing_"

__all__ = ["Correspondence", "Evaluation", "read_parameters"]


@dataclass(frozen=True)
class Evaluation:
    """Geodesic errors of ``p2p`` against ground truth, normalised by sqrt(source area).

    Attributes:
        mean_geodesic_error: mean of ``errors``.
        errors: (r,) per-correspondence errors on the source shape (r = ground-truth pairs
            evaluated; a deterministic subset when there were more than the cap).
        mean_symmetric_geodesic_error, symmetric_errors: against min(truth, mirrored truth);
            None without a mirrored truth.
        method: geodesic method ("heat" or "exact").
    """

    mean_geodesic_error: float
    errors: np.ndarray
    mean_symmetric_geodesic_error: float | None = None
    symmetric_errors: np.ndarray | None = None
    method: str = "heat"


@dataclass(frozen=True)
class Correspondence:
    """A dense correspondence from a source X to a target Y (conventions: module docstring).

    Attributes:
        fmap: (k_Y, k_X) C_{X,Y}. p2p: (n_Y,) source vertex of each target vertex.
        coarse_fmap: (k̃, k̃) C_{X̃,Ỹ} between the proxies, None without proxies.
        coarse_p2p: (m_Y,) proxy point map, None without proxies.
        source_name, target_name, source_hash, target_hash: provenance.
        parameters: every option of the run (JSON-serialisable values).
        timings: seconds per stage.
        evaluation: :class:`Evaluation` when ground truth was given.
        package_version: the fmap-hier version that computed it.
        source_repair, target_repair: what the repair of each input changed (the fields of
            :class:`simplify.repair.RepairReport`), None when it was not repaired; the repair
            options are in ``parameters["shape"]["repair"]``.
        orientation: the map's orientation record (``score``, ``suspect``,
            ``source_symmetry``, ``target_symmetry``, ``search``;
            :func:`fmap_hier.pair_records.orientation_record`),
            None for files written before it existed.
        isometry: how the pair was matched (``spectral_distortion``, ``kind``: "near-isometric"
            or "non-isometric", ``forced``; :func:`fmap_hier.pair_records.isometry_record`), None
            for files written before it existed.
    """

    fmap: np.ndarray
    p2p: np.ndarray
    coarse_fmap: np.ndarray | None
    coarse_p2p: np.ndarray | None
    source_name: str
    target_name: str
    source_hash: str
    target_hash: str
    n_source: int
    parameters: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    evaluation: Evaluation | None = None
    package_version: str = field(default_factory=_package_version)
    source_repair: dict[str, Any] | None = None
    target_repair: dict[str, Any] | None = None
    orientation: dict[str, Any] | None = None
    isometry: dict[str, Any] | None = None
    collection: dict[str, Any] | None = None

    @property
    def n_target(self) -> int:
        return int(self.p2p.shape[0])

    @property
    def mean_geodesic_error(self) -> float | None:
        return None if self.evaluation is None else self.evaluation.mean_geodesic_error

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the file (layout: module docstring) atomically; returns its path."""

        def fill(fh: h5py.File) -> None:
            fh.create_dataset("fmap", data=np.asarray(self.fmap, dtype=np.float64))
            fh.create_dataset("p2p", data=np.asarray(self.p2p, dtype=np.int64))
            if self.coarse_fmap is not None:
                fh.create_dataset("coarse/fmap",
                                  data=np.asarray(self.coarse_fmap, dtype=np.float64))
            if self.coarse_p2p is not None:
                fh.create_dataset("coarse/p2p", data=np.asarray(self.coarse_p2p, dtype=np.int64))
            attrs: dict[str, Any] = {
                "format": FORMAT, "format_version": np.int64(FORMAT_VERSION),
                "source_name": self.source_name, "target_name": self.target_name,
                "source_hash": self.source_hash, "target_hash": self.target_hash,
                "n_source": np.int64(self.n_source), "n_target": np.int64(self.n_target),
                "parameters": json.dumps(self.parameters, sort_keys=True),
                "package_version": self.package_version,
            }
            for stage, seconds in self.timings.items():
                attrs[TIMING_PREFIX + stage] = np.float64(seconds)
            for role, report in (("source", self.source_repair), ("target", self.target_repair)):
                if report is not None:
                    attrs[f"{role}_repair"] = json.dumps(report, sort_keys=True)
            for name in ("orientation", "isometry", "collection"):
                if getattr(self, name) is not None:
                    attrs[name] = json.dumps(getattr(self, name), sort_keys=True)
            ev = self.evaluation
            if ev is not None:
                fh.create_dataset("errors", data=np.asarray(ev.errors, dtype=np.float64))
                attrs["mean_geodesic_error"] = np.float64(ev.mean_geodesic_error)
                attrs["n_evaluated"] = np.int64(np.size(ev.errors))
                attrs["geodesic_method"] = ev.method
                if ev.symmetric_errors is not None:
                    fh.create_dataset("symmetric_errors",
                                      data=np.asarray(ev.symmetric_errors, dtype=np.float64))
                    attrs["mean_symmetric_geodesic_error"] = np.float64(
                        ev.mean_symmetric_geodesic_error)
            fh.attrs.update(attrs)

        return write_hdf5_atomic(path, fill)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Correspondence:
        """Read a file written by :meth:`save`.

        Raises:
            StorageError: missing file, not HDF5, another format or version, missing data.
        """
        return read_hdf5(path, _load, what="a correspondence file")


def _check_format(fh: h5py.File) -> None:
    fmt = attr_text(fh.attrs.get("format", ""))
    if fmt != FORMAT:
        raise StorageError(f"not a {FORMAT!r} file (format attribute: {fmt!r})")
    version = int(fh.attrs.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise StorageError(f"unsupported format_version {version} (this fmap-hier reads "
                           f"version {FORMAT_VERSION})")
    missing = [name for name in ("fmap", "p2p") if name not in fh]
    missing += [name for name in ("source_name", "target_name", "source_hash", "target_hash",
                                  "n_source", "parameters") if name not in fh.attrs]
    if missing:
        raise StorageError("missing required dataset(s) or attribute(s): " + ", ".join(missing))


def _load(fh: h5py.File) -> Correspondence:
    _check_format(fh)
    a = fh.attrs
    evaluation = None
    if "errors" in fh and "mean_geodesic_error" in a:
        sym = fh["symmetric_errors"][()] if "symmetric_errors" in fh else None
        evaluation = Evaluation(
            mean_geodesic_error=float(a["mean_geodesic_error"]), errors=fh["errors"][()],
            mean_symmetric_geodesic_error=(float(a["mean_symmetric_geodesic_error"])
                                           if "mean_symmetric_geodesic_error" in a else None),
            symmetric_errors=sym, method=attr_text(a.get("geodesic_method", "heat")))
    return Correspondence(
        fmap=fh["fmap"][()], p2p=fh["p2p"][()].astype(np.int64),
        coarse_fmap=fh["coarse/fmap"][()] if "coarse/fmap" in fh else None,
        coarse_p2p=fh["coarse/p2p"][()].astype(np.int64) if "coarse/p2p" in fh else None,
        source_name=attr_text(a["source_name"]), target_name=attr_text(a["target_name"]),
        source_hash=attr_text(a["source_hash"]), target_hash=attr_text(a["target_hash"]),
        n_source=int(a["n_source"]), parameters=json.loads(attr_text(a["parameters"])),
        timings={k[len(TIMING_PREFIX):]: float(v) for k, v in a.items()
                 if k.startswith(TIMING_PREFIX)},
        evaluation=evaluation, package_version=attr_text(a.get("package_version", "unknown")),
        source_repair=_json_attr(a, "source_repair"), target_repair=_json_attr(a, "target_repair"),
        orientation=_json_attr(a, "orientation"), isometry=_json_attr(a, "isometry"),
        collection=_json_attr(a, "collection"))


def _json_attr(attrs: h5py.AttributeManager, name: str) -> Any:
    """The JSON attribute ``name`` decoded, or None when absent."""
    return json.loads(attr_text(attrs[name])) if name in attrs else None


def read_parameters(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``parameters`` and hashes of a result file, or None if it is missing or unreadable
    (used to decide whether a dataset run can skip a pair)."""
    try:
        with h5py.File(path, "r") as fh:
            _check_format(fh)
            return {"parameters": json.loads(attr_text(fh.attrs["parameters"])),
                    "source_hash": attr_text(fh.attrs["source_hash"]),
                    "target_hash": attr_text(fh.attrs["target_hash"])}
    except (OSError, KeyError, ValueError, TypeError, StorageError):
        return None
