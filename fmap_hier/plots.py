"""Pictures: functional-map matrices, spectral quality curves, error curves, coloured meshes.

Headless: figures are drawn on matplotlib's Agg canvas directly (no pyplot state, no display
needed) and every PNG is written atomically (a temporary file in the target folder, then
:func:`os.replace`). The pixel size of every picture is ``figsize × dpi`` exactly (no tight
bounding box), so callers and tests know it in advance.

Meshes are drawn by a small orthographic renderer on a 2-D axes: triangles projected with a fixed
camera, sorted far to near (painter's algorithm), back faces culled on closed meshes, and
Lambert-shaded from a light near the viewer so that the shape reads at a glance. This is
matplotlib, not a GPU renderer: about a second per 50K triangles.

Camera (:func:`view_rotation`): ``up`` is a coordinate axis ("x", "y" or "z"; OBJ scans and Spot
are y-up, TOSCA is z-up); the view direction is the remaining axis along which the mesh is
thinnest (so the two largest extents face the viewer), turned by ``azim`` degrees about ``up``
and raised by ``elev`` degrees. Side-by-side pictures use the camera of the first mesh for both.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmap_hier.colored_ply import coordinate_colors, scalar_colors, transfer_colors
from matching.evaluation import plot_cumulative_curves
from simplify import simplify_mesh
from simplify.atomic import save_png
from simplify.engine import COST_NAMES
from simplify.errors import FmapHierError, SimplificationWarning, StorageError
from simplify.report import spectral_report
from simplify.validation import boundary_edges

__all__ = [
    "QualityCurves",
    "plot_correspondence",
    "plot_error_curves",
    "plot_fmap",
    "plot_quality_curves",
    "plot_scalar_field",
    "quality_curves",
    "read_result_errors",
    "view_rotation",
]

_AXES = {"x": 0, "y": 1, "z": 2}
CORRESPONDENCE_FORMAT = "fmap-hier/correspondence"


# ---------------------------------------------------------------------------------------------
# figure plumbing


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _save_png(fig, path: str | os.PathLike[str], dpi: int) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically; the directory must exist."""
    try:
        return save_png(fig, path, dpi=dpi, error=StorageError)
    except OSError as exc:
        raise StorageError(f"cannot write {os.fspath(path)!r}: {exc}") from exc


# ---------------------------------------------------------------------------------------------
# functional map image


def plot_fmap(C: np.ndarray, path: str | os.PathLike[str], *, title: str | None = None,
              cmap: str = "Blues", dpi: int = 100, size: tuple[float, float] = (5.5, 5.0)
              ) -> Path:
    """|C| as a heat map (row i = target basis function, column j = source basis function).

    Args:
        C: (k2, k1) functional map, e.g. C_{X,X̃} of a simplification or C_{X,Y} of a pair.
        path: PNG file to write; the picture is ``size[0]·dpi × size[1]·dpi`` pixels.
    """
    C = np.asarray(C, dtype=np.float64)
    if C.ndim != 2 or C.size == 0 or not np.isfinite(C).all():
        raise FmapHierError(f"plot_fmap needs a finite 2-D matrix, got shape {C.shape}")
    fig = _figure(*size)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(np.abs(C), cmap=cmap, interpolation="nearest", vmin=0.0,
                   vmax=max(float(np.abs(C).max()), 1e-300), aspect="equal")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="|C|")
    ax.set_xlabel(f"source basis index (k = {C.shape[1]})")
    ax.set_ylabel(f"target basis index (k = {C.shape[0]})")
    ax.set_title(title or f"|C|, {C.shape[0]} × {C.shape[1]}")
    fig.tight_layout()
    return _save_png(fig, path, dpi)


# ---------------------------------------------------------------------------------------------
# spectral quality versus output size (the paper's Figure 8)


@dataclass(frozen=True)
class QualityCurves:
    """‖C‖_L and ‖C‖_D of simplifications of one mesh, per cost and output size.

    Attributes:
        n_fine: input vertex count.
        sizes: (S,) requested coarse vertex counts, ascending.
        n_coarse: (C, S) coarse vertex counts reached.
        costs: the C costs, in row order.
        laplacian: (C, S) ‖C Λ − Λ̃ C‖_F. orthogonality: (C, S) ‖Cᵀ C − I‖_F.
        k: eigenpairs K.
    """

    n_fine: int
    sizes: np.ndarray
    n_coarse: np.ndarray
    costs: tuple[str, ...]
    laplacian: np.ndarray
    orthogonality: np.ndarray
    k: int

    @property
    def ratios(self) -> np.ndarray:
        """(C, S) |Ṽ| / |V|."""
        return self.n_coarse / self.n_fine


