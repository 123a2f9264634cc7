"""``fmap-hier simplify --repair`` on a dirty mesh file, and its option checks."""

from __future__ import annotations

import numpy as np
from meshes import icosphere

from fmap_hier.cli import main
from simplify.mesh_io import write_mesh


def dirty_file(tmp_path):
    V, F = icosphere(2)
    F = F.copy()
    F[:6] = F[:6][:, ::-1]  # flipped patch
    V = np.vstack([V, V[F[0, :2]].mean(axis=0) * 1.5, [[7.0, 7.0, 7.0]]])
    F = np.vstack([F, [[F[0, 0], F[0, 1], len(V) - 2]], F[:2]])  # a fin, duplicate faces
    path = tmp_path / "dirty.obj"
    write_mesh(path, V, F)
    return path


def test_repair_flag_repairs_and_reports(tmp_path, capsys):
    path = dirty_file(tmp_path)
    out = tmp_path / "o.h5"
    assert main(["simplify", str(path), "-n", "40", "--k", "8", "-o", str(out)]) == 2
    assert "fmap-hier: error:" in capsys.readouterr().err
    assert main(["simplify", str(path), "-n", "40", "--k", "8", "-o", str(out),
                 "--repair"]) == 0
    text = capsys.readouterr().out
    assert "repair:" in text and "non-manifold edges" in text and "flipped 6 faces" in text
    assert "duplicate faces" in text and "unreferenced" in text
    assert "fine mesh:    162 vertices" in text
    assert out.exists()


def test_repair_options_need_repair(tmp_path, capsys):
    path = dirty_file(tmp_path)
    code = main(["simplify", str(path), "-n", "40", "-o", str(tmp_path / "o.h5"),
                 "--keep-components", "largest"])
    assert code == 2 and "only apply with --repair" in capsys.readouterr().err
    code = main(["simplify", str(path), "-n", "40", "-o", str(tmp_path / "o.h5"),
                 "--repair", "--keep-components", "0"])
    assert code == 2
