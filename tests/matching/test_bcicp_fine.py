"""matching.bcicp_fine: the original BCICP's repairs on full-resolution meshes."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import SPOT

from matching.api import mesh_spectrum
from matching.bcicp_fine import (
    _coverage,
    _graph,
    _inverse_fill,
    _local_smoothing,
    _nearest_safe_fill,
    _nearest_source,
    _outlier_copy,
    bcicp_fine_refine,
)
from matching.errors import MatchingError
from simplify import read_mesh, simplify_mesh


@pytest.fixture(scope="module")
def spot_pair():
    """A 900-vertex Spot and a rotated, vertex-permuted copy, unit area, with known truth."""
    V, F = read_mesh(SPOT)
    coarse = simplify_mesh(V, F, 900, cost="qem", k=5)
    V1, s1 = mesh_spectrum(coarse.vertices, coarse.faces, 50)
    rng = np.random.default_rng(5)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    perm = rng.permutation(V1.shape[0])  # vertex i of shape 2 is vertex perm[i] of shape 1
    V2 = V1[perm] @ Q.T
    F2 = np.argsort(perm)[coarse.faces]
    _, s2 = mesh_spectrum(V2, F2, 50)
    return V1, coarse.faces, s1, V2, F2, s2, perm


def test_nearest_marked_vertex_along_the_mesh_matches_a_multi_source_dijkstra(spot_pair):
    from scipy.sparse.csgraph import dijkstra

    V1, F1 = spot_pair[:2]
    g = _graph(V1, F1)
    rng = np.random.default_rng(2)
    queries = rng.choice(g.n, 200, replace=False)
    for share in (0.5, 0.02):  # marked vertices near every query, and far from most
        marked = rng.random(g.n) < share
        reference = dijkstra(g.lengths, indices=np.flatnonzero(marked), min_only=True)
        dist, nearest = _nearest_source(g, marked, queries)
        np.testing.assert_allclose(dist, reference[queries], rtol=1e-12)
        assert marked[nearest].all()
        assert (dist[marked[queries]] == 0).all()
        assert (nearest[marked[queries]] == queries[marked[queries]]).all()
        # the nearest vertex is at that distance from its query
        back = dijkstra(g.lengths, indices=queries[:20])[np.arange(20), nearest[:20]]
        np.testing.assert_allclose(back, dist[:20], rtol=1e-12)
        limit = float(np.median(dist))
        dist_l, nearest_l = _nearest_source(g, marked, queries, limit=limit)
        far = dist > limit
        assert (nearest_l[far] == -1).all() and np.isinf(dist_l[far]).all()
        np.testing.assert_array_equal(dist_l[~far], dist[~far])
    # nothing marked (or no path): −1 and inf
    dist, nearest = _nearest_source(g, np.zeros(g.n, dtype=bool), queries[:5])
    assert (nearest == -1).all() and np.isinf(dist).all()


def _error(V1, p2p, truth):
    return np.linalg.norm(V1[p2p] - V1[truth], axis=1).mean()


@pytest.mark.parametrize("smoothing", [True, False])
def test_a_damaged_isometry_is_repaired(spot_pair, smoothing):
    V1, F1, s1, V2, F2, s2, perm = spot_pair
    rng = np.random.default_rng(0)
    start = perm.copy()
    # a patch of shape 2 mapped to one wrong place, and 10 % of the vertices sent anywhere
    patch = np.argsort(np.linalg.norm(V2 - V2[0], axis=1))[:40]
    start[patch] = perm[np.argmax(np.linalg.norm(V2 - V2[0], axis=1))]
    noise = rng.random(perm.size) < 0.1
    start[noise] = rng.integers(0, V1.shape[0], noise.sum())
    res = bcicp_fine_refine(V1, F1, s1.evecs, V2, F2, s2.evecs, p2p_21=start, k=30, n_iter=4,
                            smoothing=smoothing)
    assert _error(V1, res.p2p_21, perm) < 0.2 * _error(V1, start, perm)
    # both directions end mostly consistent and covering
    assert res.coverage.shape == (5, 2) and (res.coverage[-1] > 0.6).all()
    assert np.mean(res.p2p_12[res.p2p_21] == np.arange(V2.shape[0])) > 0.5


def test_the_coverage_fills_only_raise_the_coverage(spot_pair):
    V1, F1, _, V2, F2, _, perm = spot_pair
    rng = np.random.default_rng(1)
    collapsed = perm.copy()
    collapsed[rng.random(perm.size) < 0.3] = perm[0]  # a third of shape 2 sent to one vertex
    inverse = np.argsort(perm)  # the true map 1 → 2
    n1 = V1.shape[0]
    filled = _inverse_fill(collapsed, inverse, n1)
    assert _coverage(filled, n1) > _coverage(collapsed, n1)
    # the true inverse tells each uncovered vertex its preimage: the truth comes back
    np.testing.assert_array_equal(filled, perm)
    safe = _nearest_safe_fill(collapsed, inverse, _graph(V2, F2), n1, 1.02)
    assert _coverage(safe, n1) >= _coverage(collapsed, n1)
    # every vertex that moved had a shared image, so no covered vertex was uncovered
    moved = safe != collapsed
    assert moved.any() and (np.bincount(collapsed, minlength=n1)[collapsed[moved]] >= 2).all()


def test_an_outlier_patch_copies_its_neighbours_images(spot_pair):
    V1, F1, _, V2, F2, _, perm = spot_pair
    g1, g2 = _graph(V1, F1), _graph(V2, F2)
    longest = max(g1.lengths.max(), g2.lengths.max())
    start = perm.copy()
    patch = np.argsort(np.linalg.norm(V2 - V2[0], axis=1))[:30]
    far = perm[np.argmax(np.linalg.norm(V2 - V2[0], axis=1))]
    start[patch] = far
    out = _outlier_copy(start, g2, g1, longest, 0.08)
    # the patch's images now lie next to the patch's true images (its border neighbours')
    err_before = np.linalg.norm(V1[start[patch]] - V1[perm[patch]], axis=1).mean()
    err_after = np.linalg.norm(V1[out[patch]] - V1[perm[patch]], axis=1).mean()
    assert err_after < 0.25 * err_before
    # outside the patch only its border band (end vertices of the cut edges) can change, and
    # only to a neighbour's image
    changed = np.flatnonzero((out != start) & ~np.isin(np.arange(perm.size), patch))
    near_patch = np.linalg.norm(V2[changed][:, None] - V2[patch][None], axis=2).min(axis=1)
    assert (near_patch <= 2 * longest).all()
    assert np.linalg.norm(V1[out[changed]] - V1[perm[changed]], axis=1).max() < 3 * longest


def test_the_local_smoothing_pulls_scattered_images_back_to_their_rings(spot_pair):
    V1, F1, _, V2, F2, _, perm = spot_pair
    g1, g2 = _graph(V1, F1), _graph(V2, F2)
    longest = max(g1.lengths.max(), g2.lengths.max())
    rng = np.random.default_rng(3)
    start = perm.copy()
    # isolated vertices of shape 2 (no two adjacent) sent anywhere: discontinuous, ring intact
    scattered = rng.choice(perm.size, 60, replace=False)
    E = g2.edges
    adjacent = np.isin(E[:, 0], scattered) & np.isin(E[:, 1], scattered)
    scattered = np.setdiff1d(scattered, E[adjacent].ravel())
    start[scattered] = rng.integers(0, V1.shape[0], scattered.size)
    out = _local_smoothing(start, g2, g1, longest)
    # each takes the image nearest its ring's mean image: its own true image or a neighbour of
    # it (measured: the true image for 35 of 37, 2026-12-25)
    err = np.linalg.norm(V1[out[scattered]] - V1[perm[scattered]], axis=1)
    assert (err <= longest).all() and np.mean(out[scattered] == perm[scattered]) > 0.8
    # a vertex whose ring is mapped continuously keeps its image
    touching = E[np.isin(E, scattered).any(axis=1)].ravel()
    far = np.setdiff1d(np.arange(perm.size), np.r_[scattered, touching])
    np.testing.assert_array_equal(out[far], start[far])
    # below the coverage gate nothing moves
    sparse = start.copy()
    sparse[rng.random(perm.size) < 0.6] = 0
    np.testing.assert_array_equal(_local_smoothing(sparse, g2, g1, longest), sparse)


def test_bad_inputs_are_refused(spot_pair):
    V1, F1, s1, V2, F2, s2, perm = spot_pair
    with pytest.raises(MatchingError, match="evecs1"):
        bcicp_fine_refine(V1, F1, s1.evecs[:, :10], V2, F2, s2.evecs, p2p_21=perm, k=20)
    with pytest.raises(MatchingError, match="point map"):
        bcicp_fine_refine(V1, F1, s1.evecs, V2, F2, s2.evecs, p2p_21=perm[:-1])
    with pytest.raises(MatchingError, match="outlier_fraction"):
        bcicp_fine_refine(V1, F1, s1.evecs, V2, F2, s2.evecs, p2p_21=perm, outlier_fraction=1)
