"""Repair where users match (issue 14, item 6): ``match --repair``, ``run --repair``, the shape
cache keys of repaired shapes, and the ``fmap-hier repair`` command."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from dataset_maker import write_broken_mesh
from meshes import icosphere

from fmap_hier.cli import main
from fmap_hier.correspondence import Correspondence
from fmap_hier.shape import ShapeOptions, load_mesh, prepare_shape
from simplify.mesh_io import read_mesh, write_mesh
from simplify.repair import RepairOptions

#: Small and fast: 642-vertex meshes, 100-vertex proxies.
FAST = ["--k", "20", "--coarse", "100"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """``clean.off`` (an icosphere, 642 vertices), ``fin.off`` (the same with one extra face
    on an edge: a non-manifold edge, its apex the last vertex) and ``lead.off`` (the clean mesh
    after an unused vertex 0: repairing it renumbers every vertex)."""
    d = tmp_path_factory.mktemp("repair_match")
    V, F = icosphere(3)
    write_mesh(d / "clean.off", V, F)
    a, b = F[0, :2]
    write_mesh(d / "fin.off", np.vstack([V, (V[a] + V[b]) * 0.7]),
               np.vstack([F, [[a, b, len(V)]]]))
    write_mesh(d / "lead.off", np.vstack([[[3.0, 3.0, 3.0]], V]), F + 1)
    return d


def _cli(argv, capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _no_leftovers(directory: Path, *expected: str) -> None:
    """Only ``expected`` files in ``directory``: no partial output, no temporary file."""
    assert sorted(p.name for p in directory.iterdir()) == sorted(expected)


# ---------------------------------------------------------------------------------------------
# match
# ---------------------------------------------------------------------------------------------


def test_match_without_repair_names_the_option(folder, tmp_path, capsys):
    out = tmp_path / "fc.h5"
    code, stdout, err = _cli(["match", folder / "fin.off", folder / "clean.off", "-o", out,
                              "--no-cache", *FAST], capsys)
    assert code == 2 and stdout == ""
    assert err.startswith("fmap-hier: error:") and "fin.off: non-manifold edges" in err
    assert "rerun with --repair (repair the mesh before use)" in err and "=" not in err
    _no_leftovers(tmp_path)


def test_match_with_repair_succeeds_and_records_it(folder, tmp_path, capsys):
    out = tmp_path / "fc.h5"
    code, stdout, err = _cli(["match", folder / "fin.off", folder / "clean.off", "-o", out,
                              "--cache-dir", tmp_path / "cache", "--repair", "--quiet", *FAST],
                             capsys)
    assert code == 0, err
    corr = Correspondence.load(out)
    assert corr.n_source == 642 and corr.n_target == 642  # the fin's apex went with it
    assert corr.parameters["shape"]["repair"] == RepairOptions().as_dict()
    src, tgt = corr.source_repair, corr.target_repair
    assert (src["nonmanifold_edges"], src["faces_removed_at_nonmanifold_edges"],
            src["orphaned_vertices_removed"], src["n_faces_out"]) == (1, 1, 1, 1280)
    assert (tgt["n_vertices_in"], tgt["n_vertices_out"], tgt["faces_flipped"]) == (642, 642, 0)
    with h5py.File(out, "r") as fh:
        assert json.loads(fh.attrs["source_repair"])["nonmanifold_edges"] == 1
    code, stdout, _ = _cli(["match", folder / "fin.off", folder / "clean.off", "-o", out,
                            "--cache-dir", tmp_path / "cache", "--repair", *FAST], capsys)
    assert code == 0
    assert "repair:       source: resolved 1 non-manifold edges (mode 'remove': 1 extra faces " \
           "removed); removed 1 vertices used only by removed faces" in stdout
    assert "repair:       target: nothing to repair" in stdout


def test_repair_options_need_repair_on_match(folder, tmp_path, capsys):
    code, _, err = _cli(["match", folder / "fin.off", folder / "clean.off", "-o",
                         tmp_path / "x.h5", "--keep-components", "largest", *FAST], capsys)
    assert code == 2 and "only apply with --repair" in err


def test_ground_truth_of_a_renumbered_mesh_is_refused(folder, tmp_path, capsys):
    out = tmp_path / "lc.h5"
    code, _, err = _cli(["match", folder / "lead.off", folder / "clean.off", "-o", out,
                         "--no-cache", "--repair", "--gt", "identity", *FAST], capsys)
    assert code == 2
    assert "the repair removed, merged or split vertices of lead" in err
    assert "ground truth (indices of the input's vertices) no longer applies" in err
    _no_leftovers(tmp_path)


# ---------------------------------------------------------------------------------------------
# the shape cache
# ---------------------------------------------------------------------------------------------


def test_repaired_and_unrepaired_shapes_never_share_a_cache_entry(folder, tmp_path):
    cache = tmp_path / "cache"
    kwargs = {"k": 20, "coarse": 100, "cache_dir": cache}
    plain = prepare_shape(folder / "clean.off", **kwargs)
    repaired = prepare_shape(folder / "clean.off", repair=True, **kwargs)
    cut = prepare_shape(folder / "clean.off", repair=RepairOptions(nonmanifold_edges="cut"),
                        **kwargs)
    # The same mesh (nothing to repair), three options, three entries.
    assert plain.mesh_hash == repaired.mesh_hash == cut.mesh_hash
    assert len({plain.key, repaired.key, cut.key}) == 3
    assert not (plain.from_cache or repaired.from_cache or cut.from_cache)
    assert sorted(p.stem for p in cache.glob("*.h5")) == sorted([plain.key, repaired.key,
                                                                 cut.key])
    again = prepare_shape(folder / "clean.off", repair=True, **kwargs)
    assert again.from_cache and again.key == repaired.key
    assert again.options.repair == RepairOptions() and plain.options.repair is None
    assert again.repair_report is not None and not again.repair_report.changed
    # Unrepaired options keep the keys they had before the option existed.
    assert "repair" not in ShapeOptions().as_dict()
    assert ShapeOptions(**repaired.options.as_dict()) == repaired.options


def test_load_mesh_reports_the_repair_and_the_renumbering(folder):
    fin = load_mesh(folder / "fin.off", repair=True)
    assert fin.vertices.shape == (642, 3) and fin.vertex_map is None  # only the last went
    assert fin.report.nonmanifold_edges == 1 and set(fin.timings) == {"read", "repair"}
    lead = load_mesh(folder / "lead.off", repair=True)
    np.testing.assert_array_equal(lead.vertex_map, np.arange(1, 643))
    assert load_mesh(folder / "clean.off").report is None


# ---------------------------------------------------------------------------------------------
# run
# ---------------------------------------------------------------------------------------------


def test_run_with_repair_matches_the_dirty_scan(folder, tmp_path, capsys):
    data = tmp_path / "data"
    data.mkdir()
    for name in ("fin", "clean"):
        (data / f"{name}.off").write_bytes((folder / f"{name}.off").read_bytes())
    (data / "pairs.txt").write_text("fin clean\n")
    base = ["run", data, "--pairs", data / "pairs.txt", "-o", tmp_path / "res", "--jobs", "1",
            "--quiet", *FAST]
    code, _, err = _cli(base, capsys)
    assert code == 1
    assert "failed       fin -> clean: source fin: MeshError:" in err
    assert "non-manifold edges" in err and "rerun with --repair" in err and "=" not in err
    code, text, err = _cli([*base, "--repair"], capsys)
    assert code == 0, err
    assert "1: 1 done, 0 skipped (existing), 0 failed" in text
    corr = Correspondence.load(tmp_path / "res" / "pairs" / "fin__clean.h5")
    assert corr.parameters["shape"]["repair"] == RepairOptions().as_dict()
    assert corr.source_repair["nonmanifold_edges"] == 1
    # Resumable with the repair: the pair file is current.
    code, text, _ = _cli([*base, "--repair"], capsys)
    assert code == 0 and "1: 0 done, 1 skipped (existing), 0 failed" in text


# ---------------------------------------------------------------------------------------------
# fmap-hier repair
# ---------------------------------------------------------------------------------------------


def test_repair_command_writes_a_valid_mesh_and_reports(folder, tmp_path, capsys):
    out = tmp_path / "fixed.ply"
    code, text, err = _cli(["repair", folder / "fin.off", "-o", out], capsys)
    assert code == 0 and err == ""
    V, F = read_mesh(out)  # validates
    V0, F0 = read_mesh(folder / "clean.off")
    np.testing.assert_array_equal(V, V0)
    np.testing.assert_array_equal(F, F0)
    assert "input:  643 vertices, 1281 faces" in text
    assert "resolved 1 non-manifold edges (mode 'remove': 1 extra faces removed)" in text
    assert "removed 1 vertices used only by removed faces" in text
    assert "output: 642 vertices, 1280 faces, 1 components" in text
    assert "renumbered" not in text

    code, text, _ = _cli(["repair", folder / "fin.off", "-o", out, "--json",
                          "--nonmanifold-edges", "cut"], capsys)
    summary = json.loads(text)
    assert code == 0 and summary["changed"] and not summary["renumbered"]
    assert summary["report"]["nonmanifold_edge_mode"] == "cut"
    assert summary["report"]["nonmanifold_edges_cut"] == 1
    _no_leftovers(tmp_path, "fixed.ply")


def test_repair_command_vertex_map(folder, tmp_path, capsys):
    out, vmap = tmp_path / "lead_fixed.obj", tmp_path / "lead.vts"
    code, text, _ = _cli(["repair", folder / "lead.off", "-o", out, "--vertex-map", vmap],
                         capsys)
    assert code == 0 and "removed 1 unreferenced vertices" in text
    assert "vertices:     renumbered" in text
    np.testing.assert_array_equal(np.loadtxt(vmap, dtype=np.int64), np.arange(2, 644))
    code, text, _ = _cli(["repair", folder / "clean.off", "-o", out, "-q"], capsys)
    assert code == 0 and text == ""
    assert read_mesh(out)[0].shape == (642, 3)


def _all_degenerate(path: Path) -> Path:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    write_mesh(path, V, np.array([[0, 1, 2], [1, 2, 3]]))
    return path


@pytest.mark.parametrize("make, argv, match", [
    (lambda d: d / "missing.off", ["-o", "{d}/out.ply"], "input mesh not found"),
    (lambda d: write_broken_mesh(d / "broken.off"), ["-o", "{d}/out.ply"], "broken.off: line"),
    (lambda d: _all_degenerate(d / "flat.off"), ["-o", "{d}/out.ply"], "no valid face left"),
    (lambda d: write_broken_mesh(d / "m.off"), ["-o", "{d}/out.stl"],
     "the extension must be one of .obj, .off, .ply"),
    (lambda d: write_broken_mesh(d / "m.off"), ["-o", "{d}/nowhere/out.ply"],
     "output directory does not exist"),
    (lambda d: write_broken_mesh(d / "m.off"), ["-o", "{d}/out.ply", "--vertex-map",
                                                 "{d}/out.ply"],
     "--vertex-map and --output name the same file"),
])
def test_repair_command_rejects_bad_input_cleanly(make, argv, match, tmp_path, capsys):
    mesh = make(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, stdout, err = _cli(["repair", mesh, *[a.format(d=tmp_path) for a in argv]], capsys)
    assert code == 2 and stdout == ""
    assert err.startswith("fmap-hier: error:") and match in err, err
    assert "Traceback" not in err
    _no_leftovers(tmp_path, *before)


def test_repair_command_refuses_to_overwrite_its_input(folder, tmp_path, capsys):
    mesh = tmp_path / "m.off"
    mesh.write_bytes((folder / "fin.off").read_bytes())
    code, _, err = _cli(["repair", mesh, "-o", mesh], capsys)
    assert code == 2 and "would overwrite the input" in err
    assert mesh.read_bytes() == (folder / "fin.off").read_bytes()
