"""Large pairs end to end (issue 19): time, peak memory and error of ``fmap-hier match``.

Reads a folder made by ``scripts/make_large_pair.py`` (``pairs.txt``, the meshes and their
``corres/*.vts`` truth). For every pair, each run is a fresh ``fmap-hier match`` process (so
its peak memory is its own: the ``peak_memory_mb`` of its ``--json``, the larger of the
process and its largest shape worker); "wall" is the command's time without the evaluation
against the truth (reported apart: geodesics from every truth point on the fine mesh):

* hierarchy from scratch (an empty shape cache), then again with both shapes cached;
* direct matching (``--coarse 0``) from scratch, where the pair has at most ``--direct-max``
  vertices per shape (above it, said so in the table instead of run).

The error ratio column compares each error with the hierarchy's on the smallest pair of the
folder (level 0: the same shapes at full resolution).

    python scripts/make_large_pair.py /tmp/large --levels 0 1 2
    python scripts/bench_large.py /tmp/large --markdown
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import read_pairs, table  # noqa: E402

from simplify.mesh_io import read_mesh  # noqa: E402


def match(folder: Path, source: str, target: str, cache: Path, extra: list[str],
          timeout: float, out: Path, evaluate: bool = True) -> dict:
    """One ``fmap-hier match`` run writing ``out``; its ``--json`` summary plus the wall time
    seen here. ``evaluate``: pass the truth (``--gt``) so that the command measures the
    error."""
    gt = f"{folder / 'corres' / f'{source}.vts'},{folder / 'corres' / f'{target}.vts'}"
    cmd = [sys.executable, "-m", "fmap_hier", "match", str(folder / f"{source}.off"),
           str(folder / f"{target}.off"), "-o", str(out), "--cache-dir", str(cache),
           *(["--gt", gt] if evaluate else []), "--json", *extra]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"failed": f"timed out after {timeout:.0f} s"}
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"failed": (proc.stderr.strip().splitlines() or ["no message"])[-1]}
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    summary["wall"] = wall
    return summary


def _same_point_map(a: Path, b: Path) -> bool:
    import h5py
    import numpy as np

    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        return bool(np.array_equal(fa["p2p"][()], fb["p2p"][()]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="a folder of scripts/make_large_pair.py")
    p.add_argument("--direct-max", type=int, default=120_000,
                   help="run direct matching up to this many vertices (default: %(default)s)")
    p.add_argument("--timeout", type=float, default=3600.0, help="per run, seconds")
    p.add_argument("--work", type=Path, help="folder for caches and outputs (default: a "
                                             "temporary one, deleted)")
    p.add_argument("--evaluate-cached", action="store_true",
                   help="measure the error of the cached run too (by default it is run "
                        "without the truth and its point map compared with the scratch "
                        "run's: the evaluation costs minutes above 200K vertices)")
    p.add_argument("--json", type=Path, help="write every run's summary to this file")
    p.add_argument("--markdown", action="store_true")
    args = p.parse_args(argv)

    pairs = read_pairs(args.folder / "pairs.txt")
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_large-"))
    rows, records, reference = [], [], None
    try:
        for source, target in pairs:
            n = max(read_mesh(args.folder / f"{name}.off", validate=False)[0].shape[0]
                    for name in (source, target))
            runs = [("hierarchy, scratch", "h", []), ("hierarchy, cached", "h", []),
                    ("direct, scratch", "d", ["--coarse", "0"])]
            scratch_error = None
            for label, kind, extra in runs:
                if kind == "d" and n > args.direct_max:
                    rows.append([f"{n:,}", label, "not run", "-", "-", "-", "-", "-",
                                 f"n > --direct-max {args.direct_max:,}"])
                    continue
                cache = work / f"{source}-{kind}" / "cache"
                if label.endswith("scratch") and cache.exists():
                    shutil.rmtree(cache)
                cache.mkdir(parents=True, exist_ok=True)
                print(f"{source} -> {target} ({n:,}): {label} ...", file=sys.stderr, flush=True)
                cached = label.endswith("cached")
                out = cache.parent / f"{source}__{target}{'.cached' if cached else ''}.h5"
                evaluate = not cached or args.evaluate_cached
                rec = match(args.folder, source, target, cache, extra, args.timeout, out,
                            evaluate)
                note = ""
                if not evaluate and "failed" not in rec:
                    same = _same_point_map(out, cache.parent / f"{source}__{target}.h5")
                    rec["same_map_as_scratch"] = same
                    if same and scratch_error is not None:
                        rec["mean_geodesic_error"] = scratch_error
                        note = "error: the scratch run's (identical point map)"
                    else:
                        note = "not evaluated; its point map differs from the scratch run's"
                records.append({"source": source, "target": target, "n": n, "run": label, **rec})
                if "failed" in rec:
                    rows.append([f"{n:,}", label, "failed", "-", "-", "-", "-", "-",
                                 rec["failed"]])
                    continue
                if "mean_geodesic_error" not in rec:
                    rows.append([f"{n:,}", label, f"{rec['wall']:.1f}", "-", "-", "-", "-",
                                 "-", note])
                    continue
                err = rec["mean_geodesic_error"]
                if label == "hierarchy, scratch":
                    scratch_error = err
                if reference is None and kind == "h":
                    reference = err
                mem = rec.get("peak_memory_mb", {})
                peak = max(mem.get("process", 0.0), mem.get("children", 0.0))
                stages = sorted(((k, v) for k, v in rec["timings"].items()
                                 if k not in ("total", "evaluate")),
                                key=lambda kv: -kv[1])[:3]
                evaluate = rec["timings"].get("evaluate", 0.0)
                rows.append([f"{n:,}", label, f"{rec['wall'] - evaluate:.1f}",
                             f"{evaluate:.1f}", f"{err:.4f}",
                             f"{err / reference:.2f}" if reference else "-", f"{peak:,.0f}",
                             ", ".join(f"{k} {v:.1f}" for k, v in stages), note])
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    header = ["n", "run", "wall (s)", "evaluation (s)", "error", "vs smallest", "peak MB",
              "largest stages (s)", "note"]
    print(table(rows, header, args.markdown))
    if args.json:
        args.json.write_text(json.dumps(records, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
