"""Tests of :mod:`fmap_hier.memory`: the shape stage's memory estimate and the check that
refuses work the machine cannot hold, before it starts."""

from __future__ import annotations

import pytest
from dataset_maker import FAST, run_with, shared_dataset
from meshes import icosphere

from fmap_hier import memory
from fmap_hier.errors import DatasetError, FmapHierError, InsufficientMemoryError
from fmap_hier.shape import ShapeOptions, prepare_shapes


def test_the_estimate_grows_with_the_vertices_and_the_eigenpairs() -> None:
    small, large = memory.shape_memory_mb(10_000, 100), memory.shape_memory_mb(1_000_000, 100)
    assert memory.BASE_MB < small < large
    assert memory.shape_memory_mb(1_000_000, 50) < large
    # linear in n beyond the base
    assert (memory.shape_memory_mb(2_000_000, 100) - memory.BASE_MB) == pytest.approx(
        2 * (large - memory.BASE_MB))


def test_the_check_sums_the_shapes_prepared_at_once_and_names_the_fixes() -> None:
    one = memory.shape_memory_mb(500_000, 100)
    assert memory.check_shape_memory([500_000], 100, concurrent=1, error=DatasetError,
                                     available_mb=2 * one) == pytest.approx(one)
    with pytest.raises(DatasetError, match="2 shapes of up to 500,000 vertices at once") as exc:
        memory.check_shape_memory([500_000, 400_000, 1_000], 100, concurrent=2,
                                  error=DatasetError, available_mb=1.5 * one)
    assert [f.keyword for f in exc.value.fixes] == ["k", "jobs"]
    with pytest.raises(DatasetError, match="a shape of 500,000 vertices") as exc:
        memory.check_shape_memory([500_000], 50, concurrent=4, error=DatasetError,
                                  available_mb=0.5 * one)
    assert list(exc.value.fixes) == []  # k is already 50, and one shape


def test_no_check_where_the_platform_does_not_say(monkeypatch) -> None:
    monkeypatch.setattr(memory, "available_memory_mb", lambda: None)
    assert memory.check_shape_memory([10**8], 100, concurrent=2, error=DatasetError) > 0


def test_prepare_shapes_refuses_before_it_starts(monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(memory, "available_memory_mb", lambda: 10.0)
    V, F = icosphere(3)
    with pytest.raises(InsufficientMemoryError, match="more than the 10 MB") as exc:
        prepare_shapes([(V, F)], options=ShapeOptions(k=20, coarse=100), cache=False)
    assert isinstance(exc.value, FmapHierError) and isinstance(exc.value, MemoryError)


def test_a_run_refuses_before_the_shape_stage(monkeypatch, tmp_path_factory, tmp_path) -> None:
    data, _ = shared_dataset(tmp_path_factory)
    monkeypatch.setattr(memory, "available_memory_mb", lambda: 10.0)
    with pytest.raises(DatasetError, match="needs about"):
        run_with(data, tmp_path / "out", pairs=data / "pairs.txt", jobs=1, progress=False,
                 cache_dir=tmp_path / "empty-cache", **FAST)
    assert not list((tmp_path / "empty-cache").glob("*.h5"))
