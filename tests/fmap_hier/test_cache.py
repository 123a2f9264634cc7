"""The shape cache: hits, misses, stale and corrupt files (fmap_hier.cache, prepare_shape)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from meshes import wavy_grid

from fmap_hier import cache as shape_cache
from fmap_hier.shape import mesh_hash, prepare_shape, shape_key

OPTS = {"k": 12, "coarse": 60}


@pytest.fixture()
def mesh():
    V, F = wavy_grid(14)
    return V, F


def _only_file(folder):
    files = sorted(folder.glob("*.h5"))
    assert len(files) == 1, files
    return files[0]


def test_miss_then_hit_returns_the_same_arrays(tmp_path, mesh):
    first = prepare_shape(mesh, cache_dir=tmp_path, **OPTS)
    assert not first.from_cache
    path = _only_file(tmp_path)
    assert path.name == f"{first.key}.h5"
    again = prepare_shape(mesh, cache_dir=tmp_path, **OPTS)
    assert again.from_cache
    np.testing.assert_array_equal(again.fine.evecs, first.fine.evecs)
    np.testing.assert_array_equal(again.coarse.evecs, first.coarse.evecs)
    np.testing.assert_array_equal(again.simplification.assignment,
                                  first.simplification.assignment)
    np.testing.assert_array_equal(again.descriptors, first.descriptors)
    assert again.mesh_hash == first.mesh_hash == mesh_hash(*mesh)
    assert not list(tmp_path.glob(".*tmp*")), "temporary files left behind"


def test_key_depends_on_content_and_options(tmp_path, mesh):
    V, F = mesh
    a = prepare_shape((V, F), cache_dir=tmp_path, **OPTS)
    V2 = V.copy()
    V2[0, 2] += 1e-3
    b = prepare_shape((V2, F), cache_dir=tmp_path, **OPTS)
    c = prepare_shape((V, F), cache_dir=tmp_path, k=12, coarse=70)
    assert len({a.key, b.key, c.key}) == 3
    assert not b.from_cache and not c.from_cache
    assert len(list(tmp_path.glob("*.h5"))) == 3
    # the integer dtype of the faces does not matter, their content does
    assert mesh_hash(V, F.astype(np.int32)) == mesh_hash(V, F)
    assert mesh_hash(V, F[:, [1, 2, 0]]) != mesh_hash(V, F)


def test_corrupt_file_is_detected_and_rebuilt(tmp_path, mesh):
    first = prepare_shape(mesh, cache_dir=tmp_path, **OPTS)
    path = _only_file(tmp_path)
    with h5py.File(path, "r+") as fh:  # flip data behind the checksum's back
        fh["fine/eigenvectors"][0, 1] += 1.0
    with pytest.warns(shape_cache.CacheWarning, match="checksum"):
        again = prepare_shape(mesh, cache_dir=tmp_path, **OPTS)
    assert not again.from_cache
    np.testing.assert_array_equal(again.fine.evecs, first.fine.evecs)
    # the rebuilt file is trusted again
    assert prepare_shape(mesh, cache_dir=tmp_path, **OPTS).from_cache


def test_truncated_and_garbage_files_are_rebuilt(tmp_path, mesh):
    prepare_shape(mesh, cache_dir=tmp_path, **OPTS)
    path = _only_file(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.warns(shape_cache.CacheWarning):
        assert not prepare_shape(mesh, cache_dir=tmp_path, **OPTS).from_cache
    path.write_bytes(b"not an hdf5 file at all")
    with pytest.warns(shape_cache.CacheWarning):
        assert not prepare_shape(mesh, cache_dir=tmp_path, **OPTS).from_cache
    assert prepare_shape(mesh, cache_dir=tmp_path, **OPTS).from_cache


def test_stale_pipeline_version_is_rebuilt(tmp_path, mesh):
    prepare_shape(mesh, cache_dir=tmp_path, **OPTS)
    path = _only_file(tmp_path)
    with h5py.File(path, "r+") as fh:
        fh.attrs["pipeline_version"] = np.int64(0)
    with pytest.warns(shape_cache.CacheWarning, match="stale"):
        assert not prepare_shape(mesh, cache_dir=tmp_path, **OPTS).from_cache


def test_file_under_a_wrong_name_is_not_trusted(tmp_path, mesh):
    V, F = mesh
    a = prepare_shape((V, F), cache_dir=tmp_path, **OPTS)
    V2 = V * 1.5
    key_b = shape_key(mesh_hash(V2, F), a.options)
    (tmp_path / f"{a.key}.h5").rename(tmp_path / f"{key_b}.h5")
    with pytest.warns(shape_cache.CacheWarning, match="key"):
        b = prepare_shape((V2, F), cache_dir=tmp_path, **OPTS)
    assert not b.from_cache and b.key == key_b


def test_no_cache_writes_nothing(tmp_path, mesh):
    shape = prepare_shape(mesh, cache=False, cache_dir=tmp_path, **OPTS)
    assert not shape.from_cache
    assert not list(tmp_path.iterdir())


def test_default_cache_dir_honours_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(shape_cache.ENV_CACHE_DIR, str(tmp_path / "c"))
    assert shape_cache.default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv(shape_cache.ENV_CACHE_DIR)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert shape_cache.default_cache_dir() == tmp_path / "x" / "fmap-hier"


def test_unwritable_cache_dir_is_a_clear_error(tmp_path, mesh):
    from simplify.errors import StorageError

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(StorageError, match="cache folder"):
        prepare_shape(mesh, cache_dir=blocker / "sub", **OPTS)


def test_zoomout_samples_are_cached(tmp_path, mesh, monkeypatch):
    import fmap_hier.shape as shape_module
    from matching.zoomout import farthest_point_sampling

    monkeypatch.setattr(shape_module, "FINE_SAMPLES_COUNT", 50)
    first = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    np.testing.assert_array_equal(first.fine_samples,
                                  farthest_point_sampling(first.fine.evecs[:, :20], 50, seed=0))
    again = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    assert again.from_cache
    np.testing.assert_array_equal(again.fine_samples, first.fine_samples)
    # samples recorded with another embedding dimension are not used (and not an error)
    with h5py.File(_only_file(tmp_path), "r+") as fh:
        fh["fine/zoomout_samples"].attrs["dim"] = 30
    other = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    assert other.from_cache and other.fine_samples is None
    # too few eigenpairs for the sample embedding, or too few vertices: none precomputed
    assert prepare_shape(mesh, cache=False, k=12, coarse=60).fine_samples is None


def test_fine_init_terms_are_cached(tmp_path, mesh):
    from matching.api import initial_map_terms

    fields = ("coefficients", "multiplicative", "orientation")
    first = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    expected = initial_map_terms(first.vertices, first.faces, first.fine, k_init=20)
    for f in fields:
        np.testing.assert_array_equal(getattr(first.init_terms, f), getattr(expected, f))
    again = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    assert again.from_cache
    for f in fields:
        np.testing.assert_array_equal(getattr(again.init_terms, f), getattr(first.init_terms, f))
    assert again.fine_init_terms(20, True) is again.init_terms
    assert again.fine_init_terms(10, True) is None and again.fine_init_terms(20, False) is None
    assert again.fine_init_terms(20, True, threads=2) is None  # made with one BLAS thread
    path = _only_file(tmp_path)
    # Terms of an inconsistent shape (behind a valid checksum) make the file a miss.
    with h5py.File(path, "r+") as fh:
        G = fh["fine/init_terms/orientation"][()]
        del fh["fine/init_terms/orientation"]
        fh.create_dataset("fine/init_terms/orientation", data=G[:, :5, :5])
        fh.attrs["checksum"] = shape_cache.checksum(fh)
    with pytest.warns(shape_cache.CacheWarning, match="init_terms.orientation must be"):
        rebuilt = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    assert not rebuilt.from_cache and rebuilt.init_terms is not None
    # A file written before the terms existed stays a hit, without them.
    with h5py.File(_only_file(tmp_path), "r+") as fh:
        del fh["fine/init_terms"]
        fh.attrs["checksum"] = shape_cache.checksum(fh)
    old = prepare_shape(mesh, cache_dir=tmp_path, k=24, coarse=80)
    assert old.from_cache and old.init_terms is None
    # Direct-matching shapes and shapes with fewer than 20 eigenpairs hold none.
    assert prepare_shape(mesh, cache=False, k=24, coarse=0).init_terms is None
    assert prepare_shape(mesh, cache=False, k=12, coarse=60).init_terms is None
