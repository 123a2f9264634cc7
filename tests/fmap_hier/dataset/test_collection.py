"""Tests of a dataset run's collection stage (:mod:`fmap_hier.dataset.collection`): a pair
file whose map is mirrored is outvoted by the run's other maps, replaced by the refined
composition (evaluated, recorded, atomically), and a run without the stage redoes it."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from dataset_maker import FAST, run_with

from fmap_hier.correspondence import Correspondence
from fmap_hier.dataset import DatasetError
from simplify.mesh_io import read_mesh

VICTIM = "shape0__shape2.h5"


def _run(data: Path, out: Path, cache: Path, **kw):
    return run_with(data, out, pairs=data / "pairs.txt", gt="vts", jobs=1, cache_dir=cache,
                    progress=False, **{**FAST, **kw})


def _mirror(V: np.ndarray) -> np.ndarray:
    """The generated shapes' exact x -> -x symmetry as a vertex map."""
    reflected = V * np.array([-1.0, 1.0, 1.0])
    return ((reflected[:, None, :] - V[None, :, :]) ** 2).sum(-1).argmin(axis=1)


def test_every_pair_is_voted_on_and_good_maps_are_kept(reference) -> None:
    out, run = reference
    # 4 shapes, all pairs: each pair has the 2 other shapes as intermediates
    assert {r.collection for r in run.pairs} <= {"kept", "replaced"}
    assert all(r.mean_geodesic_error < 0.02 for r in run.pairs)
    assert "collection" in run.stage_seconds
    summary = json.loads(run.summary_json.read_text())
    assert summary["parameters"]["collection"] is True
    assert summary["n_replaced"] == sum(r.collection == "replaced" for r in run.pairs)
    assert all(p["collection"] in ("kept", "replaced") for p in summary["pairs"])


def test_a_mirrored_pair_file_is_replaced_and_a_run_without_the_stage_redoes_it(
        reference, dataset, tmp_path) -> None:
    data, cache = dataset
    out = tmp_path / "res"
    shutil.copytree(reference[0], out)
    victim = out / "pairs" / VICTIM
    corr = Correspondence.load(victim)
    V0 = np.asarray(read_mesh(data / "shape0.off")[0])
    flipped = _mirror(V0)[corr.p2p]
    replace(corr, p2p=flipped).save(victim)  # still "current": same parameters and meshes
    others = {p.name: p.stat().st_mtime_ns for p in (out / "pairs").glob("*.h5")
              if p.name != VICTIM}

    run = _run(data, out, cache)
    row = next(r for r in run.pairs if f"{r.source}__{r.target}.h5" == VICTIM)
    assert row.status == "ok" and row.collection == "replaced"
    assert row.mean_geodesic_error < 0.02  # the mirrored map had ~ the symmetric distance
    repaired = Correspondence.load(victim)
    assert repaired.collection["replaced"] is True
    assert repaired.collection["via"] in ("shape1", "shape3")
    assert repaired.collection["consensus_after"] < repaired.collection["consensus_before"]
    assert repaired.parameters["collection"] is True
    assert repaired.evaluation.mean_geodesic_error == pytest.approx(row.mean_geodesic_error)
    # (measured: 88 % of the vertices map where the unflipped map sent them, 2026-12-18)
    assert np.mean(repaired.p2p == corr.p2p) > 0.8 > 0.2 > np.mean(repaired.p2p == flipped)
    assert {p.name: p.stat().st_mtime_ns for p in (out / "pairs").glob("*.h5")
            if p.name != VICTIM} == others
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]

    # a rerun keeps the repaired file; a run without the stage does not accept it
    again = _run(data, out, cache)
    assert again.counts["skipped-existing"] == len(again.pairs)
    off = _run(data, out, cache, collection=False)
    redone = {f"{r.source}__{r.target}.h5" for r in off.pairs if r.status == "ok"}
    assert redone == {VICTIM} | {r.result_file[len("pairs/"):] for r in reference[1].pairs
                                 if r.collection == "replaced"}
    assert {r.collection for r in off.pairs} <= {"", "replaced"}
    assert Correspondence.load(victim).collection is None
    assert "collection" not in off.stage_seconds


def test_collection_must_be_a_bool(dataset, tmp_path) -> None:
    data, cache = dataset
    with pytest.raises(DatasetError, match="collection must be True or False"):
        _run(data, tmp_path / "x", cache, collection="yes")


