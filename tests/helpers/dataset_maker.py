"""A small generated dataset for the dataset-run tests (no ``../shared`` needed).

Shapes are smooth, mirror-symmetric (x → −x) deformations of one stretched and bent icosphere,
each with its vertices shuffled, so the ground truth is known exactly: ``corres/NAME.vts`` row r
is (1-based) the vertex of NAME that is base vertex ``rows[r]``, and ``NAME.sym.vts`` the vertex
that is its mirror image — the TOSCA layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from meshes import icosphere

from simplify.mesh_io import write_mesh

#: Options that keep the tests fast (prepare_shape needs coarse ≥ k + 1 and coarse < n).
FAST = {"k": 30, "coarse": 150}


def _base(level: int) -> tuple[np.ndarray, np.ndarray]:
    V, F = icosphere(level)
    V = V * np.array([1.0, 1.5, 0.8])
    V[:, 2] += 0.35 * V[:, 1] ** 2 - 0.2 * V[:, 1]  # bend along y: breaks the y and z symmetry
    return V, F


def _mirror_index(V: np.ndarray) -> np.ndarray:
    mirrored = V * np.array([-1.0, 1.0, 1.0])
    d = ((mirrored[:, None, :] - V[None, :, :]) ** 2).sum(-1)
    return d.argmin(axis=1)


def make_dataset(folder: Path, *, n_shapes: int = 4, level: int = 3, n_rows: int = 200,
                 seed: int = 0) -> list[str]:
    """Write ``shape0.off``… ``corres/*.vts`` and ``pairs.txt`` (all pairs i < j) into
    ``folder``; returns the names."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "corres").mkdir(exist_ok=True)
    V0, F0 = _base(level)
    mirror = _mirror_index(V0)
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(V0.shape[0], n_rows, replace=False))
    names = []
    for i in range(n_shapes):
        a, b = 0.08 * (i + 1), 0.05 * (i % 3)
        V = V0.copy()
        V[:, 2] += a * np.sin(2.0 * V[:, 1])  # even in x: stays mirror-symmetric
        V[:, 1] += b * V[:, 0] ** 2
        V[:, 0] *= 1.0 + 0.04 * i
        perm = rng.permutation(V.shape[0])  # new vertex j is base vertex perm[j]
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        name = f"shape{i}"
        write_mesh(folder / f"{name}.off", V[perm], inv[F0])
        np.savetxt(folder / "corres" / f"{name}.vts", inv[rows] + 1, fmt="%d")
        np.savetxt(folder / "corres" / f"{name}.sym.vts", inv[mirror[rows]] + 1, fmt="%d")
        names.append(name)
    lines = ["# generated test pairs", *(f"{a}\t{b}" for j, a in enumerate(names)
                                         for b in names[j + 1:])]
    (folder / "pairs.txt").write_text("\n".join(lines) + "\n")
    return names


def write_broken_mesh(path: Path) -> Path:
    """An OFF file that promises more vertices than it has."""
    path.write_text("OFF\n10 4 0\n0 0 0\n1 0 0\n")
    return path


def shared_dataset(tmp_path_factory) -> tuple[Path, Path]:
    """(dataset folder, shape cache folder) shared by every test of the session: made once in
    pytest's session temporary folder, so the shapes are prepared once for all test files."""
    base = tmp_path_factory.getbasetemp()
    data, cache = base / "fmap_hier_small_dataset", base / "fmap_hier_small_dataset_cache"
    if not (data / ".complete").exists():
        make_dataset(data)
        (data / ".complete").write_text("")
    cache.mkdir(exist_ok=True)
    return data, cache


def pair_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file, by path."""
    import h5py

    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as fh:
        fh.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                      if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_results(dir_a: Path, dir_b: Path, pattern: str = "*.h5") -> int:
    """Every HDF5 file of ``dir_a`` has a twin in ``dir_b`` with bit-identical datasets (and
    vice versa); returns the number of files compared."""
    files_a = sorted(p.name for p in Path(dir_a).glob(pattern) if not p.name.startswith("."))
    files_b = sorted(p.name for p in Path(dir_b).glob(pattern) if not p.name.startswith("."))
    assert files_a == files_b, (files_a, files_b)
    for name in files_a:
        a, b = pair_arrays(Path(dir_a) / name), pair_arrays(Path(dir_b) / name)
        assert sorted(a) == sorted(b), name
        for key in a:
            assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, (name, key)
            assert a[key].tobytes() == b[key].tobytes(), f"{name}:{key} differs"
    return len(files_a)


def die_once_task(spec: dict) -> dict:
    """A task for the worker-death tests: its process SIGKILLs itself the first time (or every
    time with ``spec["always"]``), else returns the spec's value."""
    import os
    import signal

    marker = Path(spec["marker"])
    if spec.get("always") or not marker.exists():
        marker.write_text("")
        os.kill(os.getpid(), signal.SIGKILL)
    return {"value": spec["value"]}


def run_with(data: Path, out: Path, **kw):
    """:func:`fmap_hier.dataset.run_dataset` with its options given as keywords, sorted into the
    option objects by field name (a test convenience: the API takes the objects whole)."""
    from dataclasses import fields

    from fmap_hier.dataset import RunOptions, run_dataset
    from fmap_hier.pipeline import PairOptions
    from fmap_hier.shape import ShapeOptions

    groups = {}
    for cls in (ShapeOptions, PairOptions, RunOptions):
        names = {f.name for f in fields(cls)}
        given = {k: kw.pop(k) for k in list(kw) if k in names}
        groups[cls] = cls(**given) if given else None
    return run_dataset(data, out, shape=groups[ShapeOptions], pair=groups[PairOptions],
                       run=groups[RunOptions], **kw)
