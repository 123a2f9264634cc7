"""Crash test of ``fmap-hier run``: SIGKILL it at random moments, rerun, compare bit for bit.

1. A reference: the dataset run done once without interruption (in this process, ``jobs=1``,
   its own shape cache).
2. ``--kills`` times: start ``fmap-hier run`` as a subprocess (alternately ``--jobs 2`` and
   ``--jobs 1``, its own cache inside the results folder) and SIGKILL its main process after a
   random delay. After each kill: its worker processes must be gone (they die with their
   parent), and every data file present must be complete (each pair file loads, each cache
   file passes its checksum). A run that finishes before its kill must exit 0; then a random
   part of its pair and cache files is deleted so that the next run has work to be killed in.
3. A final uninterrupted run; then the results must equal the reference bit for bit (every
   dataset of every pair file and every cache file) and no temporary file may remain.

    python scripts/crash_test.py                          # TOSCA-5K, 6 pairs, 10 kills
    python scripts/crash_test.py --kills 20 --pairs 12 --window 2 30
    python scripts/crash_test.py --data /path/to/tosca_5k --coarse 600 --k 100

``--data`` defaults to ``../shared/data/tosca_5k`` (the first ``--pairs`` lines of its
``test_pairs.txt``); without it, a generated dataset (the tests' small meshes).
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "tosca_5k"


@dataclass
class CrashReport:
    """What :func:`crash_loop` did."""

    kills: int = 0
    completed: int = 0
    kill_delays: list[float] = field(default_factory=list)
    orphans: int = 0
    problems: list[str] = field(default_factory=list)
    seconds: float = 0.0


def run_command(dataset: Path, pairs_file: Path, out: Path, *, jobs: int,
                options: list[str]) -> list[str]:
    """The ``fmap-hier run`` command line of the crash test."""
    return [sys.executable, "-m", "fmap_hier", "run", str(dataset), "--pairs", str(pairs_file),
            "-o", str(out), "--jobs", str(jobs), "--quiet", *options]


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover
        return True
    return True


def check_integrity(out: Path) -> list[str]:
    """Problems with the data files of a results folder: every pair file must load, every
    cache file must pass its checksum (temporary files are not data and are ignored)."""
    import warnings

    from fmap_hier.cache import load_shape
    from fmap_hier.correspondence import Correspondence
    from simplify.errors import StorageError

    problems = []
    for path in sorted((out / "pairs").glob("*.h5")) if (out / "pairs").is_dir() else []:
        if path.name.startswith("."):
            continue
        try:
            Correspondence.load(path)
        except StorageError as exc:
            problems.append(f"corrupt pair file {path.name}: {exc}")
    cache = out / "cache"
    for path in sorted(cache.glob("*.h5")) if cache.is_dir() else []:
        if path.name.startswith("."):
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ok = load_shape(cache, path.stem) is not None
        if not ok:
            problems.append(f"corrupt cache file {path.name}: "
                            + "; ".join(str(w.message) for w in caught))
    return problems


def temporaries(folder: Path) -> list[Path]:
    """Temporary files or folders anywhere under ``folder``."""
    return [p for p in folder.rglob("*") if ".tmp" in p.name]


def _make_work(out: Path, rng: random.Random) -> None:
    """Delete a random part of the pair and cache files (so the next run has work again)."""
    files = sorted((out / "pairs").glob("*.h5")) + sorted((out / "cache").glob("*.h5"))
    for path in files:
        if rng.random() < 0.5:
            path.unlink()


def crash_loop(command, out: Path, *, kills: int = 10, window: tuple[float, float] = (0.6, 4.5),
               jobs_cycle: tuple[int, ...] = (2, 1), seed: int = 0,
               max_attempts: int | None = None, log=None) -> CrashReport:
    """Kill ``command(jobs)`` (a ``fmap-hier run`` command line) ``kills`` times at random
    delays in ``window`` seconds, checking the results folder ``out`` after each attempt."""
    rng = random.Random(seed)
    report = CrashReport()
    t_start = time.perf_counter()
    attempt = 0
    max_attempts = max_attempts or 4 * kills
    while report.kills < kills and attempt < max_attempts:
        jobs = jobs_cycle[attempt % len(jobs_cycle)]
        attempt += 1
        delay = rng.uniform(*window)
        with tempfile.TemporaryFile() as err:
            # (cwd outside the checkout: `python -m` imports from the working folder first)
            proc = subprocess.Popen(command(jobs), stdout=subprocess.DEVNULL, stderr=err,
                                    start_new_session=True, cwd=out.parent)
            try:
                rc = proc.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                report.kills += 1
                report.kill_delays.append(delay)
                what = f"killed after {delay:.2f} s (jobs {jobs})"
                deadline = time.monotonic() + 15.0
                while _group_alive(proc.pid) and time.monotonic() < deadline:
                    time.sleep(0.05)
                if _group_alive(proc.pid):
                    report.orphans += 1
                    report.problems.append(f"attempt {attempt}: worker processes outlived "
                                           "their killed parent")
                    os.killpg(proc.pid, signal.SIGKILL)
            else:
                err.seek(0)
                message = err.read().decode(errors="replace").strip()[-2000:]
                what = f"finished (rc {rc}, jobs {jobs}) before the kill at {delay:.2f} s"
                report.completed += 1
                if rc != 0:
                    report.problems.append(f"attempt {attempt}: exit status {rc}: {message}")
                _make_work(out, rng)
        problems = check_integrity(out)
        report.problems += [f"attempt {attempt}: {p}" for p in problems]
        if log is not None:
            log(f"attempt {attempt:2d}: {what}; {len(problems)} problem(s)")
    report.seconds = time.perf_counter() - t_start
    return report


def compare_results(reference: Path, out: Path) -> list[str]:
    """Differences between two results folders' pair and cache files (datasets, bit for bit;
    ``out`` may lack cache files that ``reference`` has)."""
    import h5py
    import numpy as np

    def arrays(path: Path) -> dict[str, np.ndarray]:
        found: dict[str, np.ndarray] = {}
        with h5py.File(path, "r") as fh:
            fh.visititems(lambda name, obj: found.__setitem__(name, obj[()])
                          if isinstance(obj, h5py.Dataset) else None)
        return found

    problems = []
    for sub in ("pairs", "cache"):
        a = sorted(p.name for p in (reference / sub).glob("*.h5") if not p.name.startswith("."))
        b = sorted(p.name for p in (out / sub).glob("*.h5") if not p.name.startswith("."))
        # every pair must be there; a cache file may be missing (a shape none of the pairs
        # left to do needed), but one that is there must be the reference's
        extra = sorted(set(b) - set(a)) if sub == "cache" else sorted(set(a) ^ set(b))
        if extra:
            problems.append(f"{sub}/: files differ: {extra}")
        for name in sorted(set(a) & set(b)):
            x, y = arrays(reference / sub / name), arrays(out / sub / name)
            if sorted(x) != sorted(y):
                problems.append(f"{sub}/{name}: datasets differ")
                continue
            for key in x:
                if x[key].dtype != y[key].dtype or x[key].tobytes() != y[key].tobytes():
                    problems.append(f"{sub}/{name}: {key} differs")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="dataset folder with a test_pairs.txt (default: %(default)s)")
    parser.add_argument("--pairs", type=int, default=6, help="first N pairs (default: 6)")
    parser.add_argument("--kills", type=int, default=10, help="SIGKILLs (default: 10)")
    parser.add_argument("--window", type=float, nargs=2, default=None, metavar=("MIN", "MAX"),
                        help="kill delay range in seconds (default: 0.6 s to 1.2 x the "
                             "uninterrupted run's time)")
    parser.add_argument("--k", type=int, default=None, help="eigenpairs (default: 100, or 30 "
                                                            "on the generated dataset)")
    parser.add_argument("--coarse", type=int, default=None,
                        help="proxy size (default: 600, or 150 on the generated dataset)")
    parser.add_argument("--gt", choices=("identity", "vts"), default="vts")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, default=None,
                        help="work in this folder and keep it (default: a temporary folder)")
    args = parser.parse_args(argv)

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    from fmap_hier.dataset import RunOptions, read_pairs_file, run_dataset
    from fmap_hier.shape import ShapeOptions

    work = args.keep or Path(tempfile.mkdtemp(prefix="fmap-hier-crash-"))
    work.mkdir(parents=True, exist_ok=True)
    data = args.data
    if (data / "test_pairs.txt").is_file():
        pairs = read_pairs_file(data / "test_pairs.txt")[:args.pairs]
        k, coarse = args.k or 100, args.coarse or 600
        label = f"{data} ({len(pairs)} pairs of test_pairs.txt)"
    else:
        sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests" / "helpers")]
        from dataset_maker import make_dataset

        data = work / "data"
        make_dataset(data)
        pairs = read_pairs_file(data / "pairs.txt")[:args.pairs]
        k, coarse = args.k or 30, args.coarse or 150
        label = f"generated ({len(pairs)} pairs; {args.data} not found)"
    pairs_file = work / "pairs.txt"
    pairs_file.write_text("".join(f"{a}\t{b}\n" for a, b in pairs))
    options = ["--k", str(k), "--coarse", str(coarse), "--gt", args.gt]
    print(f"dataset: {label}; k {k}, coarse {coarse}, {args.kills} kills")

    t0 = time.perf_counter()
    ref = run_dataset(data, work / "reference", pairs=pairs_file, gt=args.gt,
                      shape=ShapeOptions(k=k, coarse=coarse),
                      run=RunOptions(jobs=1, progress=False))
    t_ref = time.perf_counter() - t0
    print(f"reference run: {t_ref:.1f} s, {ref.counts}")
    window = tuple(args.window) if args.window else (0.6, 1.2 * t_ref + 2.0)
    out = work / "crashed"
    shutil.rmtree(out, ignore_errors=True)
    report = crash_loop(lambda jobs: run_command(data, pairs_file, out, jobs=jobs,
                                                 options=options),
                        out, kills=args.kills, window=window, seed=args.seed, log=print)
    final = subprocess.run(run_command(data, pairs_file, out, jobs=2, options=options),
                           capture_output=True, text=True, cwd=out.parent)
    problems = list(report.problems)
    if final.returncode != 0:
        problems.append(f"final run: exit status {final.returncode}: {final.stderr[-2000:]}")
    problems += compare_results(work / "reference", out)
    problems += [f"temporary file left: {p}" for p in temporaries(out)]
    print(f"{report.kills} kills (delays {min(report.kill_delays, default=0):.2f}–"
          f"{max(report.kill_delays, default=0):.2f} s), {report.completed} runs finished "
          f"before their kill, {report.orphans} orphaned workers, {report.seconds:.1f} s")
    n_files = len(list((out / "pairs").glob("*.h5"))) + len(list((out / "cache").glob("*.h5")))
    if problems:
        print("FAILED:\n  " + "\n  ".join(problems))
        return 1
    print(f"OK: {n_files} files equal the uninterrupted run bit for bit; no partial, corrupt "
          "or temporary file")
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
