"""The mirror check of non-isometric pairs (fmap_hier.mirror_check) and its place in the
pipeline: a mirrored refined map is replaced by its refined mirrored candidate, a map that
keeps its orientation costs no second refinement, and near-isometric pairs are untouched."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from meshes import bilateral_creature_pair

import fmap_hier.pipeline as pipeline
from fmap_hier.mirror_check import check_mirror, mirror_image
from fmap_hier.pipeline import PairOptions, match_shapes
from fmap_hier.shape import prepare_shape

SHAPE = {"k": 40, "coarse": 400}
NONISO = PairOptions(pair_kind="non-isometric")


@pytest.fixture(scope="module")
def creatures():
    return bilateral_creature_pair()


@pytest.fixture(scope="module")
def prepared(creatures):
    src, tgt, _ = creatures
    return (prepare_shape(src, name="creature", cache=False, **SHAPE),
            prepare_shape(tgt, name="bent", cache=False, **SHAPE))


def _never():
    raise AssertionError("the mirrored candidate was built for a map that keeps its orientation")


def test_the_mirror_image_goes_through_the_proxy_cells(prepared, creatures):
    x, _ = prepared
    mirror = creatures[2]
    n = x.n_vertices
    images = mirror_image(x, np.arange(n))
    reps = x.proxy_representatives()
    np.testing.assert_array_equal(images, reps[x.symmetry.p2p[x.simplification.assignment]])
    # within about a proxy cell of the exact mirror image (cells of ~n / 400 vertices)
    U = x.unit_vertices
    cell = np.sqrt(1.0 / SHAPE["coarse"])
    assert np.median(np.linalg.norm(U[images] - U[mirror], axis=1)) < 2 * cell


def test_on_a_fine_mesh_the_mirror_image_is_the_symmetry_itself(creatures):
    x = prepare_shape(creatures[0], cache=False, k=40, coarse=0)
    p2p = np.random.default_rng(0).integers(0, x.n_vertices, x.n_vertices)
    np.testing.assert_array_equal(mirror_image(x, p2p), x.symmetry.p2p[p2p])
    bare = replace(x, symmetry=None)
    with pytest.raises(ValueError, match="no self-symmetry"):
        mirror_image(bare, p2p)


def test_a_map_that_keeps_its_orientation_builds_no_candidate(prepared):
    x, _ = prepared
    identity = np.arange(x.n_vertices)
    check, kept = check_mirror(x, x, identity, "the map", _never)
    assert kept == "the map" and check.choice == "fitted" and check.candidate_score is None
    assert check.score > 0.9 and check.mirror_score < 0.2
    assert check.as_dict() == {"score": check.score, "mirror_score": check.mirror_score,
                               "candidate_score": None, "choice": "fitted"}


def test_a_mirrored_map_is_replaced_by_a_candidate_that_keeps_the_orientation(prepared,
                                                                             creatures):
    x, _ = prepared
    mirror, identity = creatures[2], np.arange(x.n_vertices)
    built = []

    def candidate():
        built.append(True)
        return "the candidate", identity

    check, kept = check_mirror(x, x, mirror, "the map", candidate)
    assert built and kept == "the candidate" and check.choice == "mirrored"
    assert check.score < 0.1 < 0.9 < check.mirror_score and check.candidate_score > 0.9


def test_a_candidate_that_scores_no_higher_leaves_the_map(prepared, creatures):
    x, _ = prepared
    mirror = creatures[2]
    check, kept = check_mirror(x, x, mirror, "the map", lambda: ("the candidate", mirror))
    assert kept == "the map" and check.choice == "fitted"
    assert check.candidate_score == check.score  # built, scored, and not taken


def test_only_non_isometric_pairs_get_the_check(prepared):
    x, y = prepared
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        near = match_shapes(x, y, PairOptions())
        far = match_shapes(x, y, NONISO)
        off = match_shapes(x, y, replace(NONISO, symmetry=False))
        given = match_shapes(x, y, NONISO, initial_map=near.p2p)
    assert near.orientation["mirror_check"] is None and "mirror_check" not in near.timings
    record = far.orientation["mirror_check"]
    assert record["choice"] in ("fitted", "mirrored") and "mirror_check" in far.timings
    assert record["score"] <= 1 and record["mirror_score"] <= 1
    # --no-symmetry, and a map the caller gave (its orientation is the caller's): no check
    assert off.orientation["mirror_check"] is None
    assert given.orientation["mirror_check"] is None


def _mirrored_match(monkeypatch, x):
    """Make the proxy match return its map's mirror image (a flipped match)."""
    real = pipeline._match_level

    def flipped(*args, **kwargs):
        res = real(*args, **kwargs)
        return replace(res, p2p_21=x.symmetry.p2p[res.p2p_21])

    monkeypatch.setattr(pipeline, "_match_level", flipped)


def _three_matches(monkeypatch, x, y, options):
    """(plain, checked, unchecked) with the identity truth: the pair as the pipeline matches
    it, then with a flipped match (:func:`_mirrored_match`) checked and unchecked."""
    gt = (np.arange(x.n_vertices), np.arange(x.n_vertices))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = match_shapes(x, y, options, gt=gt)
        _mirrored_match(monkeypatch, x)
        checked = match_shapes(x, y, options, gt=gt)
        unchecked = match_shapes(x, y, replace(options, symmetry=False), gt=gt)
    return plain, checked, unchecked


