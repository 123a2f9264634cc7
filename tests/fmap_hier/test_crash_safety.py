"""Crash safety of ``fmap-hier run``: SIGKILL the process at random moments (≥ 10 times, with
and without worker processes), rerun; the final results equal an uninterrupted run bit for bit
and no partial, corrupt or temporary file remains (``scripts/crash_test.py`` does the same on
a real dataset)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

from dataset_maker import FAST, shared_dataset

from fmap_hier.dataset import RunOptions, run_dataset
from fmap_hier.shape import ShapeOptions

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "crash_test.py"


def _crash_module():
    spec = importlib.util.spec_from_file_location("crash_test_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_killed_runs_resume_to_bit_identical_results(tmp_path_factory, tmp_path) -> None:
    crash = _crash_module()
    data, _ = shared_dataset(tmp_path_factory)
    pairs = data / "pairs.txt"
    reference = tmp_path / "reference"
    ref = run_dataset(data, reference, pairs=pairs, gt="vts", shape=ShapeOptions(**FAST),
                      run=RunOptions(jobs=1, progress=False))
    assert ref.counts["ok"] == 6

    out = tmp_path / "crashed"
    options = ["--k", str(FAST["k"]), "--coarse", str(FAST["coarse"]), "--gt", "vts"]
    log: list[str] = []
    report = crash.crash_loop(
        lambda jobs: crash.run_command(data, pairs, out, jobs=jobs, options=options), out,
        kills=10, window=(0.5, 3.5), seed=1, log=log.append)
    assert report.kills >= 10, log
    assert report.orphans == 0 and report.problems == [], report.problems

    final = subprocess.run(crash.run_command(data, pairs, out, jobs=2, options=options),
                           capture_output=True, text=True, cwd=tmp_path)
    assert final.returncode == 0, final.stderr
    assert crash.compare_results(reference, out) == []
    assert len(list((out / "pairs").glob("*.h5"))) == 6
    assert 1 <= len(list((out / "cache").glob("*.h5"))) <= 4  # compared with the reference's
    assert crash.temporaries(out) == []
    assert crash.check_integrity(out) == []
    summary = (out / "summary.csv").read_text().splitlines()
    assert len(summary) == 7 and all(",failed," not in line for line in summary)