STAR = [("shape0", "shape1"), ("shape0", "shape2"), ("shape0", "shape3")]


def _star_folder(reference, data: Path, out: Path) -> np.ndarray:
    """A results folder with the reference's three pairs of shape0 (a star: no pair has an
    intermediate), shape0 -> shape2 mirrored; returns the mirrored map."""
    (out / "pairs").mkdir(parents=True)
    for a, b in STAR:
        shutil.copy(reference[0] / "pairs" / f"{a}__{b}.h5", out / "pairs")
    victim = out / "pairs" / VICTIM
    corr = Correspondence.load(victim)
    flipped = _mirror(np.asarray(read_mesh(data / "shape0.off")[0]))[corr.p2p]
    replace(corr, p2p=flipped, collection=None,
            parameters={k: v for k, v in corr.parameters.items() if k != "collection"}
            ).save(victim)
    return flipped


def test_a_sparse_pairs_list_is_completed_for_the_vote(reference, dataset, tmp_path) -> None:
    data, cache = dataset
    out = tmp_path / "star"
    flipped = _star_folder(reference, data, out)
    run = run_with(data, out, pairs=STAR, gt="vts", jobs=1, cache_dir=cache, progress=False,
                   **FAST)
    # (0,1) takes shapes 2 and 3 through (1,2) and (1,3); (0,2) then has 1 and takes 3
    assert run.completion_pairs == [("shape1", "shape2"), ("shape1", "shape3"),
                                    ("shape2", "shape3")]
    extra = sorted(p.name for p in (out / "collection").glob("*.h5"))
    assert extra == ["shape1__shape2.h5", "shape1__shape3.h5", "shape2__shape3.h5"]
    assert Correspondence.load(out / "collection" / extra[0]).evaluation is None
    assert [(r.source, r.target) for r in run.pairs] == STAR  # the summary lists the pairs asked
    row = run.pairs[1]
    assert row.collection == "replaced" and row.mean_geodesic_error < 0.02
    assert np.mean(Correspondence.load(out / "pairs" / VICTIM).p2p == flipped) < 0.2
    summary = json.loads(run.summary_json.read_text())
    assert summary["completion_pairs"] == [list(p) for p in run.completion_pairs]
    assert summary["parameters"]["intermediates"] == 2

    # a rerun reuses the extra pairs' files
    stamps = {name: (out / "collection" / name).stat().st_mtime_ns for name in extra}
    again = run_with(data, out, pairs=STAR, gt="vts", jobs=1, cache_dir=cache, progress=False,
                     **FAST)
    assert again.completion_pairs == run.completion_pairs
    assert {name: (out / "collection" / name).stat().st_mtime_ns for name in extra} == stamps
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_without_completion_a_sparse_list_is_not_voted_on(reference, dataset, tmp_path) -> None:
    data, cache = dataset
    out = tmp_path / "star0"
    flipped = _star_folder(reference, data, out)
    run = run_with(data, out, pairs=STAR, gt="vts", jobs=1, cache_dir=cache, progress=False,
                   intermediates=0, **FAST)
    assert run.completion_pairs == [] and not (out / "collection").exists()
    assert [r.collection for r in run.pairs] == ["", "", ""]
    assert np.array_equal(Correspondence.load(out / "pairs" / VICTIM).p2p, flipped)


@pytest.mark.parametrize("value", [-1, 9, 1.5, True])
def test_intermediates_must_be_a_count_up_to_eight(dataset, tmp_path, value) -> None:
    data, cache = dataset
    with pytest.raises(DatasetError, match="intermediates must be an integer in"):
        _run(data, tmp_path / "x", cache, intermediates=value)


def test_a_pair_file_says_whether_its_pair_was_non_isometric(reference, tmp_path) -> None:
    import h5py

    from fmap_hier.dataset.collection import _read_pair

    path = tmp_path / VICTIM
    shutil.copy(reference[0] / "pairs" / VICTIM, path)
    p2p, flag = _read_pair(path)
    assert not flag  # the generated shapes are near-isometric
    assert np.array_equal(p2p, Correspondence.load(path).p2p)
    with h5py.File(path, "r+") as fh:
        record = json.loads(fh.attrs["isometry"])
        fh.attrs["isometry"] = json.dumps({**record, "kind": "non-isometric"})
    assert _read_pair(path)[1]
    assert _read_pair(tmp_path / "missing.h5") is None
