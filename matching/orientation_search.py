r"""Choosing a map's orientation: candidates built with the source's symmetry, two tests to pick.

A descriptor-based initial map C0 (k × k, shape 1 → shape 2) of a left/right-symmetric pair
may land in the basin of the mirrored map, or of a map that mirrors some parts only. With the
source's intrinsic symmetry S1 (:func:`matching.symmetry.self_symmetry`; C_S = Φ1ᵀ M1 Φ1[S1]
its functional map) the search refines, with the caller's refinement (ZoomOut, say):

* ``fitted``: C0;
* ``fitted∘S``: C0 C_S, the mirrored start;
* ``S∘fitted``, ``S∘(fitted∘S)``: each refined map sent through S1 (p ↦ S1[p]) and refined
  again, so that both orientation classes get two independent starts;
* ``<c>∘T``, with the target's symmetry S2 (T) too, for each of those four that the
  orientation test (below) calls a mirror image: its point map composed with S2 on the target
  side (j ↦ c(S2(j))), refined. A mirror image can be a good map up to the symmetry while
  ``S∘<c>`` is not, when S1 is the poorer of the two symmetries (TOSCA cat10 → cat3: the mirror
  images had residual 0.56 and symmetric error 0.019, every direct-class candidate sent
  through S1 residual ≥ 1.56 and error ≥ 0.106, a partial flip);
* ``repaired <c>`` for each of the four starts: the regions where candidate c agrees with its
  partner of the other class (:func:`matching.symmetry.mirrored_regions`) sent through S1,
  refined.

With the target's symmetry S2 too, the chosen map is then tested part by part: where it does
not commute with the two symmetries (:func:`matching.symmetry.commutation_regions`: one part
sent to its mirror image, its partner not), each such part alone is sent through S1 and refined
(``commuted part r.i``); a candidate that beats the chosen map by the rule below replaces it
(the lowest residual of those), up to :data:`COMMUTATION_ROUNDS` times.

Other initial maps of the same direction (``alternatives``; the pipeline's is the 14 × 14 fit
next to the 20 × 20 one) get the same search each, and their chosen point maps, refined from
their k × k functional maps, are candidates ``init <k>×<k>`` that replace the chosen map when
they beat it by that rule: a descriptor fit's basin depends on its size (docs/benchmarks.md).

Last, with the reverse direction's initial map C0' (k × k, shape 2 → shape 1) and its refinement
as well, the whole search runs in the reverse direction (S2 as the source's symmetry), and its
chosen point map, read back as a map 1 → 2 (the transpose of its functional map, which for a
near-isometry is its inverse) and refined, is the candidate ``reverse``; it replaces the chosen
map when it beats it. The two directions' initial maps are fitted separately and
land in different basins as often as not: of the 17 TOSCA-5K pairs still flipped after the steps
above, the reverse direction was right on 8 (docs/benchmarks.md).

The choice uses two ground-truth-free tests, each for what it can see:

1. **orientation** (:func:`matching.symmetry.orientation_score`): candidates that reverse more
   of the surface than they keep (score < ½) are mirror images and leave the race (unless all
   do: then the best score wins). This test tells a map from its mirror image almost without
   fail, but ranks two maps of the same class poorly.
2. **spectral consistency**: the residual ‖Φ2 C − Φ1[p2p]‖²_{M2} of the point map against its
   own k × k functional map C = Φ2ᵀ M2 Φ1[p2p]. A map that mirrors only a part (which keeps
   its orientation, a twisted limb) is not smooth in the low-frequency basis, so its residual
   is higher than a consistent map's, while a map and its global mirror image have the same
   residual (which is why the orientation test comes first).

So the orientation test sorts candidates into the two classes and the residual ranks them
within the direct one: the direct-class candidate (score ≥ ½) with the lowest residual wins,
and a later candidate replaces the chosen one when it is of the direct class with a lower
residual. Last, when the chosen map's residual exceeds :data:`MIRROR_RESIDUAL_RATIO` times the
best mirror image's, the direct class is taken to hold only partial flips built through a poor
S1, and the ``<c>∘T`` candidate of the direct class with the lowest residual is chosen (they
carry S2's imprecision in their residual, so the plain rule does not pick them).

Within a class the orientation score differs by noise: on the 600-vertex proxies of
TOSCA horse15 → horse5 the right map scored 0.893 and a partially mirrored one 0.906. A rule
that also asked for a higher score (the earlier one: a candidate had to beat the fitted map on
both tests) kept partial flips that the residual saw (on the 134 TOSCA-5K pairs, every
candidate of the search carried to the fine map: mean error 0.0291 and 9 flipped with that
rule, 0.0256 and 6 with this one, 0.0246 and 5 for the best candidate per pair;
docs/benchmarks.md). When no candidate is of the direct class, the best score wins.

The record (every candidate's score and residual, the choice, the reversed share before and
after, the repaired share) goes with the result. When the choice is the fitted map, the
caller's final refinement starts from C0 itself, so the result is the one without the search.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from matching.conversions import p2p_to_fmap, spectral_residual
from matching.symmetry import (
    commutation_regions,
    flip_regions,
    mirrored_regions,
    orientation_score,
)

__all__ = ["SEARCH_K", "OrientationSearch", "search_orientation", "spectral_residual"]

#: The four refined starts (module docstring) and, for each, its partner of the other class.
PARTNERS = {"fitted": "S∘fitted", "fitted∘S": "S∘(fitted∘S)", "S∘fitted": "fitted",
            "S∘(fitted∘S)": "fitted∘S"}
#: Candidates scoring below this keep less of the surface's orientation than they reverse:
#: mirror images, out of the race (module docstring).
MIN_DIRECT_SCORE = 0.5
#: A chosen map whose residual exceeds this many times the best mirror image's is taken for a
#: partial flip built through a poor S1 (module docstring): a map and its mirror image are
#: equally smooth, so between the two classes' best candidates the residual differs by the
#: symmetries' imprecision only. Over the 134 TOSCA-5K pairs matched alone the ratio of the
#: chosen map to the best mirror image was ≤ 1.43 on every unflipped pair and 2.77 on the one
#: pair whose direct class held no right candidate (cat10 → cat3; docs/benchmarks.md).
MIRROR_RESIDUAL_RATIO = 2.0
#: Rounds of the part-by-part test with the target's symmetry (module docstring): a second round
#: finds a part that the first one's repair uncovers; the third found nothing more on the
#: 20 flipped TOSCA-5K pairs (docs/benchmarks.md).
COMMUTATION_ROUNDS = 2

#: The size up to which :func:`matching.match_meshes` refines the candidates (its
#: ``search_k``; the chosen one continues to the full size). Each candidate is compared by its
#: point map's orientation score and its residual at the initial map's size (20), which a
#: ZoomOut to three times that size already settles; the search's ~28 ZoomOuts are then a
#: third of their cost. On the 134 TOSCA-5K pairs matched alone: 0.0261 mean error and 2
#: flipped at 60, 0.0253 and 3 at 40, 0.0259 and 1 refined to 100; the search of cat0 → cat3
#: (28K, cached) from 1.65–1.88 s to 0.54–0.58 s (docs/benchmarks.md).
SEARCH_K = 60
#: (k × k) start → (refined map (k2 × k1), point map (n2,)).
Refinement = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class OrientationSearch:
    """The outcome of :func:`search_orientation`.

    Attributes:
        choice: the chosen candidate's name (module docstring).
        fmap_12: (k2, k1) its refined map. p2p_21: (n2,) its point map.
        scores: candidate name → orientation score of its refined point map.
        residuals: candidate name → spectral residual (:func:`spectral_residual`).
        reversed_before: reversed share (1 − score) of the refined fitted map.
        reversed_after: reversed share of the chosen map.
        repaired_share: area share of shape 2 re-mapped through the symmetry by the region
            repair that made the chosen candidate (0 for the others).
        reverse_choice: the reverse direction's search's choice, None when it did not run.
    """

    choice: str
    fmap_12: np.ndarray
    p2p_21: np.ndarray
    scores: dict[str, float] = field(default_factory=dict)
    residuals: dict[str, float] = field(default_factory=dict)
    reversed_before: float = 0.0
    reversed_after: float = 0.0
    repaired_share: float = 0.0
    reverse_choice: str | None = None

    def as_dict(self) -> dict[str, object]:
        """The record without the arrays (JSON types)."""
        return {"choice": self.choice, "scores": {k: float(v) for k, v in self.scores.items()},
                "residuals": {k: float(v) for k, v in self.residuals.items()},
                "reversed_before": float(self.reversed_before),
                "reversed_after": float(self.reversed_after),
                "repaired_share": float(self.repaired_share),
                "reverse_choice": self.reverse_choice}


def search_orientation(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                       basis1: np.ndarray, mass1: np.ndarray, basis2: np.ndarray,
                       mass2: np.ndarray, fmap_init: np.ndarray, symmetry1: np.ndarray,
                       refine: Refinement, *,
                       symmetry2: np.ndarray | None = None,
                       fmap_init_21: np.ndarray | None = None,
                       refine_21: Refinement | None = None,
                       alternatives: Sequence[np.ndarray] = ()) -> OrientationSearch:
    """Refine the candidates of the module docstring and choose one by its rule.

    Args:
        V1, F1, V2, F2: the two meshes (oriented alike), as matched.
        basis1: (n1, ≥k) M1-orthonormal Φ1, mass1: (n1,); basis2, mass2 likewise.
        fmap_init: (k, k) the initial C_12.
        symmetry1: (n1,) shape 1's self-symmetry (vertex ↦ mirror vertex), checked by the
            caller.
        refine: the refinement applied to every candidate's (k × k) start.
        symmetry2: (n2,) shape 2's self-symmetry, or None: with it, the chosen map's parts
            that do not commute with the symmetries are tried one by one (module docstring).
        fmap_init_21: (k, k) the reverse direction's initial map C_21, and refine_21 its
            refinement ((k × k) start → (refined C_21, point map (n1,) into shape 2)): with
            both and ``symmetry2``, the ``reverse`` candidate (module docstring).
        alternatives: other (k', k') initial maps C_12 (k' ≤ the refinement's final size),
            each searched alike (module docstring).

    Returns:
        :class:`OrientationSearch`.
    """
    k = fmap_init.shape[0]
    phi1, phi2 = basis1[:, :k], basis2[:, :k]
    mirror = p2p_to_fmap(symmetry1, phi1, phi1, mass1)  # C_S: f ↦ f∘S1 on shape 1

    def start(p2p_21: np.ndarray) -> np.ndarray:
        return p2p_to_fmap(p2p_21, phi1, phi2, mass2)

    refined: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    scores: dict[str, float] = {}
    residuals: dict[str, float] = {}

    def add(name: str, C: np.ndarray) -> None:
        refined[name] = refine(C)
        p2p = refined[name][1]
        scores[name] = orientation_score(V1, F1, V2, F2, p2p).score
        residuals[name] = spectral_residual(p2p, phi1, phi2, mass2)

    add("fitted", fmap_init)
    add("fitted∘S", fmap_init @ mirror)
    add("S∘fitted", start(symmetry1[refined["fitted"][1]]))
    add("S∘(fitted∘S)", start(symmetry1[refined["fitted∘S"][1]]))
    if symmetry2 is not None:
        _add_target_mirrored(symmetry2, refined, scores, add, start)
    shares = {}
    _add_repaired(V1, V2, F2, mass2, symmetry1, refined, shares, add, start)
    choice = _choose(scores, residuals)
    choice = _commutation_rounds(V1, V2, F2, mass2, symmetry1, symmetry2, choice, refined,
                                 scores, residuals, shares, add, start)
    for other in alternatives:
        found = search_orientation(V1, F1, V2, F2, basis1, mass1, basis2, mass2, other,
                                   symmetry1, refine, symmetry2=symmetry2)
        name = f"init {other.shape[0]}×{other.shape[1]}"
        add(name, start(found.p2p_21))
        if _beats(name, choice, scores, residuals):
            choice = name
    reverse = None
    if symmetry2 is not None and fmap_init_21 is not None and refine_21 is not None:
        reverse = search_orientation(V2, F2, V1, F1, basis2, mass2, basis1, mass1,
                                     fmap_init_21, symmetry2, refine_21, symmetry2=symmetry1)
        # its point map (n1,) into shape 2, read back 1 → 2: C_12 ≈ C_21ᵀ
        add("reverse", p2p_to_fmap(reverse.p2p_21, phi2, phi1, mass1).T)
        if _beats("reverse", choice, scores, residuals):
            choice = "reverse"
    choice = _prefer_target_mirrored(choice, scores, residuals)
    C, p2p = refined[choice]
    return OrientationSearch(choice=choice, fmap_12=C, p2p_21=p2p, scores=scores,
                             residuals=residuals, reversed_before=1.0 - scores["fitted"],
                             reversed_after=1.0 - scores[choice],
                             repaired_share=shares.get(choice, 0.0),
                             reverse_choice=None if reverse is None else reverse.choice)


def _add_target_mirrored(symmetry2: np.ndarray,
                         refined: dict[str, tuple[np.ndarray, np.ndarray]],
                         scores: dict[str, float], add: Callable[[str, np.ndarray], None],
                         start: Callable[[np.ndarray], np.ndarray]) -> None:
    """The ``<c>∘T`` candidates of :func:`search_orientation` (module docstring): each of the
    four refined starts c of the mirror class (score < :data:`MIN_DIRECT_SCORE`), composed
    with the target's symmetry T = S2 (``symmetry2`` (n2,); j ↦ c(S2(j))) and refined with
    ``add`` (name, start map). ``refined``: name → (refined map, point map (n2,)); ``start``:
    point map (n2,) → its (k × k) start map."""
    for name in PARTNERS:
        if scores[name] < MIN_DIRECT_SCORE:
            add(f"{name}∘T", start(refined[name][1][symmetry2]))


def _add_repaired(V1: np.ndarray, V2: np.ndarray, F2: np.ndarray, mass2: np.ndarray,
                  symmetry1: np.ndarray, refined: dict[str, tuple[np.ndarray, np.ndarray]],
                  shares: dict[str, float], add: Callable[[str, np.ndarray], None],
                  start: Callable[[np.ndarray], np.ndarray]) -> None:
    """The ``repaired <c>`` candidates of :func:`search_orientation` (module docstring): for
    each of the four refined starts c, the regions where c agrees with its partner of the
    other class sent through S1 (``symmetry1`` (n1,)) and refined with ``add`` (name, start
    map); their area shares of shape 2 go to ``shares``. ``refined``: name → (refined map,
    point map (n2,)); ``start``: point map (n2,) → its (k × k) start map."""
    for name, partner in PARTNERS.items():
        p2p = refined[name][1]
        region = mirrored_regions(V1, V2, F2, mass2, p2p, refined[partner][1], symmetry1)
        if region.any():
            shares[f"repaired {name}"] = float(mass2[region].sum() / mass2.sum())
            add(f"repaired {name}", start(flip_regions(p2p, symmetry1, region)))


def _commutation_rounds(V1: np.ndarray, V2: np.ndarray, F2: np.ndarray, mass2: np.ndarray,
                        symmetry1: np.ndarray, symmetry2: np.ndarray | None, choice: str,
                        refined: dict[str, tuple[np.ndarray, np.ndarray]],
                        scores: dict[str, float], residuals: dict[str, float],
                        shares: dict[str, float], add: Callable[[str, np.ndarray], None],
                        start: Callable[[np.ndarray], np.ndarray]) -> str:
    """The part-by-part test of :func:`search_orientation` with the target's symmetry
    ``symmetry2`` (n2,) (module docstring; none without it): up to :data:`COMMUTATION_ROUNDS`
    rounds of ``commuted part r.i`` candidates, added as in :func:`_add_repaired`, each round
    from the chosen candidate ``choice``; returns the chosen candidate's name after them."""
    for round_ in range(COMMUTATION_ROUNDS if symmetry2 is not None else 0):
        p2p = refined[choice][1]
        parts = commutation_regions(V1, V2, F2, mass2, p2p, symmetry1, symmetry2)
        names = []
        for i, part in enumerate(parts):
            region = np.zeros(p2p.shape[0], dtype=bool)
            region[part] = True
            names.append(f"commuted part {round_ + 1}.{i + 1}")
            shares[names[-1]] = float(mass2[part].sum() / mass2.sum())
            add(names[-1], start(flip_regions(p2p, symmetry1, region)))
        better = [name for name in names if _beats(name, choice, scores, residuals)]
        if not better:
            break
        choice = min(better, key=lambda name: residuals[name])
    return choice