def test_a_flipped_non_isometric_match_is_repaired(prepared, monkeypatch):
    """A mirrored proxy match, lifted and polished, scores below its mirror image: the
    mirrored candidate (that mirror image, polished) is taken, and is as good as the map the
    pipeline makes without the flip. (On this near-isometric creature the non-isometric
    treatment itself is poor, 0.46 against 0.08 as near-isometric, but it keeps the
    orientation; the check is about the orientation.)"""
    x, y = prepared
    plain, checked, unchecked = _three_matches(monkeypatch, x, y, NONISO)
    assert plain.orientation["mirror_check"]["choice"] == "fitted"
    record = checked.orientation["mirror_check"]
    assert record["choice"] == "mirrored" and record["candidate_score"] > record["score"]
    assert checked.orientation["score"] == pytest.approx(record["candidate_score"])
    assert unchecked.orientation["score"] < 0.5 < 0.9 < checked.orientation["score"]
    assert checked.mean_geodesic_error == pytest.approx(plain.mean_geodesic_error, rel=0.1)


def test_direct_matching_checks_its_fine_bcicp_the_same_way(creatures, monkeypatch):
    x = prepare_shape(creatures[0], cache=False, k=40, coarse=0)
    y = prepare_shape(creatures[1], cache=False, k=40, coarse=0)
    plain, checked, unchecked = _three_matches(monkeypatch, x, y, NONISO)
    assert checked.isometry["fine_refine"] == "bcicp"
    assert plain.orientation["mirror_check"]["choice"] == "fitted"
    assert checked.orientation["mirror_check"]["choice"] == "mirrored"
    # the flipped map (score 0.02, error 0.28) repaired: the polished mirror image keeps the
    # orientation and is within a quarter of the unflipped map's error (0.042 against 0.038)
    assert unchecked.orientation["score"] < 0.1 < 0.9 < checked.orientation["score"]
    assert checked.mean_geodesic_error < 1.25 * plain.mean_geodesic_error
    assert checked.mean_geodesic_error < 0.25 * unchecked.mean_geodesic_error


def test_the_command_line_summary_reports_the_check():
    from fmap_hier.commands.match import orientation_summary

    check = {"score": 0.43, "mirror_score": 0.59, "candidate_score": 0.68, "choice": "mirrored"}
    record = {"score": 0.68, "suspect": True, "source_symmetry": True, "target_symmetry": True,
              "search": None, "mirror_check": check}
    text = orientation_summary(record)
    assert "mirror image scores 0.590" in text and "kept the mirrored map" in text
    quiet = orientation_summary({**record, "mirror_check": {**check, "candidate_score": None,
                                                            "choice": "fitted"}})
    assert "mirror image scores 0.590" in quiet and "candidate" not in quiet


def test_the_polished_mirror_is_the_mirror_image_after_a_short_fine_bcicp(prepared,
                                                                          monkeypatch):
    """polished_mirror: the fine BCICP from S_X ∘ T, at most MIRROR_POLISH_ITERATIONS, no
    smoothing; the proxy map mirrored with it and its functional map recomputed."""
    import fmap_hier.mirror_check as mc
    from fmap_hier.polish import proxy_fmap

    x, y = prepared
    rng = np.random.default_rng(2)
    T = rng.integers(0, x.n_vertices, y.n_vertices)
    coarse = rng.integers(0, x.coarse.evecs.shape[0], y.coarse.evecs.shape[0])
    calls = []

    def recording(xs, ys, p2p, options, *, lifted):
        calls.append((p2p.copy(), options.fine_bcicp_iterations, lifted))
        return np.eye(3), p2p[::-1].copy()

    monkeypatch.setattr(mc, "fine_bcicp", recording)
    for asked, run in ((10, mc.MIRROR_POLISH_ITERATIONS), (1, 1)):
        fmap, p2p, coarse_fmap, coarse_p2p = mc.polished_mirror(
            x, y, T, coarse, replace(NONISO, fine_bcicp_iterations=asked))
        start, iterations, lifted = calls[-1]
        np.testing.assert_array_equal(start, mirror_image(x, T))
        assert iterations == run and lifted
        np.testing.assert_array_equal(p2p, start[::-1])
        np.testing.assert_array_equal(coarse_p2p, x.symmetry.p2p[coarse])
        np.testing.assert_allclose(coarse_fmap, proxy_fmap(x, y, coarse_p2p, NONISO))
    assert mc.polished_mirror(x, y, T, None, NONISO)[2:] == (None, None)


def test_a_polish_other_than_bcicp_rebuilds_the_candidate_from_the_matched_map(
        prepared, monkeypatch):
    """With a ZoomOut polish (``fine_refine_nonisometric``; the fine BCICP's size limit) the
    mirrored candidate is lifted and polished again from the mirrored proxy map."""
    x, y = prepared
    options = replace(NONISO, fine_refine_nonisometric="zoomout")
    plain, checked, unchecked = _three_matches(monkeypatch, x, y, options)
    assert plain.isometry["fine_refine"] == checked.isometry["fine_refine"] == "zoomout"
    assert checked.orientation["mirror_check"]["choice"] == "mirrored"
    assert unchecked.orientation["score"] < 0.5 < 0.9 < checked.orientation["score"]
    assert checked.mean_geodesic_error == pytest.approx(plain.mean_geodesic_error, rel=0.1)
