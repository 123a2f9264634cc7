"""Geodesic distance rows kept between evaluations of maps into one mesh.

Evaluating a point map into shape 1 costs one geodesic solve per ground-truth vertex of shape 1
(:func:`matching.evaluation.evaluate_map`); a dataset run evaluates every pair whose source is
the same shape against the same truth vertices, so the same solves were repeated for each of
its pairs (1,000–2,000 heat solves, seconds per pair at 5K vertices). :class:`DistanceRows`
keeps the rows of the most recently used meshes in memory, within a byte budget, and computes
only the rows a request lacks. A row is exactly what :func:`matching.geodesics.geodesic_distances`
returns for that source, so an evaluation gives the same numbers with and without it.

A mesh is recognised by a digest of its vertex and face arrays and the method, never by name.
The process-wide instance :data:`DISTANCE_ROWS` (budget :data:`ROWS_BUDGET_BYTES`) serves the
evaluator; requests larger than the budget are computed and not kept.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from matching.geodesics import geodesic_distances

__all__ = ["DISTANCE_ROWS", "ROWS_BUDGET_BYTES", "DistanceRows"]

#: Memory the process-wide cache may hold: 128 MiB is ~3,300 rows of a 5,000-vertex mesh (one
#: shape's truth and mirrored truth), ~600 of a 28K one (a 1,000-point truth there is not kept).
ROWS_BUDGET_BYTES = 128 * 2**20


@dataclass
class _Entry:
    sources: np.ndarray  # (m,) sorted unique vertex indices
    rows: np.ndarray     # (m, n) float64 distances from each source to every vertex


class DistanceRows:
    """An LRU store of geodesic distance rows, per mesh, within ``budget_bytes``."""

    def __init__(self, budget_bytes: int = ROWS_BUDGET_BYTES) -> None:
        self.budget_bytes = int(budget_bytes)
        self._entries: OrderedDict[bytes, _Entry] = OrderedDict()
        self._lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        """Bytes of distance rows held."""
        with self._lock:
            return self._held()

    def _held(self) -> int:
        return sum(e.rows.nbytes for e in self._entries.values())

    def clear(self) -> None:
        """Drop every row."""
        with self._lock:
            self._entries.clear()

    def rows(self, V: np.ndarray, F: np.ndarray, sources: np.ndarray, method: str
             ) -> tuple[np.ndarray, np.ndarray]:
        """Distance rows of ``sources`` on the mesh (V (n, 3), F (f, 3)).

        Args:
            sources: (s,) **sorted unique** vertex indices (checked by the caller).
            method: "heat" or "exact" (:mod:`matching.geodesics`).

        Returns:
            ``(position, D)``: D (m, n) float64 with D[position[j]] the distances from
            sources[j] to every vertex (D may hold more rows than asked for). Rows beyond the
            budget are computed all the same and not kept: a caller that cannot afford
            (s, n) floats at once computes them in blocks instead.
        """
        V = np.ascontiguousarray(V, dtype=np.float64)
        F = np.ascontiguousarray(F, dtype=np.int64)
        key = _mesh_key(V, F, method)
        with self._lock:
            entry = self._entries.pop(key, None)
        kept = entry
        have = np.zeros(0, dtype=np.int64) if entry is None else entry.sources
        missing = np.setdiff1d(sources, have, assume_unique=True)
        if missing.size:
            need = (have.size + missing.size) * V.shape[0] * 8
            if need <= self.budget_bytes:
                with self._lock:
                    # room first, so that the store never holds more than its budget plus
                    # the request being served
                    self._evict(self.budget_bytes - need)
            # the solves run outside the lock: another thread may add the same rows meanwhile
            fresh = geodesic_distances(V, F, missing, method=method)
            if entry is None:
                entry = _Entry(missing, fresh)
            else:
                merged = np.union1d(entry.sources, missing)
                rows = np.empty((merged.size, V.shape[0]))
                rows[np.searchsorted(merged, entry.sources)] = entry.rows
                rows[np.searchsorted(merged, missing)] = fresh
                entry = _Entry(merged, rows)
        position = np.searchsorted(entry.sources, sources)
        # a request beyond the budget is served and not kept; the mesh keeps the rows it had
        keep = entry if entry.rows.nbytes <= self.budget_bytes else kept
        if keep is not None:
            with self._lock:
                self._evict(self.budget_bytes - keep.rows.nbytes)
                self._entries[key] = keep
        return position, entry.rows

    def _evict(self, allowed: int) -> None:
        """Drop the least recently used meshes until at most ``allowed`` bytes are held (call
        with the lock held)."""
        while self._entries and self._held() > allowed:
            self._entries.popitem(last=False)


def _mesh_key(V: np.ndarray, F: np.ndarray, method: str) -> bytes:
    digest = hashlib.blake2b(digest_size=20)
    for part in (method.encode(), np.asarray(V.shape, dtype=np.int64).tobytes(), V.tobytes(),
                 np.asarray(F.shape, dtype=np.int64).tobytes(), F.tobytes()):
        digest.update(part)
    return digest.digest()


#: The evaluator's process-wide store (:func:`matching.evaluation.evaluate_map`).
DISTANCE_ROWS = DistanceRows()
