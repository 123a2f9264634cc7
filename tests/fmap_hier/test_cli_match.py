"""``fmap-hier match`` and ``fmap-hier demo``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fmap_hier.cli import main
from fmap_hier.correspondence import Correspondence
from fmap_hier.demo import example_mesh_path
from simplify.mesh_io import write_mesh


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    from fmap_hier.demo import demo_pair

    folder = tmp_path_factory.mktemp("pair")
    d = demo_pair()
    write_mesh(folder / "a.obj", d.V1, d.F1)
    write_mesh(folder / "b.ply", d.V2, d.F2)
    np.savetxt(folder / "a.vts", d.gt_source + 1, fmt="%d")
    np.savetxt(folder / "b.vts", d.gt_target + 1, fmt="%d")
    return folder


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_match_json_with_vts_ground_truth(pair_files, tmp_path, capsys):
    out = tmp_path / "ab.h5"
    code, stdout, _ = _run(["match", pair_files / "a.obj", pair_files / "b.ply", "-o", out,
                            "--coarse", "300", "--k", "60", "--json", "--cache-dir",
                            tmp_path / "cache", "--init", "proxy",
                            "--zoomout-final-iterations", "1",
                            "--gt", f"{pair_files / 'a.vts'},{pair_files / 'b.vts'}"], capsys)
    assert code == 0
    summary = json.loads(stdout)
    assert summary["n_source"] == 2930 and summary["n_target"] == 2500
    assert 0 < summary["mean_geodesic_error"] < 0.022  # measured 0.0146 (2026-12-18)
    assert summary["seconds"] > 0
    corr = Correspondence.load(out)
    assert corr.p2p.shape == (2500,) and corr.fmap.shape == (60, 60)
    assert corr.source_name == "a" and corr.target_name == "b"
    assert corr.parameters["shape"]["coarse"] == 300
    assert corr.parameters["pair"]["init"] == "proxy"
    assert corr.parameters["pair"]["zoomout_final_iterations"] == 1


def test_match_text_summary_and_baseline(pair_files, tmp_path, capsys):
    out = tmp_path / "direct.h5"
    code, stdout, _ = _run(["match", pair_files / "a.obj", pair_files / "b.ply", "-o", out,
                            "--coarse", "0", "--k", "30", "--no-cache"], capsys)
    assert code == 0
    assert "direct matching" in stdout and "timings" in stdout
    assert Correspondence.load(out).coarse_p2p is None


@pytest.mark.parametrize("argv, message", [
    (["match", "missing.obj", "b.ply", "-o", "x.h5"], "not found"),
    (["match", "a.obj", "b.ply", "-o", "nodir/x.h5"], "does not exist"),
    (["match", "a.obj", "b.ply", "-o", "x.h5", "--coarse", "50"], "cannot hold"),
    (["match", "a.obj", "b.ply", "-o", "a.obj"], "overwrite"),
])
def test_match_errors_are_one_line(pair_files, argv, message, capsys, monkeypatch):
    monkeypatch.chdir(pair_files)
    code, _, err = _run(argv + ["--no-cache"], capsys)
    assert code == 2
    assert message in err and "Traceback" not in err


def test_match_usage_errors(capsys):
    assert _run(["match", "a", "b", "-o", "x.h5", "--gt", "only_one.vts"], capsys)[0] == 2
    assert _run(["match", "a", "b", "-o", "x.h5", "--coarse", "-1"], capsys)[0] == 2


def test_demo_writes_its_files_and_reports_the_error(tmp_path, capsys):
    folder = tmp_path / "demo"
    code, stdout, _ = _run(["demo", "-o", folder, "--cache-dir", tmp_path / "cache"], capsys)
    assert code == 0
    assert "error:" in stdout and str(folder) in stdout
    for name in ("source.obj", "target.obj", "source.vts", "target.vts", "result.h5",
                 "correspondence.png", "spot_source.ply", "spot_target.ply"):
        assert (folder / name).stat().st_size > 0, name
    corr = Correspondence.load(folder / "result.h5")
    assert corr.mean_geodesic_error < 0.021  # measured 0.0138 (2026-12-18)


def test_a_suspect_map_is_one_warning_line_and_the_pair_kind_is_reported(monkeypatch, capsys):
    """A suspect map's warning reaches stderr as one ``fmap-hier: warning:`` line (not Python's
    two-line form with a source path), and the summary says how the pair was matched."""
    import warnings
    from argparse import Namespace
    from io import StringIO

    from fmap_hier.commands import match as match_command
    from matching.errors import MirroredMapWarning

    def fake_match(source, target, **kwargs):
        warnings.warn("a → b: the map keeps the orientation on only 40% of b's surface",
                      MirroredMapWarning, stacklevel=2)
        return "corr"

    args = Namespace(coarse=600, k=100, cost="spectral", refine=None, fine_refine="zoomout",
                     lift="fmap", k_lift=20, regularization=0.0, zoomout_samples=2500,
                     zoomout_final_iterations=0, init="fine", symmetry=True,
                     pair_kind="auto", cache=True, cache_dir=None, quiet=True, json=False)
    err = StringIO()
    assert match_command.run_match(fake_match, "a", "b", args, err) == "corr"
    assert err.getvalue() == ("fmap-hier: warning: a → b: the map keeps the orientation on only "
                              "40% of b's surface\n")
    record = {"spectral_distortion": 0.31, "kind": "non-isometric", "forced": False,
              "fine_refine": "bcicp"}
    line = match_command.isometry_summary(record, {"pair": {"k_init_nonisometric": 30}})
    assert line == ("non-isometric (told by the spectra; spectral distortion 0.310): "
                    "wide-band initial map 30 x 30, fine polish bcicp")


def test_match_refuses_work_the_memory_cannot_hold(tmp_path, capsys, monkeypatch) -> None:
    from fmap_hier import memory

    monkeypatch.setattr(memory, "available_memory_mb", lambda: 10.0)
    src = example_mesh_path()
    rc = main(["match", str(src), str(src), "-o", str(tmp_path / "out.h5"), "--no-cache",
               "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "needs about" in err and "--k 50" in err
    assert not (tmp_path / "out.h5").exists()
