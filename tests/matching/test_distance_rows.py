"""Tests of matching.distance_rows: kept geodesic rows are the solver's rows, only missing rows
are solved, the budget and the LRU order hold, and evaluations do not change."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import grid, icosphere

import matching.distance_rows as dr
from matching.distance_rows import DISTANCE_ROWS, DistanceRows
from matching.evaluation import evaluate_map
from matching.geodesics import geodesic_distances


@pytest.fixture
def solves(monkeypatch):
    """Record the sources of every solve the store asks for."""
    asked = []
    real = dr.geodesic_distances

    def counting(V, F, sources, *, method="heat"):
        asked.append(np.asarray(sources).copy())
        return real(V, F, sources, method=method)

    monkeypatch.setattr(dr, "geodesic_distances", counting)
    return asked


def _rows_of(store, V, F, sources, method="heat"):
    position, D = store.rows(V, F, np.asarray(sources, dtype=np.int64), method)
    return D[position]


def test_rows_are_the_solvers_and_only_missing_rows_are_solved(solves):
    V, F = icosphere(2)
    store = DistanceRows(budget_bytes=2**20)
    first = _rows_of(store, V, F, [1, 4, 7])
    np.testing.assert_array_equal(first, geodesic_distances(V, F, [1, 4, 7]))
    both = _rows_of(store, V, F, [0, 4, 7, 30])
    np.testing.assert_array_equal(both, geodesic_distances(V, F, [0, 4, 7, 30]))
    again = _rows_of(store, V, F, [1, 30])
    np.testing.assert_array_equal(again, geodesic_distances(V, F, [1, 30]))
    assert [a.tolist() for a in solves] == [[1, 4, 7], [0, 30]]
    assert store.nbytes == 5 * len(V) * 8


def test_meshes_and_methods_are_told_apart(solves):
    V, F = icosphere(2)
    store = DistanceRows(budget_bytes=2**20)
    moved = V * 2.0
    a = _rows_of(store, V, F, [3])
    b = _rows_of(store, moved, F, [3])
    np.testing.assert_allclose(b, 2.0 * a, rtol=1e-6)
    exact = _rows_of(store, V, F, [3], method="exact")
    np.testing.assert_array_equal(exact, geodesic_distances(V, F, [3], method="exact"))
    assert len(solves) == 3


def test_the_budget_holds_and_the_least_recent_mesh_goes_first(solves):
    V1, F1 = icosphere(2)
    V2, F2 = grid(12)
    row1, row2 = len(V1) * 8, len(V2) * 8
    store = DistanceRows(budget_bytes=4 * row1 + 2 * row2)
    _rows_of(store, V1, F1, [0, 1, 2, 3])
    _rows_of(store, V2, F2, [0, 1])
    assert store.nbytes == 4 * row1 + 2 * row2
    _rows_of(store, V2, F2, [2])  # V2 grows past the budget: V1 (least recent) goes
    assert store.nbytes == 3 * row2
    _rows_of(store, V1, F1, [0])
    assert len(solves) == 4 and store.nbytes <= store.budget_bytes
    # a request larger than the whole budget is answered, not kept, and evicts nothing
    held = store.nbytes
    big = _rows_of(store, V1, F1, np.arange(store.budget_bytes // row1 + 1))
    np.testing.assert_array_equal(big, geodesic_distances(V1, F1, np.arange(len(big))))
    assert store.nbytes == held


def test_an_evaluation_is_the_same_with_and_without_kept_rows(monkeypatch):
    V, F = grid(14)
    rng = np.random.default_rng(3)
    g1, g2, gs = (rng.integers(0, len(V), 60) for _ in range(3))
    maps = [rng.integers(0, len(V), len(V)) for _ in range(2)]
    DISTANCE_ROWS.clear()
    kept = [evaluate_map(V, F, p, g1, g2, gt_1_sym=gs) for p in maps]
    assert DISTANCE_ROWS.nbytes > 0
    monkeypatch.setattr(DISTANCE_ROWS, "budget_bytes", 0)
    for p, ev in zip(maps, kept, strict=True):
        fresh = evaluate_map(V, F, p, g1, g2, gt_1_sym=gs)
        np.testing.assert_array_equal(fresh.errors, ev.errors)
        np.testing.assert_array_equal(fresh.symmetric_errors, ev.symmetric_errors)
