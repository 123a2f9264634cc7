"""simplify.threads.blas_threads: limits every loaded BLAS library inside the block only."""

from __future__ import annotations

from threadpoolctl import threadpool_info

from simplify.threads import blas_threads


def _blas_counts() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_limit_applies_inside_the_block_and_is_restored():
    before = _blas_counts()
    assert before  # numpy's and scipy's BLAS are loaded by the import of simplify.threads
    with blas_threads(1):
        assert _blas_counts() == [1] * len(before)
        with blas_threads(None):  # None leaves the current setting
            assert _blas_counts() == [1] * len(before)
    assert _blas_counts() == before


def test_none_changes_nothing():
    before = _blas_counts()
    with blas_threads(None):
        assert _blas_counts() == before