def _target_sizes(sizes: Sequence[float], n: int) -> np.ndarray:
    out = []
    for s in sizes:
        s = float(s)
        m = int(round(s * n)) if 0 < s < 1 else int(s)
        if s != int(s) and not 0 < s < 1:
            raise FmapHierError(f"size {s}: give a vertex count (integer >= 4) or a fraction "
                                "strictly between 0 and 1")
        if not 4 <= m < n:
            raise FmapHierError(f"size {s} means {m} vertices; need 4 <= size < {n} (the "
                                "input's vertex count)")
        out.append(m)
    if not out:
        raise FmapHierError("give at least one output size")
    return np.unique(np.asarray(out, dtype=np.int64))


def quality_curves(V: np.ndarray, F: np.ndarray, sizes: Sequence[float], *,
                   costs: Sequence[str] = COST_NAMES, k: int = 100,
                   progress: bool = False) -> QualityCurves:
    """Simplify (V, F) to each size with each cost and report ‖C‖_L, ‖C‖_D.

    ``sizes`` are vertex counts (>= 4) or fractions of the input in (0, 1). Each of the
    C × S runs is a full :func:`simplify.simplify_mesh` call (it recomputes the fine spectrum), so
    this costs C × S simplifications.
    """
    import warnings

    n = int(np.shape(V)[0])
    targets = _target_sizes(sizes, n)
    costs = tuple(costs)
    lap = np.empty((len(costs), targets.size))
    orth = np.empty_like(lap)
    reached = np.empty((len(costs), targets.size), dtype=np.int64)
    for i, cost in enumerate(costs):
        for j, m in enumerate(targets):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SimplificationWarning)
                res = simplify_mesh(V, F, int(m), cost=cost, k=k, progress=progress)
            rep = spectral_report(res.fmap, res.fine_eigenvalues, res.coarse_eigenvalues)
            lap[i, j], orth[i, j] = rep.laplacian_norm, rep.orthogonality_norm
            reached[i, j] = res.n_coarse
    return QualityCurves(n_fine=n, sizes=targets, n_coarse=reached, costs=costs,
                         laplacian=lap, orthogonality=orth, k=int(k))


def plot_quality_curves(curves: QualityCurves, path: str | os.PathLike[str], *,
                        title: str | None = None, dpi: int = 100,
                        size: tuple[float, float] = (10.0, 4.2)) -> Path:
    """Two panels, ‖C‖_L and ‖C‖_D against |Ṽ|/|V| (log y), one line per cost."""
    fig = _figure(*size)
    axes = [fig.add_subplot(1, 2, i + 1) for i in range(2)]
    for ax, values, label in ((axes[0], curves.laplacian, r"$\|C\|_L = \|C\Lambda - "
                               r"\tilde\Lambda C\|_F$"),
                              (axes[1], curves.orthogonality, r"$\|C\|_D = \|C^\top C - I\|_F$")):
        for i, cost in enumerate(curves.costs):
            ax.plot(curves.ratios[i], values[i], marker="o", ms=4, label=cost)
        ax.set_xlabel(r"$|\tilde V| \,/\, |V|$")
        ax.set_ylabel(label)
        if np.all(values > 0):
            ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(title or f"spectral quality vs size ({curves.n_fine} vertices, K = {curves.k})")
    fig.tight_layout()
    return _save_png(fig, path, dpi)


# ---------------------------------------------------------------------------------------------
# cumulative geodesic error curves


