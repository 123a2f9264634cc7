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


_UNGUARDED_SCRIPT = """
import sys, warnings
sys.path[:0] = {paths!r}
from meshes import icosphere
from fmap_hier.shape import ShapeOptions, prepare_shapes
V, F = icosphere(5)  # 10,242 vertices: above PARALLEL_MIN_VERTICES, so workers are tried
meshes = [(V, F), (V * [1.0, 1.1, 0.9], F)]
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    shapes, _ = prepare_shapes(meshes, options=ShapeOptions(k=8, coarse=0), jobs=2,
                               cache=False)
print("shapes", len(shapes), [s.n_vertices for s in shapes])
print("warned", any("could not start or died" in str(w.message) for w in caught))
"""


def test_prepare_shapes_without_a_main_guard_falls_back_to_this_process(tmp_path):
    """A script without an ``if __name__ == "__main__":`` guard: the spawned workers cannot
    import it, so the shapes are prepared in the calling process, with a warning."""
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).resolve()
    script = tmp_path / "unguarded.py"
    script.write_text(_UNGUARDED_SCRIPT.format(
        paths=[str(here.parents[1] / "helpers"), str(here.parents[2])]))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "shapes 2 [10242, 10242]" in done.stdout
    assert "warned True" in done.stdout


def test_warnings_of_shape_workers_reach_the_caller():
    """A warning raised while a worker prepares a shape is raised again in the calling process
    (so that its filters, ``pytest.warns`` and the command line's formatting see it)."""
    import pytest
    from meshes import icosphere

    from fmap_hier.shape import PARALLEL_MIN_VERTICES, ShapeOptions, prepare_shapes
    from simplify.errors import SimplificationWarning

    V, F = icosphere(5)
    assert V.shape[0] >= PARALLEL_MIN_VERTICES  # so the two shapes go to worker processes
    with pytest.warns(SimplificationWarning, match="below 3·k") as record:
        shapes, _ = prepare_shapes([(V, F), (V * [1.0, 1.1, 0.9], F)],
                                   options=ShapeOptions(k=8, coarse=20), jobs=2, cache=False)
    assert len(shapes) == 2 and all(s.simplification is not None for s in shapes)
    assert sum("below 3·k" in str(w.message) for w in record) >= 2  # one per shape
