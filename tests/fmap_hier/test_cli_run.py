"""Tests of ``fmap-hier run`` and ``fmap-hier eval`` (in process, through :func:`main`)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from dataset_maker import FAST, shared_dataset, write_broken_mesh

from fmap_hier.cli import main

FAST_ARGS = ["--k", str(FAST["k"]), "--coarse", str(FAST["coarse"])]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> tuple[Path, Path]:
    return shared_dataset(tmp_path_factory)


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def _run_args(data: Path, out: Path, cache: Path, *extra) -> list:
    return ["run", data, "--pairs", data / "pairs.txt", "-o", out, "--jobs", "1",
            "--cache-dir", cache, "--quiet", *FAST_ARGS, *extra]


def test_run_prints_a_summary_then_resumes(dataset, tmp_path, capsys) -> None:
    data, cache = dataset
    out = tmp_path / "res"
    rc, text, err = _cli(_run_args(data, out, cache, "--gt", "vts"), capsys)
    assert rc == 0, err
    assert "6: 6 done, 0 skipped (existing), 0 failed" in text
    assert "mean error" in text and "flipped" in text and "per pair (mean)" in text
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and {r["status"] for r in rows} == {"ok"}
    # measured 0, 0.0066, 0.0130, 0, 0, 0.0134 (2026-12-18); bound 1.5× the worst
    assert all(float(r["mean_geodesic_error"]) < 0.02 for r in rows)
    assert all((out / r["result_file"]).is_file() for r in rows)
    assert err == ""  # --quiet: no progress bar

    rc, text, _ = _cli(_run_args(data, out, cache, "--gt", "vts", "--json"), capsys)
    summary = json.loads(text)
    assert rc == 0 and summary["counts"] == {"ok": 0, "skipped-existing": 6, "failed": 0}
    assert summary["mean_geodesic_error"] == pytest.approx(
        sum(float(r["mean_geodesic_error"]) for r in rows) / 6)
    assert summary == json.loads((out / "summary.json").read_text())
    # A pair-stage option reaches the pairs: a changed option redoes them, and is recorded.
    rc, text, _ = _cli(_run_args(data, out, cache, "--gt", "vts", "--json", "--init", "proxy"),
                       capsys)
    summary = json.loads(text)
    assert rc == 0 and summary["counts"]["ok"] == 6
    assert summary["parameters"]["pair"]["init"] == "proxy"


def test_run_reports_the_collection_stage_and_turns_it_off(dataset, tmp_path, capsys) -> None:
    data, cache = dataset
    rc, text, err = _cli(_run_args(data, tmp_path / "on", cache), capsys)
    assert rc == 0, err
    assert "collection   6 pair(s) checked against the others' maps" in text
    rc, text, err = _cli(_run_args(data, tmp_path / "off", cache, "--no-collection",
                                   "--json"), capsys)
    summary = json.loads(text)
    assert rc == 0 and summary["parameters"]["collection"] is False
    assert summary["n_replaced"] == 0 and "collection" not in summary["stage_seconds"]
    assert {p["collection"] for p in summary["pairs"]} == {""}


def test_run_completes_a_sparse_pairs_file_for_the_vote(dataset, tmp_path, capsys) -> None:
    data, cache = dataset
    star = tmp_path / "star.txt"
    star.write_text("shape0 shape1\nshape0 shape2\nshape0 shape3\n")
    argv = ["run", data, "--pairs", star, "--jobs", "1", "--cache-dir", cache, "--quiet",
            *FAST_ARGS]
    rc, text, err = _cli([*argv, "-o", tmp_path / "on"], capsys)
    assert rc == 0, err
    assert "collection   3 pair(s) checked" in text
    assert "with 3 extra pair(s) matched for the vote" in text
    assert len(list((tmp_path / "on" / "collection").glob("*.h5"))) == 3
    rc, text, err = _cli([*argv, "-o", tmp_path / "off", "--collection-intermediates", "0",
                          "--json"], capsys)
    summary = json.loads(text)
    assert rc == 0 and summary["parameters"]["intermediates"] == 0
    assert summary["completion_pairs"] == [] and {p["collection"] for p in summary["pairs"]} == {""}
    rc, _, err = _cli([*argv, "-o", tmp_path / "bad", "--collection-intermediates", "9"], capsys)
    assert rc == 2 and "--collection-intermediates: invalid choice: 9" in err


def test_run_with_a_bad_mesh_exits_1_and_names_it(dataset, tmp_path, capsys) -> None:
    data, cache = dataset
    bad = tmp_path / "data"
    shutil.copytree(data, bad)
    write_broken_mesh(bad / "broken.off")
    rc, text, err = _cli(["run", bad, "--all-pairs", "-o", tmp_path / "res", "--jobs", "1",
                          "--cache-dir", cache, "--quiet", *FAST_ARGS], capsys)
    assert rc == 1
    assert "10: 6 done, 0 skipped (existing), 4 failed" in text
    assert err.count("failed") == 4 and "broken" in err and "MeshError" in err


def test_run_usage_and_input_errors(dataset, tmp_path, capsys) -> None:
    data, _ = dataset
    rc, _, err = _cli(["run", data, "--pairs", data / "pairs.txt", "--all-pairs", "-o",
                       tmp_path / "r"], capsys)
    assert rc == 2 and "not allowed with" in err
    rc, _, err = _cli(["run", data, "-o", tmp_path / "r"], capsys)
    assert rc == 2 and "--pairs" in err
    rc, _, err = _cli(["run", tmp_path / "nowhere", "--all-pairs", "-o", tmp_path / "r"],
                      capsys)
    assert rc == 2 and err.startswith("fmap-hier: error: dataset folder not found")
    bad_pairs = tmp_path / "pairs.txt"
    bad_pairs.write_text("shape0 shape1 shape2\n")
    rc, _, err = _cli(["run", data, "--pairs", bad_pairs, "-o", tmp_path / "r"], capsys)
    assert rc == 2 and "line 1" in err and "two shape names" in err
    rc, _, err = _cli(["run", data, "--all-pairs", "-o", tmp_path / "r", "--k", "30",
                       "--coarse", "20"], capsys)
    assert rc == 2 and "cannot hold k = 30" in err


def test_eval_reports_evaluates_and_draws(dataset, tmp_path, capsys) -> None:
    data, cache = dataset
    out = tmp_path / "res"
    assert _cli(_run_args(data, out, cache), capsys)[0] == 0  # no ground truth
    rc, text, _ = _cli(["eval", out, "--json"], capsys)
    report = json.loads(text)
    assert rc == 0 and report["n_evaluated"] == 0 and report["n_pairs"] == 6
    assert {p["status"] for p in report["pairs"]} == {"not-evaluated"}

    curve = tmp_path / "curve.png"
    rc, text, _ = _cli(["eval", out, "--gt", "vts", "--dataset", data, "-o", curve, "--quiet",
                        "--json"], capsys)
    report = json.loads(text)
    assert rc == 0 and report["n_evaluated"] == 6
    assert {p["status"] for p in report["pairs"]} == {"evaluated"}
    # measured 0.00550 both (2026-12-18); bound 1.5× that
    assert 0 < report["mean_symmetric_geodesic_error"] <= report["mean_geodesic_error"] < 0.0083
    assert curve.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from matplotlib.image import imread

    assert imread(curve).shape[:2] == (540, 720)

    rc, text, _ = _cli(["eval", out], capsys)  # now stored: a plain report
    assert rc == 0 and "mean error" in text and text.count(" ok") == 6
    assert f"{report['mean_geodesic_error']:.4f}" in text

    rc, _, err = _cli(["eval", out, "--gt", "vts"], capsys)
    assert rc == 2 and "--dataset" in err
    rc, _, err = _cli(["eval", tmp_path], capsys)
    assert rc == 2 and "no pairs/ folder" in err
