"""Tests of matching.evaluation: .vts reading, geodesic errors, curves and map statistics."""

from __future__ import annotations

import numpy as np
import pytest
from meshes import grid, icosphere

import matching.evaluation as ev
from matching.distance_rows import DISTANCE_ROWS
from matching.errors import MatchingError
from matching.evaluation import (
    MatchEvaluation,
    bijectivity,
    coverage,
    cumulative_error_curve,
    edge_distortion,
    evaluate_map,
    geodesic_errors,
    identity_ground_truth,
    plot_cumulative_curves,
    read_vts,
    symmetric_geodesic_errors,
)

# ---------------------------------------------------------------------------------------------
# .vts files
# ---------------------------------------------------------------------------------------------


def test_read_vts_is_zero_based_keeps_repeats_and_ignores_blank_lines(tmp_path):
    p = tmp_path / "a.vts"
    p.write_text("3\n1  \n\n  2\n3\r\n\n\n")
    idx = read_vts(p)
    assert idx.dtype == np.int64
    np.testing.assert_array_equal(idx, [2, 0, 1, 2])


@pytest.mark.parametrize("content", ["", "\n  \n", "1\n2.5\n", "1\nfoo\n", "1 2\n", "0\n1\n",
                                     "-3\n"])
def test_read_vts_rejects_bad_files_naming_them(tmp_path, content):
    p = tmp_path / "broken_truth.vts"
    p.write_text(content)
    with pytest.raises(MatchingError, match="broken_truth.vts"):
        read_vts(p)


def test_read_vts_missing_file(tmp_path):
    with pytest.raises(MatchingError, match="nope.vts"):
        read_vts(tmp_path / "nope.vts")


def test_identity_ground_truth():
    g1, g2 = identity_ground_truth(4)
    np.testing.assert_array_equal(g1, np.arange(4))
    np.testing.assert_array_equal(g2, np.arange(4))
    with pytest.raises(MatchingError, match="n must be an integer >= 1, got 0"):
        identity_ground_truth(0)


# ---------------------------------------------------------------------------------------------
# geodesic errors
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flat():
    """A planar 6 × 6 grid of side 2.5 (area 6.25): geodesic = Euclidean distance."""
    V, F = grid(6)
    return V * 0.5, F


def test_geodesic_error_on_flat_grid_is_euclidean_over_sqrt_area(flat):
    V1, F1 = flat
    n1 = len(V1)
    rng = np.random.default_rng(3)
    # Shape 2 is abstract here (only the map's length matters): 9 vertices.
    p2p_21 = rng.integers(0, n1, size=9)
    gt_2 = np.array([0, 4, 4, 8, 2, 7])   # repeats allowed
    gt_1 = np.array([5, 30, 11, 11, 0, 35])
    err = geodesic_errors(V1, F1, p2p_21, gt_1, gt_2, method="exact")
    # Measured on shape 1, between where the map sends gt_2 and the true gt_1.
    expected = np.linalg.norm(V1[p2p_21[gt_2]] - V1[gt_1], axis=1) / np.sqrt(6.25)
    np.testing.assert_allclose(err, expected, rtol=1e-9, atol=1e-12)
    raw = geodesic_errors(V1, F1, p2p_21, gt_1, gt_2, method="exact", normalize=False)
    np.testing.assert_allclose(raw, expected * 2.5, rtol=1e-9, atol=1e-12)
    assert expected.max() > 0.2  # not a vacuous comparison


def test_identity_map_has_zero_error():
    V, F = icosphere(2)
    g1, g2 = identity_ground_truth(len(V))
    err = geodesic_errors(V, F, np.arange(len(V)), g1, g2)
    assert err.shape == (len(V),)
    assert np.abs(err).max() < 1e-8
    # and a shifted map does not
    assert geodesic_errors(V, F, np.roll(np.arange(len(V)), 1), g1, g2).mean() > 0.01


def test_blocked_distances_match_single_block(flat, monkeypatch):
    V1, F1 = flat
    # the blocked path is the one for rows beyond the kept rows' budget
    monkeypatch.setattr(DISTANCE_ROWS, "budget_bytes", 0)
    rng = np.random.default_rng(5)
    p2p = rng.integers(0, len(V1), size=len(V1))
    g1 = rng.integers(0, len(V1), size=50)
    g2 = rng.integers(0, len(V1), size=50)
    g1s = rng.integers(0, len(V1), size=50)
    whole = symmetric_geodesic_errors(V1, F1, p2p, g1, g1s, g2)
    direct = geodesic_errors(V1, F1, p2p, g1, g2)
    # A budget of 3 rows of distances per block forces many blocks.
    monkeypatch.setattr(ev, "_DIST_BLOCK_BYTES", 3 * 8 * len(V1))
    np.testing.assert_array_equal(symmetric_geodesic_errors(V1, F1, p2p, g1, g1s, g2), whole)
    np.testing.assert_array_equal(geodesic_errors(V1, F1, p2p, g1, g2), direct)
    # ... with one heat solver (one prefactorisation) for all the blocks
    import potpourri3d as pp3d

    built = []
    real = pp3d.MeshHeatMethodDistanceSolver

    def counting(*args, **kwargs):
        built.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(pp3d, "MeshHeatMethodDistanceSolver", counting)
    np.testing.assert_array_equal(geodesic_errors(V1, F1, p2p, g1, g2), direct)
    assert len(built) == 1