def read_result_errors(results_dir: str | os.PathLike[str]) -> tuple[np.ndarray, list[str]]:
    """Concatenated per-vertex geodesic errors of the pair files of a results directory.

    Reads every ``*.h5`` of ``results_dir`` (not recursive) whose root attribute ``format`` is
    ``"fmap-hier/correspondence"`` and that holds a 1-D float dataset ``errors``; other files are
    skipped.

    Returns:
        ``(errors (r,), files used)``.

    Raises:
        StorageError: not a directory, or no pair file in it has an ``errors`` dataset.
    """
    import h5py

    d = Path(results_dir)
    if not d.is_dir():
        raise StorageError(f"results directory not found: {str(d)!r}")
    chunks, used, seen = [], [], 0
    for f in sorted(d.glob("*.h5")):
        try:
            with h5py.File(f, "r") as fh:
                fmt = fh.attrs.get("format")
                fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
                if fmt != CORRESPONDENCE_FORMAT:
                    continue
                seen += 1
                if "errors" not in fh or not isinstance(fh["errors"], h5py.Dataset):
                    continue
                e = np.asarray(fh["errors"][()], dtype=np.float64).ravel()
        except OSError:
            continue
        if e.size and np.isfinite(e).all():
            chunks.append(e)
            used.append(f.name)
    if not chunks:
        what = (f"none of its {seen} pair files has an 'errors' dataset (per-vertex geodesic "
                "errors are stored only when the run was evaluated against ground truth)"
                if seen else "it holds no fmap-hier pair result file (*.h5)")
        raise StorageError(f"cannot plot errors of {str(d)!r}: {what}")
    return np.concatenate(chunks), used


