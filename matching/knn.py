"""Nearest-neighbour search in spectral embeddings: the project's one implementation.

KD-trees degrade to brute force in the 30–100 dimensions of spectral embeddings, so this is a
blocked brute force on GEMM: ‖x − y‖² = ‖x‖² − 2 x·y + ‖y‖², with the query rows processed in
blocks that keep the (block × n_reference) distance matrix in a few MB.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from matching.errors import MatchingError
from matching.validation import check_count

_BLOCK_BYTES = 32 * 2**20
#: The arithmetics :func:`nearest_neighbors` offers.
PRECISIONS = ("double", "single")


def check_precision(name: str, value: str) -> str:
    """One of :data:`PRECISIONS`, else MatchingError naming the argument (here rather than in
    ``matching.validation``, which imports this module)."""
    if value not in PRECISIONS:
        raise MatchingError(f"{name} must be 'double' or 'single', got {value!r}")
    return value


def _search_arrays(query: np.ndarray, reference: np.ndarray, precision: str, name: str
                   ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The checked (q, d) and (r, d) points of a brute-force search in its arithmetic
    (:func:`nearest_neighbors`' ``precision``) and the float64 originals; ``name`` for the
    errors."""
    query = np.asarray(query, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    if query.ndim != 2 or reference.ndim != 2 or query.shape[1] != reference.shape[1]:
        raise MatchingError(f"{name} needs (q, d) and (r, d) arrays, got "
                            f"{query.shape} and {reference.shape}")
    if reference.shape[0] == 0:
        raise MatchingError(f"{name}: the reference set is empty")
    if not (np.isfinite(query).all() and np.isfinite(reference).all()):
        raise MatchingError(f"{name}: the embeddings contain NaN or inf")
    check_precision("precision", precision)
    exact = (query, reference)  # float64, for the distances of single-precision results
    if precision == "single" and query.shape[0] and query.shape[1]:
        centre = reference.mean(axis=0)
        query, reference = query - centre, reference - centre
        largest = max(np.abs(query).max(), np.abs(reference).max())
        if largest > 0:
            # A power of two scales exactly: the argmin is unchanged, float32 cannot overflow
            # or underflow into denormals.
            scale = np.ldexp(1.0, -int(np.frexp(largest)[1]))
            query, reference = query * scale, reference * scale
        query = query.astype(np.float32)
        reference = reference.astype(np.float32)
    return query, reference, exact


@njit(cache=True)
def _row_and_column_minima(cross, x_sq, y_sq, offset, row_best, col_dist, col_best):
    """:func:`mutual_nearest_neighbors`' pass over one row block (compiled; every index is a
    loop bound of the checked arrays): ``cross`` (b, r) = −2 X_block Yᵀ; each row's argmin
    of cross + ‖y‖² goes to ``row_best`` (b,), and each column's running minimum of the
    squared distance cross + ‖x‖² + ‖y‖² and its row (+ ``offset``) to ``col_dist``,
    ``col_best`` (r,). Strict comparisons: ties keep the lowest index, as numpy's argmin."""
    b, r = cross.shape
    for i in range(b):
        best = np.inf
        arg = 0
        for j in range(r):
            v = cross[i, j] + y_sq[j]
            if v < best:
                best = v
                arg = j
            v = v + x_sq[i]
            if v < col_dist[j]:
                col_dist[j] = v
                col_best[j] = i + offset
        row_best[i] = arg


def mutual_nearest_neighbors(X: np.ndarray, Y: np.ndarray, *, precision: str = "double"
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Both directions' nearest neighbours from one pass over the distances ‖x_i − y_j‖².

    ``nearest_neighbors(X, Y)`` and ``nearest_neighbors(Y, X)`` share their (q × r) distance
    matrix: its row minima are the first, its column minima the second. One blocked GEMM gives
    both (measured ~1.7× faster than the two searches at 5,000 × 5,000 points in 100
    dimensions); the column minima are merged across the row blocks.

    Args:
        X: (q, d) points. Y: (r, d) points (neither empty).
        precision: as :func:`nearest_neighbors` (single: both sets centred at Y's mean).

    Returns:
        ((q,) index of each X row's nearest Y row, (r,) index of each Y row's nearest X row),
        int64; ties go to the lowest index. The same neighbours as the two searches up to
        rounding near-ties (the two sums are rounded differently).
    """
    if np.shape(X)[0:1] == (0,):
        raise MatchingError("mutual_nearest_neighbors: the first point set is empty")
    X, Y, _ = _search_arrays(X, Y, precision, "mutual_nearest_neighbors")
    q, r = X.shape[0], Y.shape[0]
    x_sq = np.einsum("ij,ij->i", X, X)
    y_sq = np.einsum("ij,ij->i", Y, Y)
    y_t = np.ascontiguousarray(-2.0 * Y.T)
    block = max(1, min(q, _BLOCK_BYTES // (Y.itemsize * r)))
    row_best = np.empty(q, dtype=np.int64)
    col_best = np.zeros(r, dtype=np.int64)
    col_dist = np.full(r, np.inf, dtype=X.dtype)
    for start in range(0, q, block):
        stop = min(start + block, q)
        _row_and_column_minima(X[start:stop] @ y_t, x_sq[start:stop], y_sq, start,
                               row_best[start:stop], col_dist, col_best)
    return row_best, col_best


def nearest_neighbors(query: np.ndarray, reference: np.ndarray, *,
                      return_distances: bool = False,
                      precision: str = "double") -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Index of the nearest reference row for every query row (Euclidean).

    Args:
        query: (q, d) points.
        reference: (r, d) points.
        return_distances: also return the (q,) Euclidean distances.
        precision: "double" (exact up to float64 rounding) or "single": the distance GEMM in
            float32, on points centred at the reference mean (which keeps the cancellation in
            ‖y‖² − 2 x·y small) and scaled by a power of two to a largest coordinate in
            [0.5, 1) (exact, so neither overflow nor underflow can occur); returned distances
            are recomputed in double precision for the chosen neighbours.
            ``scripts/bench_knn.py`` (TOSCA-5K eigenvectors, 5,000 × 5,000, one thread): 1.9×
            faster at d = 30, 60 and 100, with the same neighbour for 100.00 % of the queries.
            Only near-ties can resolve differently (relative gap ≲ 1e-6 of the squared
            norms), so use it where the point map feeds a least-squares fit (ZoomOut's
            intermediate steps), not for a returned map.

    Returns:
        (q,) int64 indices into ``reference`` (ties go to the lowest index), and optionally the
        distances.
    """
    query, reference, exact = _search_arrays(query, reference, precision, "nearest_neighbors")
    q, r = query.shape[0], reference.shape[0]
    ref_sq = np.einsum("ij,ij->i", reference, reference)
    block = max(1, min(q, _BLOCK_BYTES // (reference.itemsize * r)))
    idx = np.empty(q, dtype=np.int64)
    dist = np.empty(q) if return_distances else None
    ref_t = np.ascontiguousarray(-2.0 * reference.T)
    for start in range(0, q, block):
        stop = min(start + block, q)
        # ‖y‖² − 2 x·y; the query norm is constant per row, so it does not change the argmin.
        # (queries × references) with a row-wise argmin: contiguous reductions, measured 2.5–3×
        # faster than the transposed layout on 5,000 × 5,000 searches.
        d = query[start:stop] @ ref_t
        d += ref_sq[None, :]
        best = np.argmin(d, axis=1)
        idx[start:stop] = best
        if dist is not None and query.dtype == np.float32:
            diff = exact[0][start:stop] - exact[1][best]
            dist[start:stop] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        elif dist is not None:
            qs = np.einsum("ij,ij->i", query[start:stop], query[start:stop])
            dist[start:stop] = np.sqrt(np.maximum(d[np.arange(stop - start), best] + qs, 0.0))
    if return_distances:
        return idx, dist
    return idx


def _scan_cells(query: np.ndarray, reference: np.ndarray, ref_sq: np.ndarray,
                cell_start: np.ndarray, probes: np.ndarray) -> np.ndarray:
    """Nearest row of ``reference`` (sorted by cell) among each query's probed cells.

    One GEMM per cell, between the queries that probe it and its rows, so the work runs at
    BLAS speed. A compiled scalar loop without fastmath (which the project avoids for
    determinism) measured about 3× slower on cat0 → cat3: 1.14 s for its scan alone against
    0.43 s for this whole search, 8 cells. Ties go to the lowest row. The queries of a cell are
    taken in blocks whose (block × cell) distance matrix stays within a few MB: cells and the
    queries probing them are uneven, and on a 445,848-vertex pair one unblocked cell product
    took 10 GB.
    """
    q, n_probe = probes.shape
    m = cell_start.size - 1
    best = np.full(q, np.inf)
    arg = np.full(q, np.iinfo(np.int64).max, dtype=np.int64)
    pair_query = np.repeat(np.arange(q, dtype=np.int64), n_probe)
    pair_cell = probes.ravel()
    order = np.argsort(pair_cell, kind="stable")
    pair_query, pair_cell = pair_query[order], pair_cell[order]
    bounds = np.searchsorted(pair_cell, np.arange(m + 1))
    for c in range(m):
        lo, hi = bounds[c], bounds[c + 1]
        start, stop = cell_start[c], cell_start[c + 1]
        if lo == hi or start == stop:
            continue
        cell_t = -2.0 * reference[start:stop].T
        block = max(1, _BLOCK_BYTES // (query.itemsize * (stop - start)))
        for b in range(lo, hi, block):
            rows = pair_query[b:min(b + block, hi)]  # distinct: a query probes a cell once
            d = query[rows] @ cell_t
            d += ref_sq[None, start:stop]
            j = np.argmin(d, axis=1)
            dj = d[np.arange(rows.size), j]
            gj = j + start
            better = (dj < best[rows]) | ((dj == best[rows]) & (gj < arg[rows]))
            best[rows[better]] = dj[better]
            arg[rows[better]] = gj[better]
    return arg


def partitioned_nearest_neighbors(query: np.ndarray, reference: np.ndarray, cells: np.ndarray,
                                  *, n_probe: int = 8, subcells: np.ndarray | None = None,
                                  n_subprobe: int = 16) -> np.ndarray:
    """Approximate nearest reference row of every query row, searching a few cells only.

    An inverted-file search: the reference rows are grouped by ``cells`` (e.g. the proxy
    vertex each fine vertex was merged into: compact patches of the surface, hence compact in a
    smooth spectral embedding); each query is compared with the centroids of all cells
    (:func:`nearest_neighbors`' GEMM), and then exactly with the rows of its ``n_probe``
    nearest cells. Cost O(q·(m + n_probe·r/m)·d) instead of O(q·r·d) for m cells. The result
    is the exact nearest neighbour whenever it lies in a probed cell; with ``n_probe ≥ m`` it
    is always exact.

    With ``subcells`` (a finer partition nested in ``cells``, e.g. from :func:`split_cells`)
    the search has two levels, so that its cost stops growing with the cell size: each query
    is compared with the centroids of the sub-cells of its ``n_probe`` nearest cells, then
    exactly with the rows of its ``n_subprobe`` nearest of those sub-cells. Cost
    O(q·(m + n_probe·s + n_subprobe·t)·d) for sub-cells of t rows, s per cell. The result is
    the exact nearest neighbour whenever it lies in a probed sub-cell.

    Args:
        query: (q, d), reference: (r, d) points.
        cells: (r,) non-negative cell label of each reference row (labels need not be dense).
        n_probe: cells searched per query.
        subcells: None, or (r,) non-negative sub-cell labels, each sub-cell inside one cell.
        n_subprobe: sub-cells searched per query (with ``subcells``).

    Returns:
        (q,) int64 indices into ``reference``.
    """
    query, reference, cells, subcells = _check_partition(query, reference, cells, n_probe,
                                                         subcells, n_subprobe)
    labels, dense = np.unique(cells, return_inverse=True)
    m = labels.size
    if subcells is not None:
        sub = np.unique(subcells, return_inverse=True)[1]
        parent = np.full(int(sub.max()) + 1, -1, dtype=np.int64)
        parent[sub] = dense
        if (parent[sub] != dense).any():
            raise MatchingError("subcells must be nested in cells: a sub-cell spans two cells")
        subcells = (sub, parent)
    counts = np.bincount(dense, minlength=m)
    probes, ranking, centre = _probe_cells(query, reference, dense, counts, n_probe,
                                           two_level=subcells is not None)
    if subcells is not None:
        return _two_level_search(query, ranking, centre, reference, dense, probes, subcells,
                                 n_subprobe)
    order = np.argsort(dense, kind="stable")
    sorted_ref = np.ascontiguousarray(reference[order])
    cell_start = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(counts, out=cell_start[1:])
    ref_sq = np.einsum("ij,ij->i", sorted_ref, sorted_ref)
    local = _scan_cells(query, sorted_ref, ref_sq, cell_start, probes)
    return order[local].astype(np.int64)


def _check_partition(query, reference, cells, n_probe, subcells, n_subprobe
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`partitioned_nearest_neighbors`' arguments checked: (query (q, d) contiguous
    float64, reference (r, d) float64, cells (r,), subcells (r,) or None)."""
    query = np.ascontiguousarray(query, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    cells = np.asarray(cells)
    if query.ndim != 2 or reference.ndim != 2 or query.shape[1] != reference.shape[1]:
        raise MatchingError(f"partitioned_nearest_neighbors needs (q, d) and (r, d) arrays, "
                            f"got {query.shape} and {reference.shape}")
    if cells.shape != (reference.shape[0],) or not np.issubdtype(cells.dtype, np.integer):
        raise MatchingError(f"cells must be ({reference.shape[0]},) integer labels, got "
                            f"{cells.shape} {cells.dtype}")
    if reference.shape[0] == 0:
        raise MatchingError("partitioned_nearest_neighbors: the reference set is empty")
    if cells.min() < 0:
        raise MatchingError("cells must be non-negative labels")
    check_count("n_probe", n_probe)
    if subcells is not None:
        subcells = np.asarray(subcells)
        if subcells.shape != cells.shape or not np.issubdtype(subcells.dtype, np.integer):
            raise MatchingError(f"subcells must be ({cells.size},) integer labels, got "
                                f"{subcells.shape} {subcells.dtype}")
        if subcells.min() < 0:
            raise MatchingError("subcells must be non-negative labels")
        check_count("n_subprobe", n_subprobe)
    if not (np.isfinite(query).all() and np.isfinite(reference).all()):
        raise MatchingError("partitioned_nearest_neighbors: the embeddings contain NaN or inf")
    return query, reference, cells, subcells


def _probe_cells(query, reference, dense, counts, n_probe, *, two_level
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Each query's ``n_probe`` nearest cells by centroid (cells ``dense`` (r,), dense labels
    of ``counts`` (m,) rows each): (probes (q, min(n_probe, m)) distinct cells per row, the
    queries the ranking used (q, d), the centre (d,) they were shifted by or None). With
    ``two_level`` the ranking is in float32 on points centred at the reference mean."""
    m = counts.size
    centroids = _label_means(reference, dense, counts)
    n_probe = int(min(n_probe, m))
    probes = np.empty((query.shape[0], n_probe), dtype=np.int64)  # distinct cells per row
    ranking = query
    centre = None
    if two_level:
        # The two-level search only ranks cells and sub-cells by their centroids (the final
        # scan is in double precision): in float32, on points centred at the reference mean
        # (small cancellation in ‖c‖² − 2 q·c), half the time of the largest GEMM.
        centre = reference.mean(axis=0)
        ranking = (query - centre).astype(np.float32)
        centroids = (centroids - centre).astype(np.float32)
    cen_sq = np.einsum("ij,ij->i", centroids, centroids)
    block = max(1, min(query.shape[0], _BLOCK_BYTES // (8 * m)))
    for start in range(0, query.shape[0], block):
        stop = min(start + block, query.shape[0])
        dist = cen_sq[None, :] - 2.0 * (ranking[start:stop] @ centroids.T)
        if n_probe < m and two_level:
            probes[start:stop] = _smallest(dist, n_probe)
        elif n_probe < m:
            probes[start:stop] = np.argpartition(dist, n_probe - 1, axis=1)[:, :n_probe]
        else:
            probes[start:stop] = np.arange(m)[None, :]
    return probes, ranking, centre


def _two_level_search(query, ranking, centre, reference, dense, probes, subcells, n_subprobe):
    """The sub-cell levels of :func:`partitioned_nearest_neighbors` (cells ``dense``, dense
    labels, and each query's probed cells ``probes`` (q, P) given; sub-cells are ranked with
    ``ranking``, the float32 queries centred at ``centre``; ``subcells`` = (dense sub-cell
    labels (r,), the cell of each sub-cell), checked nested)."""
    m = int(dense.max()) + 1
    sub, parent = subcells
    ms = parent.size
    # Number the sub-cells cell by cell, so the sub-cells of cell c are a contiguous range.
    by_parent = np.argsort(parent, kind="stable")
    renumber = np.empty(ms, dtype=np.int64)
    renumber[by_parent] = np.arange(ms)
    sub = renumber[sub]
    parent = parent[by_parent]
    sub_count = np.bincount(sub, minlength=ms)
    centroids = (_label_means(reference, sub, sub_count) - centre).astype(np.float32)
    cen_sq = np.einsum("ij,ij->i", centroids, centroids)
    first_sub = np.searchsorted(parent, np.arange(m + 1))  # sub-cells of c: first[c]..first[c+1]
    width = int(np.diff(first_sub).max())
    order = np.argsort(sub, kind="stable")
    sorted_ref = np.ascontiguousarray(reference[order])
    sub_start = np.zeros(ms + 1, dtype=np.int64)
    np.cumsum(sub_count, out=sub_start[1:])
    ref_sq = np.einsum("ij,ij->i", sorted_ref, sorted_ref)
    q, P = probes.shape
    n_sub = int(min(n_subprobe, P * width))
    out = np.empty(q, dtype=np.int64)
    # Queries in blocks whose (block × P·width) sub-cell distances stay within a few MB.
    block = max(1, min(q, _BLOCK_BYTES // (8 * P * width)))
    for start in range(0, q, block):
        stop = min(start + block, q)
        pb = probes[start:stop]
        dist = np.full((stop - start, P, width), np.inf)
        pair_row = np.repeat(np.arange(stop - start), P)
        pair_slot = np.tile(np.arange(P), stop - start)
        pair_cell = pb.ravel()
        by_cell = np.argsort(pair_cell, kind="stable")
        bounds = np.searchsorted(pair_cell[by_cell], np.arange(m + 1))
        for c in range(m):
            lo, hi = bounds[c], bounds[c + 1]
            if lo == hi:
                continue
            idx = by_cell[lo:hi]
            rows, slots = pair_row[idx], pair_slot[idx]
            a, b = first_sub[c], first_sub[c + 1]
            d = cen_sq[None, a:b] - 2.0 * (ranking[start + rows] @ centroids[a:b].T)
            dist[rows, slots, : b - a] = d
        flat = dist.reshape(stop - start, P * width)
        pick = _smallest(flat, n_sub) if n_sub < P * width \
            else np.broadcast_to(np.arange(P * width), flat.shape)
        picked = np.take_along_axis(flat, pick, axis=1)
        slot, j = np.divmod(pick, width)
        sub_probe = first_sub[np.take_along_axis(pb, slot, axis=1)] + j
        # Padding (a cell with fewer than `width` sub-cells) never wins over a real sub-cell;
        # where picked, it stands for the query's best sub-cell (a repeat changes nothing).
        best = sub_probe[np.arange(stop - start), np.argmin(picked, axis=1)]
        pad = ~np.isfinite(picked)
        sub_probe[pad] = np.broadcast_to(best[:, None], sub_probe.shape)[pad]
        sub_probe = _distinct_rows(sub_probe)
        local = _scan_cells(query[start:stop], sorted_ref, ref_sq, sub_start, sub_probe)
        out[start:stop] = order[local]
    return out


def _label_means(points: np.ndarray, labels: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(m, d) mean of the rows of ``points`` (r, d) that carry each dense label of ``labels``
    (r,) in range(m), ``counts`` (m,) rows each: one sparse product, which sums each label's
    rows in row order (as an accumulation would) at BLAS-like speed."""
    r = points.shape[0]
    members = sp.csr_matrix((np.ones(r), (labels, np.arange(r))), shape=(counts.size, r))
    return (members @ points) / counts[:, None]


@njit(cache=True)
def _smallest_rows(dist, k, out):
    """out[i] = the columns of the k smallest entries of row i (ties: lowest column), by
    insertion into a sorted k-list: ~k/4 comparisons per entry once the list is full, where
    ``np.argpartition`` on (q, 600) rows took a quarter of the two-level search."""
    n_cols = dist.shape[1]
    best = np.empty(k)
    for i in range(dist.shape[0]):
        size = 0
        for j in range(n_cols):
            d = dist[i, j]
            if size == k and not d < best[k - 1]:
                continue
            pos = size if size < k else k - 1
            while pos > 0 and best[pos - 1] > d:
                if pos < k:
                    best[pos] = best[pos - 1]
                    out[i, pos] = out[i, pos - 1]
                pos -= 1
            best[pos] = d
            out[i, pos] = j
            if size < k:
                size += 1


def _smallest(dist: np.ndarray, k: int) -> np.ndarray:
    """(b, k) int64 columns of the k smallest entries of each row of ``dist`` (b, c), k ≤ c
    (:func:`_smallest_rows`; NaN never occurs here: the distances are of finite points, and
    padding is +inf)."""
    out = np.empty((dist.shape[0], k), dtype=np.int64)
    _smallest_rows(np.ascontiguousarray(dist), k, out)
    return out


def _distinct_rows(probes: np.ndarray) -> np.ndarray:
    """Each row sorted with its repeated entries set to -1 (which :func:`_scan_cells` skips):
    a query must probe a cell at most once."""
    s = np.sort(probes, axis=1)
    rep = np.zeros_like(s, dtype=bool)
    rep[:, 1:] = s[:, 1:] == s[:, :-1]
    s[rep] = -1
    return s


def split_cells(points: np.ndarray, cells: np.ndarray, max_size: int) -> np.ndarray:
    """Sub-cells of at most ``max_size`` rows nested in ``cells``: each cell is cut in two
    through its centroid, across the principal direction of its ``points`` (a few power
    iterations of its covariance), until every part is small enough (or cannot be cut: all
    its points equal).

    Args:
        points: (r, d) coordinates of the rows (e.g. vertex positions, d = 3).
        cells: (r,) non-negative cell labels.
        max_size: the largest sub-cell, ≥ 1.

    Returns:
        (r,) int64 dense sub-cell labels; rows of one sub-cell share a cell.
    """
    points = np.asarray(points, dtype=np.float64)
    max_size = check_count("max_size", max_size)
    labels = np.unique(np.asarray(cells), return_inverse=True)[1].astype(np.int64)
    settled = np.zeros(int(labels.max()) + 1 if labels.size else 0, dtype=bool)
    while True:
        counts = np.bincount(labels, minlength=settled.size)
        split = (counts > max_size) & ~settled
        if not split.any():
            break
        rows = np.flatnonzero(split[labels])
        groups, g = np.unique(labels[rows], return_inverse=True)
        G = sp.csr_matrix((np.ones(rows.size), (g, np.arange(rows.size))),
                          shape=(groups.size, rows.size))
        X = points[rows]
        Y = X - (G @ X / counts[groups][:, None])[g]
        # Start from each group's point farthest from its centroid.
        norm = np.einsum("ij,ij->i", Y, Y)
        far = np.lexsort((-norm, g))
        v = Y[far[np.searchsorted(g[far], np.arange(groups.size))]]
        for _ in range(4):
            v = G @ (np.einsum("ij,ij->i", Y, v[g])[:, None] * Y)
            v /= np.maximum(np.linalg.norm(v, axis=1), 1e-300)[:, None]
        side = np.einsum("ij,ij->i", Y, v[g]) > 0.0
        moved = np.bincount(g, weights=side, minlength=groups.size)
        cut = (moved > 0) & (moved < np.bincount(g, minlength=groups.size))
        settled[groups[~cut]] = True
        new_id = settled.size + np.cumsum(cut) - 1  # one new label per cut group
        go = side & cut[g]
        labels[rows[go]] = new_id[g[go]]
        settled = np.concatenate([settled, np.zeros(int(cut.sum()), dtype=bool)])
    return np.unique(labels, return_inverse=True)[1].astype(np.int64)
