"""The last orientation check of a non-isometric pair: its refined map against its mirror image.

The orientation search (:mod:`matching.orientation_search`) chooses among candidate maps before
the refinement, by rules that rest on near-isometry, so a non-isometric pair is not searched
(:mod:`fmap_hier.pipeline`). Its refined fine map T: Y → X can still be mirrored, in whole or in
large parts. This check reads T once more against its mirror image S_X ∘ T through X's
self-symmetry S_X (:func:`mirror_image`). If the mirror image keeps the orientation
(:func:`matching.symmetry.orientation_score`) on more of Y than T itself does, T is probably
mirrored: the pipeline then builds the mirrored candidate and keeps whichever of the two
refined maps scores higher (:func:`check_mirror`). Where T was refined by the fine-level BCICP
(every non-isometric pair up to its size limit), the candidate is the mirror image itself,
polished by MIRROR_POLISH_ITERATIONS of the fine BCICP (:func:`polished_mirror`): the mirror
image of a refined map is refined up to the symmetry's precision and, on a proxy, the cells'
quantisation, so a short polish is enough (1, 3 and 5 iterations ended within 0.005 of each
other on the 7 gorilla → man pairs where the check builds it, 0.292–0.297, and within 0.007 of
the full refinement from the mirrored proxy map, 0.299, at a third of its cost). Otherwise the
candidate is built the way T was, from the mirrored matched map. There is no threshold: two
scores of one pair are compared with each other, which the lower scores of non-isometric pairs
(0.6–0.8 for good maps of a gorilla on a man, against 0.92–0.96 for near-isometric people)
leave meaningful.

Measured on the 35 TOSCA gorilla → man pairs (docs/benchmarks.md, "Non-isometric pairs").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, TypeVar

import numpy as np

from fmap_hier.pair_options import PairOptions
from fmap_hier.polish import fine_bcicp, proxy_fmap
from fmap_hier.shape import PreparedShape
from matching.symmetry import orientation_score
from simplify.threads import blas_threads

__all__ = ["MIRROR_POLISH_ITERATIONS", "MirrorCheck", "check_mirror", "mirror_image",
           "polished_mirror"]

#: Fine-BCICP iterations that polish the mirror image of a refined map into the mirrored
#: candidate (module docstring; the refinement itself runs ``fine_bcicp_iterations``, 10).
MIRROR_POLISH_ITERATIONS = 3

Refined = TypeVar("Refined")


@dataclass(frozen=True)
class MirrorCheck:
    """The outcome of :func:`check_mirror`.

    Attributes:
        score: orientation score of the refined map T.
        mirror_score: orientation score of its mirror image S_X ∘ T.
        candidate_score: orientation score of the refined mirrored candidate; None when it
            was not built (mirror_score ≤ score).
        choice: "fitted" (T kept) or "mirrored" (the candidate replaced it).
    """

    score: float
    mirror_score: float
    candidate_score: float | None
    choice: str

    def as_dict(self) -> dict[str, Any]:
        """The record in JSON types."""
        return {"score": float(self.score), "mirror_score": float(self.mirror_score),
                "candidate_score": None if self.candidate_score is None
                else float(self.candidate_score), "choice": self.choice}


def mirror_image(x: PreparedShape, p2p: np.ndarray) -> np.ndarray:
    """S_X ∘ p2p: (n_Y,) each image vertex of the fine map ``p2p`` (n_Y,) replaced by its
    mirror vertex on X. X's symmetry lives on the mesh X is matched on: on a proxy, an image
    vertex's proxy cell goes to its mirror cell, represented by that cell's fine vertex
    (:meth:`PreparedShape.proxy_representatives`). Needs ``x.symmetry``."""
    if x.symmetry is None:
        raise ValueError(f"{x.name} has no self-symmetry")
    if x.simplification is None:
        return x.symmetry.p2p[p2p]
    cells = x.simplification.assignment[p2p]
    return x.proxy_representatives()[x.symmetry.p2p[cells]]


def polished_mirror(x: PreparedShape, y: PreparedShape, p2p: np.ndarray,
                    coarse_p2p: np.ndarray | None, options: PairOptions
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The mirrored candidate of a map refined by the fine-level BCICP: ``(C_XY, p2p (n_Y,),
    C_X̃Ỹ or None, coarse p2p (n_Ỹ,) or None)``.

    The fine map is the mirror image S_X ∘ p2p (:func:`mirror_image`) polished by
    min(MIRROR_POLISH_ITERATIONS, ``options.fine_bcicp_iterations``) iterations of
    :func:`fmap_hier.polish.fine_bcicp`, without the original's local smoothing (the map is a
    refined one, not a point map read off an initial fit). With proxies, the proxy map
    ``coarse_p2p`` (n_Ỹ,) is mirrored with it (S_X̃ ∘ coarse_p2p) and its functional map
    recomputed, so the pair file's proxy match stays the fine map's."""
    iterations = min(MIRROR_POLISH_ITERATIONS, options.fine_bcicp_iterations)
    with blas_threads(options.threads):
        fmap, mirrored = fine_bcicp(x, y, mirror_image(x, p2p),
                                    replace(options, fine_bcicp_iterations=iterations),
                                    lifted=True)
        if coarse_p2p is None:
            return fmap, mirrored, None, None
        coarse = x.symmetry.p2p[coarse_p2p]
        return fmap, mirrored, proxy_fmap(x, y, coarse, options), coarse


def check_mirror(x: PreparedShape, y: PreparedShape, p2p: np.ndarray, refined: Refined,
                 mirrored: Callable[[], tuple[Refined, np.ndarray]]
                 ) -> tuple[MirrorCheck, Refined]:
    """The check of the module docstring for the refined fine map ``p2p`` (n_Y,) of x → y.

    Args:
        x: the map's image side, with a self-symmetry. y: its domain.
        p2p: (n_Y,) the refined map T. refined: whatever the caller keeps with it (returned
            as it is when T stays).
        mirrored: builds the refined mirrored candidate, returning ``(its refined, its fine
            p2p (n_Y,))``; called only when T's mirror image scores higher than T.

    Returns:
        ``(MirrorCheck, the chosen refined)``.
    """
    score = orientation_score(x.vertices, x.faces, y.vertices, y.faces, p2p).score
    mirror = orientation_score(x.vertices, x.faces, y.vertices, y.faces,
                               mirror_image(x, p2p)).score
    # (NaN scores, every image degenerate, compare False: T stays)
    if not mirror > score:
        return MirrorCheck(float(score), float(mirror), None, "fitted"), refined
    candidate, candidate_p2p = mirrored()
    candidate_score = orientation_score(x.vertices, x.faces, y.vertices, y.faces,
                                        candidate_p2p).score
    taken = bool(candidate_score > score)
    return (MirrorCheck(float(score), float(mirror), float(candidate_score),
                        "mirrored" if taken else "fitted"), candidate if taken else refined)
