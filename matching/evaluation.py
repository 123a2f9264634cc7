r"""Evaluation of point-to-point maps against ground-truth correspondences.

Conventions (pyFM's): a point map ``p2p_21`` has length n2 and sends vertex i of shape 2 to
vertex ``p2p_21[i]`` of shape 1. Ground truth comes as two index arrays of equal length r
(``.vts`` files, e.g. TOSCA/FAUST/SHREC): vertex ``gt_2[j]`` of shape 2 corresponds to vertex
``gt_1[j]`` of shape 1.

Geodesic error (Kim et al. 2011, the standard benchmark measure)
    The map is judged **on shape 1, the shape it points into**:

    .. math::  \varepsilon_j = d_1\big(p2p_{21}[gt_2[j]],\ gt_1[j]\big) / \sqrt{\mathrm{area}_1}

    with d_1 the geodesic distance on shape 1 (:mod:`matching.geodesics`); dividing by
    sqrt(area) makes errors comparable across shapes (the normalisation is optional).
    With a left/right-swapped truth ``gt_1_sym`` the symmetric error is min(ε_j, ε_j^sym):
    intrinsic methods cannot tell a shape from its mirror image, so benchmarks often report both.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from matching.distance_rows import DISTANCE_ROWS
from matching.errors import MatchingError
from matching.geodesics import geodesic_distance_blocks
from matching.validation import check_count, check_indices, check_mesh, check_point_map
from simplify.atomic import save_png
from simplify.operators import mesh_edges, surface_area

__all__ = [
    "DEFAULT_THRESHOLDS",
    "MatchEvaluation",
    "bijectivity",
    "coverage",
    "cumulative_error_curve",
    "edge_distortion",
    "evaluate_map",
    "geodesic_errors",
    "identity_ground_truth",
    "plot_cumulative_curves",
    "read_vts",
    "symmetric_geodesic_errors",
]

#: Default thresholds of the cumulative error curve (normalised geodesic error).
DEFAULT_THRESHOLDS = np.linspace(0.0, 0.25, 101)
#: Memory budget of one block of (sources × n1) geodesic distances.
_DIST_BLOCK_BYTES = 64 * 2**20


# ---------------------------------------------------------------------------------------------
# ground truth
# ---------------------------------------------------------------------------------------------


def read_vts(path: str | os.PathLike) -> np.ndarray:
    """Read a ``.vts`` correspondence file: one 1-based vertex index per line.

    Blank lines and surrounding whitespace are ignored; indices may repeat (several rows can
    name the same vertex).

    Returns:
        (r,) int64 **0-based** indices.

    Raises:
        MatchingError: unreadable or empty file, a line that is not exactly one integer, or an
            index < 1 (the message names the file and the line).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MatchingError(f"cannot read correspondence file {path}: {exc}") from exc
    values = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        token = line.strip()
        if not token:
            continue
        try:
            values.append(int(token))
        except ValueError:
            raise MatchingError(f"{path}, line {lineno}: expected one integer vertex index, got "
                                f"{token[:40]!r}") from None
    if not values:
        raise MatchingError(f"correspondence file {path} holds no vertex indices")
    idx = np.asarray(values, dtype=np.int64)
    if idx.min() < 1:
        bad = int(np.argmin(idx))
        raise MatchingError(f"{path}: .vts indices are 1-based, found {idx[bad]} (entry {bad + 1})")
    return idx - 1


