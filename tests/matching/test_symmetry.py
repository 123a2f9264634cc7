"""Mirror flips: the orientation test, self-symmetry, region repair and the orientation search.

The synthetic creature (tests/helpers/meshes.py) is exactly left/right symmetric (x ↦ −x maps
its vertex set onto itself), so its symmetry, a mirrored map and a map with one side swapped are
known.
"""

from __future__ import annotations

import numpy as np
import pytest
from meshes import bilateral_creature, chiral_blob

from matching.api import initial_map_terms, match_meshes, mesh_spectrum
from matching.conversions import p2p_to_fmap
from matching.descriptors import descriptors
from matching.errors import MatchingError
from matching.symmetry import (
    SUSPECT_SCORE,
    SYMMETRY_ORIENT_RATIOS,
    commutation_regions,
    flip_regions,
    mirrored_regions,
    orientation_score,
    reversing_fits,
    self_symmetry,
    sign_starts,
    symmetry_quality,
)


@pytest.fixture(scope="module")
def creature_pair():
    """Source, a bent copy (same vertex order: the truth is the identity) and the source's
    exact mirror map, with K = 60 unit-area spectra."""
    V1, F1, mirror = bilateral_creature()
    V2, F2, _ = bilateral_creature(bend=0.35)
    U1, s1 = mesh_spectrum(V1, F1, 60)
    _, s2 = mesh_spectrum(V2, F2, 60)
    return V1, F1, V2, F2, mirror, s1, s2, U1


def _mean_error(U1: np.ndarray, p2p: np.ndarray) -> float:
    """Mean Euclidean distance (unit area) of each image from the true (identity) one."""
    return float(np.linalg.norm(U1[p2p] - U1, axis=1).mean())


def test_orientation_score_of_identity_and_mirror(creature_pair):
    V1, F1, V2, F2, mirror, *_ = creature_pair
    n = len(V1)
    assert orientation_score(V1, F1, V1, F1, np.arange(n)).score == 1.0
    assert orientation_score(V1, F1, V1, F1, mirror).score == 0.0
    direct = orientation_score(V1, F1, V2, F2, np.arange(n))
    mirrored = orientation_score(V1, F1, V2, F2, mirror)
    assert direct.score == 1.0 and mirrored.score == 0.0  # the bend keeps every triangle's side
    assert direct.degenerate == 0.0 and direct.reversed_share == 0.0
    assert set(np.unique(mirrored.face_signs)) == {-1}


def test_orientation_score_measures_a_swapped_part(creature_pair):
    V1, F1, V2, F2, mirror, *_ = creature_pair
    n = len(V1)
    side = np.linalg.norm(V1 - V1[np.argmax(V1[:, 0] * (V1[:, 2] < 0))], axis=1) < 1.8
    partial = np.where(side, mirror, np.arange(n))
    score = orientation_score(V1, F1, V2, F2, partial).score
    # measured 0.701 for 28.5 % of the vertices swapped (2026-12-18)
    assert abs(score - (1 - side.mean())) < 0.03
    assert 0.0 < score < SUSPECT_SCORE


def test_orientation_score_ignores_scale_and_rigid_motion(creature_pair):
    V1, F1, V2, F2, mirror, *_ = creature_pair
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    partial = np.where(V1[:, 0] > 0.3, mirror, np.arange(len(V1)))
    a = orientation_score(V1, F1, V2, F2, partial)
    b = orientation_score(3.0 * V1 @ R.T + 1.0, F1, 0.5 * V2 - 2.0, F2, partial)
    assert a.score == pytest.approx(b.score, abs=1e-12)
    np.testing.assert_array_equal(a.face_signs, b.face_signs)


def test_orientation_score_of_a_collapsed_map_is_nan(creature_pair):
    V1, F1, V2, F2, *_ = creature_pair
    s = orientation_score(V1, F1, V2, F2, np.zeros(len(V2), dtype=np.int64))
    assert np.isnan(s.score) and s.degenerate == 1.0


def test_orientation_score_rejects_bad_maps(creature_pair):
    V1, F1, V2, F2, *_ = creature_pair
    with pytest.raises(MatchingError, match="shape"):
        orientation_score(V1, F1, V2, F2, np.arange(5))
    with pytest.raises(MatchingError, match=r"values must lie in \[0, 642\)"):
        orientation_score(V1, F1, V2, F2, np.full(len(V2), len(V1)))