def test_geodesic_distance_blocks_are_the_distances(flat):
    from matching.geodesics import geodesic_distance_blocks, geodesic_distances

    V, F = flat
    sources = np.array([0, 5, 9, 5, 20])
    for method in ("heat", "exact"):
        whole = geodesic_distances(V, F, sources, method=method)
        parts = list(geodesic_distance_blocks(V, F, sources, block=2, method=method))
        assert [start for start, _ in parts] == [0, 2, 4]
        np.testing.assert_array_equal(np.vstack([D for _, D in parts]), whole)
    assert geodesic_distances(V, F, np.array([], dtype=np.int64)).shape == (0, len(V))


def test_symmetric_error_is_min_of_direct_and_mirrored(flat):
    V1, F1 = flat
    n1 = len(V1)
    ij = np.arange(n1)
    mirror = (5 - ij // 6) * 6 + ij % 6  # x ↦ 2.5 − x on the 6 × 6 grid
    assert np.allclose(V1[mirror, 0], 2.5 - V1[:, 0])
    g1, g2 = identity_ground_truth(n1)
    rng = np.random.default_rng(0)
    p2p = rng.integers(0, n1, size=n1)
    direct = geodesic_errors(V1, F1, p2p, g1, g2)
    mirrored = geodesic_errors(V1, F1, p2p, mirror, g2)
    sym = symmetric_geodesic_errors(V1, F1, p2p, g1, mirror, g2)
    np.testing.assert_allclose(sym, np.minimum(direct, mirrored), rtol=1e-12)
    assert (sym <= direct + 1e-15).all() and (sym < direct - 1e-3).any()
    # The mirror map is perfect up to symmetry and bad without it.
    assert np.abs(symmetric_geodesic_errors(V1, F1, mirror, g1, mirror, g2)).max() < 1e-8
    assert geodesic_errors(V1, F1, mirror, g1, g2).mean() > 0.2


def test_geodesic_error_bad_inputs(flat):
    V1, F1 = flat
    n1 = len(V1)
    p2p = np.zeros(10, dtype=np.int64)
    bad = [
        (lambda: geodesic_errors(V1, F1, p2p, [0, 1], [0]),                # length mismatch
         "gt_1 and gt_2 must have the same length, got 2 and 1"),
        (lambda: geodesic_errors(V1, F1, p2p, [0, n1], [0, 1]),            # gt_1 out of range
         rf"gt_1 values must lie in \[0, {n1}\), found \[0, {n1}\]"),
        (lambda: geodesic_errors(V1, F1, p2p, [0, 1], [0, 10]),            # gt_2 ≥ n2
         r"gt_2 values must lie in \[0, 10\), found \[0, 10\]"),
        (lambda: geodesic_errors(V1, F1, p2p.astype(float), [0], [0]),     # float map
         "p2p_21 must hold integers, got dtype float64"),
        (lambda: geodesic_errors(V1, F1, p2p + n1, [0], [0]),              # map out of range
         rf"p2p_21 values must lie in \[0, {n1}\), found \[{n1}, {n1}\]"),
        (lambda: geodesic_errors(V1, F1, p2p, [], []),                     # empty truth
         r"gt_1 must be a non-empty 1-D array of vertex indices, got shape \(0,\)"),
        (lambda: geodesic_errors(V1, F1, p2p, [0], [0], method="dijkstra"),
         "unknown geodesic method 'dijkstra'"),
        (lambda: symmetric_geodesic_errors(V1, F1, p2p, [0, 1], [0], [0, 1]),
         r"gt_1_sym must have the length of gt_1 \(2\), got 1"),
        (lambda: geodesic_errors(V1[:, :2], F1, p2p, [0], [0]),
         rf"shape 1: V must be an \(n, 3\) array with n >= 3, got shape \({n1}, 2\)"),
    ]
    for call, match in bad:
        with pytest.raises(MatchingError, match=match):
            call()


# ---------------------------------------------------------------------------------------------
# cumulative curves
# ---------------------------------------------------------------------------------------------


def test_cumulative_curve_hand_example():
    t, frac = cumulative_error_curve([0.1, 0.2, 0.2, 0.3], [0.0, 0.15, 0.2, 0.5])
    np.testing.assert_allclose(frac, [0.0, 0.25, 0.75, 1.0])
    np.testing.assert_array_equal(t, [0.0, 0.15, 0.2, 0.5])


def test_cumulative_curve_default_thresholds_monotone_and_reaches_one():
    errors = np.random.default_rng(2).random(500) * 0.2
    t, frac = cumulative_error_curve(errors)
    assert t.shape == frac.shape == (101,) and t[0] == 0.0 and t[-1] == 0.25
    assert (np.diff(frac) >= 0).all()
    assert frac[t >= errors.max()].min() == 1.0 and frac[t < errors.max()].max() < 1.0
    with pytest.raises(MatchingError, match="needs at least one error"):
        cumulative_error_curve([])
    with pytest.raises(MatchingError, match="thresholds must be ascending"):
        cumulative_error_curve([0.1], [0.2, 0.1])


def test_plot_writes_png_atomically(tmp_path):
    out = tmp_path / "plots" / "curves.png"
    rng = np.random.default_rng(0)
    res = plot_cumulative_curves({"a": rng.random(100) * 0.1, "b": rng.random(100) * 0.3}, out,
                                 title="test")
    assert res == out
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 1000
    assert [p.name for p in out.parent.iterdir()] == ["curves.png"]  # no temp file left
    with pytest.raises(MatchingError, match="needs at least one curve"):
        plot_cumulative_curves({}, tmp_path / "empty.png")


# ---------------------------------------------------------------------------------------------
# coverage, bijectivity, edge distortion
# ---------------------------------------------------------------------------------------------


def test_coverage_and_bijectivity_hand_made():
    assert coverage(np.array([0, 0, 1]), 4) == 0.5
    assert coverage(np.array([3, 2, 1, 0]), 4) == 1.0
    # i = 0 → 1 → 0 ✓, i = 1 → 0 → 1 ✓, i = 2 → 0 → 1 ✗
    assert bijectivity(np.array([1, 0, 0]), np.array([1, 0])) == pytest.approx(2 / 3)
    perm = np.random.default_rng(1).permutation(7)
    assert bijectivity(perm, np.argsort(perm)) == 1.0
    with pytest.raises(MatchingError, match=r"p2p_21 values must lie in \[0, 4\), found \[0, 4\]"):
        coverage(np.array([0, 4]), 4)
    with pytest.raises(MatchingError, match=r"p2p_21 values must lie in \[0, 2\), found \[0, 2\]"):
        bijectivity(np.array([0, 2]), np.array([0, 1]))  # 2 ≥ n1


def test_edge_distortion(flat):
    V, F = flat
    n = len(V)
    ident = np.arange(n)
    assert edge_distortion(V, F, V, F, ident) == pytest.approx(0.0, abs=1e-12)
    # Both shapes are scaled to unit area first: a uniformly scaled copy is not distorted.
    assert edge_distortion(V, F, 3.0 * V, F, ident) == pytest.approx(0.0, abs=1e-12)
    # Collapsing everything to one vertex shrinks every edge to length 0: distortion 1.
    assert edge_distortion(V, F, V, F, np.zeros(n, dtype=np.int64)) == pytest.approx(1.0)
    # Stretching shape 2 along x by 2 (then re-normalising area) distorts some edges.
    V2 = V * [2.0, 1.0, 1.0]
    assert edge_distortion(V, F, V2, F, ident) > 0.05


# ---------------------------------------------------------------------------------------------
# evaluate_map
# ---------------------------------------------------------------------------------------------


def test_evaluate_map_agrees_with_the_individual_measures(flat):
    V, F = flat
    n = len(V)
    ij = np.arange(n)
    mirror = (5 - ij // 6) * 6 + ij % 6
    rng = np.random.default_rng(4)
    p2p_21 = rng.integers(0, n, size=n)
    p2p_12 = rng.integers(0, n, size=n)
    g1, g2 = identity_ground_truth(n)
    res = evaluate_map(V, F, p2p_21, g1, g2, gt_1_sym=mirror, p2p_12=p2p_12, V2=V, F2=F)
    assert isinstance(res, MatchEvaluation)
    direct = geodesic_errors(V, F, p2p_21, g1, g2)
    np.testing.assert_allclose(res.errors, direct, rtol=1e-12)
    assert res.mean_error == pytest.approx(direct.mean())
    assert res.median_error == pytest.approx(np.median(direct))
    np.testing.assert_allclose(res.symmetric_errors,
                               symmetric_geodesic_errors(V, F, p2p_21, g1, mirror, g2),
                               rtol=1e-12)
    assert res.mean_symmetric_error <= res.mean_error
    assert res.coverage == coverage(p2p_21, n)
    assert res.bijectivity == bijectivity(p2p_21, p2p_12)
    assert res.edge_distortion == pytest.approx(edge_distortion(V, F, V, F, p2p_21))
    t, frac = res.curve()
    assert frac[-1] <= 1.0 and t.size == 101

    bare = evaluate_map(V, F, p2p_21, g1, g2)
    assert bare.symmetric_errors is None and bare.mean_symmetric_error is None
    assert bare.bijectivity is None and bare.edge_distortion is None
    with pytest.raises(MatchingError, match="pass both V2 and F2 .* or neither"):
        evaluate_map(V, F, p2p_21, g1, g2, V2=V)