def identity_ground_truth(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth of a shape and its vertex-aligned copy: ``(gt_1, gt_2) = (arange(n),) * 2``."""
    idx = np.arange(check_count("n", n, 1), dtype=np.int64)
    return idx, idx.copy()


def _check_symmetric_truth(gt_1_sym: np.ndarray, gt_1: np.ndarray, n1: int) -> np.ndarray:
    gt_1_sym = check_indices("gt_1_sym", gt_1_sym, n1)
    if gt_1_sym.shape != gt_1.shape:
        raise MatchingError(f"gt_1_sym must have the length of gt_1 ({gt_1.size}), got "
                            f"{gt_1_sym.size}")
    return gt_1_sym


# ---------------------------------------------------------------------------------------------
# geodesic errors
# ---------------------------------------------------------------------------------------------


def _distances_to_targets(V1: np.ndarray, F1: np.ndarray, predicted: np.ndarray,
                          targets: list[np.ndarray], method: str) -> list[np.ndarray]:
    """d_1(predicted[j], target[j]) for each target array, one geodesic solve per unique target.

    The sources of the geodesic solves are the unique ground-truth vertices of all target arrays
    together (benchmarks repeat them, and the symmetric truth shares most of them); they are
    processed in blocks so that only a (block × n1) slice of distances is alive at a time —
    or, when all their rows fit :data:`matching.distance_rows.DISTANCE_ROWS`' budget, taken
    from and kept in that store (the same rows).
    """
    n1 = V1.shape[0]
    uniq, inverse = np.unique(np.concatenate(targets), return_inverse=True)
    rows = inverse.reshape(len(targets), -1)
    cols = np.tile(predicted, len(targets))
    flat_rows = rows.ravel()
    if uniq.size * n1 * 8 <= DISTANCE_ROWS.budget_bytes:
        # the rows of this mesh's truth vertices are kept for the next map evaluated into it
        position, D = DISTANCE_ROWS.rows(V1, F1, uniq, method)
        return list(D[position[flat_rows], cols].reshape(len(targets), -1))
    out = np.empty(flat_rows.size)
    block = max(1, _DIST_BLOCK_BYTES // (8 * n1))
    # Sort the query pairs by source row once, so each block handles a contiguous slice.
    order = np.argsort(flat_rows, kind="stable")
    sorted_rows = flat_rows[order]
    for start, D in geodesic_distance_blocks(V1, F1, uniq, block=block, method=method):
        stop = start + D.shape[0]
        lo, hi = np.searchsorted(sorted_rows, [start, stop])
        sel = order[lo:hi]
        out[sel] = D[flat_rows[sel] - start, cols[sel]]
    return list(out.reshape(len(targets), -1))


def _prepare(V1, F1, p2p_21, gt_1, gt_2):
    V1, F1 = check_mesh(V1, F1, "shape 1")
    n1 = V1.shape[0]
    p2p_21 = check_indices("p2p_21", p2p_21, n1)
    gt_1 = check_indices("gt_1", gt_1, n1)
    gt_2 = check_indices("gt_2", gt_2, p2p_21.shape[0])
    if gt_1.shape != gt_2.shape:
        raise MatchingError(f"gt_1 and gt_2 must have the same length, got {gt_1.size} and "
                            f"{gt_2.size}")
    return V1, F1, p2p_21, gt_1, gt_2


def _area_scale(V1: np.ndarray, F1: np.ndarray, normalize: bool) -> float:
    if not normalize:
        return 1.0
    area = surface_area(V1, F1)
    if not np.isfinite(area) or area <= 0:
        raise MatchingError(f"shape 1 has non-positive area {area}; cannot normalise errors")
    return 1.0 / np.sqrt(area)


def geodesic_errors(V1: np.ndarray, F1: np.ndarray, p2p_21: np.ndarray, gt_1: np.ndarray,
                    gt_2: np.ndarray, *, method: str = "heat",
                    normalize: bool = True) -> np.ndarray:
    """Per-correspondence geodesic error of a point map, measured on shape 1.

    ε_j = d_1(p2p_21[gt_2[j]], gt_1[j]) / sqrt(area_1)  (no division when ``normalize=False``).

    Args:
        V1: (n1, 3), F1: (f1, 3) shape 1, the shape the map points into.
        p2p_21: (n2,) point map, values in [0, n1).
        gt_1: (r,) ground-truth vertices of shape 1; gt_2: (r,) the matching vertices of shape 2.
        method: geodesic method of :func:`matching.geodesics.geodesic_distances`
            ("heat" or "exact"); one solve per unique vertex of gt_1.
        normalize: divide by the square root of shape 1's area.

    Returns:
        (r,) float64 errors.
    """
    V1, F1, p2p_21, gt_1, gt_2 = _prepare(V1, F1, p2p_21, gt_1, gt_2)
    scale = _area_scale(V1, F1, normalize)
    (d,) = _distances_to_targets(V1, F1, p2p_21[gt_2], [gt_1], method)
    return d * scale


def symmetric_geodesic_errors(V1: np.ndarray, F1: np.ndarray, p2p_21: np.ndarray,
                              gt_1: np.ndarray, gt_1_sym: np.ndarray, gt_2: np.ndarray, *,
                              method: str = "heat", normalize: bool = True) -> np.ndarray:
    """Per-correspondence min(ε_j, ε_j^sym): the error against gt_1 or its mirror ``gt_1_sym``.

    ``gt_1_sym[j]`` is the left/right-swapped counterpart of ``gt_1[j]`` on shape 1 (e.g.
    TOSCA's ``NAME.sym.vts``). Arguments otherwise as in :func:`geodesic_errors`; both error
    sets share one geodesic solve per unique vertex of gt_1 ∪ gt_1_sym.
    """
    V1, F1, p2p_21, gt_1, gt_2 = _prepare(V1, F1, p2p_21, gt_1, gt_2)
    gt_1_sym = _check_symmetric_truth(gt_1_sym, gt_1, V1.shape[0])
    scale = _area_scale(V1, F1, normalize)
    d, d_sym = _distances_to_targets(V1, F1, p2p_21[gt_2], [gt_1, gt_1_sym], method)
    return np.minimum(d, d_sym) * scale


# ---------------------------------------------------------------------------------------------
# cumulative curves
# ---------------------------------------------------------------------------------------------


def cumulative_error_curve(errors: np.ndarray, thresholds: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of correspondences with error <= each threshold.

    Args:
        errors: (r,) non-negative errors.
        thresholds: (t,) ascending thresholds; default ``np.linspace(0, 0.25, 101)``.

    Returns:
        ``(thresholds (t,), fraction (t,))``, fraction non-decreasing in [0, 1].
    """
    errors = np.asarray(errors, dtype=np.float64).ravel()
    if errors.size == 0:
        raise MatchingError("cumulative_error_curve needs at least one error")
    if np.isnan(errors).any():
        raise MatchingError("errors contain NaN")
    thresholds = DEFAULT_THRESHOLDS.copy() if thresholds is None else np.asarray(
        thresholds, dtype=np.float64).ravel()
    if thresholds.size == 0 or not np.isfinite(thresholds).all():
        raise MatchingError("thresholds must be a non-empty array of finite numbers")
    if (np.diff(thresholds) < 0).any():
        raise MatchingError("thresholds must be ascending")
    counts = np.searchsorted(np.sort(errors), thresholds, side="right")
    return thresholds, counts / errors.size


def plot_cumulative_curves(curves: Mapping[str, np.ndarray], path: str | os.PathLike, *,
                           thresholds: np.ndarray | None = None, title: str | None = None,
                           dpi: int = 120) -> Path:
    """Plot cumulative geodesic-error curves ``{label: errors}`` to a PNG file.

    Rendered with matplotlib's Agg canvas directly (no pyplot state, no display needed) and
    written atomically (:func:`simplify.atomic.save_png`: a new file gets a plain ``open()``'s
    permissions, a replaced one keeps its own). The folder is created if missing.

    Returns:
        The path written.
    """
    if not curves:
        raise MatchingError("plot_cumulative_curves needs at least one curve")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    fig = Figure(figsize=(6.0, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for label, errors in curves.items():
        t, frac = cumulative_error_curve(errors, thresholds)
        ax.plot(t, 100.0 * frac, label=f"{label} (mean {np.mean(errors):.4f})")
    ax.set_xlabel("geodesic error (normalised by sqrt(area))")
    ax.set_ylabel("% correspondences")
    ax.set_ylim(0.0, 100.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_png(fig, path, dpi=dpi, error=MatchingError)


# ---------------------------------------------------------------------------------------------
# map quality without ground truth
# ---------------------------------------------------------------------------------------------


def coverage(p2p_21: np.ndarray, n1: int) -> float:
    """Fraction of the n1 vertices of shape 1 that are the image of some vertex of shape 2.

    Either direction: ``coverage(p2p_12, n2)`` is the coverage of shape 2 by a map 1 → 2.
    """
    n1 = check_count("n1", n1, 1)
    p2p_21 = check_indices("p2p_21", p2p_21, n1)
    hit = np.zeros(n1, dtype=bool)
    hit[p2p_21] = True
    return float(hit.mean())


def bijectivity(p2p_21: np.ndarray, p2p_12: np.ndarray) -> float:
    """Fraction of shape-2 vertices i that come back to themselves: p2p_12[p2p_21[i]] == i.

    One-sided: ``bijectivity(p2p_12, p2p_21)`` is the round-trip fraction of shape 1's vertices
    (BCICP reports the mean of both sides).

    Args:
        p2p_21: (n2,) values in [0, n1). p2p_12: (n1,) values in [0, n2).
    """
    p2p_12 = np.asarray(p2p_12)
    if p2p_12.ndim != 1 or p2p_12.size == 0:
        raise MatchingError(f"p2p_12 must be a non-empty 1-D point map, got {p2p_12.shape}")
    p2p_21 = check_indices("p2p_21", p2p_21, p2p_12.size)
    p2p_12 = check_indices("p2p_12", p2p_12, p2p_21.size)
    return float((p2p_12[p2p_21] == np.arange(p2p_21.size)).mean())


def edge_distortion(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                    p2p_21: np.ndarray) -> float:
    """Mean relative change of edge length under the map (Euclidean, at unit area).

    Both shapes are first scaled to unit total area; then, over the unique edges (i, j) of
    shape 2 (zero-length edges skipped),

        mean over edges of | ‖x1[p(i)] − x1[p(j)]‖ / ‖x2[i] − x2[j]‖ − 1 |

    with p = p2p_21: 0 for an isometry realised vertex to vertex, about 1 for a map that
    collapses neighbourhoods to a point, larger for maps that tear them apart.
    """
    V1, F1 = check_mesh(V1, F1, "shape 1")
    V2, F2 = check_mesh(V2, F2, "shape 2")
    p2p_21 = check_point_map(p2p_21, V2.shape[0], V1.shape[0])
    V1 = V1 * _area_scale(V1, F1, True)
    V2 = V2 * _area_scale(V2, F2, True)
    E = mesh_edges(F2)
    len2 = np.linalg.norm(V2[E[:, 0]] - V2[E[:, 1]], axis=1)
    keep = len2 > 0
    if not keep.any():
        raise MatchingError("shape 2 has no edge of positive length")
    E, len2 = E[keep], len2[keep]
    len1 = np.linalg.norm(V1[p2p_21[E[:, 0]]] - V1[p2p_21[E[:, 1]]], axis=1)
    return float(np.mean(np.abs(len1 / len2 - 1.0)))


# ---------------------------------------------------------------------------------------------
# one-call summary
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MatchEvaluation:
    """Summary of a point map p2p_21 against ground truth (errors normalised as requested).

    Attributes:
        errors: (r,) per-correspondence geodesic errors on shape 1.
        mean_error, median_error: their mean and median.
        symmetric_errors, mean_symmetric_error: the same against min(truth, mirrored truth);
            None without a symmetric truth.
        coverage: fraction of shape-1 vertices hit by the map.
        bijectivity: fraction of shape-2 vertices with p2p_12[p2p_21[i]] == i; None without
            p2p_12.
        edge_distortion: see :func:`edge_distortion`; None without shape 2's mesh.
    """

    errors: np.ndarray
    mean_error: float
    median_error: float
    coverage: float
    symmetric_errors: np.ndarray | None = None
    mean_symmetric_error: float | None = None
    bijectivity: float | None = None
    edge_distortion: float | None = None

    def curve(self, thresholds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cumulative error curve of :attr:`errors` (see :func:`cumulative_error_curve`)."""
        return cumulative_error_curve(self.errors, thresholds)


def evaluate_map(V1: np.ndarray, F1: np.ndarray, p2p_21: np.ndarray, gt_1: np.ndarray,
                 gt_2: np.ndarray, *, gt_1_sym: np.ndarray | None = None,
                 p2p_12: np.ndarray | None = None, V2: np.ndarray | None = None,
                 F2: np.ndarray | None = None, method: str = "heat",
                 normalize: bool = True) -> MatchEvaluation:
    """Evaluate a point map p2p_21 in one call (direct and optional symmetric errors share
    their geodesic solves).

    Args:
        V1, F1, p2p_21, gt_1, gt_2, method, normalize: as in :func:`geodesic_errors`.
        gt_1_sym: (r,) mirrored ground truth on shape 1, for the symmetric error.
        p2p_12: (n1,) reverse map, for the bijectivity.
        V2, F2: shape 2, for the edge distortion.
    """
    V1, F1, p2p_21, gt_1, gt_2 = _prepare(V1, F1, p2p_21, gt_1, gt_2)
    if (V2 is None) != (F2 is None):
        raise MatchingError("pass both V2 and F2 (for the edge distortion) or neither")
    scale = _area_scale(V1, F1, normalize)
    predicted = p2p_21[gt_2]
    sym = None
    if gt_1_sym is None:
        (d,) = _distances_to_targets(V1, F1, predicted, [gt_1], method)
    else:
        gt_1_sym = _check_symmetric_truth(gt_1_sym, gt_1, V1.shape[0])
        d, d_sym = _distances_to_targets(V1, F1, predicted, [gt_1, gt_1_sym], method)
        sym = np.minimum(d, d_sym) * scale
    errors = d * scale
    return MatchEvaluation(
        errors=errors,
        mean_error=float(errors.mean()),
        median_error=float(np.median(errors)),
        coverage=coverage(p2p_21, V1.shape[0]),
        symmetric_errors=sym,
        mean_symmetric_error=None if sym is None else float(sym.mean()),
        bijectivity=None if p2p_12 is None else bijectivity(p2p_21, p2p_12),
        edge_distortion=None if V2 is None else edge_distortion(V1, F1, V2, F2, p2p_21),
    )
