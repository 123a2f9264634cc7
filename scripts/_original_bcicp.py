"""Run the authors' own BCICP (MATLAB code, through GNU Octave) on one pair, for measurement.

``scripts/bench_noniso.py --methods original_code --original-code DIR`` calls
:func:`run_original_bcicp`: the original refinement (``utils/func_bcicp/bcicp_refine.m`` of
``llorz/SGA18_orientation_BCICP_code``, a checkout the user provides — nothing of it is part of
this project) started from a given initial point map, with the parameters of the authors'
TOSCA non-isometric example (k = 50 Laplacian eigenvectors, 10 iterations). What this module
writes is glue of its own:

* each shape as a ``.mat`` file: its vertices, triangles (1-based) and the dense geodesic
  matrix the original reads as ``S.Gamma`` (the authors compute it by fast marching with a
  MATLAB-only binary; here :func:`matching.geodesics.geodesic_distances` with the heat method,
  symmetrised as the original does);
* an Octave driver that builds the original's shape structures with the original's own
  ``MESH.preprocess`` (its cotangent Laplacian and ``eigs``), completes the initial map's other
  direction as the project does (the benchmark stores one direction), calls ``bcicp_refine``
  and writes the refined map;
* two functions Octave lacks or cannot reach: ``knnsearch`` (nearest rows, brute force) and a
  path to the package's private helpers (Octave does not resolve ``+MESH/private`` from a
  package function), copied at run time into the work folder.

Results are cached in the work folder (keyed by the pair, k and the iterations): a 5K pair takes
~6 minutes on one core, as the authors' logs report for MATLAB.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

_DRIVER = r"""
function fmaphier_original_bcicp(shape1, shape2, init_map, out_map, k, num_iters)
% S1 -> S2 is the direction of init_map (line i: 1-based vertex of S2 for vertex i of S1).
S1 = load_shape(shape1, k); S2 = load_shape(shape2, k);
B1 = S1.evecs(:, 1:k); B2 = S2.evecs(:, 1:k);
T12 = load(init_map); T12 = T12(:);
% the other direction read off the least-squares map, as fmap-hier completes a one-way map
C21 = B1 \ B2(T12, :);
T21 = knnsearch(B1 * C21, B2);
[~, T12_new] = bcicp_refine(S1, S2, B1, B2, T21, T12, num_iters);
fid = fopen([out_map '.part'], 'w'); fprintf(fid, '%d\n', T12_new); fclose(fid);
rename([out_map '.part'], out_map);
end

function S = load_shape(file, k)
d = load(file);
S.surface.TRIV = double(d.TRIV); S.surface.VERT = d.VERT;
S.surface.X = d.VERT(:, 1); S.surface.Y = d.VERT(:, 2); S.surface.Z = d.VERT(:, 3);
S.nv = size(d.VERT, 1); S.nf = size(d.TRIV, 1); S.name = d.name;
S = MESH.preprocess(S, 'cacheDir', '/nonexistent/', 'IfComputeLB', true, 'numEigs', k, ...
                    'IfComputeGeoDist', false);
