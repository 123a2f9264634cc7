"""Nearest-neighbour search (matching.knn): exact GEMM search and the cell-restricted one."""

from __future__ import annotations

import numpy as np
import pytest

from matching.errors import MatchingError
from matching.knn import (
    mutual_nearest_neighbors,
    nearest_neighbors,
    partitioned_nearest_neighbors,
    split_cells,
)


def _brute(query, reference):
    d = ((query[:, None, :] - reference[None, :, :]) ** 2).sum(-1)
    return d.argmin(1)


def _clusters(seed, n_clusters, per, dim, query_noise):
    """(reference in tight clusters, cluster labels, 300 queries near reference points)."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(n_clusters, dim)) * 5
    labels = np.repeat(np.arange(n_clusters), per)
    R = centres[labels] + rng.normal(size=(labels.size, dim)) * 0.3
    Q = R[rng.choice(labels.size, 300, replace=False)] + rng.normal(size=(300, dim)) * query_noise
    return R, labels, Q


def test_exact_search_matches_brute_force():
    rng = np.random.default_rng(0)
    Q, R = rng.normal(size=(300, 7)), rng.normal(size=(500, 7))
    np.testing.assert_array_equal(nearest_neighbors(Q, R), _brute(Q, R))


@pytest.mark.parametrize("block_bytes", [None, 8 * 500, 8 * 500 * 7])
def test_mutual_search_gives_both_directions(monkeypatch, block_bytes):
    import matching.knn as knn

    if block_bytes is not None:  # 1 or 7 query rows per block: the column minima merge
        # 300 or 43 times
        monkeypatch.setattr(knn, "_BLOCK_BYTES", block_bytes)
    rng = np.random.default_rng(3)
    X, Y = rng.normal(size=(300, 7)), rng.normal(size=(500, 7))
    X[17] = X[5]  # a tie among the X rows: the lower index wins
    row, col = mutual_nearest_neighbors(X, Y)
    np.testing.assert_array_equal(row, _brute(X, Y))
    np.testing.assert_array_equal(col, _brute(Y, X))
    assert 17 not in col
    row32, col32 = mutual_nearest_neighbors(X, Y, precision="single")
    assert (row32 == row).mean() > 0.99 and (col32 == col).mean() > 0.99
    with pytest.raises(MatchingError, match="empty"):
        mutual_nearest_neighbors(np.zeros((0, 7)), Y)
    with pytest.raises(MatchingError, match="empty"):
        mutual_nearest_neighbors(X, np.zeros((0, 7)))
    with pytest.raises(MatchingError, match="NaN"):
        mutual_nearest_neighbors(np.full((2, 7), np.nan), Y)
    with pytest.raises(MatchingError, match=r"\(q, d\)"):
        mutual_nearest_neighbors(X, Y[:, :3])


def test_partitioned_search_is_exact_when_every_cell_is_probed():
    rng = np.random.default_rng(1)
    Q, R = rng.normal(size=(200, 5)), rng.normal(size=(400, 5))
    cells = rng.integers(0, 9, size=400) * 3 + 7  # sparse labels are fine
    np.testing.assert_array_equal(partitioned_nearest_neighbors(Q, R, cells, n_probe=9),
                                  _brute(Q, R))


def test_partitioned_search_blocks_large_cells_without_changing_the_result(monkeypatch):
    # uneven cells: one holds most of the points; a tiny block budget splits every cell's
    # queries into many blocks, and the answer must not change (nor differ from brute force
    # when every cell is probed)
    from matching import knn

    rng = np.random.default_rng(3)
    Q, R = rng.normal(size=(300, 6)), rng.normal(size=(500, 6))
    cells = np.where(rng.random(500) < 0.8, 0, rng.integers(1, 6, size=500))
    whole = partitioned_nearest_neighbors(Q, R, cells, n_probe=2)
    monkeypatch.setattr(knn, "_BLOCK_BYTES", 512)  # 512 / (8 · ~400 rows) -> 1-row blocks
    np.testing.assert_array_equal(partitioned_nearest_neighbors(Q, R, cells, n_probe=2), whole)
    np.testing.assert_array_equal(partitioned_nearest_neighbors(Q, R, cells, n_probe=6),
                                  _brute(Q, R))


def test_partitioned_search_finds_neighbours_in_compact_cells():
    # reference points in 40 tight clusters; labels = cluster; queries near the points
    R, labels, Q = _clusters(2, 40, 25, 10, 0.05)
    exact = _brute(Q, R)
    # Approximate by design: at most one of the 300 queries may miss (measured: none,
    # 2026-12-18; the bound allows one near-tie resolved differently by another BLAS).
    approx = partitioned_nearest_neighbors(Q, R, labels, n_probe=2)
    assert np.sum(approx != exact) <= 1
    # and with one probe it still returns a point of the right cluster (measured: all 300)
    one = partitioned_nearest_neighbors(Q, R, labels, n_probe=1)
    assert np.sum(labels[one] != labels[exact]) <= 1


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


def test_single_precision_search_agrees_with_double():
    # Spectral-embedding-like data, with a common offset large enough that float32 without the
    # centring gets most neighbours wrong (cancellation in ‖y‖² − 2 x·y), and a decaying spread
    # over 60 dimensions.
    rng = np.random.default_rng(3)
    scale = 1.0 / (1.0 + np.arange(60))
    R = 300.0 + rng.normal(size=(2000, 60)) * scale
    Q = R[rng.choice(2000, 700)] + rng.normal(size=(700, 60)) * scale * 0.05
    exact, d_exact = nearest_neighbors(Q, R, return_distances=True)
    single, d_single = nearest_neighbors(Q, R, return_distances=True, precision="single")
    np.testing.assert_array_equal(exact, _brute(Q, R))
    # Only near-ties may resolve differently, and then to a point (almost) as near.
    # (measured: none of the 700 differs, 2026-12-18; at most one near-tie may)
    assert np.sum(single != exact) <= 1
    d_chosen = np.linalg.norm(Q - R[single], axis=1)
    np.testing.assert_allclose(d_chosen, d_exact, rtol=1e-3, atol=1e-6)
    # the returned distances are those of the chosen neighbours, in double precision
    np.testing.assert_allclose(d_single, d_chosen, rtol=1e-12)
    _, d_self = nearest_neighbors(R[:5], R, return_distances=True, precision="single")
    np.testing.assert_array_equal(d_self, 0.0)


@pytest.mark.parametrize("magnitude", [1e-30, 1e30])
def test_single_precision_search_is_scale_free(magnitude):
    # float32 would underflow (1e-30² is below its range) or overflow (1e30²) without the
    # power-of-two scaling; with it the search is the one at unit scale.
    rng = np.random.default_rng(4)
    Q, R = rng.normal(size=(50, 4)), rng.normal(size=(80, 4))
    np.testing.assert_array_equal(
        nearest_neighbors(Q * magnitude, R * magnitude, precision="single"), _brute(Q, R))


def test_single_precision_search_edge_cases_and_bad_precision():
    R = np.random.default_rng(5).normal(size=(6, 3))
    assert nearest_neighbors(np.zeros((0, 3)), R, precision="single").shape == (0,)
    np.testing.assert_array_equal(nearest_neighbors(np.zeros((3, 3)), np.zeros((4, 3)),
                                                    precision="single"), 0)  # ties → lowest
    Q = R
    with pytest.raises(MatchingError, match="precision"):
        nearest_neighbors(Q, R, precision="half")


def test_split_cells_nests_and_bounds_the_sizes():
    rng = np.random.default_rng(4)
    X = rng.normal(size=(3000, 3))
    cells = rng.integers(0, 7, size=3000) * 2  # sparse labels
    sub = split_cells(X, cells, 50)
    counts = np.bincount(sub)
    assert counts.max() <= 50 and counts.min() >= 1
    assert np.array_equal(np.unique(sub), np.arange(sub.max() + 1))  # dense
    for k in range(sub.max() + 1):  # nested: one cell per sub-cell
        assert np.unique(cells[sub == k]).size == 1
    # Cuts through the centroid across the principal direction: compact parts, far fewer
    # than one per point and about 2·n / max_size at most.
    assert sub.max() + 1 <= 2 * 3000 // 50 + 7
    np.testing.assert_array_equal(split_cells(X, cells, 50), sub)  # deterministic
    # Points that cannot be told apart stay together, whatever the size.
    same = split_cells(np.zeros((100, 3)), np.zeros(100, dtype=int), 10)
    assert np.unique(same).size == 1


def test_two_level_search_is_exact_when_everything_is_probed():
    rng = np.random.default_rng(5)
    Q, R = rng.normal(size=(300, 6)), rng.normal(size=(800, 6))
    cells = rng.integers(0, 5, size=800) * 3 + 1
    sub = split_cells(R[:, :3], cells, 20)
    got = partitioned_nearest_neighbors(Q, R, cells, n_probe=5, subcells=sub,
                                        n_subprobe=10**6)
    np.testing.assert_array_equal(got, _brute(Q, R))


def test_two_level_search_blocks_without_changing_the_result(monkeypatch):
    from matching import knn

    rng = np.random.default_rng(6)
    Q, R = rng.normal(size=(200, 5)), rng.normal(size=(600, 5))
    cells = rng.integers(0, 6, size=600)
    sub = split_cells(R, cells, 16)
    whole = partitioned_nearest_neighbors(Q, R, cells, n_probe=3, subcells=sub, n_subprobe=5)
    monkeypatch.setattr(knn, "_BLOCK_BYTES", 2048)
    np.testing.assert_array_equal(
        partitioned_nearest_neighbors(Q, R, cells, n_probe=3, subcells=sub, n_subprobe=5),
        whole)


def test_two_level_search_finds_neighbours_in_compact_cells():
    # 20 tight clusters of 100 points, each its own cell, split into sub-cells of ≤ 25.
    R, labels, Q = _clusters(7, 20, 100, 8, 0.02)
    exact = _brute(Q, R)
    sub = split_cells(R, labels, 25)
    got = partitioned_nearest_neighbors(Q, R, labels, n_probe=2, subcells=sub, n_subprobe=4)
    # Approximate by design; measured 2026-12-24: 300 of 300 found (the bound allows 3).
    assert np.sum(got != exact) <= 3
    assert np.sum(labels[got] != labels[exact]) == 0


def test_two_level_search_rejects_bad_subcells():
    R = np.random.default_rng(8).normal(size=(6, 2))
    cells = np.array([0, 0, 0, 1, 1, 1])
    with pytest.raises(MatchingError, match="nested"):
        partitioned_nearest_neighbors(R[:1], R, cells, subcells=np.array([0, 0, 1, 1, 2, 2]))
    with pytest.raises(MatchingError, match="subcells must be"):
        partitioned_nearest_neighbors(R[:1], R, cells, subcells=np.zeros(5, dtype=int))
    with pytest.raises(MatchingError, match="n_subprobe"):
        partitioned_nearest_neighbors(R[:1], R, cells, subcells=cells, n_subprobe=0)


def test_smallest_columns_per_row():
    from matching.knn import _smallest

    rng = np.random.default_rng(9)
    for dtype in (np.float32, np.float64):
        D = rng.normal(size=(200, 37)).astype(dtype)
        D[0] = 1.0  # all tied: the lowest columns
        D[1, 5:] = np.inf  # fewer finite entries than k: the padding fills the rest
        got = _smallest(D, 7)
        want = np.argsort(D, axis=1, kind="stable")[:, :7]
        for row_got, row_want in zip(got, want, strict=True):
            assert set(row_got) == set(row_want)
        np.testing.assert_array_equal(np.sort(got[0]), np.arange(7))
        assert set(range(5)) <= set(got[1])  # the 5 finite entries are among the 7
