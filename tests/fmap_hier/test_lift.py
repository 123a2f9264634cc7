"""Lifting proxy maps to the fine meshes (fmap_hier.lift)."""

from __future__ import annotations

import numpy as np
import pytest

from fmap_hier.lift import lift_fmap, lift_point_map, representative_vertices, restrict_fmap
from fmap_hier.shape import prepare_shape
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from simplify.mesh_io import read_mesh


@pytest.fixture(scope="module")
def permuted_pair(tmp_path_factory):
    """Spot (X) and a vertex-permuted copy (Y), both prepared with 300-vertex proxies; the
    true fine map is p2p_YX = perm (target vertex j is source vertex perm[j])."""
    from fmap_hier.demo import example_mesh_path

    V, F = read_mesh(example_mesh_path())
    perm = np.random.default_rng(3).permutation(V.shape[0])
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(perm.size)
    cache = tmp_path_factory.mktemp("cache")
    x = prepare_shape((V, F), k=40, coarse=300, cache_dir=cache)
    y = prepare_shape((V[perm], inverse[F]), k=40, coarse=300, cache_dir=cache)
    return x, y, perm


def _exact_coarse_map(x, y, true_p2p):
    """The proxy map induced by the true fine map: proxy vertex ỹ → its representative fine
    vertex y → true source vertex → its proxy vertex."""
    sy = y.simplification
    reps_y = representative_vertices(y.unit_vertices, sy.vertices * y.scale, sy.assignment)
    return x.simplification.assignment[true_p2p[reps_y]]


def test_lift_recovers_the_fine_map_from_an_exact_coarse_map(permuted_pair):
    x, y, perm = permuted_pair
    kl = 20
    p2p_c = _exact_coarse_map(x, y, perm)
    C_c = p2p_to_fmap(p2p_c, x.coarse.evecs[:, :kl], y.coarse.evecs[:, :kl], y.coarse.mass)
    C = lift_fmap(C_c, x.simplification.fmap[:, :kl], y.simplification.fmap[:, :kl])
    C_true = p2p_to_fmap(perm, x.fine.evecs[:, :kl], y.fine.evecs[:, :kl], y.fine.mass)
    assert C.shape == (kl, kl)
    rel = np.linalg.norm(C - C_true) / np.linalg.norm(C_true)
    # The copy's proxy is the same proxy permuted, so the lift is exact up to rounding
    # (measured 4.2e-15, 2026-12-18).
    assert rel < 1e-12, rel
    # The point map it induces is the truth's own, which on this exact copy is the truth
    # (measured: every vertex, 2026-12-18).
    p2p = fmap_to_p2p(C, x.fine.evecs[:, :kl], y.fine.evecs[:, :kl])
    p2p_best = fmap_to_p2p(C_true, x.fine.evecs[:, :kl], y.fine.evecs[:, :kl])
    np.testing.assert_array_equal(p2p_best, perm)
    np.testing.assert_array_equal(p2p, perm)


def test_lift_of_the_identity_chain_is_exact():
    # If C_{Y,Ỹ} is invertible and the coarse map is C_{Y,Ỹ} C_true C_{X,X̃}⁻¹, the lift
    # returns C_true exactly (least squares with a square invertible system).
    rng = np.random.default_rng(0)
    k = 12
    red_x = rng.normal(size=(k, k)) + 3 * np.eye(k)
    red_y = rng.normal(size=(k, k)) + 3 * np.eye(k)
    C_true = rng.normal(size=(k, k))
    coarse = red_y @ C_true @ np.linalg.inv(red_x)
    np.testing.assert_allclose(lift_fmap(coarse, red_x, red_y), C_true, atol=1e-9)


def test_restriction_is_the_least_squares_inverse_of_the_lift():
    # Reduced maps with more coarse rows than fine columns (full column rank): restricting a
    # fine map to the proxies and lifting it back returns it exactly.
    rng = np.random.default_rng(2)
    red_x = rng.normal(size=(30, 20))
    red_y = rng.normal(size=(30, 20))
    C = rng.normal(size=(20, 20))
    coarse = restrict_fmap(C, red_x, red_y, size=(30, 30))
    assert coarse.shape == (30, 30)
    np.testing.assert_allclose(lift_fmap(coarse, red_x, red_y), C, atol=1e-9)
    # It minimises ‖C̃ A_X − A_Y C‖: the residual is orthogonal to the rows of A_X.
    residual = coarse @ red_x - red_y @ C
    np.testing.assert_allclose(residual @ red_x.T, 0.0, atol=1e-8)
    # A smaller size is the leading block of the full solution (all coarse rows are used).
    small = restrict_fmap(C, red_x, red_y, size=(10, 10))
    np.testing.assert_allclose(small, coarse[:10, :10], atol=1e-12)
    with pytest.raises(MatchingError, match="cannot restrict"):
        restrict_fmap(C, red_x, red_y, size=(40, 10))


