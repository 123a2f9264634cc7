"""Collection consistency: repairing a pair's map with the maps of the run's other pairs.

A map that flips a limb (or the whole shape) scores well on every pairwise test, but it does
not agree with the other maps of a collection: for shapes X, Y, Z matched pairwise, the
composed map X ← Y ← Z is close to the direct X ← Z when all three maps are right, and also
when two of them are flipped, but not when one is. Each intermediate shape Y gives a candidate,
and a flipped map is outvoted by them.

Conventions (as everywhere in the project): the map of a pair (X, Z) is a point map
``p2p_ZX`` (n_Z,) that gives each vertex of the target Z a vertex of the source X. For an
intermediate Y,

    p2p_ZX^(Y) = p2p_YX[p2p_ZY]                                   (composition through Y)

where a pair matched only in the other direction is inverted by nearest preimages
(:func:`invert_point_map`). Two maps into X differ by

    d(T, T') = mean_z ‖x(T(z)) − x(T'(z))‖ / sqrt(area_X)          (:func:`map_disagreement`)

(3-D distance on X, scale-free; a flipped part moves across the symmetry plane, far from
where it belongs), and a map's *consensus* is its median disagreement with the pair's
compositions (the lower median: for an even count, the larger half's smallest value): low when
at least half of the collection agrees with it.

:func:`collection_repair` (a run of :func:`fmap_hier.dataset.run_dataset` calls it after the
pair stage):

1. For each pair with at least :data:`MIN_INTERMEDIATES` intermediates (shapes matched to both
   of its shapes, at most :data:`MAX_INTERMEDIATES`, by name), the medoid of {its map} ∪
   {its compositions} (the candidate with the lowest lower-median disagreement with the
   others; the pair's own map on ties).
   When the medoid is a composition, that composition is refined like any initial map (the
   caller's ``refine``: on the proxies, lifted, polished), giving the pair an alternative.
2. Each pair then keeps, of its maps, the one with the lowest consensus given the other
   pairs' current choices; repeated until no choice changes (iterated conditional modes:
   repairs of one pair change the compositions of the others).
3. Steps 1–2 again with the chosen maps (:data:`ROUNDS` in all): a repair can make a new,
   better medoid available to a pair whose compositions passed through a flipped map.

Pairs with fewer intermediates keep their maps: with one intermediate, a disagreement of the
three maps cannot say which one is wrong. A dataset run therefore first matches the extra pairs
that give every pair enough intermediates (:func:`completion_pairs`), among shapes the run
already pairs with one of the pair's shapes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from matching.errors import MatchingError
from matching.validation import check_count
from simplify.operators import surface_area

__all__ = [
    "CollectionChoice",
    "collection_repair",
    "completion_pairs",
    "compose_point_maps",
    "intermediates",
    "invert_point_map",
    "map_disagreement",
    "voted_pairs",
]

#: A pair needs this many intermediate shapes for its consensus to be asked: with fewer, a
#: disagreement cannot tell which map is wrong.
MIN_INTERMEDIATES = 2
#: Intermediates used per pair (the first by name): bounds the work in large classes, where
#: the median over this many compositions is already stable.
MAX_INTERMEDIATES = 8
#: Rounds of candidate generation and choice (module docstring, step 3).
ROUNDS = 2
#: Sweeps of the choice (step 2) per round; it stops as soon as no choice changes.
MAX_SWEEPS = 10

Pair = tuple[str, str]
#: ``refine(requests)`` takes ``[(source, target, initial_map), ...]`` (initial_map: (n_target,)
#: target vertex → source vertex) and returns, per request, the refined point map or None when
#: the refinement failed.
Refine = Callable[[Sequence[tuple[str, str, np.ndarray]]], Sequence[np.ndarray | None]]


@dataclass(frozen=True)
class CollectionChoice:
    """What the collection did with one pair's map.

    Attributes:
        source, target: the pair.
        intermediates: the shapes whose compositions voted.
        consensus_before: the pair's own map's consensus, with the other pairs' own maps.
        consensus_after: the kept map's consensus, with the other pairs' kept maps.
        candidate: 0: the pair's own map is kept; r ≥ 1: the alternative of round r.
        via: the intermediate whose composition seeded the kept alternative (None if kept).
        tried: the intermediates whose compositions were refined for this pair.
    """

    source: str
    target: str
    intermediates: tuple[str, ...]
    consensus_before: float
    consensus_after: float
    candidate: int = 0
    via: str | None = None
    tried: tuple[str, ...] = ()

    @property
    def replaced(self) -> bool:
        return self.candidate != 0

    def as_record(self) -> dict[str, object]:
        """JSON-ready record (a pair file's ``collection`` attribute)."""
        return {"intermediates": list(self.intermediates),
                "consensus_before": self.consensus_before,
                "consensus_after": self.consensus_after, "replaced": self.replaced,
                "via": self.via, "tried": list(self.tried)}


def invert_point_map(p2p_21: np.ndarray, vertices2: np.ndarray) -> np.ndarray:
    """The inverse of a point map by nearest preimages.

    p2p_12[v] = argmin_u ‖x2(p2p_21[u]) − x2(v)‖: each vertex v of shape 2 takes the vertex u
    of shape 1 whose image is nearest to it in space (every vertex of shape 2 gets one, hit or
    not).

    Args:
        p2p_21: (n1,) for each vertex of shape 1 a vertex of shape 2 — careful: this is the
            map *from* shape 1 here, i.e. the ``p2p`` array of a pair whose target is shape 1.
        vertices2: (n2, 3) shape 2's vertices.

    Returns:
        (n2,) int64: for each vertex of shape 2 a vertex of shape 1.
    """
    p2p_21 = np.asarray(p2p_21, dtype=np.int64)
    vertices2 = np.asarray(vertices2, dtype=np.float64)
    if p2p_21.ndim != 1 or p2p_21.size == 0:
        raise MatchingError(f"p2p_21 must be a non-empty 1-D array, got shape {p2p_21.shape}")
    if vertices2.ndim != 2 or vertices2.shape[1] != 3:
        raise MatchingError(f"vertices2 must be (n2, 3), got {vertices2.shape}")
    if p2p_21.min() < 0 or p2p_21.max() >= vertices2.shape[0]:
        raise MatchingError(f"p2p_21 values must lie in [0, {vertices2.shape[0]})")
    _, nearest = cKDTree(vertices2[p2p_21]).query(vertices2)
    return np.asarray(nearest, dtype=np.int64)


def compose_point_maps(p2p_yx: np.ndarray, p2p_zy: np.ndarray) -> np.ndarray:
    """p2p_ZX = p2p_YX ∘ p2p_ZY: (n_Z,) for each vertex of Z a vertex of X."""
    return np.asarray(p2p_yx, dtype=np.int64)[np.asarray(p2p_zy, dtype=np.int64)]


def map_disagreement(vertices: np.ndarray, p2p_a: np.ndarray, p2p_b: np.ndarray,
                     scale: float = 1.0) -> float:
    """d(a, b) = scale · mean_z ‖x(a(z)) − x(b(z))‖ for two (n_Z,) maps into the shape with
    (n_X, 3) ``vertices``; ``scale`` = 1 / sqrt(area_X) makes it scale-free."""
    return float(np.linalg.norm(vertices[p2p_a] - vertices[p2p_b], axis=1).mean() * scale)


def _links(pairs: Sequence[Pair]) -> dict[str, set[str]]:
    """Each shape's partners in ``pairs`` (either direction)."""
    linked: dict[str, set[str]] = {}
    for a, b in pairs:
        linked.setdefault(a, set()).add(b)
        linked.setdefault(b, set()).add(a)
    return linked


def _common(linked: Mapping[str, set[str]], pair: Pair, limit: int) -> tuple[str, ...]:
    x, z = pair
    return tuple(sorted((linked.get(x, set()) & linked.get(z, set())) - {x, z})[:limit])


def intermediates(pair: Pair, pairs: Sequence[Pair], *,
                  limit: int = MAX_INTERMEDIATES) -> tuple[str, ...]:
    """The shapes Y (sorted, at most ``limit``) matched both to the pair's source and target
    (in either direction) by ``pairs``."""
    return _common(_links(pairs), pair, limit)


def voted_pairs(pairs: Sequence[Pair], *, limit: int = MAX_INTERMEDIATES
                ) -> dict[Pair, tuple[str, ...]]:
    """The pairs the collection votes on — those with at least :data:`MIN_INTERMEDIATES`
    intermediates — each with its intermediates (:func:`intermediates`, the partners of all
    pairs gathered once)."""
    linked = _links(pairs)
    via = {p: _common(linked, p, limit) for p in pairs}
    return {p: v for p, v in via.items() if len(v) >= MIN_INTERMEDIATES}


def completion_pairs(pairs: Sequence[Pair], *,
                     want: int | Mapping[Pair, int] = MIN_INTERMEDIATES) -> list[Pair]:
    """Extra pairs to match so that every pair of ``pairs`` has ``want`` intermediates.

    A pairs file that lists each shape's pairs sparsely (every 4th pair of a class, one
    source matched to many targets, two classes matched across) leaves most pairs without
    intermediates, so the collection cannot vote on them. For each pair (X, Z) in order, while
    it has fewer than its ``want`` intermediates, the shapes Y already matched to exactly one
    of X and Z are taken (by name) and the missing pair, (X, Y) or (Z, Y), is added; later
    pairs count the added ones. A shape matched to neither is never used: a pair of the run is
    the only evidence that two shapes are comparable (of one class, say), so one extra match
    per intermediate suffices and no cross-class pair is invented.

    Args:
        pairs: the (source, target) pairs matched.
        want: intermediates per pair (0: none added; at most :data:`MAX_INTERMEDIATES`), one
            count for all or a count per pair (pairs it does not name: 0).

    Returns:
        The extra pairs (in neither direction among ``pairs``), each once, in the order added.
    """
    if isinstance(want, Mapping):
        wanted = {p: check_count(f"want[{p}]", n, 0, MAX_INTERMEDIATES) for p, n in want.items()}
    else:
        count = check_count("want", want, 0, MAX_INTERMEDIATES)
        wanted = dict.fromkeys(pairs, count)
    linked = _links(pairs)
    shapes = sorted(linked)
    extra: list[Pair] = []
    for x, z in pairs:
        need = wanted.get((x, z), 0)
        have = len(_common(linked, (x, z), MAX_INTERMEDIATES))
        for y in shapes:
            if have >= need:
                break
            if y in (x, z) or (y in linked[x]) == (y in linked[z]):
                continue  # the pair itself, an intermediate already, or linked to neither
            new = (x, y) if y in linked[z] else (z, y)
            extra.append(new)
            linked[new[0]].add(y)
            linked[y].add(new[0])
            have += 1
    return extra


class _Collection:
    """The run's current maps and the compositions they give (inverses cached per map)."""

    def __init__(self, maps: Mapping[Pair, np.ndarray],
                 meshes: Mapping[str, tuple[np.ndarray, np.ndarray]]):
        self.vertices = {n: np.asarray(V, dtype=np.float64) for n, (V, _) in meshes.items()}
        self.scales = {n: 1.0 / np.sqrt(surface_area(V, F)) for n, (V, F) in meshes.items()}
        self.current = {p: np.asarray(m, dtype=np.int64) for p, m in maps.items()}
        self._inverse: dict[Pair, np.ndarray] = {}

    def set(self, pair: Pair, p2p: np.ndarray) -> None:
        self.current[pair] = p2p
        self._inverse.pop(pair, None)

    def into(self, a: str, b: str) -> np.ndarray:
        """(n_b,) the current map b → a (a pair (a, b), or the inverse of the pair (b, a))."""
        if (a, b) in self.current:
            return self.current[(a, b)]
        if (b, a) not in self._inverse:
            self._inverse[(b, a)] = invert_point_map(self.current[(b, a)], self.vertices[b])
        return self._inverse[(b, a)]

    def compositions(self, pair: Pair, via: Sequence[str]) -> list[np.ndarray]:
        x, z = pair
        return [compose_point_maps(self.into(x, y), self.into(y, z)) for y in via]

    def consensus(self, pair: Pair, p2p: np.ndarray, comps: Sequence[np.ndarray]) -> float:
        V, s = self.vertices[pair[0]], self.scales[pair[0]]
        return _lower_median([map_disagreement(V, p2p, c, s) for c in comps])

    def medoid(self, pair: Pair, comps: Sequence[np.ndarray]) -> int:
        """Index in [own map] + comps of the candidate with the lowest lower-median
        disagreement with the others (0, the own map, on ties)."""
        V, s = self.vertices[pair[0]], self.scales[pair[0]]
        cands = [self.current[pair], *comps]
        c = len(cands)
        D = np.zeros((c, c))
        for i in range(c):
            for j in range(i + 1, c):
                D[i, j] = D[j, i] = map_disagreement(V, cands[i], cands[j], s)
        return int(np.argmin([_lower_median(np.delete(D[i], i)) for i in range(c)]))


def _lower_median(values) -> float:
    """The ⌈m/2⌉-th smallest of m values: the median for odd m; for even m, the smaller middle
    value, so that a map that agrees with half of the others (and they with it) counts as
    agreed with — with two intermediates, one flipped composition does not outweigh the other.
    """
    v = np.sort(np.asarray(values, dtype=np.float64))
    return float(v[(v.size - 1) // 2])


def collection_repair(maps: Mapping[Pair, np.ndarray],
                      meshes: Mapping[str, tuple[np.ndarray, np.ndarray]], refine: Refine, *,
                      rounds: int = ROUNDS, max_intermediates: int = MAX_INTERMEDIATES
                      ) -> tuple[dict[Pair, np.ndarray], dict[Pair, CollectionChoice]]:
    """Repair maps that the collection outvotes (module docstring).

    Args:
        maps: {(source, target): (n_target,) point map target → source}, one per matched pair.
        meshes: {name: ((n, 3) vertices, (f, 3) faces)} for every shape the pairs name (the
            meshes the maps index).
        refine: refines a batch of composed initial maps (see :data:`Refine`); called once per
            round with every request of the round, so that the caller can run them in parallel.
        rounds: candidate rounds (≥ 1). max_intermediates: intermediates per pair (≥ 2).

    Returns:
        (kept maps, choices): the maps after the repair (the same arrays where kept) and a
        :class:`CollectionChoice` per pair with enough intermediates.
    """
    check_count("rounds", rounds)
    check_count("max_intermediates", max_intermediates, MIN_INTERMEDIATES)
    missing = sorted({n for p in maps for n in p} - set(meshes))
    if missing:
        raise MatchingError(f"no mesh for the shapes {missing}")
    col = _Collection(maps, meshes)
    via = voted_pairs(list(col.current), limit=max_intermediates)
    voted = list(via)
    before = {p: col.consensus(p, col.current[p], col.compositions(p, via[p])) for p in voted}
    options: dict[Pair, list[np.ndarray]] = {p: [col.current[p]] for p in voted}
    seeds: dict[Pair, list[str | None]] = {p: [None] for p in voted}
    chosen = {p: 0 for p in voted}
    tried: dict[Pair, list[str]] = {p: [] for p in voted}
    for _ in range(rounds):
        requests: list[tuple[Pair, str, np.ndarray]] = []
        for p in voted:
            comps = col.compositions(p, via[p])
            m = col.medoid(p, comps)
            if m > 0 and via[p][m - 1] not in tried[p]:
                requests.append((p, via[p][m - 1], comps[m - 1]))
                tried[p].append(via[p][m - 1])
        if not requests:
            break
        refined = refine([(p[0], p[1], init) for p, _, init in requests])
        for (p, y, _), p2p in zip(requests, refined, strict=True):
            if p2p is not None:
                options[p].append(np.asarray(p2p, dtype=np.int64))
                seeds[p].append(y)
        _choose(col, voted, via, options, chosen)
    choices = {p: CollectionChoice(
        source=p[0], target=p[1], intermediates=via[p], consensus_before=before[p],
        consensus_after=col.consensus(p, col.current[p], col.compositions(p, via[p])),
        candidate=chosen[p], via=seeds[p][chosen[p]], tried=tuple(tried[p])) for p in voted}
    return dict(col.current), choices


def _choose(col: _Collection, voted: Sequence[Pair], via: Mapping[Pair, tuple[str, ...]],
            options: Mapping[Pair, list[np.ndarray]], chosen: dict[Pair, int]) -> None:
    """Step 2 of the module docstring: each pair with alternatives keeps its map of lowest
    consensus, sweeping until no choice changes; a change needs a strictly lower consensus."""
    contested = [p for p in voted if len(options[p]) > 1]
    for _ in range(MAX_SWEEPS):
        changed = False
        for p in contested:
            comps = col.compositions(p, via[p])
            scores = [col.consensus(p, m, comps) for m in options[p]]
            best = int(np.argmin(scores))
            if scores[best] < scores[chosen[p]]:
                chosen[p] = best
                col.set(p, options[p][best])
                changed = True
        if not changed:
            break
