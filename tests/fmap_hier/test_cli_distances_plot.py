"""Tests of ``fmap-hier distances`` and ``fmap-hier plot`` on small generated meshes."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from matplotlib.image import imread
from meshes import icosphere, write_off

from fmap_hier.cli import main
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import laplacian_operators, normalize_area
from simplify.spectral_distances import spectral_distances


@pytest.fixture
def mesh(tmp_path: Path) -> Path:
    V, F = icosphere(3)  # 642 vertices
    return write_off(tmp_path / "blob.off", V * np.array([1.0, 1.3, 0.8]), F)


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def png_size(path: Path) -> tuple[int, int]:
    assert path.is_file() and path.stat().st_size > 0
    return imread(path).shape[:2]


def write_pair(path: Path, n_target: int, n_source: int, errors=None) -> Path:
    with h5py.File(path, "w") as fh:
        fh.attrs["format"] = "fmap-hier/correspondence"
        fh.attrs["source_name"] = "src"
        fh.attrs["target_name"] = "tgt"
        fh.create_dataset("p2p", data=np.arange(n_target, dtype=np.int64) % n_source)
        fh.create_dataset("fmap", data=np.eye(12, 10))
        fh.create_dataset("coarse/fmap", data=np.eye(8))
        if errors is not None:
            fh.create_dataset("errors", data=np.asarray(errors, dtype=np.float64))
    return path


def test_distances_on_a_proxy_end_to_end(mesh, tmp_path, capsys):
    out, ply, png = tmp_path / "d.h5", tmp_path / "d.ply", tmp_path / "d.png"
    rc, so, se = run(["distances", mesh, "--source", "0,300", "--kind", "biharmonic",
                      "--coarse", "150", "--k", "20", "-o", out, "--ply", ply, "--png", png],
                     capsys)
    assert rc == 0, se
    assert "150-vertex spectral proxy" in so
    with h5py.File(out) as fh:
        assert fh.attrs["format"] == "fmap-hier/spectral-values"
        assert fh.attrs["coarse"] == 150 and fh.attrs["kind"] == "biharmonic"
        values = fh["values"][()]
        np.testing.assert_array_equal(fh["sources"][()], [0, 300])
    assert values.shape == (2, 642)
    assert values[0, 0] == 0.0 and values[1, 300] == 0.0 and values.max() > 0
    assert b"property uchar red" in ply.read_bytes()[:400]
    assert png_size(png) == (500, 600)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_distances_fine_matches_the_api(mesh, tmp_path, capsys):
    from simplify.mesh_io import read_mesh

    out = tmp_path / "f.h5"
    rc, _, se = run(["distances", mesh, "--source", "7", "--kind", "diffusion", "--t", "0.05",
                     "--coarse", "0", "--k", "30", "-o", out, "-q"], capsys)
    assert rc == 0, se
    V, F = read_mesh(mesh)
    Vu, _ = normalize_area(V, F)
    evals, evecs = laplacian_eigenpairs(*laplacian_operators(Vu, F), 30)
    with h5py.File(out) as fh:
        np.testing.assert_allclose(fh["values"][0],
                                   spectral_distances(evals, evecs, 7, kind="diffusion", t=0.05),
                                   rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(fh["times"][()], [0.05])
        assert fh.attrs["coarse"] == 0


def test_hks_and_proxy_file(mesh, tmp_path, capsys):
    simp = tmp_path / "s.h5"
    rc, _, se = run(["simplify", mesh, "-n", "150", "--k", "20", "-o", simp, "-q"], capsys)
    assert rc == 0, se
    out = tmp_path / "h.h5"
    rc, _, se = run(["distances", mesh, "--kind", "hks", "--proxy", simp, "--t", "0.01,0.1",
                     "-o", out, "--png", tmp_path / "h.png", "-q"], capsys)
    assert rc == 0, se
    with h5py.File(out) as fh:
        assert fh["values"].shape == (2, 642) and (fh["values"][()] > 0).all()
        assert fh.attrs["k"] == 20 and "sources" not in fh
    # A proxy of another mesh is refused.
    other = write_off(tmp_path / "other.off", *icosphere(2))
    rc, _, se = run(["distances", other, "--kind", "hks", "--proxy", simp, "-o", out], capsys)
    assert rc == 2 and "simplifies a mesh of 642 vertices" in se


@pytest.mark.parametrize("argv, message", [
    (["--kind", "hks", "--source", "3"], "--source is not used by --kind hks"),
    (["--kind", "commute"], "needs --source"),
    (["--kind", "commute", "--source", "5000"], "out of range"),
    (["--kind", "commute", "--source", "1", "--t", "0.1"], "has none"),
    (["--kind", "biharmonic", "--source", "1", "--coarse", "700"], "not below"),
    (["--kind", "biharmonic", "--source", "1", "--coarse", "50", "--k", "60"], "larger than"),
])
def test_distances_errors(mesh, tmp_path, capsys, argv, message):
    rc, _, se = run(["distances", mesh, *argv, "-o", tmp_path / "x.h5"], capsys)
    assert rc == 2 and message in se
    assert not (tmp_path / "x.h5").exists()


def test_plot_fmap_from_simplification_and_pair_files(mesh, tmp_path, capsys):
    simp = tmp_path / "s.h5"
    assert run(["simplify", mesh, "-n", "150", "--k", "20", "-o", simp, "-q"], capsys)[0] == 0
    rc, _, se = run(["plot", "fmap", simp, "-o", tmp_path / "a.png"], capsys)
    assert rc == 0, se
    assert png_size(tmp_path / "a.png") == (500, 550)
    pair = write_pair(tmp_path / "pair.h5", 642, 642)
    for ds in ("fmap", "coarse/fmap"):
        rc, _, se = run(["plot", "fmap", pair, "--dataset", ds, "-o", tmp_path / "b.png"],
                        capsys)
        assert rc == 0, se
        assert png_size(tmp_path / "b.png") == (500, 550)
    rc, _, se = run(["plot", "fmap", pair, "--dataset", "nope", "-o", tmp_path / "c.png"],
                    capsys)
    assert rc == 2 and "no dataset 'nope'" in se


def test_plot_errors(tmp_path, capsys):
    a, b, c = (tmp_path / x for x in "abc")
    for d in (a, b, c):
        d.mkdir()
    write_pair(a / "1.h5", 10, 10, errors=np.linspace(0, 0.1, 10))
    write_pair(a / "2.h5", 10, 10)
    write_pair(b / "1.h5", 10, 10, errors=np.linspace(0, 0.2, 10))
    write_pair(c / "1.h5", 10, 10)
    rc, so, se = run(["plot", "errors", a, b, "--labels", "hier,zoomout", "-o",
                      tmp_path / "e.png"], capsys)
    assert rc == 0, se
    assert "hier: 1 pair file(s), 10 errors" in so
    assert png_size(tmp_path / "e.png") == (540, 720)
    rc, _, se = run(["plot", "errors", a, c, "-o", tmp_path / "f.png"], capsys)
    assert rc == 2 and "'errors' dataset" in se and not (tmp_path / "f.png").exists()


def test_plot_correspondence_and_ply(mesh, tmp_path, capsys):
    pair = write_pair(tmp_path / "pair.h5", 642, 642)
    rc, so, se = run(["plot", "correspondence", mesh, mesh, pair, "-o", tmp_path / "c.png",
                      "--ply-prefix", tmp_path / "cc", "--up", "z"], capsys)
    assert rc == 0, se
    assert png_size(tmp_path / "c.png") == (500, 1000)
    assert (tmp_path / "cc_source.ply").stat().st_size > 0
    assert (tmp_path / "cc_target.ply").stat().st_size > 0
    small = write_off(tmp_path / "small.off", *icosphere(2))
    rc, _, se = run(["plot", "correspondence", mesh, small, pair, "-o", tmp_path / "d.png"],
                    capsys)
    assert rc == 2 and "swapped" in se


def test_plot_quality(tmp_path, capsys):
    m = write_off(tmp_path / "ico.off", *icosphere(2))
    rc, so, se = run(["plot", "quality", m, "--sizes", "60,100", "--costs", "qem,edge_length",
                      "--k", "10", "-o", tmp_path / "q.png"], capsys)
    assert rc == 0, se
    assert so.count("qem") == 2 and png_size(tmp_path / "q.png") == (420, 1000)
    rc, _, se = run(["plot", "quality", m, "--sizes", "60", "--costs", "fast", "-o",
                     tmp_path / "r.png"], capsys)
    assert rc == 2 and "unknown cost" in se
