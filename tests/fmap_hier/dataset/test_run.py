"""Tests of :func:`fmap_hier.dataset.run_dataset`: stages, resumability, failures, determinism
across worker counts and executors (local processes, a real Dask LocalCluster)."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dataset_maker import (
    FAST,
    assert_same_results,
    pair_arrays,
    run_with,
    write_broken_mesh,
)

from fmap_hier.correspondence import Correspondence
from fmap_hier.dataset import (
    SUMMARY_FIELDS,
    DatasetError,
    RunOptions,
    evaluate_results,
    find_meshes,
    read_pairs_file,
    remove_stale_temporaries,
    run_dataset,
)

N_PAIRS = 6  # 4 shapes, all pairs i < j


def _run(data: Path, out: Path, cache_dir: Path | None, **kw):
    kw = {"pairs": data / "pairs.txt", "gt": "vts", "jobs": 1, "progress": False, **FAST, **kw}
    return run_with(data, out, cache_dir=cache_dir, **kw)


def _temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".tmp" in p.name]


# ---------------------------------------------------------------------------------------------
# end to end


def test_run_writes_every_pair_and_the_summaries(reference) -> None:
    out, run = reference
    assert run.counts == {"ok": N_PAIRS, "skipped-existing": 0, "failed": 0}
    assert len(run.shapes) == 4 and {s.status for s in run.shapes} <= {"computed", "cached"}
    for row in run.pairs:
        corr = Correspondence.load(out / row.result_file)
        assert (corr.source_name, corr.target_name) == (row.source, row.target)
        assert corr.p2p.shape == (642,) and corr.fmap.shape == (30, 30)
        assert corr.parameters["ground_truth"] == "vts"
        # near-isometric, known truth: the matching must be good, and the file holds its errors
        # (measured 0, 0.0066, 0.0130, 0, 0, 0.0134 for the six pairs, 2026-12-18)
        assert row.mean_geodesic_error < 0.02
        assert row.mean_symmetric_geodesic_error <= row.mean_geodesic_error + 1e-12
        assert np.isclose(corr.evaluation.errors.mean(), row.mean_geodesic_error)
    with open(run.summary_csv, newline="") as fh:
        table = list(csv.DictReader(fh))
    assert tuple(table[0]) == SUMMARY_FIELDS
    assert [(r["source"], r["target"]) for r in table] == [(r.source, r.target)
                                                           for r in run.pairs]
    assert float(table[0]["mean_geodesic_error"]) == run.pairs[0].mean_geodesic_error
    summary = json.loads(run.summary_json.read_text())
    assert summary["counts"]["ok"] == N_PAIRS
    assert summary["mean_geodesic_error"] == pytest.approx(run.mean_geodesic_error)
    assert len(summary["shapes"]) == 4 and len(summary["pairs"]) == N_PAIRS
    assert not _temporaries(out)


def test_rerun_skips_every_pair_and_touches_no_file(reference) -> None:
    out, first = reference
    before = {p: p.stat().st_mtime_ns for p in (out / "pairs").glob("*.h5")}
    run = _run(Path(first.parameters["dataset_dir"]), out, first.cache_dir, jobs=2)
    assert run.counts == {"ok": 0, "skipped-existing": N_PAIRS, "failed": 0}
    assert {s.status for s in run.shapes} == {"not-needed"}  # no shape was even loaded
    assert {p: p.stat().st_mtime_ns for p in (out / "pairs").glob("*.h5")} == before
    assert [r.mean_geodesic_error for r in run.pairs] == \
        [r.mean_geodesic_error for r in first.pairs]


def test_deleting_one_result_redoes_only_it(reference, dataset, tmp_path) -> None:
    data, cache = dataset
    out = tmp_path / "res"
    shutil.copytree(reference[0], out)
    victim = out / "pairs" / "shape1__shape3.h5"
    original = pair_arrays(victim)
    victim.unlink()
    run = _run(data, out, cache)
    assert [(r.source, r.target) for r in run.pairs if r.status == "ok"] == [("shape1",
                                                                                "shape3")]
    assert run.counts["skipped-existing"] == N_PAIRS - 1
    redone = pair_arrays(victim)
    assert all(redone[k].tobytes() == original[k].tobytes() for k in original)


def test_changed_parameters_or_truth_redo_the_pairs(reference, dataset, tmp_path) -> None:
    data, cache = dataset
    out = tmp_path / "res"
    shutil.copytree(reference[0], out)
    run = _run(data, out, cache, k_lift=10)  # another option: every result is stale
    assert run.counts["ok"] == N_PAIRS
    assert all(Correspondence.load(out / r.result_file).parameters["pair"]["k_lift"] == 10
               for r in run.pairs)
    # no truth asked: current files are kept whatever they were evaluated against
    assert _run(data, out, cache, k_lift=10, gt=None).counts["skipped-existing"] == N_PAIRS
    # another truth than the stored one: redone (and evaluated against it)
    again = _run(data, out, cache, k_lift=10, pairs=[("shape0", "shape1")], gt="identity")
    assert again.counts["ok"] == 1
    assert Correspondence.load(out / again.pairs[0].result_file).parameters[
        "ground_truth"] == "identity"


def test_bad_mesh_fails_only_its_own_pairs(dataset, tmp_path) -> None:
    data, cache = dataset
    bad = tmp_path / "data"
    shutil.copytree(data, bad)
    write_broken_mesh(bad / "broken.off")
    (bad / "corres" / "broken.vts").write_text("1\n")
    pairs = [("shape0", "shape1"), ("broken", "shape2"), ("shape2", "broken"),
             ("shape0", "missing"), ("shape2", "shape3")]
    (bad / "corres" / "shape3.vts").unlink()  # no truth: that pair fails too, alone
    run = _run(bad, tmp_path / "res", cache, pairs=pairs, jobs=2)
    status = {(r.source, r.target): r for r in run.pairs}
    assert status["shape0", "shape1"].status == "ok"
    for key in (("broken", "shape2"), ("shape2", "broken")):
        assert status[key].status == "failed"
        assert "broken" in status[key].reason and "MeshError" in status[key].reason
        assert status[key].result_file == ""
    assert "no mesh file missing" in status["shape0", "missing"].reason
    assert "shape3.vts" in status["shape2", "shape3"].reason
    assert len(run.failures) == 4
    assert sorted(p.name for p in (tmp_path / "res" / "pairs").glob("*.h5")) == \
        ["shape0__shape1.h5"]
    with open(run.summary_csv, newline="") as fh:
        table = {(r["source"], r["target"]): r for r in csv.DictReader(fh)}
    assert table["broken", "shape2"]["status"] == "failed"
    assert "MeshError" in table["broken", "shape2"]["reason"]
    assert {s.name: s.status for s in run.shapes}["broken"] == "failed"


def test_a_shape_that_cannot_be_prepared_fails_its_pairs(dataset, tmp_path) -> None:
    data, _ = dataset
    run = _run(data, tmp_path / "res", tmp_path / "cache", pairs=[("shape0", "shape1")],
               k=30, coarse=700)  # proxy larger than the 642-vertex meshes
    assert run.counts["failed"] == 1
    assert "SimplificationError" in run.pairs[0].reason and "source shape0" in \
        run.pairs[0].reason


# ---------------------------------------------------------------------------------------------
# determinism across worker counts and executors


def test_two_workers_give_bit_identical_results(reference, dataset, tmp_path) -> None:
    data, _ = dataset
    out = tmp_path / "res"
    run = _run(data, out, None, jobs=2)  # its own cache: the shape stage runs in workers too
    assert run.counts["ok"] == N_PAIRS
    assert {s.status for s in run.shapes} == {"computed"}
    assert assert_same_results(reference[0] / "pairs", out / "pairs") == N_PAIRS
    # and the shapes the workers prepared are the ones the in-process run prepared
    keys = {p.name for p in (out / "cache").glob("*.h5")}
    assert len(keys) == 4
    for name in keys:
        a, b = pair_arrays(out / "cache" / name), pair_arrays(reference[1].cache_dir / name)
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)


def test_dask_cluster_gives_bit_identical_results(reference, dataset, tmp_path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    data, _ = dataset
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None, silence_logs=40) as cluster:
        run = _run(data, tmp_path / "res", tmp_path / "cache", scheduler=cluster.scheduler_address)
    assert run.counts["ok"] == N_PAIRS
    assert run.parameters["scheduler"].startswith("tcp://")
    assert assert_same_results(reference[0] / "pairs", tmp_path / "res" / "pairs") == N_PAIRS


def test_no_cache_leaves_no_cache_behind(reference, dataset, tmp_path) -> None:
    data, _ = dataset
    out = tmp_path / "res"
    run = _run(data, out, None, cache=False, pairs=[("shape0", "shape2")])
    assert run.counts["ok"] == 1 and run.cache_dir is None
    assert sorted(p.name for p in out.iterdir()) == [".locks", "pairs", "summary.csv",
                                                     "summary.json"]
    a = pair_arrays(out / "pairs" / "shape0__shape2.h5")
    b = pair_arrays(reference[0] / "pairs" / "shape0__shape2.h5")
    assert all(a[k].tobytes() == b[k].tobytes() for k in b)


# ---------------------------------------------------------------------------------------------
# evaluation afterwards


def test_evaluate_results_matches_the_evaluation_of_the_run(reference, dataset, tmp_path
                                                            ) -> None:
    data, cache = dataset
    out = tmp_path / "res"
    run = _run(data, out, cache, gt=None)
    assert all(r.mean_geodesic_error is None for r in run.pairs)
    assert {r.status for r in evaluate_results(out)} == {"not-evaluated"}
    # meshes from the shape cache (no dataset given) for identity, from the dataset for vts
    rows = evaluate_results(out, gt="vts", dataset_dir=data, cache_dir=cache)
    assert {r.status for r in rows} == {"evaluated"}
    expected = {(r.source, r.target): r for r in reference[1].pairs}
    for r in rows:
        ref = expected[r.source, r.target]
        assert r.mean_geodesic_error == ref.mean_geodesic_error
        assert r.mean_symmetric_geodesic_error == ref.mean_symmetric_geodesic_error
    assert assert_same_results(reference[0] / "pairs", out / "pairs") == N_PAIRS
    assert {r.status for r in evaluate_results(out, gt="vts", dataset_dir=data)} == {"ok"}
    rows = evaluate_results(out, gt="identity", cache_dir=cache)  # shapes from the cache
    assert {r.status for r in rows} == {"evaluated"}
    assert all(r.mean_symmetric_geodesic_error is None for r in rows)
    with pytest.raises(DatasetError, match="--dataset"):
        evaluate_results(out, gt="vts")


# ---------------------------------------------------------------------------------------------
# small pieces


def test_pairs_file_format(tmp_path) -> None:
    f = tmp_path / "pairs.txt"
    f.write_text("# header\ncat0\tcat1\n\n  cat1   cat2  # trailing comment\ncat0\tcat1\n")
    assert read_pairs_file(f) == [("cat0", "cat1"), ("cat1", "cat2"), ("cat0", "cat1")]
    f.write_text("cat0 cat1\ncat2\n")
    with pytest.raises(DatasetError, match="line 2"):
        read_pairs_file(f)
    f.write_text("# nothing\n")
    with pytest.raises(DatasetError, match="no pair"):
        read_pairs_file(f)


def test_all_pairs_and_argument_errors(dataset, tmp_path) -> None:
    data, cache = dataset
    assert list(find_meshes(data)) == ["shape0", "shape1", "shape2", "shape3"]
    run = _run(data, tmp_path / "res", cache, pairs=None, all_pairs=True, gt=None)
    assert [(r.source, r.target) for r in run.pairs] == [(a, b) for a, b in (
        ("shape0", "shape1"), ("shape0", "shape2"), ("shape0", "shape3"),
        ("shape1", "shape2"), ("shape1", "shape3"), ("shape2", "shape3"))]
    with pytest.raises(DatasetError, match="--pairs"):
        run_dataset(data, tmp_path / "x", run=RunOptions(progress=False))
    with pytest.raises(DatasetError, match="not found"):
        run_dataset(tmp_path / "nowhere", tmp_path / "x", all_pairs=True)
    with pytest.raises(DatasetError, match="not a shape name"):
        run_dataset(data, tmp_path / "x", pairs=[("../shape0", "shape1")])
    with pytest.raises(DatasetError, match="ground truth"):
        run_dataset(data, tmp_path / "x", all_pairs=True, gt="oracle")
    with pytest.raises(DatasetError, match="tcp://"):
        run_with(data, tmp_path / "x", all_pairs=True, scheduler="localhost", **FAST)
    with pytest.raises(DatasetError, match="jobs must be an integer >= 1"):
        RunOptions(jobs=0)
    with pytest.raises(DatasetError, match="shape must be a ShapeOptions"):
        run_dataset(data, tmp_path / "x", all_pairs=True, shape={"k": 30})


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)
    stale = tmp_path / f".a.h5.tmp-{pid}-0badc0de"
    stale_dir = tmp_path / f".tmp-cache-{pid}-00ff00ff"
    live = tmp_path / f".b.h5.tmp-{os.getppid()}-12345678"  # a running process (our parent)
    own = tmp_path / f".c.csv.tmp-{os.getpid()}-9abcdef0"
    keep = tmp_path / "a.h5"
    for p in (stale, live, own, keep):
        p.write_text("x")
    stale_dir.mkdir()
    (stale_dir / "k.h5").write_text("x")
    assert sorted(remove_stale_temporaries(tmp_path)) == sorted([stale, stale_dir])
    assert live.exists() and own.exists() and keep.exists()
    assert remove_stale_temporaries(tmp_path, include_own=True) == [own]


def test_a_killed_worker_process_is_replaced_and_its_task_retried(tmp_path) -> None:
    from dataset_maker import die_once_task

    from fmap_hier.process_pool import LocalPool

    specs = [{"value": 0, "marker": str(tmp_path / "a")},
             {"value": 1, "marker": str(tmp_path / "b"), "always": True},
             {"value": 2, "marker": str(tmp_path / "c")}]
    (tmp_path / "c").write_text("")  # task 2 never dies (but may share a broken pool)
    pool = LocalPool(2, max_attempts=2)
    try:
        got = dict(pool.map_unordered(die_once_task, specs,
                                      lambda spec, reason: {"failed": reason}))
    finally:
        pool.close()
    assert got[0] == {"value": 0} and got[2] == {"value": 2}
    assert "died 2 times" in got[1]["failed"]


def test_local_pool_without_solo_retries_fails_every_unfinished_task_at_once(tmp_path):
    """``retry_alone=False`` (the shape stage's pool): a broken pool hands every unfinished
    task back through ``fail`` at once instead of rerunning them one by one."""
    from dataset_maker import die_once_task

    from fmap_hier.process_pool import LocalPool

    specs = [{"value": 0, "marker": str(tmp_path / "a"), "always": True},
             {"value": 1, "marker": str(tmp_path / "b"), "always": True}]
    pool = LocalPool(2, retry_alone=False)
    try:
        got = dict(pool.map_unordered(die_once_task, specs,
                                      lambda spec, reason: {"failed": reason}))
    finally:
        pool.close()
    assert set(got) == {0, 1}
    assert all("worker processes stopped" in r["failed"] for r in got.values())