def test_restriction_is_well_conditioned_across_a_near_degenerate_pair():
    # Fine eigenvectors k-1 and k nearly degenerate: the coarse basis mixes them by a 45°
    # rotation, so the leading k × k block of C_{X,X̃} is nearly singular but its full column
    # block is orthonormal. Restricting an orthogonal map must not blow it up.
    k, K = 20, 40
    R = np.eye(K)
    c = s = np.sqrt(0.5)
    R[k - 1, k - 1], R[k - 1, k], R[k, k - 1], R[k, k] = c, -s, s, c
    R[k - 1, k - 1] = R[k - 1, k - 1] * 1e-3  # the kept row almost loses fine vector k-1
    Q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(k, k)))
    red = R[:, :K]
    small = restrict_fmap(Q, red, red, size=(k, k))
    assert np.linalg.cond(red[:k, :k]) > 100  # the leading block is the trap
    assert np.linalg.norm(small, 2) < 1.5  # an orthogonal map stays of norm ~1
    naive = red[:k, :k] @ Q @ np.linalg.pinv(red[:k, :k])
    assert np.linalg.norm(naive, 2) > 10 * np.linalg.norm(small, 2)


def test_regularized_lift_solves_its_normal_equations():
    rng = np.random.default_rng(1)
    k = 8
    red_x, red_y, coarse = (rng.normal(size=(k, k)) for _ in range(3))
    lam_x, lam_y = np.sort(rng.uniform(0, 50, k)), np.sort(rng.uniform(0, 50, k))
    alpha = 0.3
    C = lift_fmap(coarse, red_x, red_y, regularization=alpha, evals_source=lam_x,
                  evals_target=lam_y)
    B = coarse @ red_x
    # gradient of ‖A C − B‖² + α Σ (λY_i − λX_j)² C_ij² vanishes at the solution
    W = (lam_y[:, None] - lam_x[None, :]) ** 2
    grad = red_y.T @ (red_y @ C - B) + alpha * W * C
    assert np.abs(grad).max() < 1e-8
    # and the regulariser pulls C towards commuting with the Laplacians
    C0 = lift_fmap(coarse, red_x, red_y)
    assert np.sum(W * C**2) < np.sum(W * C0**2)


def test_point_map_lift_through_assignments():
    # 6 fine target vertices on 3 proxy vertices; 4 fine source vertices on 2 proxy vertices
    V_src = np.array([[0.0, 0, 0], [0.1, 0, 0], [1, 0, 0], [1.2, 0, 0]])
    Vc_src = np.array([[0.09, 0, 0], [1.0, 0, 0]])
    assign_src = np.array([0, 0, 1, 1])
    reps = representative_vertices(V_src, Vc_src, assign_src)
    np.testing.assert_array_equal(reps, [1, 2])
    p2p_c = np.array([1, 0, 1])  # proxy target vertex → proxy source vertex
    assign_tgt = np.array([0, 0, 1, 2, 2, 1])
    np.testing.assert_array_equal(lift_point_map(p2p_c, assign_tgt, reps), [2, 2, 1, 2, 2, 1])


def test_lift_rejects_inconsistent_shapes():
    with pytest.raises(MatchingError, match="coarse rows"):
        lift_fmap(np.eye(5), np.eye(3), np.eye(5))
    with pytest.raises(MatchingError, match="NaN"):
        lift_fmap(np.full((2, 2), np.nan), np.eye(2), np.eye(2))
    with pytest.raises(MatchingError, match="evals"):
        lift_fmap(np.eye(2), np.eye(2), np.eye(2), regularization=1.0)
    with pytest.raises(MatchingError, match="no fine vertex"):
        representative_vertices(np.zeros((2, 3)), np.zeros((3, 3)), np.array([0, 1]))
    with pytest.raises(MatchingError, match=r"point map values must lie in \[0, 2\), found "
                                            r"\[0, 5\]"):
        lift_point_map(np.array([0, 5]), np.array([0, 1]), np.array([0, 1]))