def test_self_symmetry_recovers_the_mirror(creature_pair):
    V1, F1, _, _, mirror, s1, _, _ = creature_pair
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    sym = self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d)
    assert sym is not None and sym.accepted
    np.testing.assert_array_equal(sym.p2p, mirror)  # measured: exact (2026-12-18)
    assert sym.score == 0.0 and sym.involution_error == 0.0
    assert sym.descriptor_residual < 1e-6 and sym.displacement > 0.2  # measured 0.275


def test_self_symmetry_refines_given_reversing_fits_to_the_mirror(creature_pair):
    V1, F1, _, _, mirror, s1, _, _ = creature_pair
    terms = initial_map_terms(V1, F1, s1, k_init=20)
    fits = reversing_fits(terms, s1.evals, s1.evecs, s1.mass)
    assert len(fits) == len(SYMMETRY_ORIENT_RATIOS) and all(C.shape == (20, 20) for C in fits)
    # a reversing map: the leading antisymmetric eigenfunctions change sign under it
    assert min(np.trace(C) for C in fits) < 20 - 2
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    sym = self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d, starts=fits)
    assert sym is not None and sym.accepted
    np.testing.assert_array_equal(sym.p2p, mirror)


def test_self_symmetry_uses_the_given_starts_instead_of_its_fits(creature_pair):
    V1, F1, _, _, _, s1, _, _ = creature_pair
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    # from the identity, ZoomOut stays at the identity, which is no symmetry: none accepted
    assert self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d, starts=[np.eye(20)]) is None
    with pytest.raises(MatchingError, match=r"starts\[1\] must be a square map of 2 to "
                       r"k_final = 40 eigenvectors a side, got shape \(10, 12\)"):
        self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d,
                      starts=[np.eye(20), np.eye(10, 12)])
    with pytest.raises(MatchingError, match=r"starts\[0\] must be a square map"):
        self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d, starts=[np.eye(41)])


def test_sign_starts_flip_the_odd_eigenfunctions(creature_pair):
    """On the exact mirror's shape, the parity of each simple eigenfunction is known (its
    correlation with itself through the mirror); one of the sign starts is exactly it, and
    refined it recovers the mirror."""
    V1, F1, _, _, mirror, s1, _, _ = creature_pair
    terms = initial_map_terms(V1, F1, s1, k_init=20)
    starts = sign_starts(terms.coefficients, s1.evals)
    assert starts and all(np.allclose(np.abs(C), np.eye(len(C))) for C in starts)
    k = len(starts[0])
    assert len(starts) == k - 1 and all(C[0, 0] == 1 for C in starts)
    assert [int((np.diag(C) < 0).sum()) for C in starts] == list(range(1, k))
    # the eigenvalues kept are simple: none within 5 % of its predecessor
    lam = s1.evals[:k]
    assert np.all(np.diff(lam[1:]) >= 0.05 * lam[2:])
    phi = s1.evecs[:, :k]
    parity = np.sign(np.einsum("ij,ij->j", s1.mass[:, None] * phi, phi[mirror]))
    assert any(np.array_equal(np.diag(C), parity) for C in starts)
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    sym = self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d, starts=starts)
    assert sym is not None
    np.testing.assert_array_equal(sym.p2p, mirror)


def test_sign_starts_need_simple_leading_eigenvalues():
    A = np.ones((20, 3))
    # the 3rd eigenvalue repeats the 2nd: fewer than SIGN_MIN_K simple ones, no start
    assert sign_starts(A, np.array([0.0, 1.0, 2.0, 2.02] + [float(i) for i in range(3, 19)])) == []
    starts = sign_starts(A, np.arange(20, dtype=float), max_k=6)
    assert len(starts) == 5 and starts[0].shape == (6, 6)
    # the clearest splits: ‖a_i‖ of φ1..φ5 = 0.5, 0.01, 0.4, 0.02, 0.3; sorted 0.01, 0.02 | 0.3,
    # 0.4, 0.5, so the largest gap of the logs is after m = 2, the next after m = 1
    B = np.array([[1.0], [0.5], [0.01], [0.4], [0.02], [0.3]])
    evals = np.arange(6, dtype=float)
    (clearest,) = sign_starts(B, evals, max_starts=1)
    np.testing.assert_array_equal(np.diag(clearest), [1, 1, -1, 1, -1, 1])
    two = sign_starts(B, evals, max_starts=2)
    assert [int((np.diag(C) < 0).sum()) for C in two] == [1, 2]
    assert len(sign_starts(B, evals)) == 5
    with pytest.raises(MatchingError, match="min_gap must be a relative gap"):
        sign_starts(A, np.arange(20, dtype=float), min_gap=1.5)
    with pytest.raises(MatchingError, match="evals must be a 1-D array"):
        sign_starts(A, np.full(20, np.nan))