def _beats(name: str, choice: str, scores: dict[str, float],
           residuals: dict[str, float]) -> bool:
    """Whether candidate ``name`` replaces the chosen one: of the direct class, and the chosen
    one is not or has a higher residual."""
    if not scores[name] >= MIN_DIRECT_SCORE:
        return False
    return not scores[choice] >= MIN_DIRECT_SCORE or residuals[name] < residuals[choice]


def _prefer_target_mirrored(choice: str, scores: dict[str, float],
                            residuals: dict[str, float]) -> str:
    """The last step of the choice (module docstring): when the chosen direct-class candidate's
    residual exceeds :data:`MIRROR_RESIDUAL_RATIO` × the lowest of the mirror class, the
    ``<c>∘T`` candidate of the direct class with the lowest residual, if any; else ``choice``."""
    mirrored = [residuals[name] for name, s in scores.items() if not s >= MIN_DIRECT_SCORE]
    if (not mirrored or not scores[choice] >= MIN_DIRECT_SCORE
            or not residuals[choice] > MIRROR_RESIDUAL_RATIO * min(mirrored)):
        return choice
    through_target = [name for name, s in scores.items()
                      if name.endswith("∘T") and s >= MIN_DIRECT_SCORE]
    return min(through_target, key=lambda name: residuals[name]) if through_target else choice


def _choose(scores: dict[str, float], residuals: dict[str, float]) -> str:
    """The module docstring's rule: the direct-class candidate with the lowest residual (ties
    keep the earlier candidate); when no candidate is of the direct class, the best score."""
    direct = [name for name, s in scores.items() if s >= MIN_DIRECT_SCORE]
    if not direct:
        return _best(scores)
    return min(direct, key=lambda name: residuals[name])


def _best(scores: dict[str, float]) -> str:
    """The highest-scoring candidate; ties (and NaN scores) keep the earlier one."""
    best = next(iter(scores))
    for name, value in scores.items():
        if value > scores[best]:
            best = name
    return best