S.Gamma = d.Gamma;
end
"""

_KNNSEARCH = r"""
function idx = knnsearch(X, Y)
% for every row of Y, the nearest row of X (Euclidean; ties to the lowest index)
nx = sum(X .^ 2, 2)';
idx = zeros(size(Y, 1), 1);
for s = 1:2000:size(Y, 1)
  e = min(s + 1999, size(Y, 1));
  [~, idx(s:e)] = min(bsxfun(@plus, sum(Y(s:e, :) .^ 2, 2), nx) - 2 * Y(s:e, :) * X', [], 2);
end
end
"""


def check_original_code(code_dir: Path, octave: str) -> None:
    """Raise SystemExit with what is missing, before any pair is run."""
    if shutil.which(octave) is None:
        raise SystemExit(f"--methods original_code needs GNU Octave ({octave!r} not found; "
                         "on Debian: apt-get install octave)")
    if not (code_dir / "utils" / "func_bcicp" / "bcicp_refine.m").is_file():
        raise SystemExit(f"{code_dir} is not a checkout of llorz/SGA18_orientation_BCICP_code "
                         "(no utils/func_bcicp/bcicp_refine.m); pass it as --original-code")


def _write_shape(path: Path, name: str, V: np.ndarray, F: np.ndarray) -> None:
    import scipy.io

    from matching.geodesics import geodesic_matrix

    if path.exists():
        return
    # the whole 5K shape, not a proxy: 200 MB, which this measurement affords
    D = geodesic_matrix(V, F, method="heat", max_vertices=V.shape[0])
    fd, name_part = tempfile.mkstemp(suffix=".mat", dir=path.parent)
    os.close(fd)
    part = Path(name_part)
    scipy.io.savemat(str(part), {"VERT": np.asarray(V, dtype=np.float64),
                                 "TRIV": np.asarray(F, dtype=np.float64) + 1,
                                 "Gamma": D, "name": name})
    part.replace(path)


def run_original_bcicp(code_dir: Path, work_dir: Path, names: tuple[str, str],
                       meshes: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                       initial_map: np.ndarray, *, octave: str = "octave-cli", k: int = 50,
                       num_iters: int = 10) -> tuple[np.ndarray, float]:
    """The original BCICP's refinement of ``initial_map`` (n1,) (0-based vertices of shape 2
    for each vertex of shape 1): ``(refined map (n1,), seconds)``; cached in ``work_dir``.

    ``meshes``: ((V1, F1), (V2, F2)) in the shapes' own units (the original's thresholds are
    ratios of lengths). The seconds are the Octave run's (shape preprocessing included, the
    geodesic matrices not), or the cached run's."""
    work_dir.mkdir(parents=True, exist_ok=True)
    out = work_dir / f"{names[0]}_{names[1]}_k{k}_it{num_iters}.map"
    meta = out.with_suffix(".json")
    if out.exists() and meta.exists():
        return np.loadtxt(out, dtype=np.int64).reshape(-1) - 1, json.loads(meta.read_text())[
            "seconds"]
    shapes = []
    for name, (V, F) in zip(names, meshes, strict=True):
        path = work_dir / f"{name}.mat"
        _write_shape(path, name, V, F)
        shapes.append(path)
    shim = work_dir / "octave"
    if not shim.is_dir():
        part = Path(tempfile.mkdtemp(dir=work_dir))
        for helper in (code_dir / "utils" / "+MESH" / "private").glob("*.m"):
            shutil.copy(helper, part / helper.name)
        (part / "knnsearch.m").write_text(_KNNSEARCH)
        (part / "fmaphier_original_bcicp.m").write_text(_DRIVER)
        part.replace(shim)
    with tempfile.NamedTemporaryFile("w", suffix=".txt", dir=work_dir, delete=False) as f:
        np.savetxt(f, np.asarray(initial_map, dtype=np.int64) + 1, fmt="%d")
        init = Path(f.name)
    script = (f"addpath(genpath('{code_dir / 'utils'}')); addpath('{shim}'); "
              f"fmaphier_original_bcicp('{shapes[0]}', '{shapes[1]}', '{init}', '{out}', "
              f"{int(k)}, {int(num_iters)});")
    t0 = time.perf_counter()
    try:
        run = subprocess.run([octave, "--no-gui", "--quiet", "--eval", script],
                             capture_output=True, text=True)
    finally:
        init.unlink(missing_ok=True)
    seconds = time.perf_counter() - t0
    if run.returncode != 0 or not out.exists():
        tail = "\n".join(run.stderr.strip().splitlines()[-8:])
        raise SystemExit(f"the original BCICP failed on {names[0]} -> {names[1]} "
                         f"(octave exit {run.returncode}):\n{tail}")
    meta.write_text(json.dumps({"seconds": seconds}))
    return np.loadtxt(out, dtype=np.int64).reshape(-1) - 1, seconds
