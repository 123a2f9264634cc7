"""Fixtures of the dataset-run tests: the generated dataset and one reference run of it."""

from __future__ import annotations

from pathlib import Path

import pytest
from dataset_maker import FAST, run_with, shared_dataset


@pytest.fixture(scope="package")
def dataset(tmp_path_factory) -> tuple[Path, Path]:
    return shared_dataset(tmp_path_factory)


@pytest.fixture(scope="package")
def reference(dataset, tmp_path_factory):
    """An uninterrupted in-process run (jobs=1) with ground truth and the defaults (collection
    stage included); tests copy its folder before changing anything."""
    data, cache = dataset
    out = tmp_path_factory.mktemp("reference")
    run = run_with(data, out, pairs=data / "pairs.txt", gt="vts", jobs=1, cache_dir=cache,
                   progress=False, **FAST)
    return out, run
