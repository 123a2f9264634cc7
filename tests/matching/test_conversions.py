"""nearest_neighbors and the fmap ↔ p2p conversions."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import icosphere

from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.knn import nearest_neighbors
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import laplacian_operators, normalize_area


def test_nearest_neighbors_matches_brute_force():
    rng = np.random.default_rng(0)
    query = rng.standard_normal((300, 40))
    ref = rng.standard_normal((500, 40))
    d = ((query[:, None, :] - ref[None, :, :]) ** 2).sum(-1)
    idx, dist = nearest_neighbors(query, ref, return_distances=True)
    assert np.array_equal(idx, d.argmin(axis=1))
    np.testing.assert_allclose(dist, np.sqrt(d.min(axis=1)), atol=1e-10)


def test_nearest_neighbors_blocks_give_the_same_answer(monkeypatch):
    rng = np.random.default_rng(1)
    query, ref = rng.standard_normal((257, 8)), rng.standard_normal((100, 8))
    full = nearest_neighbors(query, ref)
    import matching.knn as knn

    monkeypatch.setattr(knn, "_BLOCK_BYTES", 8 * 100 * 7)  # 7 query rows per block
    assert np.array_equal(nearest_neighbors(query, ref), full)


@pytest.mark.parametrize(
    ("query", "ref", "match"),
    [
        (np.zeros((3, 2)), np.zeros((3, 3)), "arrays"),
        (np.zeros((3, 2)), np.zeros((0, 2)), "empty"),
        (np.full((3, 2), np.nan), np.zeros((3, 2)), "NaN"),
    ],
)
def test_nearest_neighbors_bad_input(query, ref, match):
    with pytest.raises(MatchingError, match=match):
        nearest_neighbors(query, ref)


@pytest.fixture(scope="module")
def sphere_basis():
    V, F = icosphere(2)
    Vu, _ = normalize_area(V, F)
    L, m = laplacian_operators(Vu, F)
    return laplacian_eigenpairs(L, m, 16)[1], m


def test_identity_map_gives_identity_fmap_and_back(sphere_basis):
    phi, m = sphere_basis
    n = phi.shape[0]
    C = p2p_to_fmap(np.arange(n), phi, phi, m)
    np.testing.assert_allclose(C, np.eye(phi.shape[1]), atol=1e-10)
    assert np.array_equal(fmap_to_p2p(C, phi, phi), np.arange(n))
    assert np.array_equal(fmap_to_p2p(C, phi, phi, adjoint=True), np.arange(n))


def test_permutation_round_trip(sphere_basis):
    phi1, m1 = sphere_basis
    rng = np.random.default_rng(2)
    perm = rng.permutation(phi1.shape[0])  # vertex i of shape 2 is vertex perm[i] of shape 1
    phi2, m2 = phi1[perm], m1[perm]
    C = p2p_to_fmap(perm, phi1, phi2, m2)
    np.testing.assert_allclose(C, np.eye(phi1.shape[1]), atol=1e-10)
    assert np.array_equal(fmap_to_p2p(C, phi1, phi2), perm)
    assert np.array_equal(fmap_to_p2p(C, phi1, phi2, precision="single"), perm)
    cells = np.arange(phi1.shape[0]) % 7
    with pytest.raises(MatchingError, match="double precision only"):
        fmap_to_p2p(C, phi1, phi2, cells1=cells, precision="single")


def test_conversion_bad_inputs(sphere_basis):
    phi, m = sphere_basis
    n = phi.shape[0]
    with pytest.raises(MatchingError, match="shape"):
        p2p_to_fmap(np.arange(n - 1), phi, phi, m)
    with pytest.raises(MatchingError, match="values must lie"):
        p2p_to_fmap(np.full(n, n), phi, phi, m)
    with pytest.raises(MatchingError, match="integers"):
        p2p_to_fmap(np.zeros(n), phi, phi, m)
    with pytest.raises(MatchingError, match="eigenvectors"):
        fmap_to_p2p(np.eye(20), phi, phi)
