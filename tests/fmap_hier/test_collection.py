"""Tests of :mod:`fmap_hier.collection`: the map algebra, the consensus and the repair of maps
that the collection outvotes (synthetic collections with known truth: the same symmetric
creature in several poses, so the identity is every pair's true map and the mirror its flip).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from meshes import bilateral_creature

from fmap_hier.collection import (
    MIN_INTERMEDIATES,
    collection_repair,
    completion_pairs,
    compose_point_maps,
    intermediates,
    invert_point_map,
    map_disagreement,
    voted_pairs,
)
from matching.errors import MatchingError


def _collection(n_shapes: int = 5):
    meshes, mirror = {}, None
    for i in range(n_shapes):
        V, F, mirror = bilateral_creature(level=3, bend=0.15 * i)
        meshes[f"s{i}"] = (V, F)
    names = sorted(meshes)
    n = meshes[names[0]][0].shape[0]
    maps = {p: np.arange(n) for p in itertools.combinations(names, 2)}
    return meshes, maps, mirror


def _keep(requests):
    """A stand-in refinement that returns each initial map unchanged."""
    return [init for _, _, init in requests]


def test_inverse_and_composition_follow_the_target_to_source_convention() -> None:
    V, _, _ = bilateral_creature(level=2)
    rng = np.random.default_rng(0)
    perm = rng.permutation(V.shape[0])
    inverse = invert_point_map(perm, V)
    np.testing.assert_array_equal(perm[inverse], np.arange(V.shape[0]))
    np.testing.assert_array_equal(inverse[perm], np.arange(V.shape[0]))
    # composing a map with its inverse is the identity, in the documented order
    np.testing.assert_array_equal(compose_point_maps(perm, inverse), np.arange(V.shape[0]))
    a, b = rng.integers(0, 10, 7), rng.integers(0, 7, 5)
    np.testing.assert_array_equal(compose_point_maps(a, b), a[b])


def test_inverse_rejects_bad_input() -> None:
    V, _, _ = bilateral_creature(level=2)
    with pytest.raises(ValueError, match="values must lie"):
        invert_point_map(np.array([0, V.shape[0]]), V)
    with pytest.raises(ValueError, match="vertices2"):
        invert_point_map(np.array([0, 1]), V[:, :2])
    with pytest.raises(ValueError, match="non-empty"):
        invert_point_map(np.array([], dtype=int), V)


def test_disagreement_is_zero_for_equal_maps_and_scale_free() -> None:
    V, F, mirror = bilateral_creature(level=3)
    ident = np.arange(V.shape[0])
    assert map_disagreement(V, ident, ident) == 0.0
    from simplify.operators import surface_area

    d1 = map_disagreement(V, ident, mirror, 1 / np.sqrt(surface_area(V, F)))
    d2 = map_disagreement(3 * V, ident, mirror, 1 / np.sqrt(surface_area(3 * V, F)))
    assert d1 > 0.1  # the mirror moves most of the shape across its symmetry plane
    assert d1 == pytest.approx(d2)


def test_intermediates_are_the_shapes_matched_to_both() -> None:
    pairs = [("a", "b"), ("a", "c"), ("c", "b"), ("b", "d"), ("d", "a"), ("e", "a")]
    assert intermediates(("a", "b"), pairs) == ("c", "d")
    assert intermediates(("a", "b"), pairs, limit=1) == ("c",)
    assert intermediates(("a", "e"), pairs) == ()


def test_a_mirrored_map_is_repaired_and_correct_maps_are_kept() -> None:
    meshes, maps, mirror = _collection()
    maps[("s1", "s3")] = mirror.copy()  # the flipped pair
    calls = []

    def refine(requests):
        calls.extend((a, b) for a, b, _ in requests)
        return _keep(requests)

    kept, choices = collection_repair(maps, meshes, refine)
    assert set(choices) == set(maps)  # 5 shapes: every pair has 3 intermediates
    assert calls == [("s1", "s3")]  # only the outvoted pair is refined
    ident = np.arange(mirror.size)
    for p, choice in choices.items():
        np.testing.assert_array_equal(kept[p], ident)
        assert choice.replaced == (p == ("s1", "s3"))
    c = choices[("s1", "s3")]
    assert c.via in c.intermediates and c.tried == (c.via,)
    assert c.consensus_before > 0.1 and c.consensus_after == 0.0
    assert c.as_record()["replaced"] is True


def test_a_partly_flipped_map_and_two_flipped_maps_of_a_triangle_are_repaired() -> None:
    meshes, maps, mirror = _collection(6)
    V = meshes["s0"][0]
    partial = np.arange(mirror.size)
    left = V[:, 0] > 0.3  # one side's limb region only
    partial[left] = mirror[left]
    maps[("s0", "s4")] = partial
    maps[("s1", "s2")] = mirror.copy()
    maps[("s2", "s3")] = mirror.copy()  # s1 -> s2 -> s3 composes to a correct map
    kept, choices = collection_repair(maps, meshes, _keep)
    ident = np.arange(mirror.size)
    for p in maps:
        np.testing.assert_array_equal(kept[p], ident, err_msg=str(p))
    assert {p for p, c in choices.items() if c.replaced} == {("s0", "s4"), ("s1", "s2"),
                                                             ("s2", "s3")}


def test_pairs_without_enough_intermediates_are_left_alone() -> None:
    meshes, maps, mirror = _collection(3)
    # each pair of 3 shapes has one intermediate: nothing can be decided
    assert MIN_INTERMEDIATES == 2
    maps[("s0", "s1")] = mirror.copy()
    kept, choices = collection_repair(maps, meshes, _keep)
    assert choices == {}
    np.testing.assert_array_equal(kept[("s0", "s1")], mirror)


def test_a_failed_refinement_keeps_the_pair_s_own_map() -> None:
    meshes, maps, mirror = _collection()
    maps[("s1", "s3")] = mirror.copy()
    kept, choices = collection_repair(maps, meshes, lambda reqs: [None] * len(reqs))
    np.testing.assert_array_equal(kept[("s1", "s3")], mirror)
    assert not choices[("s1", "s3")].replaced


def test_maps_in_the_other_direction_are_inverted() -> None:
    meshes, maps, mirror = _collection()
    # store some pairs target -> source reversed: the identity stays the identity
    for p in [("s0", "s2"), ("s1", "s4")]:
        maps[(p[1], p[0])] = maps.pop(p)
    maps[("s1", "s3")] = mirror.copy()
    kept, choices = collection_repair(maps, meshes, _keep)
    assert choices[("s1", "s3")].replaced
    np.testing.assert_array_equal(kept[("s1", "s3")], np.arange(mirror.size))


def test_bad_arguments_are_reported() -> None:
    meshes, maps, _ = _collection(4)
    with pytest.raises(ValueError, match="rounds"):
        collection_repair(maps, meshes, _keep, rounds=0)
    with pytest.raises(ValueError, match="max_intermediates"):
        collection_repair(maps, meshes, _keep, max_intermediates=1)
    del meshes["s2"]
    with pytest.raises(ValueError, match="no mesh"):
        collection_repair(maps, meshes, _keep)


def test_voted_pairs_are_those_with_enough_intermediates() -> None:
    pairs = [("a", "b"), ("a", "c"), ("c", "b"), ("b", "d"), ("d", "a"), ("e", "a")]
    voted = voted_pairs(pairs)
    assert voted == {p: intermediates(p, pairs) for p in pairs
                     if len(intermediates(p, pairs)) >= MIN_INTERMEDIATES}
    assert voted == {("a", "b"): ("c", "d")}


def _undirected(pairs):
    return {frozenset(p) for p in pairs}


@pytest.mark.parametrize("pairs", [
    # every 4th pair of a 6-shape class, a star, two classes matched across only
    [p for i, p in enumerate(itertools.combinations("abcdef", 2)) if i % 4 == 0],
    [("a", "b"), ("a", "c"), ("a", "d"), ("a", "e")],
    [(m, g) for m in ("m1", "m2", "m3") for g in ("g1", "g2")],
])
def test_completion_gives_every_pair_its_intermediates(pairs) -> None:
    for want in (1, 2, 3):
        extra = completion_pairs(pairs, want=want)
        assert not _undirected(extra) & _undirected(pairs)
        assert len(_undirected(extra)) == len(extra)  # each once
        everything = [*pairs, *extra]
        shapes = {n for p in pairs for n in p}
        for p in pairs:
            reachable = len({n for q in pairs for n in q if set(q) & set(p)} - set(p))
            assert len(intermediates(p, everything)) >= min(want, reachable)
        assert {n for p in extra for n in p} <= shapes
    assert completion_pairs(pairs, want=0) == []


def test_completion_adds_one_match_per_intermediate_and_never_crosses_unlinked_shapes() -> None:
    # men matched to gorillas only: a man-man or gorilla-gorilla pair completes each
    cross = [("m1", "g1"), ("m1", "g2"), ("m2", "g1"), ("m2", "g2")]
    assert completion_pairs(cross) == [("g1", "g2"), ("m1", "m2")]
    # two unrelated components: nothing links x, y to a, b, c
    extra = completion_pairs([("a", "b"), ("b", "c"), ("x", "y")])
    assert extra == [("a", "c")]
    assert completion_pairs([("x", "y")]) == []


def test_completion_rejects_a_bad_count() -> None:
    for bad in (-1, 9, 2.0, True):
        with pytest.raises(MatchingError, match="want"):
            completion_pairs([("a", "b")], want=bad)


def test_completion_counts_can_differ_per_pair() -> None:
    cross = [("m1", "g1"), ("m1", "g2"), ("m1", "g3"), ("m2", "g1"), ("m2", "g2"),
             ("m2", "g3")]
    few = completion_pairs(cross, want=1)
    assert few == [("g1", "g2"), ("g3", "g1")]  # g1 is then an intermediate of m1/m2 -> g2, g3
    many = completion_pairs(cross, want={("m1", "g1"): 3})
    assert many == [("g1", "g2"), ("g1", "g3"), ("m1", "m2")]
    assert completion_pairs(cross, want={}) == []
    with pytest.raises(MatchingError, match="want"):
        completion_pairs(cross, want={("m1", "g1"): -1})
