"""Every output file gets the permissions a plain ``open()`` would give (issue 14, item 5).

A new file must be ``0o666 & ~umask`` (a directory ``0o777 & ~umask``), a replaced file keeps
its own mode (:func:`simplify.atomic.atomic_path`), and no temporary ``.NAME.tmp-*`` is left
behind. Checked under three umasks for every writer: meshes (OFF/OBJ/PLY, plain and coloured),
HDF5 (simplification, correspondence, shape cache, spectral values, dataset pair files), text
(``.vts``, dataset summaries), lock files and every PNG, both through the Python functions and
through ``fmap_hier.cli.main``. The meshes are small icospheres, so this takes seconds.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from dataset_maker import make_dataset
from meshes import icosphere

import fmap_hier.demo
from fmap_hier.cli import main

#: 0o022: the usual default; 0o077: private files; 0o002: group-shared files (e.g. a shared cache).
UMASKS = (0o022, 0o077, 0o002)
#: A mode no umask above gives, set on a file before it is replaced.
ODD_MODE = 0o604


@pytest.fixture(params=UMASKS, ids=lambda m: f"umask{m:03o}")
def umask(request) -> int:
    old = os.umask(request.param)
    try:
        yield request.param
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def assert_plain_outputs(folder: Path, umask: int) -> list[Path]:
    """Every file below ``folder`` has mode 0o666 & ~umask, every folder 0o777 & ~umask, and
    none is a temporary leftover; returns the files."""
    entries = sorted(folder.rglob("*"))
    leftovers = [str(p.relative_to(folder)) for p in entries if ".tmp" in p.name]
    assert leftovers == []
    wrong = [(str(p.relative_to(folder)), oct(mode(p)),
              oct((0o777 if p.is_dir() else 0o666) & ~umask))
             for p in entries if mode(p) != (0o777 if p.is_dir() else 0o666) & ~umask]
    assert wrong == []  # (file, mode, expected)
    return [p for p in entries if p.is_file()]


# ---------------------------------------------------------------------------------------------
# the Python writers


@pytest.fixture(scope="module")
def objects() -> dict:
    """Small inputs of every writer: a 162-vertex icosphere, its simplification, a prepared
    shape and a correspondence (computed once)."""
    from fmap_hier.correspondence import Correspondence
    from fmap_hier.shape import prepare_shape
    from simplify import simplify_mesh

    V, F = icosphere(2)
    V = V * np.array([1.0, 1.3, 0.8])
    simp = simplify_mesh(V, F, 60, k=10)
    shape = prepare_shape((V, F), k=10, coarse=40, cache=False, name="ico")
    corr = Correspondence(fmap=np.eye(10), p2p=np.arange(V.shape[0]), coarse_fmap=np.eye(5),
                          coarse_p2p=np.arange(40), source_name="a", target_name="b",
                          source_hash="0" * 40, target_hash="1" * 40, n_source=V.shape[0])
    return {"V": V, "F": F, "simp": simp, "shape": shape, "corr": corr}


def _writers(o: dict) -> dict[str, Callable[[Path], list[Path]]]:
    """name -> function writing into a folder and returning the files it wrote."""
    from fmap_hier.cache import save_shape
    from fmap_hier.colored_ply import (
        coordinate_colors,
        write_colored_mesh,
        write_correspondence_meshes,
    )
    from fmap_hier.commands.distances import write_values
    from fmap_hier.plots import (
        QualityCurves,
        plot_correspondence,
        plot_error_curves,
        plot_fmap,
        plot_quality_curves,
        plot_scalar_field,
    )
    from fmap_hier.storage import save_simplification, write_hdf5_atomic, write_text_atomic
    from matching.evaluation import plot_cumulative_curves
    from simplify.atomic import atomic_path, save_png, write_atomic
    from simplify.errors import FmapHierError
    from simplify.mesh_io import write_mesh

    V, F = o["V"], o["F"]
    n = V.shape[0]
    colours = coordinate_colors(V)
    field = V[:, 1].copy()
    errors = np.linspace(0.0, 0.2, 50)
    curves = QualityCurves(n_fine=n, sizes=np.array([40, 80]), n_coarse=np.array([[40, 80]]),
                           costs=("qem",), laplacian=np.array([[2.0, 1.0]]),
                           orthogonality=np.array([[0.5, 0.2]]), k=10)

    def one(name: str, write: Callable[[Path], object]) -> Callable[[Path], list[Path]]:
        def run(folder: Path) -> list[Path]:
            write(folder / name)
            return [folder / name]
        return run

    def raw(path: Path) -> None:
        with atomic_path(path, error=FmapHierError) as tmp:
            tmp.write_bytes(b"raw")

    def figure_png(path: Path) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(1, 1))
        FigureCanvasAgg(fig)
        save_png(fig, path, dpi=20, error=FmapHierError)

    writers = {
        "atomic_path": one("raw.bin", raw),
        "write_atomic": one("raw2.bin", lambda p: write_atomic(
            p, lambda fh: fh.write(b"x"), error=FmapHierError)),
        "save_png": one("fig.png", figure_png),
        "write_text_atomic": one("notes.txt", lambda p: write_text_atomic(p, "é\n")),
        "write_hdf5_atomic": one("any.h5", lambda p: write_hdf5_atomic(
            p, lambda fh: fh.create_dataset("x", data=np.arange(3)))),
        "save_simplification": one("simp.h5", lambda p: save_simplification(p, o["simp"])),
        "Correspondence.save": one("pair.h5", lambda p: o["corr"].save(p)),
        "save_shape": lambda folder: [save_shape(folder, o["shape"])],
        "distances.write_values": one("values.h5", lambda p: write_values(
            p, field[None], sources=np.array([0]), times=None, attrs={"kind": "test"})),
        "write_colored_mesh": one("coloured.ply", lambda p: write_colored_mesh(
            p, V, F, colours)),
        "write_correspondence_meshes": lambda folder: list(write_correspondence_meshes(
            folder / "corr", V, F, V, F, np.arange(n))),
        "plot_fmap": one("fmap.png", lambda p: plot_fmap(np.eye(10), p, dpi=30)),
        "plot_quality_curves": one("quality.png", lambda p: plot_quality_curves(
            curves, p, dpi=30)),
        "plot_error_curves": one("errors.png", lambda p: plot_error_curves(
            {"a": errors}, p, dpi=30)),
        "plot_cumulative_curves": one("cumulative.png", lambda p: plot_cumulative_curves(
            {"a": errors}, p, dpi=30)),
        "plot_correspondence": one("corr.png", lambda p: plot_correspondence(
            V, F, V, F, np.arange(n), p, dpi=30)),
        "plot_scalar_field": one("field.png", lambda p: plot_scalar_field(
            V, F, field, p, dpi=30)),
    }
    for ext in (".off", ".obj", ".ply"):
        writers[f"write_mesh{ext}"] = one(f"mesh{ext}", lambda p: write_mesh(p, V, F))
        writers[f"write_mesh{ext}+colours"] = one(
            f"colour{ext}", lambda p: write_mesh(p, V, F, vertex_colors=colours))
    return writers


WRITER_NAMES = sorted(["atomic_path", "write_atomic", "save_png", "write_text_atomic",
                       "write_hdf5_atomic", "save_simplification", "Correspondence.save",
                       "save_shape", "distances.write_values", "write_colored_mesh",
                       "write_correspondence_meshes", "plot_fmap", "plot_quality_curves",
                       "plot_error_curves", "plot_cumulative_curves", "plot_correspondence",
                       "plot_scalar_field"]
                      + [f"write_mesh{e}{c}" for e in (".off", ".obj", ".ply")
                         for c in ("", "+colours")])


def test_writer_list_is_complete(objects) -> None:
    assert sorted(_writers(objects)) == WRITER_NAMES


@pytest.mark.parametrize("name", WRITER_NAMES)
def test_python_writer_creates_plain_mode_and_keeps_a_replaced_mode(name, objects, umask,
                                                                    tmp_path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    write = _writers(objects)[name]
    written = write(folder)
    assert written and all(p.is_file() and p.stat().st_size > 0 for p in written)
    assert sorted(assert_plain_outputs(folder, umask)) == sorted(written)

    # Replacing: the new content arrives in a new inode, with the old file's mode.
    inodes = {}
    for p in written:
        p.chmod(ODD_MODE)
        inodes[p] = p.stat().st_ino
    assert sorted(write(folder)) == sorted(written)
    for p in written:
        assert mode(p) == ODD_MODE, p.name
        assert p.stat().st_ino != inodes[p], f"{p.name} was not replaced"
    assert not [p for p in folder.iterdir() if ".tmp" in p.name]


def test_writing_through_a_symlink_keeps_the_link_and_the_target_mode(umask, tmp_path) -> None:
    from simplify.mesh_io import write_mesh

    V, F = icosphere(0)
    target = tmp_path / "real.obj"
    write_mesh(target, V, F)
    assert mode(target) == 0o666 & ~umask
    target.chmod(ODD_MODE)
    link = tmp_path / "link.obj"
    link.symlink_to(target)
    write_mesh(link, 2 * V, F)
    assert link.is_symlink() and mode(target) == ODD_MODE
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_lock_files_have_the_plain_mode(umask, tmp_path) -> None:
    """A shared (umask 0o002) cache needs group-writable locks: they are opened read-write."""
    from fmap_hier.cache import entry_lock
    from fmap_hier.storage import file_lock

    with file_lock(tmp_path / "a.lock"), entry_lock(tmp_path, "key"):
        pass
    assert {p.name: mode(p) for p in tmp_path.iterdir()} == {
        "a.lock": 0o666 & ~umask, "key.lock": 0o666 & ~umask}


def test_dataset_run_and_evaluation_outputs(umask, tmp_path) -> None:
    """run_dataset's pair files, summaries, shape cache and locks; evaluate_results' rewrites."""
    from fmap_hier.dataset import RunOptions, evaluate_results, run_dataset
    from fmap_hier.shape import ShapeOptions

    data = tmp_path / "data"
    make_dataset(data, n_shapes=2, level=2, n_rows=40)
    out = tmp_path / "res"
    run = run_dataset(data, out, all_pairs=True, gt="vts", shape=ShapeOptions(k=20, coarse=60),
                      run=RunOptions(jobs=1, progress=False))
    assert [r.status for r in run.pairs] == ["ok"]
    files = {str(p.relative_to(out)) for p in assert_plain_outputs(out, umask)}
    assert {"summary.csv", "summary.json", "pairs/shape0__shape1.h5"} <= files
    assert any(f.startswith("cache/") and f.endswith(".h5") for f in files)
    assert any(f.startswith(".locks/") for f in files)

    pair = out / "pairs" / "shape0__shape1.h5"
    pair.chmod(ODD_MODE)
    ino = pair.stat().st_ino
    rows = evaluate_results(out, gt="vts", dataset_dir=data, force=True)
    assert [r.status for r in rows] == ["evaluated"]
    assert pair.stat().st_ino != ino and mode(pair) == ODD_MODE


# ---------------------------------------------------------------------------------------------
# the command line


def _cli(argv: list, capsys) -> str:
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    return captured.out


@pytest.fixture
def small_demo_pair(monkeypatch):
    """The demo's writers on a 162-vertex pair instead of Spot (the writing is what is tested):
    a stretched icosphere and a bent, re-ordered copy, with the truth."""
    V1, F1 = icosphere(2)
    V1 = V1 * np.array([1.0, 1.3, 0.8])
    order = np.random.default_rng(0).permutation(V1.shape[0])
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    V2 = fmap_hier.demo.bend(V1, angle=0.5)[order]
    pair = fmap_hier.demo.DemoPair(V1=V1, F1=F1, V2=np.ascontiguousarray(V2),
                                   F2=inverse[F1].astype(np.int64), gt_source=order)
    monkeypatch.setattr(fmap_hier.demo, "demo_pair", lambda: pair)
    return pair


def test_every_command_output_has_the_plain_mode(umask, tmp_path, capsys,
                                                 small_demo_pair) -> None:
    from simplify.mesh_io import write_mesh

    inputs = tmp_path / "in"
    inputs.mkdir()
    mesh = inputs / "ico.off"
    write_mesh(mesh, small_demo_pair.V1, small_demo_pair.F1)
    other = inputs / "bent.ply"
    write_mesh(other, small_demo_pair.V2, small_demo_pair.F2)
    data = inputs / "data"
    make_dataset(data, n_shapes=2, level=2, n_rows=40)
    out = tmp_path / "out"
    out.mkdir()
    fast = ["--k", "20", "--coarse", "60", "--k-lift", "10", "--zoomout-samples", "proxy"]

    def commands() -> None:
        _cli(["simplify", mesh, "-n", "40", "--k", "10", "-o", out / "simp.h5",
              "--mesh-out", out / "coarse.obj", "-q"], capsys)
        _cli(["plot", "fmap", out / "simp.h5", "-o", out / "fmap.png"], capsys)
        _cli(["distances", mesh, "--source", "0", "--kind", "biharmonic", "--coarse", "40",
              "--k", "10", "-o", out / "d.h5", "--ply", out / "d.ply", "--png", out / "d.png",
              "-q"], capsys)
        _cli(["match", mesh, other, "-o", out / "match.h5", "--cache-dir", out / "cache",
              "-q", *fast], capsys)
        _cli(["plot", "correspondence", mesh, other, out / "match.h5", "-o", out / "c.png",
              "--ply-prefix", out / "c"], capsys)
        _cli(["plot", "quality", mesh, "--sizes", "60", "--costs", "qem", "--k", "10",
              "-o", out / "quality.png"], capsys)
        _cli(["run", data, "--all-pairs", "-o", out / "res", "--jobs", "1", "--gt", "vts",
              "--quiet", "--k", "20", "--coarse", "60"], capsys)
        _cli(["eval", out / "res", "--gt", "vts", "--dataset", data, "--force", "-q",
              "-o", out / "curve.png"], capsys)
        _cli(["plot", "errors", out / "res" / "pairs", "-o", out / "errors.png"], capsys)
        _cli(["demo", "-o", out / "demo", "--cache-dir", out / "demo-cache", "-q", *fast],
             capsys)

    commands()
    files = {str(p.relative_to(out)) for p in assert_plain_outputs(out, umask)}
    expected = {"simp.h5", "coarse.obj", "fmap.png", "d.h5", "d.ply", "d.png", "match.h5",
                "c.png", "c_source.ply", "c_target.ply", "quality.png", "res/summary.csv",
                "res/summary.json", "res/pairs/shape0__shape1.h5", "curve.png", "errors.png",
                *(f"demo/{f}" for f in ("source.obj", "target.obj", "source.vts", "target.vts",
                                        "result.h5", "correspondence.png", "spot_source.ply",
                                        "spot_target.ply"))}
    assert expected <= files
    for cache in ("cache", "demo-cache", "res/cache"):
        assert any(f.startswith(f"{cache}/") and f.endswith(".h5") for f in files), cache
        assert any(f.startswith(f"{cache}/") and f.endswith(".lock") for f in files), cache

    # Run everything again over files of another mode: each is replaced and keeps that mode.
    written = {out / f: None for f in expected}
    for p in written:
        p.chmod(ODD_MODE)
        written[p] = p.stat().st_ino
    commands()
    assert [str(p.relative_to(out)) for p in written if mode(p) != ODD_MODE] == []
    assert [str(p.relative_to(out)) for p, ino in written.items()
            if p.stat().st_ino == ino] == []
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
