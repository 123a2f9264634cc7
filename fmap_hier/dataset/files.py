"""The results folder on disk: stale temporaries, whether a pair file is current, the row of an
existing file."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

from fmap_hier.correspondence import read_parameters
from fmap_hier.dataset.results import PairRow, orientation_fields
from fmap_hier.storage import attr_text

_TEMP_FILE = re.compile(r"^\..+\.tmp-(\d+)-[0-9a-f]+$")


_TEMP_DIR = re.compile(r"^\.tmp-cache-(\d+)-[0-9a-f]+$")


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # somebody else's live process
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike[str], *,
                             include_own: bool = False) -> list[Path]:
    """Delete the temporary files (``.<name>.tmp-<pid>-<hex>``, left by an atomic write that
    was killed) and temporary cache folders (``.tmp-cache-<pid>-<hex>``) in ``folder`` whose
    process is no longer running on this machine; returns what was deleted.

    ``include_own``: also those of the calling process (when it is not writing any more).
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    me = os.getpid()
    for entry in folder.iterdir():
        m = _TEMP_FILE.match(entry.name) or _TEMP_DIR.match(entry.name)
        if m is None:
            continue
        pid = int(m.group(1))
        if (pid == me and not include_own) or (pid != me and _pid_alive(pid)):
            continue
        try:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
        except FileNotFoundError:
            pass
    return removed


def _is_current(path: Path, expected: dict[str, Any], source_hash: str, target_hash: str,
                gt_tag: str | None, collection: bool) -> bool:
    """Whether the pair file ``path`` holds the result of these parameters and meshes (and an
    evaluation against ``gt_tag`` when one is asked for); a map the collection stage put there
    counts only for a run with that stage."""
    found = read_parameters(path)
    if found is None:
        return False
    params = dict(found["parameters"])
    stored_gt = params.pop("ground_truth", None)
    if params.pop("collection", False) and not collection:
        return False
    if params != expected or found["source_hash"] != source_hash \
            or found["target_hash"] != target_hash:
        return False
    return gt_tag is None or stored_gt == gt_tag


def _existing_row(path: Path, source: str, target: str, results_dir: Path) -> PairRow:
    import h5py

    with h5py.File(path, "r") as fh:
        a = fh.attrs

        def num(key: str) -> float | None:
            return float(a[key]) if key in a else None

        seconds = (num("timing_total") or 0.0) + (num("timing_evaluate") or 0.0)
        return PairRow(source=source, target=target, status="skipped-existing",
                       mean_geodesic_error=num("mean_geodesic_error"),
                       mean_symmetric_geodesic_error=num("mean_symmetric_geodesic_error"),
                       **orientation_fields(
                           json.loads(attr_text(a["orientation"])) if "orientation" in a
                           else None),
                       collection="replaced" if "collection" in a else "", seconds=seconds,
                       n_source=int(a["n_source"]), n_target=int(a["n_target"]),
                       result_file=str(path.relative_to(results_dir)))