def test_reversing_fits_need_the_orientation_operators(creature_pair):
    V1, F1, _, _, _, s1, _, _ = creature_pair
    terms = initial_map_terms(V1, F1, s1, k_init=20, orientation=False)
    with pytest.raises(MatchingError, match="needs the orientation operators"):
        reversing_fits(terms, s1.evals, s1.evecs, s1.mass)


def test_self_symmetry_is_none_without_a_mirror_symmetry():
    V, F = chiral_blob()
    _, s = mesh_spectrum(V, F, 40)
    d = descriptors(s.evals, s.evecs, s.mass)
    assert self_symmetry(V, F, s.evals, s.evecs, s.mass, d) is None


def test_symmetry_quality_refuses_the_identity_and_an_arbitrary_map(creature_pair):
    V1, F1, _, _, _, s1, _, _ = creature_pair
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    n = len(V1)
    ident = symmetry_quality(V1, F1, np.arange(n), d, s1.mass)
    assert ident.score == 1.0 and ident.displacement == 0.0 and not ident.accepted
    arbitrary = symmetry_quality(V1, F1, np.random.default_rng(1).permutation(n), d, s1.mass)
    assert arbitrary.descriptor_residual > 0.9 and not arbitrary.accepted  # measured ~1


def test_self_symmetry_rejects_bad_sizes(creature_pair):
    V1, F1, _, _, _, s1, _, _ = creature_pair
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    with pytest.raises(MatchingError, match="k_init must be an integer in"):
        self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d, k_init=100)
    with pytest.raises(MatchingError, match="k_final must be an integer in"):
        self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d, k_init=20, k_final=10)


def test_mirrored_regions_find_the_swapped_side(creature_pair):
    V1, F1, V2, F2, mirror, _, s2, _ = creature_pair
    n = len(V1)
    side = V1[:, 0] > 0.4
    partial = np.where(side, mirror, np.arange(n))
    # the mirrored counterpart of the true map is the mirror itself
    region = mirrored_regions(V1, V2, F2, s2.mass, partial, mirror, mirror)
    assert (region == side).mean() > 0.97  # measured on the smoothed boundary (2026-12-18)
    np.testing.assert_array_equal(flip_regions(partial, mirror, region)[region & side],
                                  np.flatnonzero(region & side))
    with pytest.raises(MatchingError, match="min_area"):
        mirrored_regions(V1, V2, F2, s2.mass, partial, mirror, mirror, min_area=1.5)
    with pytest.raises(MatchingError, match="mass2"):
        mirrored_regions(V1, V2, F2, s2.mass[:-1], partial, mirror, mirror)


