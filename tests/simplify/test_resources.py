"""Tests of :mod:`simplify.resources` and :mod:`simplify.progress`."""

from __future__ import annotations

import numpy as np

from simplify.progress import stage
from simplify.resources import available_memory_mb, peak_memory_mb


def test_peak_memory_grows_with_an_allocation() -> None:
    before = peak_memory_mb()["process"]
    block = np.ones(64 * 2**20 // 8)  # 64 MB, touched
    after = peak_memory_mb()["process"]
    assert before > 10 and after >= before and block.sum() > 0
    assert peak_memory_mb()["children"] >= 0


def test_available_memory_is_read_from_meminfo(tmp_path) -> None:
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24684432 kB\nMemAvailable:    2097152 kB\n")
    assert available_memory_mb(meminfo) == 2048.0
    meminfo.write_text("MemTotal: 1 kB\n")
    assert available_memory_mb(meminfo) is None
    assert available_memory_mb(tmp_path / "missing") is None


def test_a_stage_shows_a_bar_only_when_enabled(capsys) -> None:
    with stage("eigensolve", True):
        pass
    assert "eigensolve" in capsys.readouterr().err
    with stage("eigensolve", False):
        pass
    assert capsys.readouterr().err == ""
