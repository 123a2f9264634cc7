"""Tests of the ``fmap-hier`` command line.

The ``*_end_to_end`` tests run the real pipeline (mesh I/O, engine, storage) on a generated
icosphere; the others either stop before the engine or replace it with a stub.
"""

from __future__ import annotations

import subprocess
import sys
import types
import warnings
from dataclasses import replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from meshes import icosphere, write_off

import simplify
from fmap_hier.cli import build_parser, main
from fmap_hier.storage import load_simplification, read_attributes, sha256_file
from simplify.errors import SimplificationError, SimplificationWarning
from simplify.result import Simplification

# --------------------------------------------------------------------------------------------
# helpers


@pytest.fixture
def sphere_off(tmp_path: Path) -> Path:
    V, F = icosphere(3)  # 642 vertices, 1280 faces
    V = V * np.array([1.0, 1.3, 0.8])  # break the symmetry a little
    return write_off(tmp_path / "sphere.off", V, F)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


# --------------------------------------------------------------------------------------------
# end to end, real engine


def test_icosphere_helper() -> None:
    V, F = icosphere(3)
    assert V.shape == (642, 3) and F.shape == (1280, 3)
    assert np.unique(F).size == 642


def test_simplify_end_to_end(sphere_off: Path, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res.h5"
    coarse = tmp_path / "coarse.off"
    rc, stdout, stderr = run(
        ["simplify", str(sphere_off), "--vertices", "300", "--k", "20", "-o", str(out),
         "--mesh-out", str(coarse)],
        capsys,
    )
    assert rc == 0, stderr
    res = load_simplification(out)
    assert res.n_fine == 642
    assert res.reached_target
    assert res.n_coarse == 300
    assert res.k == 20 and res.cost == "spectral"
    assert res.fmap.shape == (20, 20)
    assert res.assignment.shape == (642,)
    np.testing.assert_allclose(np.asarray(res.restriction.sum(axis=1)).ravel(), 1.0)
    attrs = read_attributes(out)
    assert attrs["input_file"] == "sphere.off"
    assert attrs["input_sha256"] == sha256_file(sphere_off)

    from simplify.mesh_io import read_mesh

    Vc, Fc = read_mesh(coarse)
    assert Vc.shape == (300, 3)
    assert Fc.shape == res.faces.shape

    assert "642 vertices" in stdout and "300 vertices" in stdout
    assert "||C||_L" in stdout and "||C||_D" in stdout
    assert "energy" in stdout and "timings" in stdout and "eigensolve" in stdout
    assert "relative error" in stdout
    assert "target:       reached" in stdout
    assert "Traceback" not in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["coarse.off", "res.h5", "sphere.off"]


def test_simplify_ratio_quiet_end_to_end(sphere_off: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res.h5"
    rc, stdout, stderr = run(
        ["simplify", str(sphere_off), "--ratio", "0.5", "--cost", "qem", "--placement",
         "midpoint", "--k", "20", "-o", str(out), "--quiet"],
        capsys,
    )
    assert rc == 0, stderr
    assert stdout == ""
    res = load_simplification(out)
    assert res.n_coarse == round(0.5 * 642)
    assert res.cost == "qem"


def test_target_larger_than_mesh_is_an_error_end_to_end(
        sphere_off: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res.h5"
    rc, _, stderr = run(["simplify", str(sphere_off), "--vertices", "100000", "-o", str(out)],
                        capsys)
    assert rc == 2
    assert stderr.startswith("fmap-hier: error:")
    assert "Traceback" not in stderr
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# with a stubbed engine and mesh I/O (independent of the engine)


def _tiny_result(n_target: int, *, reached: bool = True) -> Simplification:
    n, m = 10, n_target
    assignment = np.arange(n, dtype=np.int64) % m
    P = sp.csr_matrix((np.ones(n), (assignment, np.arange(n))), shape=(m, n))
    P = sp.csr_matrix(sp.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P)
    kc = min(4, m)
    return Simplification(
        vertices=np.zeros((m, 3)), faces=np.array([[0, 1, 2]], dtype=np.int64),
        restriction=P, assignment=assignment,
        fine_eigenvalues=np.array([0.0, 1.0, 2.0, 3.0]),
        coarse_eigenvalues=np.array([0.0, 1.1, 2.2, 3.3])[:kc],
        fmap=np.eye(kc, 4), energy=0.5, cost="spectral", k=4, n_collapses=n - m,
        n_rejections=0, n_reevaluations=0, reached_target=reached,
        timings={"eigensolve": 0.1, "reduction": 0.2, "coarse_eigensolve": 0.05, "total": 0.35},
    )


@pytest.fixture
def stub_engine(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Replace read_mesh/write_mesh/simplify_mesh by stubs; record their calls."""
    build_parser()  # every command module imported first, so that none binds a stub for good
    calls: dict[str, Any] = {"written": []}
    try:
        from simplify import mesh_io
    except ImportError:
        mesh_io = types.ModuleType("simplify.mesh_io")
        monkeypatch.setitem(sys.modules, "simplify.mesh_io", mesh_io)
        monkeypatch.setattr(simplify, "mesh_io", mesh_io, raising=False)

    def read_mesh(path: Any, *, drop_unreferenced: bool = False) -> tuple[Any, Any]:
        calls["read"] = (Path(path), drop_unreferenced)
        return np.zeros((10, 3)), np.zeros((16, 3), dtype=np.int64)

    def write_mesh(path: Any, V: Any, F: Any) -> None:
        calls["written"].append(Path(path))
        Path(path).write_text("mesh\n")

    def simplify_mesh(V: Any, F: Any, n_vertices: int, **kwargs: Any) -> Simplification:
        calls["simplify"] = (n_vertices, kwargs)
        if calls.get("warn"):
            warnings.warn("the coarse mesh is small", SimplificationWarning, stacklevel=2)
        if calls.get("fail"):
            raise SimplificationError("cannot do that")
        return _tiny_result(n_vertices, reached=not calls.get("unreached"))

    monkeypatch.setattr(mesh_io, "read_mesh", read_mesh, raising=False)
    monkeypatch.setattr(mesh_io, "write_mesh", write_mesh, raising=False)
    monkeypatch.setattr(simplify, "simplify_mesh", simplify_mesh, raising=False)
    return calls


def test_arguments_are_passed_through(tmp_path: Path, stub_engine: dict[str, Any],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    mesh = tmp_path / "m.obj"
    mesh.write_text("whatever\n")
    out = tmp_path / "o.h5"
    rc, stdout, stderr = run(
        ["simplify", str(mesh), "--ratio", "0.3", "--cost", "edge_length", "--k", "7",
         "--placement", "midpoint", "--schedule", "single", "--prereducer", "engine",
         "--drop-unreferenced", "-o",
         str(out), "--mesh-out", str(tmp_path / "c.ply")],
        capsys,
    )
    assert rc == 0, stderr
    assert stub_engine["read"] == (mesh, True)
    assert stub_engine["simplify"] == (3, {"cost": "edge_length", "k": 7,
                                           "placement": "midpoint", "mass_weight": None,
                                           "schedule": "single", "progress": True,
                                           "prereducer": "engine"})
    assert stub_engine["written"] == [tmp_path / "c.ply"]
    assert load_simplification(out).n_coarse == 3
    assert read_attributes(out)["input_sha256"] == sha256_file(mesh)
    assert "||C||_L" in stdout and "target:       reached" in stdout
    assert stderr == ""


def test_defaults_and_quiet(tmp_path: Path, stub_engine: dict[str, Any],
                            capsys: pytest.CaptureFixture[str]) -> None:
    mesh = tmp_path / "m.obj"
    mesh.write_text("whatever\n")
    rc, stdout, _ = run(["simplify", str(mesh), "-n", "5", "-o", str(tmp_path / "o.h5"), "-q"],
                        capsys)
    assert rc == 0
    assert stdout == ""
    assert stub_engine["read"] == (mesh, False)
    assert stub_engine["simplify"] == (5, {"cost": "spectral", "k": 100,
                                           "placement": "optimal", "mass_weight": None,
                                           "schedule": "auto", "progress": False})


def test_unreached_target_is_reported(tmp_path: Path, stub_engine: dict[str, Any],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    stub_engine["unreached"] = True
    mesh = tmp_path / "m.obj"
    mesh.write_text("whatever\n")
    rc, stdout, stderr = run(["simplify", str(mesh), "-n", "5", "-o", str(tmp_path / "o.h5")],
                             capsys)
    assert rc == 0
    assert "NOT REACHED" in stdout
    assert "warning: target of 5 vertices NOT reached" in stderr
    rc, stdout, stderr = run(
        ["simplify", str(mesh), "-n", "5", "-o", str(tmp_path / "o.h5"), "--quiet"], capsys)
    assert rc == 0 and stdout == ""
    assert "NOT reached" in stderr


def test_engine_warnings_become_one_line(tmp_path: Path, stub_engine: dict[str, Any],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    stub_engine["warn"] = True
    mesh = tmp_path / "m.obj"
    mesh.write_text("whatever\n")
    for _ in range(2):  # shown every time, not once per process
        rc, _, stderr = run(["simplify", str(mesh), "-n", "5", "-o", str(tmp_path / "o.h5")],
                            capsys)
        assert rc == 0
        assert stderr == "fmap-hier: warning: the coarse mesh is small\n"


def test_engine_error_exits_2_without_traceback(tmp_path: Path, stub_engine: dict[str, Any],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    stub_engine["fail"] = True
    mesh = tmp_path / "m.obj"
    mesh.write_text("whatever\n")
    out = tmp_path / "o.h5"
    rc, _, stderr = run(["simplify", str(mesh), "-n", "5", "-o", str(out)], capsys)
    assert rc == 2
    assert stderr == "fmap-hier: error: cannot do that\n"
    assert not out.exists()


def test_tiny_ratio_is_an_error(tmp_path: Path, stub_engine: dict[str, Any],
                                capsys: pytest.CaptureFixture[str]) -> None:
    mesh = tmp_path / "m.obj"
    mesh.write_text("whatever\n")
    rc, _, stderr = run(["simplify", str(mesh), "--ratio", "0.01", "-o",
                         str(tmp_path / "o.h5")], capsys)
    assert rc == 2
    assert stderr.startswith("fmap-hier: error:") and "ratio" in stderr
    assert "simplify" not in stub_engine


# --------------------------------------------------------------------------------------------
# usage and errors before the engine runs


def test_help_lists_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    rc, stdout, _ = run(["simplify", "--help"], capsys)
    assert rc == 0
    for opt in ("MESH", "--vertices", "--ratio", "--cost", "spectral", "qem", "edge_length",
                "--k", "--placement", "optimal", "midpoint", "--output", "-o", "--mesh-out",
                "--drop-unreferenced", "--quiet", "default: 100", "default: spectral",
                "default: optimal"):
        assert opt in stdout, opt


def test_top_level_help_and_version(capsys: pytest.CaptureFixture[str]) -> None:
    rc, stdout, _ = run(["--help"], capsys)
    assert rc == 0 and "simplify" in stdout
    rc, stdout, _ = run(["--version"], capsys)
    assert rc == 0 and stdout.startswith("fmap-hier ")


def test_no_command_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, stderr = run([], capsys)
    assert rc == 2
    assert "usage" in stderr


def test_missing_mesh_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.h5"
    rc, stdout, stderr = run(["simplify", str(tmp_path / "nope.obj"), "-n", "10", "-o",
                              str(out)], capsys)
    assert rc == 2
    assert stderr.startswith("fmap-hier: error:")
    assert "not found" in stderr and "nope.obj" in stderr
    assert "Traceback" not in stderr
    assert stdout == ""
    assert not out.exists()


def test_missing_output_directory_exits_2(sphere_off: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, stderr = run(["simplify", str(sphere_off), "-n", "10", "-o",
                         str(tmp_path / "nodir" / "o.h5")], capsys)
    assert rc == 2
    assert "fmap-hier: error:" in stderr and "does not exist" in stderr


def test_output_must_not_overwrite_input(sphere_off: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    before = sphere_off.read_bytes()
    rc, _, stderr = run(["simplify", str(sphere_off), "-n", "10", "-o", str(sphere_off)],
                        capsys)
    assert rc == 2 and "overwrite the input" in stderr
    assert sphere_off.read_bytes() == before


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--vertices", "10", "--ratio", "0.5"], "not allowed with"),
        ([], "one of the arguments --vertices"),
        (["--ratio", "1.5"], "between 0 and 1"),
        (["--ratio", "0"], "between 0 and 1"),
        (["--vertices", "0"], "positive integer"),
        (["--vertices", "ten"], "positive integer"),
        (["--vertices", "10", "--cost", "magic"], "invalid choice"),
        (["--vertices", "10", "--k", "-3"], "positive integer"),
    ],
)
def test_usage_errors_exit_2(sphere_off: Path, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str], extra: list[str],
                             message: str) -> None:
    rc, _, stderr = run(["simplify", str(sphere_off), "-o", str(tmp_path / "o.h5"), *extra],
                        capsys)
    assert rc == 2
    assert message in stderr
    assert not (tmp_path / "o.h5").exists()


def test_missing_output_option_exits_2(sphere_off: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, stderr = run(["simplify", str(sphere_off), "-n", "10"], capsys)
    assert rc == 2 and "--output" in stderr


def test_python_dash_m_help(tmp_path) -> None:
    # (cwd outside the checkout: `python -m` imports from the working folder first)
    proc = subprocess.run([sys.executable, "-m", "fmap_hier", "--help"], capture_output=True,
                          text=True, timeout=120, check=False, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "simplify" in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "fmap_hier", "simplify", "--help"],
                          capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "--vertices" in proc.stdout


def test_python_dash_m_usage_error_exit_code(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "fmap_hier", "simplify", "x.obj"],
                          capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr


def test_console_script_is_declared() -> None:
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    assert scripts.get("fmap-hier") == "fmap_hier.cli:main"


def test_replace_keeps_result_type() -> None:
    # _tiny_result must stay a valid Simplification for the stubbed tests above.
    res = replace(_tiny_result(3), energy=1.0)
    assert res.n_fine == 10 and res.n_coarse == 3
