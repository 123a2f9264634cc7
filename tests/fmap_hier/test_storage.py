"""Tests of fmap_hier.storage: HDF5 round trip, layout, atomic writes and bad files."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.sparse as sp

import fmap_hier
from fmap_hier import storage
from fmap_hier.storage import load_simplification, save_simplification, sha256_file
from simplify.errors import FmapHierError, StorageError
from simplify.result import Simplification


def make_result(*, with_eigenvectors: bool = True) -> Simplification:
    """A small hand-built, self-consistent Simplification: n = 6, m = 3, K = 4, K̃ = 3."""
    rng = np.random.default_rng(42)
    n, m, kf, kc = 6, 3, 4, 3
    assignment = np.array([0, 0, 1, 2, 1, 2], dtype=np.int64)
    P = sp.csr_matrix(
        np.array([[0.5, 0.5, 0.0, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 0.25, 0.0, 0.75, 0.0],
                  [0.0, 0.0, 0.0, 1 / 3, 0.0, 2 / 3]])
    )
    return Simplification(
        vertices=rng.standard_normal((m, 3)),
        faces=np.array([[0, 1, 2], [0, 2, 1]], dtype=np.int64),
        restriction=P,
        assignment=assignment,
        fine_eigenvalues=np.array([0.0, 1.25, 3.5, 7.0]),
        coarse_eigenvalues=np.array([1e-14, 1.3, 3.25]),
        fmap=rng.standard_normal((kc, kf)),
        energy=0.0123,
        cost="spectral",
        k=kf,
        n_collapses=n - m,
        n_rejections=2,
        n_reevaluations=17,
        reached_target=True,
        timings={"eigensolve": 0.5, "reduction": 1.25, "coarse_eigensolve": 0.125,
                 "total": 1.875},
        fine_eigenvectors=rng.standard_normal((n, kf)),
        coarse_eigenvectors=rng.standard_normal((m, kc)) if with_eigenvectors else None,
        scale=0.37,
        schedule="auto",
    )


def assert_same(a: Simplification, b: Simplification) -> None:
    for name in ("vertices", "faces", "assignment", "fine_eigenvalues", "coarse_eigenvalues",
                 "fmap"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert sp.isspmatrix_csr(b.restriction)
    assert a.restriction.shape == b.restriction.shape
    np.testing.assert_array_equal(a.restriction.data, b.restriction.data)
    np.testing.assert_array_equal(a.restriction.indices, b.restriction.indices)
    np.testing.assert_array_equal(a.restriction.indptr, b.restriction.indptr)
    for name in ("energy", "cost", "k", "n_collapses", "n_rejections", "n_reevaluations",
                 "reached_target", "timings", "scale", "n_fine", "n_coarse", "schedule"):
        assert getattr(a, name) == getattr(b, name), name
    if a.coarse_eigenvectors is None:
        assert b.coarse_eigenvectors is None
    else:
        np.testing.assert_array_equal(a.coarse_eigenvectors, b.coarse_eigenvectors)


@pytest.mark.parametrize("with_eigenvectors", [True, False])
def test_round_trip_is_exact(tmp_path: Path, with_eigenvectors: bool) -> None:
    res = make_result(with_eigenvectors=with_eigenvectors)
    path = tmp_path / "out.h5"
    returned = save_simplification(path, res)
    assert returned == path
    loaded = load_simplification(path)
    assert isinstance(loaded, Simplification)
    assert_same(res, loaded)
    assert loaded.fine_eigenvectors is None  # not stored
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"]  # no temp file left


def test_round_trip_of_unreached_target_and_other_cost(tmp_path: Path) -> None:
    from dataclasses import replace

    res = replace(make_result(), reached_target=False, cost="edge_length", timings={})
    path = tmp_path / "x.h5"
    save_simplification(str(path), res)  # str paths too
    loaded = load_simplification(str(path))
    assert loaded.reached_target is False
    assert loaded.cost == "edge_length"
    assert loaded.timings == {}


def test_layout_is_readable_with_plain_h5py(tmp_path: Path) -> None:
    res = make_result()
    mesh = tmp_path / "input mesh.off"
    mesh.write_bytes(b"OFF\n0 0 0\n")
    digest = sha256_file(mesh)
    path = tmp_path / "out.h5"
    save_simplification(path, res, input_path=mesh, input_sha256=digest,
                        extra_attrs={"note": "hello", "seed": 7})
    with h5py.File(path, "r") as fh:
        expected = {
            "coarse/vertices": ((3, 3), np.float64),
            "coarse/faces": ((2, 3), np.int64),
            "coarse/eigenvalues": ((3,), np.float64),
            "coarse/eigenvectors": ((3, 3), np.float64),
            "fine/eigenvalues": ((4,), np.float64),
            "restriction/data": ((res.restriction.nnz,), np.float64),
            "restriction/indices": ((res.restriction.nnz,), np.int64),
            "restriction/indptr": ((4,), np.int64),
            "assignment": ((6,), np.int64),
            "fmap": ((3, 4), np.float64),
        }
        found = []
        fh.visititems(lambda name, obj: found.append(name)
                      if isinstance(obj, h5py.Dataset) else None)
        assert sorted(found) == sorted(expected)
        for name, (shape, dtype) in expected.items():
            assert fh[name].shape == shape, name
            assert fh[name].dtype == dtype, name
        np.testing.assert_array_equal(fh["restriction"].attrs["shape"], [3, 6])
        assert fh["restriction"].attrs["shape"].dtype == np.int64
        np.testing.assert_array_equal(fh["fmap"][()], res.fmap)
        np.testing.assert_array_equal(fh["assignment"][()], res.assignment)

        a = fh.attrs
        assert a["format"] == "fmap-hier/simplification"
        assert a["format_version"] == 1
        assert a["cost"] == "spectral"
        assert a["k"] == 4
        assert a["n_fine"] == 6
        assert a["n_coarse"] == 3
        assert a["energy"] == pytest.approx(0.0123)
        assert bool(a["reached_target"]) is True
        assert a["n_collapses"] == 3
        assert a["n_rejections"] == 2
        assert a["n_reevaluations"] == 17
        assert a["scale"] == 0.37
        assert a["input_file"] == "input mesh.off"
        assert a["input_sha256"] == digest
        assert a["package_version"] == fmap_hier.__version__
        assert a["timing_eigensolve"] == 0.5
        assert a["timing_total"] == 1.875
        assert a["note"] == "hello"
        assert a["seed"] == 7
    attrs = storage.read_attributes(path)
    assert attrs["input_sha256"] == digest
    assert attrs["seed"] == 7 and isinstance(attrs["seed"], int)


def test_input_attributes_absent_when_not_given(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    with h5py.File(path, "r") as fh:
        assert "input_file" not in fh.attrs
        assert "input_sha256" not in fh.attrs


def test_sha256_file(tmp_path: Path) -> None:
    data = os.urandom(3 * 1024 + 17)
    f = tmp_path / "blob.bin"
    f.write_bytes(data)
    assert sha256_file(f) == hashlib.sha256(data).hexdigest()
    assert sha256_file(f, chunk_size=100) == hashlib.sha256(data).hexdigest()
    with pytest.raises(StorageError, match="cannot read"):
        sha256_file(tmp_path / "missing.bin")


class Boom(RuntimeError):
    pass


def test_round_trip_of_prereduction_fields(tmp_path: Path) -> None:
    from dataclasses import replace

    res = replace(make_result(), prereduced_vertices=50_000, spectrum_of="prereduced",
                  prereducer="fast")
    path = save_simplification(tmp_path / "p.h5", res)
    loaded = load_simplification(path)
    assert ((loaded.prereduced_vertices, loaded.spectrum_of, loaded.prereducer)
            == (50_000, "prereduced", "fast"))
    with h5py.File(path, "r+") as fh:  # files written before these fields existed
        del fh.attrs["prereduced_vertices"], fh.attrs["spectrum_of"], fh.attrs["prereducer"]
    old = load_simplification(path)
    assert (old.prereduced_vertices, old.spectrum_of, old.prereducer) == (0, "input", "")


def _explode(*args: object, **kwargs: object) -> None:
    raise Boom("simulated crash mid-write")


def test_failed_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "out.h5"
    # Crash after some datasets were already written to the temporary file.
    monkeypatch.setattr(h5py.Group, "create_group", _explode)
    with pytest.raises(Boom, match="simulated crash mid-write"):
        save_simplification(path, make_result())
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_existing_file(tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "out.h5"
    good = make_result()
    save_simplification(path, good)
    before = path.read_bytes()
    monkeypatch.setattr(os, "replace", _explode)  # crash at the very last step
    from dataclasses import replace

    with pytest.raises(Boom, match="simulated crash mid-write"):
        save_simplification(path, replace(good, energy=99.0))
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"]
    assert load_simplification(path).energy == good.energy


def test_keyboard_interrupt_mid_write_cleans_up(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupt(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt("simulated interrupt")

    path = tmp_path / "out.h5"
    monkeypatch.setattr(storage, "_write", interrupt)
    with pytest.raises(KeyboardInterrupt, match="simulated interrupt"):
        save_simplification(path, make_result())
    assert list(tmp_path.iterdir()) == []


def test_unstorable_extra_attr_is_storage_error(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    with pytest.raises(StorageError, match="cannot store attribute"):
        save_simplification(path, make_result(), extra_attrs={"bad": {"a": 1}})
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(StorageError, match="reserved"):
        save_simplification(path, make_result(), extra_attrs={"format": "x"})
    with pytest.raises(StorageError, match="reserved"):
        save_simplification(path, make_result(), extra_attrs={"timing_total": 1.0})


def test_write_into_missing_directory_is_storage_error(tmp_path: Path) -> None:
    with pytest.raises(StorageError, match="does not exist"):
        save_simplification(tmp_path / "nope" / "out.h5", make_result())


def test_inconsistent_result_is_refused(tmp_path: Path) -> None:
    from dataclasses import replace

    bad = replace(make_result(), fmap=np.zeros((2, 4)))
    with pytest.raises(StorageError, match="fmap"):
        save_simplification(tmp_path / "out.h5", bad)
    bad = replace(make_result(), assignment=np.zeros(5, dtype=np.int64))
    with pytest.raises(StorageError, match="assignment"):
        save_simplification(tmp_path / "out.h5", bad)
    assert list(tmp_path.iterdir()) == []


def test_load_missing_file(tmp_path: Path) -> None:
    with pytest.raises(StorageError, match="no such file") as info:
        load_simplification(tmp_path / "missing.h5")
    assert isinstance(info.value, FmapHierError)


def test_load_directory(tmp_path: Path) -> None:
    with pytest.raises(StorageError, match="not a regular file"):
        load_simplification(tmp_path)


@pytest.mark.parametrize("content", [b"", b"this is not HDF5\n" * 100])
def test_load_non_hdf5(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "junk.h5"
    path.write_bytes(content)
    with pytest.raises(StorageError, match="not an HDF5 file"):
        load_simplification(path)


def test_load_truncated_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(StorageError, match=r"cannot read .*out\.h5' as a simplification file.*"
                                           r"truncated"):
        load_simplification(path)


def test_load_foreign_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as fh:
        fh.create_dataset("x", data=np.arange(3))
    with pytest.raises(StorageError, match="format"):
        load_simplification(path)


def test_load_unknown_version(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    with h5py.File(path, "a") as fh:
        fh.attrs["format_version"] = 99
    with pytest.raises(StorageError, match="format_version"):
        load_simplification(path)


@pytest.mark.parametrize("name", ["fmap", "restriction/indptr", "coarse/faces",
                                  "fine/eigenvalues"])
def test_load_missing_dataset(tmp_path: Path, name: str) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    with h5py.File(path, "a") as fh:
        del fh[name]
    with pytest.raises(StorageError, match=f"missing required dataset.*{name}"):
        load_simplification(path)


def test_load_missing_attribute(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    with h5py.File(path, "a") as fh:
        del fh.attrs["energy"]
        del fh["restriction"].attrs["shape"]
    with pytest.raises(StorageError, match="missing required attribute.*energy.*shape"):
        load_simplification(path)


def test_load_wrong_dtype(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    with h5py.File(path, "a") as fh:
        faces = fh["coarse/faces"][()]
        del fh["coarse/faces"]
        fh["coarse/faces"] = faces.astype(np.float64)
    with pytest.raises(StorageError, match="coarse/faces"):
        load_simplification(path)


def test_load_malformed_csr(tmp_path: Path) -> None:
    path = tmp_path / "out.h5"
    save_simplification(path, make_result())
    with h5py.File(path, "a") as fh:
        fh["restriction"].attrs["shape"] = np.array([3, 6, 1], dtype=np.int64)
    with pytest.raises(StorageError, match="shape"):
        load_simplification(path)
