"""scripts/_original_bcicp.py: the glue that runs the authors' BCICP in Octave (indices,
direction, the shape files, the cache), with a stand-in for their code."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from meshes import icosphere

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))
spec = importlib.util.spec_from_file_location("_original_bcicp", SCRIPTS / "_original_bcicp.py")
original = importlib.util.module_from_spec(spec)
spec.loader.exec_module(original)

# A stand-in for the authors' repository: their preprocessing gives a 4-function "basis", their
# refinement checks what it was handed and returns the initial map unchanged.
_PREPROCESS = """function S = preprocess(S, varargin)
S.evecs = [ones(S.nv, 1), S.surface.VERT];
end
"""
_REFINE = """function [T21, T12] = bcicp_refine(S1, S2, B1, B2, T21_ini, T12_ini, num_iter)
assert(isequal(size(S1.Gamma), [S1.nv, S1.nv]) && isequal(size(S2.Gamma), [S2.nv, S2.nv]));
assert(min(T12_ini) >= 1 && max(T12_ini) <= S2.nv && numel(T12_ini) == S1.nv);
assert(min(T21_ini) >= 1 && max(T21_ini) <= S1.nv && numel(T21_ini) == S2.nv);
assert(min(S1.surface.TRIV(:)) == 1 && size(B1, 2) == 4);
T21 = T21_ini; T12 = T12_ini;
end
"""


def _fake_code(root: Path) -> Path:
    (root / "utils" / "+MESH" / "private").mkdir(parents=True)
    (root / "utils" / "func_bcicp").mkdir(parents=True)
    (root / "utils" / "+MESH" / "preprocess.m").write_text(_PREPROCESS)
    (root / "utils" / "func_bcicp" / "bcicp_refine.m").write_text(_REFINE)
    return root


def test_missing_code_or_octave_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="not a checkout"):
        original.check_original_code(tmp_path, sys.executable)
    with pytest.raises(SystemExit, match="needs GNU Octave"):
        original.check_original_code(_fake_code(tmp_path / "code"), "no-such-octave-program")


def test_shape_file_holds_one_based_triangles_and_a_symmetric_geodesic_matrix(tmp_path):
    V, F = icosphere(1)
    path = tmp_path / "s.mat"
    original._write_shape(path, "s", V, F)
    d = scipy.io.loadmat(str(path))
    assert d["TRIV"].min() == 1 and (d["TRIV"] - 1 == F).all()
    G = d["Gamma"]
    assert G.shape == (V.shape[0], V.shape[0])
    np.testing.assert_allclose(G, G.T)
    assert (np.diag(G) == 0).all() and (G[~np.eye(V.shape[0], dtype=bool)] > 0).all()
    assert list(tmp_path.iterdir()) == [path]   # no temporary left behind


@pytest.mark.skipif(shutil.which("octave-cli") is None, reason="GNU Octave not installed")
def test_the_map_goes_through_octave_and_back_unchanged_and_is_cached(tmp_path):
    V1, F1 = icosphere(1)
    V2, F2 = icosphere(2)
    rng = np.random.default_rng(0)
    init = rng.integers(0, V2.shape[0], V1.shape[0])   # shape 1 → shape 2, 0-based
    code = _fake_code(tmp_path / "code")
    args = (code, tmp_path / "work", ("a", "b"), ((V1, F1), (V2, F2)), init)
    p2p, seconds = original.run_original_bcicp(*args, k=4, num_iters=1)
    np.testing.assert_array_equal(p2p, init)
    assert seconds > 0
    (code / "utils" / "func_bcicp" / "bcicp_refine.m").unlink()   # the cache answers now
    p2p2, seconds2 = original.run_original_bcicp(*args, k=4, num_iters=1)
    np.testing.assert_array_equal(p2p2, init)
    assert seconds2 == seconds