def plot_error_curves(curves: Mapping[str, np.ndarray], path: str | os.PathLike[str], *,
                      thresholds: np.ndarray | None = None, title: str | None = None,
                      dpi: int = 120) -> Path:
    """Cumulative geodesic error curves ``{label: errors}`` on one plot (720 × 540 px at 120 dpi).

    Delegates to :func:`matching.evaluation.plot_cumulative_curves` (the same curve computation
    and figure as the matching benchmarks).
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise StorageError(f"cannot write {str(path)!r}: directory {str(path.parent)!r} does "
                           "not exist")
    return plot_cumulative_curves(curves, path, thresholds=thresholds, title=title, dpi=dpi)


# ---------------------------------------------------------------------------------------------
# mesh rendering


def view_rotation(V: np.ndarray, *, up: str = "y", elev: float = 15.0,
                  azim: float = 30.0) -> np.ndarray:
    """(3, 3) rotation whose rows are the screen's right, up and toward-viewer directions.

    The viewer looks along the axis (other than ``up``) where ``V`` is thinnest, turned by
    ``azim`` degrees about ``up`` and raised by ``elev`` degrees (module docstring).
    """
    if up not in _AXES:
        raise FmapHierError(f"up must be 'x', 'y' or 'z', got {up!r}")
    V = np.asarray(V, dtype=np.float64)
    u = np.zeros(3)
    u[_AXES[up]] = 1.0
    others = [a for a in range(3) if a != _AXES[up]]
    ext = V.max(axis=0) - V.min(axis=0)
    a = others[int(np.argmin(ext[others]))]
    v = np.zeros(3)
    v[a] = 1.0
    az, el = np.radians(azim), np.radians(elev)
    # Rodrigues about u (v ⟂ u): v cos + (u × v) sin.
    v = v * np.cos(az) + np.cross(u, v) * np.sin(az)
    v = v * np.cos(el) + u * np.sin(el)
    right = np.cross(u, v)
    right /= np.linalg.norm(right)
    screen_up = np.cross(v, right)
    return np.vstack([right, screen_up, v])


def _is_closed(F: np.ndarray, n: int) -> bool:
    return len(boundary_edges(F)) == 0


def _draw_mesh(ax, V: np.ndarray, F: np.ndarray, vertex_rgb: np.ndarray, R: np.ndarray, *,
               face_rgb: np.ndarray | None = None) -> np.ndarray:
    """Draw a shaded mesh on a 2-D axes; returns the (n, 3) camera-space vertex coordinates."""
    from matplotlib.collections import PolyCollection

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    X = (V - V.mean(axis=0)) @ R.T  # columns: screen x, screen y, depth (toward viewer)
    tri = X[F]  # (f, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    normals /= np.where(norm > 0, norm, 1.0)[:, None]
    light = np.array([-0.3, 0.4, 1.0])
    light /= np.linalg.norm(light)
    facing = normals[:, 2]
    keep = facing > 0 if _is_closed(F, V.shape[0]) else np.ones(len(F), dtype=bool)
    shade = np.abs(normals @ light)
    intensity = 0.3 + 0.7 * shade
    rgb = vertex_rgb[F].mean(axis=1) if face_rgb is None else face_rgb
    rgb = np.clip(rgb * intensity[:, None], 0.0, 1.0)
    order = np.argsort(tri[keep, :, 2].mean(axis=1), kind="stable")  # far to near
    idx = np.flatnonzero(keep)[order]
    coll = PolyCollection(tri[idx, :, :2], facecolors=rgb[idx], edgecolors=rgb[idx],
                          linewidths=0.25, antialiased=False)
    ax.add_collection(coll)
    lo, hi = X[:, :2].min(axis=0), X[:, :2].max(axis=0)
    pad = 0.04 * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()
    return X


def plot_correspondence(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                        p2p_21: np.ndarray, path: str | os.PathLike[str], *,
                        colors_1: np.ndarray | None = None, names: tuple[str, str] = (
                            "source", "target"), up: str = "y", elev: float = 15.0,
                        azim: float = 30.0, title: str | None = None, dpi: int = 100,
                        size: tuple[float, float] = (10.0, 5.0)) -> Path:
    """Source and target side by side; the target shows the source's colours through p2p_21.

    Args:
        V1, F1: source mesh (shape 1); V2, F2: target mesh (shape 2).
        p2p_21: (n2,) for each target vertex a source vertex.
        colors_1: (n1, 3) source colours in [0, 1]; default :func:`coordinate_colors` (a smooth
            field: a good map gives the target the same smooth gradients, errors show as
            patches of wrong hue or noise).
        names: panel titles.
        up, elev, azim: camera (:func:`view_rotation`), computed on the source, used for both.
    """
    V1 = np.asarray(V1, dtype=np.float64)
    V2 = np.asarray(V2, dtype=np.float64)
    c1 = coordinate_colors(V1) if colors_1 is None else np.asarray(colors_1, dtype=np.float64)
    if np.shape(p2p_21) != (V2.shape[0],):
        raise FmapHierError(f"p2p_21 must have one entry per target vertex ({V2.shape[0]}), "
                            f"got shape {np.shape(p2p_21)}")
    c2 = transfer_colors(c1, np.asarray(p2p_21))
    R = view_rotation(V1, up=up, elev=elev, azim=azim)
    fig = _figure(*size)
    for i, (V, F, c, name) in enumerate(((V1, F1, c1, names[0]), (V2, F2, c2, names[1]))):
        ax = fig.add_subplot(1, 2, i + 1)
        _draw_mesh(ax, V, F, c, R)
        ax.set_title(f"{name} ({V.shape[0]} vertices)", fontsize="medium")
    fig.suptitle(title or "correspondence: source colours carried to the target by the point map",
                 fontsize="medium")
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=0.88, wspace=0.02)
    return _save_png(fig, path, dpi)


def plot_scalar_field(V: np.ndarray, F: np.ndarray, values: np.ndarray,
                      path: str | os.PathLike[str], *, title: str | None = None,
                      cmap: str = "viridis", n_isolines: int = 10,
                      marks: np.ndarray | None = None, up: str = "y", elev: float = 15.0,
                      azim: float = 30.0, dpi: int = 100,
                      size: tuple[float, float] = (6.0, 5.0)) -> Path:
    """A per-vertex scalar field (e.g. a distance) on the mesh, with iso-lines and a colour bar.

    Iso-lines: faces whose vertex values straddle one of ``n_isolines`` evenly spaced levels are
    drawn dark (0 disables them). ``marks``: vertex indices drawn as red dots (e.g. sources).
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.shape != (V.shape[0],):
        raise FmapHierError(f"values must have one entry per vertex ({V.shape[0]}), got "
                            f"{values.shape}")
    lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
    rgb_v = scalar_colors(values, cmap=cmap, vmin=lo, vmax=hi)
    face_rgb = rgb_v[F].mean(axis=1)
    if n_isolines > 0 and hi > lo:
        band = np.floor((values - lo) / (hi - lo) * n_isolines)
        b = band[F]
        crossing = b.min(axis=1) != b.max(axis=1)
        face_rgb[crossing] *= 0.5
    R = view_rotation(V, up=up, elev=elev, azim=azim)
    fig = _figure(*size)
    ax = fig.add_axes((0.0, 0.0, 0.84, 0.9))
    X = _draw_mesh(ax, V, F, rgb_v, R, face_rgb=face_rgb)
    if marks is not None:
        m = np.atleast_1d(np.asarray(marks, dtype=np.int64))
        ax.scatter(X[m, 0], X[m, 1], s=30, c="red", edgecolors="white", linewidths=0.8,
                   zorder=5)
    cax = fig.add_axes((0.86, 0.1, 0.03, 0.7))
    fig.colorbar(ScalarMappable(norm=Normalize(lo, hi), cmap=colormaps[cmap]), cax=cax)
    fig.suptitle(title or "", fontsize="medium")
    return _save_png(fig, path, dpi)
