"""What a pair's result records besides its maps (JSON types): the pair's isometry, the map's
orientation, and the parameters it was matched with."""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict
from typing import Any

import numpy as np

from fmap_hier.mirror_check import MirrorCheck
from fmap_hier.pair_options import PairOptions
from fmap_hier.shape import PreparedShape, ShapeOptions
from matching.errors import MirroredMapWarning
from matching.isometry import NONISOMETRIC_DISTORTION, SPECTRUM_SIZE, spectral_distortion
from matching.orientation_search import OrientationSearch
from matching.symmetry import SUSPECT_SCORE, orientation_score
from simplify.repair import RepairReport


def isometry_record(x: PreparedShape, y: PreparedShape, options: PairOptions
                    ) -> dict[str, Any]:
    """What a :class:`Correspondence` records of the pair's isometry (JSON types):
    ``spectral_distortion`` (:func:`matching.isometry.spectral_distortion` of the fine
    spectra), ``kind`` ("near-isometric" or "non-isometric", the one the pair was matched as)
    and ``forced`` (whether ``PairOptions.pair_kind`` set it rather than the spectral test);
    with proxies, and for direct matching of a non-isometric pair, also ``fine_refine``, the
    fine polish that ran (set by the pipeline; direct matching: "bcicp" in place of ZoomOut)."""
    delta = spectral_distortion(x.fine.evals, y.fine.evals,
                                n=min(SPECTRUM_SIZE, x.fine.evals.size - 1,
                                      y.fine.evals.size - 1))
    if options.pair_kind == "auto":
        kind = "near-isometric" if delta <= NONISOMETRIC_DISTORTION else "non-isometric"
    else:
        kind = options.pair_kind
    return {"spectral_distortion": delta, "kind": kind, "forced": options.pair_kind != "auto"}


def orientation_record(x: PreparedShape, y: PreparedShape, p2p: np.ndarray,
                       search: OrientationSearch | None,
                       mirror_check: MirrorCheck | None = None) -> dict[str, Any]:
    """What a :class:`Correspondence` records of the map's orientation (JSON types):
    ``score`` (:func:`matching.symmetry.orientation_score` of the fine map), ``suspect``
    (score < :data:`matching.symmetry.SUSPECT_SCORE`; warns :class:`MirroredMapWarning`),
    ``source_symmetry``, ``target_symmetry`` (whether each shape has one), ``search`` (the
    orientation search's record, None when it did not run) and ``mirror_check`` (a
    non-isometric pair's :class:`fmap_hier.mirror_check.MirrorCheck` record, None when it
    did not run)."""
    score = orientation_score(x.vertices, x.faces, y.vertices, y.faces, p2p).score
    suspect = bool(score < SUSPECT_SCORE)  # (NaN: every image degenerate → not suspect)
    if suspect:
        warnings.warn(f"{x.name} → {y.name}: the map keeps the orientation on only "
                      f"{score:.0%} of {y.name}'s surface; it is probably mirrored in part "
                      "(left and right swapped)", MirroredMapWarning, stacklevel=3)
    return {"score": float(score), "suspect": suspect,
            "source_symmetry": x.symmetry is not None,
            "target_symmetry": y.symmetry is not None,
            "search": None if search is None else search.as_dict(),
            "mirror_check": None if mirror_check is None else mirror_check.as_dict()}


def report_dict(report: RepairReport | None) -> dict[str, Any] | None:
    """A repair report as a result file records it (JSON types), or None."""
    return None if report is None else asdict(report)


def pair_parameters(shape: ShapeOptions, pair: PairOptions) -> dict[str, Any]:
    """The ``parameters`` a :class:`Correspondence` records for these options, as read back
    from its file (JSON types): ``{"shape": ..., "pair": ..., "refine_used": ...}``. Dataset
    runs compare it with a file's to decide whether a pair is already done."""
    pair_dict = asdict(pair)
    if shape.coarse == 0:
        pair_dict["init"] = None  # direct matching fits its own init: the option is unused
    params = {"shape": shape.as_dict(), "pair": pair_dict,
              "refine_used": pair.resolved_refine(shape.coarse == 0)}
    return json.loads(json.dumps(params, sort_keys=True))
