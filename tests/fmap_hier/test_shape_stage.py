"""The per-shape stage's BLAS thread limit (fmap_hier.shape.compute_shape)."""

from __future__ import annotations

from meshes import icosphere
from threadpoolctl import threadpool_info, threadpool_limits

import fmap_hier.shape as shape_module
from fmap_hier.shape import SHAPE_THREADS, ShapeOptions, compute_shape


def _blas_threads() -> set[int]:
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


def test_the_shape_stage_runs_on_its_own_thread_count(monkeypatch):
    seen = []
    real = shape_module.farthest_point_sampling

    def spy(*args, **kwargs):
        seen.append(_blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(shape_module, "farthest_point_sampling", spy)
    monkeypatch.setattr(shape_module, "FINE_SAMPLES_COUNT", 50)  # sample this small mesh too
    V, F = icosphere(3)
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        compute_shape(V, F, ShapeOptions(k=20, coarse=100), name="sphere")
        after = _blas_threads()
    assert seen == [{SHAPE_THREADS}]
    assert before == after  # the caller's setting is restored
