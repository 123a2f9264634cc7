"""Tests of fmap_hier.plots and fmap_hier.colored_ply: files, pixel sizes, colours."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from matplotlib.image import imread
from meshes import icosphere

from fmap_hier.colored_ply import (
    coordinate_colors,
    scalar_colors,
    transfer_colors,
    write_correspondence_meshes,
)
from fmap_hier.plots import (
    QualityCurves,
    plot_correspondence,
    plot_error_curves,
    plot_fmap,
    plot_quality_curves,
    plot_scalar_field,
    quality_curves,
    read_result_errors,
    view_rotation,
)
from simplify.errors import FmapHierError, StorageError


def png_shape(path: Path) -> tuple[int, int]:
    assert path.is_file() and path.stat().st_size > 0
    img = imread(path)
    assert img.std() > 0.01  # not a blank picture
    return img.shape[:2]


def no_temp_files(d: Path) -> bool:
    return not [p for p in d.iterdir() if p.name.startswith(".")]


def write_pair(path: Path, errors: np.ndarray | None, n: int = 20) -> Path:
    with h5py.File(path, "w") as fh:
        fh.attrs["format"] = "fmap-hier/correspondence"
        fh.attrs["source_name"] = "a"
        fh.attrs["target_name"] = "b"
        fh.create_dataset("p2p", data=np.arange(n, dtype=np.int64)[::-1])
        fh.create_dataset("fmap", data=np.eye(5))
        if errors is not None:
            fh.create_dataset("errors", data=np.asarray(errors, dtype=np.float64))
    return path


def test_plot_fmap_pixel_size(tmp_path):
    C = np.diag(np.linspace(1, 0.2, 30)) + 0.01
    out = plot_fmap(C, tmp_path / "c.png", dpi=80, size=(5.0, 4.0))
    assert png_shape(out) == (320, 400)
    assert no_temp_files(tmp_path)
    with pytest.raises(FmapHierError, match=r"needs a finite 2-D matrix, got shape \(3,\)"):
        plot_fmap(np.ones(3), tmp_path / "bad.png")
    with pytest.raises(StorageError, match="does not exist"):
        plot_fmap(C, tmp_path / "missing" / "c.png")


def test_quality_curves_and_plot(tmp_path):
    V, F = icosphere(2)  # 162 vertices
    curves = quality_curves(V, F, [60, 0.6], costs=("qem", "edge_length"), k=10)
    assert curves.sizes.tolist() == [60, 97]
    assert curves.laplacian.shape == (2, 2) and (curves.laplacian >= 0).all()
    assert curves.ratios.max() < 1
    assert png_shape(plot_quality_curves(curves, tmp_path / "q.png")) == (420, 1000)
    with pytest.raises(FmapHierError, match="size"):
        quality_curves(V, F, [500])


def test_plot_quality_from_values(tmp_path):
    curves = QualityCurves(n_fine=1000, sizes=np.array([50, 100]),
                           n_coarse=np.array([[50, 100], [50, 100]]), costs=("spectral", "qem"),
                           laplacian=np.array([[1.0, 0.5], [3.0, 2.0]]),
                           orthogonality=np.array([[0.2, 0.1], [0.9, 0.4]]), k=20)
    out = plot_quality_curves(curves, tmp_path / "q.png", dpi=50, size=(8.0, 3.0))
    assert png_shape(out) == (150, 400)


def test_read_result_errors_and_plot(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    write_pair(a / "p1.h5", np.full(10, 0.01))
    write_pair(a / "p2.h5", np.full(5, 0.2))
    write_pair(a / "p3.h5", None)  # no errors: skipped
    (a / "summary.csv").write_text("source,target,mean_geodesic_error\n")
    with h5py.File(a / "other.h5", "w") as fh:  # another format: skipped
        fh.create_dataset("errors", data=np.ones(3))
    errors, used = read_result_errors(a)
    assert sorted(used) == ["p1.h5", "p2.h5"] and errors.size == 15
    assert np.isclose(errors.mean(), (10 * 0.01 + 5 * 0.2) / 15)
    write_pair(b / "p.h5", np.linspace(0, 0.1, 50))
    out = plot_error_curves({"a": errors, "b": read_result_errors(b)[0]}, tmp_path / "e.png")
    assert png_shape(out) == (540, 720)
    c = tmp_path / "c"
    c.mkdir()
    write_pair(c / "p.h5", None)
    with pytest.raises(StorageError, match="none of its 1 pair files has an 'errors'"):
        read_result_errors(c)
    (tmp_path / "empty").mkdir()
    with pytest.raises(StorageError, match="no fmap-hier pair result"):
        read_result_errors(tmp_path / "empty")
    with pytest.raises(StorageError, match="not found"):
        read_result_errors(tmp_path / "nope")


def test_view_rotation_is_orthonormal_and_faces_the_widest_side():
    V = np.random.default_rng(0).normal(size=(100, 3)) * np.array([5.0, 1.0, 0.2])
    R = view_rotation(V, up="y", elev=0.0, azim=0.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(np.abs(R[2]), [0, 0, 1], atol=1e-12)  # look along thin z
    np.testing.assert_allclose(R[1], [0, 1, 0], atol=1e-12)  # screen up = y
    with pytest.raises(FmapHierError, match="up must be 'x', 'y' or 'z', got 'w'"):
        view_rotation(V, up="w")


def test_plot_correspondence_and_scalar_field(tmp_path):
    V, F = icosphere(3)
    V = V * np.array([1.0, 1.5, 0.7])
    rng = np.random.default_rng(0)
    out = plot_correspondence(V, F, V, F, rng.permutation(len(V)), tmp_path / "c.png",
                              dpi=60)
    assert png_shape(out) == (300, 600)
    out = plot_scalar_field(V, F, V[:, 1], tmp_path / "s.png", marks=[0], dpi=50)
    assert png_shape(out) == (250, 300)
    assert no_temp_files(tmp_path)
    with pytest.raises(FmapHierError, match="one entry per target vertex"):
        plot_correspondence(V, F, V, F, np.arange(5), tmp_path / "x.png")


def test_colours_and_ply_export(tmp_path):
    V, F = icosphere(2)
    c = coordinate_colors(V)
    assert c.shape == (len(V), 3) and c.min() >= 0.1 - 1e-12 and c.max() <= 0.9 + 1e-12
    order = V[:, 0].argsort()
    assert np.all(np.diff(c[order, 0]) >= 0)  # red grows with x
    s = scalar_colors(np.arange(len(V), dtype=float))
    assert s.shape == (len(V), 3) and not np.allclose(s[0], s[-1])
    p2p = np.arange(len(V))[::-1].copy()
    np.testing.assert_array_equal(transfer_colors(c, p2p), c[::-1])
    with pytest.raises(FmapHierError, match="outside"):
        transfer_colors(c, np.array([len(V)]))
    p1, p2 = write_correspondence_meshes(tmp_path / "pair", V, F, V, F, p2p)
    for p in (p1, p2):
        head = p.read_bytes()[:400]
        assert b"property uchar red" in head and b"element vertex 162" in head
    assert p1.name == "pair_source.ply" and p2.name == "pair_target.ply"