def _one_limb_swapped(V1: np.ndarray, mirror: np.ndarray, radius: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(the limb: (n,) bool, a point map that sends it to its mirror image while its mirrored
    partner is mapped right) for the creature with the identity as the truth."""
    limb = np.linalg.norm(V1 - V1[np.argmax(V1[:, 0] * (V1[:, 2] < 0))], axis=1) < radius
    limb &= ~limb[mirror]
    return limb, np.where(limb, mirror, np.arange(len(V1)))


def test_commutation_regions_find_the_swapped_limb_and_its_partner(creature_pair):
    V1, F1, V2, F2, mirror, _, s2, _ = creature_pair
    limb, swapped = _one_limb_swapped(V1, mirror, 1.0)
    parts = commutation_regions(V1, V2, F2, s2.mass, swapped, mirror, mirror)
    assert len(parts) == 2
    found = [np.isin(np.arange(len(V1)), part) for part in parts]
    # one part is the limb, the other its partner (measured: all of each, and 81 % of each part
    # is in it: the 1-ring smoothing widens them by a ring)
    for side in (limb, limb[mirror]):
        best = max(found, key=lambda region: (region & side).sum())
        assert (best & side).sum() == side.sum() and (best & side).sum() > 0.75 * best.sum()
    # a map that commutes with the symmetries has no such part: the truth and its mirror image
    assert commutation_regions(V1, V2, F2, s2.mass, np.arange(len(V1)), mirror, mirror) == []
    assert commutation_regions(V1, V2, F2, s2.mass, mirror, mirror, mirror) == []
    with pytest.raises(MatchingError, match="values must lie in"):
        commutation_regions(V1, V2, F2, s2.mass, swapped, mirror, mirror + len(V1))
    with pytest.raises(MatchingError, match="min_area"):
        commutation_regions(V1, V2, F2, s2.mass, swapped, mirror, mirror, min_area=-0.1)


def test_search_with_both_symmetries_repairs_a_swapped_limb(creature_pair):
    from matching.conversions import fmap_to_p2p
    from matching.orientation_search import search_orientation

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    _, swapped = _one_limb_swapped(V1, mirror, 1.5)
    k = 30
    phi1, phi2 = s1.evecs[:, :k], s2.evecs[:, :k]

    def convert(C):  # a refinement too weak to repair the limb alone
        return C, fmap_to_p2p(C, phi1, phi2)

    start = p2p_to_fmap(swapped, phi1, phi2, s2.mass)
    one = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                             mirror, convert)
    both = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                              mirror, convert, symmetry2=mirror)
    assert not any(name.startswith("commuted") for name in one.scores)
    assert both.choice.startswith("commuted part")
    assert both.scores[both.choice] > one.scores[one.choice]
    assert both.residuals[both.choice] < one.residuals[one.choice]
    # measured 0.0362 against 0.0381 (2026-12-18)
    assert _mean_error(U1, both.p2p_21) < _mean_error(U1, one.p2p_21) - 0.001
    assert set(both.as_dict()["scores"]) > set(one.as_dict()["scores"])


def test_search_mirrors_a_mirror_image_through_the_target_when_the_source_symmetry_is_poor(
        creature_pair):
    from matching.conversions import fmap_to_p2p
    from matching.orientation_search import search_orientation

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    k = 30
    phi1, phi2 = s1.evecs[:, :k], s2.evecs[:, :k]

    def convert(C):  # a refinement too weak to repair a part alone
        return C, fmap_to_p2p(C, phi1, phi2)

    # S1 is the mirror except on one limb, which it leaves in place: every map sent through
    # it keeps that limb's part of the map in the wrong class
    limb, _ = _one_limb_swapped(V1, mirror, 1.5)
    poor = np.where(limb | limb[mirror], np.arange(len(V1)), mirror)
    start = p2p_to_fmap(mirror, phi1, phi2, s2.mass)  # the global mirror image
    one = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                             poor, convert)
    both = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                              poor, convert, symmetry2=mirror)
    assert not any(name.endswith("∘T") for name in one.scores)
    # the mirror-class starts composed with the target's (exact) symmetry: the truth
    assert {"fitted∘T"} <= set(both.scores) and "S∘fitted∘T" not in both.scores
    assert both.choice.endswith("∘T")
    assert _mean_error(U1, one.p2p_21) > 0.05     # a limb stays swapped (measured 0.101)
    assert _mean_error(U1, both.p2p_21) < 0.015   # measured 0.0090 (2026-12-25)


def test_choice_prefers_the_target_mirrored_candidates_when_the_mirror_class_fits_far_better():
    from matching.orientation_search import MIRROR_RESIDUAL_RATIO, _prefer_target_mirrored

    scores = {"fitted": 0.9, "fitted∘S": 0.1, "fitted∘S∘T": 0.88, "S∘fitted∘T": 0.1}
    residuals = {"fitted": 1.5, "fitted∘S": 0.5, "fitted∘S∘T": 2.0, "S∘fitted∘T": 0.4}
    # the chosen map is three times rougher than the best mirror image: a partial flip made
    # through a poor S1, and the direct-class candidate made through the target's symmetry wins
    assert MIRROR_RESIDUAL_RATIO * 0.4 < 1.5
    assert _prefer_target_mirrored("fitted", scores, residuals) == "fitted∘S∘T"
    # within the ratio, or with no target-mirrored candidate of the direct class, no change
    assert _prefer_target_mirrored("fitted", scores, {**residuals, "fitted": 0.75}) == "fitted"
    assert _prefer_target_mirrored("fitted", {**scores, "fitted∘S∘T": 0.2}, residuals) \
        == "fitted"
    # a mirrored choice (every candidate mirrored) and no mirror class at all: no change
    assert _prefer_target_mirrored("fitted∘S", scores, residuals) == "fitted∘S"
    assert _prefer_target_mirrored("fitted", {"fitted": 0.9}, {"fitted": 1.0}) == "fitted"


def test_search_takes_the_reverse_direction_when_it_is_right(creature_pair):
    from matching.conversions import fmap_to_p2p
    from matching.orientation_search import search_orientation

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    n = len(V1)
    k = 30
    phi1, phi2 = s1.evecs[:, :k], s2.evecs[:, :k]

    def convert(C):  # a refinement too weak to repair anything alone
        return C, fmap_to_p2p(C, phi1, phi2)

    def convert_back(C):
        return C, fmap_to_p2p(C, phi2, phi1)

    # forward: a scrambled start in neither orientation class; reverse: the truth (identity)
    scrambled = np.random.default_rng(1).permutation(n)
    start = p2p_to_fmap(scrambled, phi1, phi2, s2.mass)
    start_21 = p2p_to_fmap(np.arange(n), phi2, phi1, s1.mass)
    kw = {"symmetry2": mirror}
    forward = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                                 mirror, convert, **kw)
    both = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                              mirror, convert, fmap_init_21=start_21, refine_21=convert_back,
                              **kw)
    assert forward.reverse_choice is None and "reverse" not in forward.scores
    # the reverse search's fitted map is the truth; with this exact start its mirrored
    # compositions come back to the same map, and any of them may carry the lowest residual
    assert both.choice == "reverse" and both.reverse_choice is not None
    assert _mean_error(U1, forward.p2p_21) > 0.3
    # measured 0.0 when the reverse search kept its fitted map, 0.011 (a tenth of an edge) with
    # its mirrored composition S∘(fitted∘S), which the residual now ranks first (2026-12-24)
    assert _mean_error(U1, both.p2p_21) < 0.02
    assert both.as_dict()["reverse_choice"] == both.reverse_choice
    # without the target's symmetry there is no reverse search
    alone = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                               mirror, convert, fmap_init_21=start_21, refine_21=convert_back)
    assert alone.reverse_choice is None


def test_search_takes_another_initial_map_when_it_is_right(creature_pair):
    from matching.conversions import fmap_to_p2p
    from matching.orientation_search import search_orientation

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    n = len(V1)
    k = 30
    phi1, phi2 = s1.evecs[:, :k], s2.evecs[:, :k]

    def convert(C):  # a refinement too weak to repair anything alone (any size ≤ k)
        m = C.shape[0]
        return C, fmap_to_p2p(C, phi1[:, :m], phi2[:, :m])

    scrambled = np.random.default_rng(1).permutation(n)
    start = p2p_to_fmap(scrambled, phi1, phi2, s2.mass)
    small = p2p_to_fmap(np.arange(n), phi1[:, :24], phi2[:, :24], s2.mass)  # the truth, 24 × 24
    plain = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                               mirror, convert)
    found = search_orientation(V1, F1, V2, F2, s1.evecs, s1.mass, s2.evecs, s2.mass, start,
                               mirror, convert, alternatives=[small])
    assert found.choice == "init 24×24" and "init 24×24" not in plain.scores
    assert _mean_error(U1, plain.p2p_21) > 0.3
    assert _mean_error(U1, found.p2p_21) < 0.02  # measured 0.0106 (2026-12-18)


def test_match_meshes_checks_the_search_inits(creature_pair):
    V1, F1, V2, F2, mirror, s1, s2, _ = creature_pair
    kw = {"k": 30, "k_init": 10, "spectrum1": s1, "spectrum2": s2, "symmetry1": mirror}
    with pytest.raises(MatchingError, match="square"):
        match_meshes(V1, F1, V2, F2, search_inits=[np.ones((6, 5))], **kw)
    with pytest.raises(MatchingError, match="at most 30 x 30"):
        match_meshes(V1, F1, V2, F2, search_inits=[np.eye(31)], **kw)
    res = match_meshes(V1, F1, V2, F2, search_inits=[np.eye(6)], **kw)
    assert "init 6×6" in res.orientation.scores


def test_match_meshes_fits_the_reverse_map_with_both_symmetries(creature_pair):
    V1, F1, V2, F2, mirror, s1, s2, _ = creature_pair
    kw = {"k": 30, "k_init": 10, "spectrum1": s1, "spectrum2": s2, "symmetry1": mirror}
    one = match_meshes(V1, F1, V2, F2, **kw)
    both = match_meshes(V1, F1, V2, F2, symmetry2=mirror, **kw)
    assert one.orientation.reverse_choice is None
    assert both.orientation.reverse_choice is not None and "reverse" in both.orientation.scores
    np.testing.assert_array_equal(one.fmap_init, both.fmap_init)  # the forward fit unchanged
    C = np.eye(10)
    with pytest.raises(MatchingError, match="fmap_init_21 goes with fmap_init"):
        match_meshes(V1, F1, V2, F2, fmap_init_21=C, symmetry2=mirror, **kw)
    with pytest.raises(MatchingError, match="fmap_init_21"):
        match_meshes(V1, F1, V2, F2, fmap_init=C, fmap_init_21=np.eye(7), **kw)


def test_search_recovers_the_direct_map_from_the_mirrored_start(creature_pair):
    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    k0 = 10
    start = p2p_to_fmap(mirror, s1.evecs[:, :k0], s2.evecs[:, :k0], s2.mass)
    kw = {"k": 30, "k_init": k0, "spectrum1": s1, "spectrum2": s2, "fmap_init": start}
    plain = match_meshes(V1, F1, V2, F2, **kw)
    searched = match_meshes(V1, F1, V2, F2, symmetry1=mirror, **kw)
    assert plain.orientation is None
    assert _mean_error(U1, plain.p2p_21) > 0.2          # measured 0.245: stays mirrored
    assert _mean_error(U1, searched.p2p_21) < 0.029     # measured 0.0193
    record = searched.orientation
    assert record.choice != "fitted" and record.scores[record.choice] > 0.99
    assert record.reversed_before > 0.99 and record.reversed_after < 0.01
    record_dict = record.as_dict()
    assert set(record_dict["scores"]) >= {"fitted", "fitted∘S", "S∘fitted", "S∘(fitted∘S)"}
    assert set(record_dict["residuals"]) == set(record_dict["scores"])


def test_search_repairs_a_start_with_one_side_swapped(creature_pair):
    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    side = np.linalg.norm(V1 - V1[np.argmax(V1[:, 0] * (V1[:, 2] < 0))], axis=1) < 1.8
    start_p2p = np.where(side, mirror, np.arange(len(V1)))
    k0 = 20
    start = p2p_to_fmap(start_p2p, s1.evecs[:, :k0], s2.evecs[:, :k0], s2.mass)
    kw = {"k": 40, "k_init": k0, "spectrum1": s1, "spectrum2": s2, "fmap_init": start}
    plain = match_meshes(V1, F1, V2, F2, **kw)
    searched = match_meshes(V1, F1, V2, F2, symmetry1=mirror, **kw)
    assert _mean_error(U1, plain.p2p_21) > 0.035        # measured 0.0398: a part stays swapped
    assert _mean_error(U1, searched.p2p_21) < 0.0255    # measured 0.0170
    assert (orientation_score(V1, F1, V2, F2, searched.p2p_21).score
            > orientation_score(V1, F1, V2, F2, plain.p2p_21).score)


@pytest.mark.parametrize("refine", ["bcicp", "icp", "none"])
def test_search_feeds_every_refinement(creature_pair, refine):
    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    k0 = 10
    start = p2p_to_fmap(mirror, s1.evecs[:, :k0], s2.evecs[:, :k0], s2.mass)
    res = match_meshes(V1, F1, V2, F2, k=30, k_init=k0, spectrum1=s1, spectrum2=s2,
                       fmap_init=start, symmetry1=mirror, refine=refine)
    assert res.orientation is not None and res.orientation.reversed_after < 0.01
    assert orientation_score(V1, F1, V2, F2, res.p2p_21).score > 0.9


def test_spectral_residual_is_zero_for_a_map_of_the_basis_and_grows_with_a_swapped_part(
        creature_pair):
    from matching.orientation_search import spectral_residual

    V1, F1, V2, F2, mirror, s1, s2, _ = creature_pair
    n = len(V1)
    # the identity between a mesh and itself: Φ[p2p] = Φ lies in the span exactly
    assert spectral_residual(np.arange(n), s1.evecs[:, :20], s1.evecs[:, :20],
                             s1.mass) == pytest.approx(0.0, abs=1e-20)
    side = V1[:, 0] > 0.4
    whole = spectral_residual(mirror, s1.evecs[:, :20], s2.evecs[:, :20], s2.mass)
    direct = spectral_residual(np.arange(n), s1.evecs[:, :20], s2.evecs[:, :20], s2.mass)
    partial = spectral_residual(np.where(side, mirror, np.arange(n)), s1.evecs[:, :20],
                                s2.evecs[:, :20], s2.mass)
    assert whole == pytest.approx(direct, rel=1e-6)  # a mirror image is as smooth as the map
    assert partial > 2 * direct


def test_search_rejects_a_bad_symmetry(creature_pair):
    V1, F1, V2, F2, _, s1, s2, _ = creature_pair
    with pytest.raises(MatchingError, match="shape"):
        match_meshes(V1, F1, V2, F2, k=30, k_init=10, spectrum1=s1, spectrum2=s2,
                     symmetry1=np.arange(7))
    with pytest.raises(MatchingError, match="shape"):
        match_meshes(V1, F1, V2, F2, k=30, k_init=10, spectrum1=s1, spectrum2=s2,
                     symmetry1=np.arange(len(V1)), symmetry2=np.arange(7))


def test_choice_rule_trusts_each_test_for_what_it_sees():
    from matching.orientation_search import _beats, _choose

    # the orientation score sorts into classes, the residual ranks within the direct one
    assert _choose({"fitted": 0.9, "a": 0.95, "b": 0.1}, {"fitted": 2.0, "a": 2.5, "b": 0.5}) \
        == "fitted"
    assert _choose({"fitted": 0.9, "a": 0.85, "b": 0.1}, {"fitted": 2.0, "a": 1.0, "b": 0.5}) \
        == "a"  # a slightly lower score within the class does not count
    assert _choose({"fitted": 0.9, "a": 0.95, "c": 0.97}, {"fitted": 2.0, "a": 1.0, "c": 1.5}) \
        == "a"
    # a mirrored fitted map gives way to the most consistent direct-class candidate
    assert _choose({"fitted": 0.1, "a": 0.6, "c": 0.9}, {"fitted": 0.1, "a": 1.0, "c": 1.5}) \
        == "a"
    # no direct-class candidate at all: the best score
    assert _choose({"fitted": 0.1, "a": 0.3}, {"fitted": 1.0, "a": 2.0}) == "a"
    # ties keep the earlier candidate
    assert _choose({"fitted": 0.9, "a": 0.8}, {"fitted": 1.0, "a": 1.0}) == "fitted"
    # a later candidate replaces the choice when it is direct with a lower residual
    scores, residuals = {"c": 0.9, "d": 0.7, "m": 0.2}, {"c": 2.0, "d": 1.0, "m": 0.1}
    assert _beats("d", "c", scores, residuals) and not _beats("c", "d", scores, residuals)
    assert not _beats("m", "c", scores, residuals)  # a mirror image never replaces it
    assert _beats("c", "m", scores, residuals)  # any direct map replaces a mirror image


def test_search_that_keeps_the_fitted_map_changes_nothing(creature_pair, monkeypatch):
    import dataclasses

    import matching.api as api

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    kw = {"k": 30, "k_init": 10, "spectrum1": s1, "spectrum2": s2, "refine": "bcicp"}
    searched = match_meshes(V1, F1, V2, F2, symmetry1=mirror, **kw)
    plain = match_meshes(V1, F1, V2, F2, **kw)
    # on this exactly symmetric pair the fitted map and its mirrored compositions are the same
    # map up to rounding; whichever the residual ranks first is as good as no search (measured
    # 0.0225 against 0.0228, 2026-12-24)
    assert searched.orientation.scores[searched.orientation.choice] > 0.9
    assert _mean_error(U1, searched.p2p_21) <= _mean_error(U1, plain.p2p_21) + 1e-3
    # a search whose choice is the fitted map leaves the refinement exactly as without it
    real = api.search_orientation
    monkeypatch.setattr(api, "search_orientation", lambda *a, **k: dataclasses.replace(
        real(*a, **k), choice="fitted"))
    kept = match_meshes(V1, F1, V2, F2, symmetry1=mirror, **kw)
    np.testing.assert_array_equal(kept.p2p_21, plain.p2p_21)
    np.testing.assert_array_equal(kept.fmap_12, plain.fmap_12)


@pytest.mark.parametrize("samples", [None, 300])
def test_search_at_a_smaller_size_continues_the_chosen_map_to_k(creature_pair, monkeypatch,
                                                               samples):
    import dataclasses

    import matching.api as api

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    k0 = 10
    start = p2p_to_fmap(mirror, s1.evecs[:, :k0], s2.evecs[:, :k0], s2.mass)
    kw = {"k": 30, "k_init": k0, "spectrum1": s1, "spectrum2": s2, "fmap_init": start,
          "zoomout_samples": samples}
    sizes = []
    real_zoomout = api.zoomout
    monkeypatch.setattr(api, "zoomout", lambda *a, **k: sizes.append(
        (k["k_final"], k["final_iterations"])) or real_zoomout(*a, **k))
    searched = match_meshes(V1, F1, V2, F2, symmetry1=mirror, search_k=15, **kw)
    # the candidates stop at 16 (15 rounded up to a size the steps from 10 reach), without the
    # final iterations; the chosen one alone continues to k with them
    assert sizes[:-1] == [(16, 0)] * (len(sizes) - 1) and sizes[-1] == (30, 2)
    assert searched.fmap_12.shape == (30, 30) and searched.orientation.fmap_12.shape == (16, 16)
    assert searched.orientation.choice != "fitted"
    assert _mean_error(U1, searched.p2p_21) < 0.029     # measured 0.0193 at full size
    # a search that chooses the fitted map ends exactly as without the search: the continued
    # ZoomOut takes the steps, samples and weights of one that never stopped
    real = api.search_orientation

    def keep_fitted(*a, **k):
        record = real(*a, **k)
        C, p2p = a[10](a[8])  # the search's refinement of the initial map
        return dataclasses.replace(record, choice="fitted", fmap_12=C, p2p_21=p2p)

    monkeypatch.setattr(api, "search_orientation", keep_fitted)
    kept = match_meshes(V1, F1, V2, F2, symmetry1=mirror, search_k=15, **kw)
    plain = match_meshes(V1, F1, V2, F2, **kw)
    np.testing.assert_array_equal(kept.fmap_12, plain.fmap_12)
    np.testing.assert_array_equal(kept.p2p_21, plain.p2p_21)
    with pytest.raises(MatchingError, match="search_k"):
        match_meshes(V1, F1, V2, F2, symmetry1=mirror, search_k=1, **kw)
    # a given start larger than search_k raises the search's size to cover it (on the steps'
    # grid), not an error; one larger than k is refused
    sizes.clear()
    monkeypatch.setattr(api, "search_orientation", real)
    start20 = p2p_to_fmap(mirror, s1.evecs[:, :20], s2.evecs[:, :20], s2.mass)
    match_meshes(V1, F1, V2, F2, symmetry1=mirror, search_k=15, search_inits=[start20], **kw)
    assert sizes[0] == (20, 0)
    with pytest.raises(MatchingError, match="at most 30 x 30"):
        match_meshes(V1, F1, V2, F2, symmetry1=mirror, search_k=15, **kw,
                     search_inits=[np.eye(31)])


def test_the_search_zoomout_runs_the_reverse_direction_on_swapped_samples_and_masses(
        creature_pair):
    """``_zoomouts``'s back=True: shape 2 → 1 with the samples swapped and the masses of
    shape 1's samples; forward with shape 2's."""
    import matching.api as api
    from matching.zoomout import zoomout

    V1, F1, V2, F2, mirror, s1, s2, U1 = creature_pair
    (phi1, m1), (phi2, m2) = (s1.evecs[:, :30], s1.mass), (s2.evecs[:, :30], s2.mass)
    samples, masses = api._fixed_samples(phi1, m1, phi2, m2, 300, 10)
    run = api._zoomouts(phi1, m1, phi2, m2, step=2, samples=samples, sample_masses=masses,
                        final_iterations=1, search_precision="double")
    C = p2p_to_fmap(mirror, phi1[:, :10], phi2[:, :10], m2)
    for back, (e1, e2, mass, sub, w) in ((False, (phi1, phi2, m2, samples, masses[0])),
                                         (True, (phi2, phi1, m1, samples[::-1], masses[1]))):
        got = run(C, 24, back=back)
        want = zoomout(C, e1, e2, mass, k_final=24, step=2, subsample=sub, sample_masses=w,
                       final_iterations=1, search_precision="double")
        np.testing.assert_array_equal(got[0], want.fmap_12)
        np.testing.assert_array_equal(got[1], want.p2p_21)
    assert masses[0].shape == (samples[1].size,) and masses[1].shape == (samples[0].size,)
    # the directions differ: the swap is not a no-op
    assert not np.array_equal(run(C, 24)[0], run(C, 24, back=True)[0])


def test_a_large_meshs_own_search_refines_only_the_clearest_parity_split(creature_pair,
                                                                         monkeypatch):
    """Above SYMMETRY_SAMPLES vertices each start ends in a full-size search: self_symmetry then
    asks sign_starts for SIGN_STARTS_LARGE splits only (here the creature counts as large)."""
    import matching.symmetry as symmetry_module

    V1, F1, _, _, mirror, s1, _, _ = creature_pair
    seen = []
    real = symmetry_module.sign_starts

    def spy(*args, **kwargs):
        seen.append(kwargs.get("max_starts"))
        return real(*args, **kwargs)

    monkeypatch.setattr(symmetry_module, "sign_starts", spy)
    d = descriptors(s1.evals, s1.evecs, s1.mass)
    self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d)
    monkeypatch.setattr(symmetry_module, "SYMMETRY_SAMPLES", 300)
    sym = self_symmetry(V1, F1, s1.evals, s1.evecs, s1.mass, d)
    assert seen == [None, symmetry_module.SIGN_STARTS_LARGE]
    assert sym is not None and np.mean(sym.p2p == mirror) > 0.9  # measured 0.998 (subsampled)
