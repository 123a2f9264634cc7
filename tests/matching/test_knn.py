"""Nearest-neighbour search (matching.knn): exact GEMM search and the cell-restricted one."""

from __future__ import annotations

import numpy as np
import pytest

from matching.knn import MatchingError, nearest_neighbors, partitioned_nearest_neighbors


def _brute(query, reference):
    d = ((query[:, None, :] - reference[None, :, :]) ** 2).sum(-1)
    return d.argmin(1)


def test_exact_search_matches_brute_force():
    rng = np.random.default_rng(0)
    Q, R = rng.normal(size=(300, 7)), rng.normal(size=(500, 7))
    np.testing.assert_array_equal(nearest_neighbors(Q, R), _brute(Q, R))


def test_partitioned_search_is_exact_when_every_cell_is_probed():
    rng = np.random.default_rng(1)
    Q, R = rng.normal(size=(200, 5)), rng.normal(size=(400, 5))
    cells = rng.integers(0, 9, size=400) * 3 + 7  # sparse labels are fine
    np.testing.assert_array_equal(partitioned_nearest_neighbors(Q, R, cells, n_probe=9),
                                  _brute(Q, R))


def test_partitioned_search_finds_neighbours_in_compact_cells():
    # reference points in 40 tight clusters; labels = cluster; queries near the points
    rng = np.random.default_rng(2)
    centres = rng.normal(size=(40, 10)) * 5
    labels = np.repeat(np.arange(40), 25)
    R = centres[labels] + rng.normal(size=(1000, 10)) * 0.3
    Q = R[rng.choice(1000, 300, replace=False)] + rng.normal(size=(300, 10)) * 0.05
    exact = _brute(Q, R)
    approx = partitioned_nearest_neighbors(Q, R, labels, n_probe=2)
    assert np.mean(approx == exact) > 0.99
    # and with one probe it still returns a point of the right cluster
    one = partitioned_nearest_neighbors(Q, R, labels, n_probe=1)
    assert np.mean(labels[one] == labels[exact]) > 0.99


def test_partitioned_search_rejects_bad_input():
    R = np.zeros((4, 2))
    with pytest.raises(MatchingError, match="cells"):
        partitioned_nearest_neighbors(np.zeros((1, 2)), R, np.zeros(3, dtype=int))
    with pytest.raises(MatchingError, match="non-negative"):
        partitioned_nearest_neighbors(np.zeros((1, 2)), R, np.array([0, -1, 0, 0]))
    with pytest.raises(MatchingError, match="n_probe"):
        partitioned_nearest_neighbors(np.zeros((1, 2)), R, np.zeros(4, dtype=int), n_probe=0)
    with pytest.raises(MatchingError, match="NaN"):
        partitioned_nearest_neighbors(np.full((1, 2), np.nan), R, np.zeros(4, dtype=int))
    with pytest.raises(MatchingError, match="arrays"):
        partitioned_nearest_neighbors(np.zeros((1, 3)), R, np.zeros(4, dtype=int))
