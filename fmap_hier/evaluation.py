"""Ground truth and the evaluation of a fine point map or a :class:`Correspondence`.

The truth is "identity", a pair of ``.vts`` files (1-based, row j ↔ row j) with an optional
mirrored truth, or index arrays (:func:`ground_truth`); the error is the geodesic distance on
the source mesh between the mapped and the true vertex, over sqrt(source area)
(:func:`matching.evaluation.evaluate_map`), direct and symmetric-aware.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np

from fmap_hier.correspondence import Correspondence, Evaluation
from matching.errors import MatchingError
from matching.evaluation import MatchEvaluation, evaluate_map, read_vts

__all__ = ["MAX_EVALUATED", "evaluate_correspondence", "evaluate_point_map", "ground_truth"]

#: Evaluate at most this many ground-truth pairs (a fixed, seeded subset beyond it): one heat
#: solve per evaluated vertex, so a 28K-vertex identity truth would cost minutes.
MAX_EVALUATED = 1000


def ground_truth(gt: Any, n_source: int, n_target: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Normalise a ground-truth spec to index arrays ``(gt_source, gt_target, gt_source_sym)``.

    ``gt`` is "identity" (vertex i ↔ vertex i; needs equal sizes), a pair of ``.vts`` paths
    ``(source.vts, target.vts)`` (1-based; row j ↔ row j) optionally with a third path, the
    source's mirrored truth (``.sym.vts``), or a tuple of 0-based index arrays of that shape.
    """
    if isinstance(gt, str) and gt == "identity":
        if n_source != n_target:
            raise MatchingError(f"identity ground truth needs shapes of equal size, got "
                                f"{n_source} and {n_target} vertices")
        idx = np.arange(n_source, dtype=np.int64)
        return idx, idx.copy(), None
    if isinstance(gt, (str, os.PathLike)):
        raise MatchingError(f"ground truth must be 'identity' or a pair of .vts files, got "
                            f"{str(gt)!r}")
    try:
        parts = list(gt)
    except TypeError:
        raise MatchingError(f"unrecognised ground truth {gt!r}") from None
    if len(parts) not in (2, 3):
        raise MatchingError(f"ground truth needs 2 or 3 parts (source, target[, source "
                            f"mirrored]), got {len(parts)}")
    arrays = [read_vts(p) if isinstance(p, (str, os.PathLike)) else np.asarray(p, dtype=np.int64)
              for p in parts]
    if arrays[0].shape != arrays[1].shape or (len(arrays) == 3
                                              and arrays[2].shape != arrays[0].shape):
        raise MatchingError(f"ground-truth parts differ in length: "
                            f"{[a.shape[0] for a in arrays]}")
    if arrays[0].size and (arrays[0].max() >= n_source or arrays[1].max() >= n_target):
        raise MatchingError("ground-truth indices exceed the meshes' vertex counts "
                            f"({n_source} source, {n_target} target)")
    return arrays[0], arrays[1], arrays[2] if len(arrays) == 3 else None


def evaluate_point_map(p2p: np.ndarray, V_source: np.ndarray, F_source: np.ndarray, gt: Any,
                       n_target: int, *, method: str = "heat",
                       max_evaluated: int = MAX_EVALUATED) -> MatchEvaluation:
    """Evaluate a fine point map p2p (n_target,) (target vertex → source vertex) against
    ``gt`` (see :func:`ground_truth`) on the source mesh, as :func:`evaluate_correspondence`
    does: at most ``max_evaluated`` ground-truth pairs (a fixed subset, seed 0)."""
    if np.shape(p2p) != (n_target,):
        raise MatchingError(f"the point map must have shape ({n_target},) (one source vertex "
                            f"per target vertex), got {np.shape(p2p)}")
    g_x, g_y, g_sym = ground_truth(gt, np.shape(V_source)[0], n_target)
    if g_x.size == 0:
        raise MatchingError("the ground truth is empty")
    if g_x.size > max_evaluated:
        keep = np.sort(np.random.default_rng(0).choice(g_x.size, max_evaluated, replace=False))
        g_x, g_y = g_x[keep], g_y[keep]
        g_sym = None if g_sym is None else g_sym[keep]
    return evaluate_map(V_source, F_source, p2p, g_x, g_y, gt_1_sym=g_sym, method=method)


def evaluate_correspondence(corr: Correspondence, V_source: np.ndarray, F_source: np.ndarray,
                            gt: Any, *, method: str = "heat",
                            max_evaluated: int = MAX_EVALUATED) -> Correspondence:
    """``corr`` with its :class:`Evaluation` against ``gt`` (see :func:`ground_truth`): mean
    geodesic error on the source mesh (V_source, F_source; the map points into it), normalised
    by sqrt(source area), direct and (with a mirrored truth) symmetric; at most
    ``max_evaluated`` ground-truth pairs (a seeded random subset)."""
    if np.shape(V_source)[0] != corr.n_source:
        raise MatchingError(f"the source mesh has {np.shape(V_source)[0]} vertices, the "
                            f"correspondence {corr.n_source}")
    ev = evaluate_point_map(corr.p2p, V_source, F_source, gt, corr.n_target, method=method,
                            max_evaluated=max_evaluated)
    return replace(corr, evaluation=Evaluation(
        mean_geodesic_error=ev.mean_error, errors=ev.errors,
        mean_symmetric_geodesic_error=ev.mean_symmetric_error,
        symmetric_errors=ev.symmetric_errors, method=method))
