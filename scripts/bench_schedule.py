#!/usr/bin/env python
"""Compare collapse schedules of the spectral simplifier (:mod:`simplify.schedule`).

A schedule is a comma-separated list of phases ``COST:RADIUS:UNTIL`` run on one
:class:`simplify.engine.CollapseEngine` that carries the input's K eigenvectors through every
phase (``CollapseEngine.set_phase``); the last phase must end at the target. ``auto`` is the
default schedule of :func:`simplify.collapse_schedule` for each mesh. For every mesh and
schedule the table gives the reduction time (engine construction included, the fine eigensolve
excluded: it is the same for all) and the spectral quality ‖C‖_L, ‖C‖_D of
C = Φ̃ᵀ M̃ P Φ against the coarse mesh's own eigenpairs (:mod:`simplify.report`), and the
ratio of each to the first schedule's (measured in the same process). One BLAS thread; the
default mass term (w = 1).

Examples::

    python scripts/bench_schedule.py ../shared/data/tosca_fullres/cat0.off
    python scripts/bench_schedule.py a.off b.off --schedules single auto \\
        qem:1:3000,spectral:2:600 --markdown
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

from _report import table
from threadpoolctl import threadpool_limits

from fmap_hier.demo import example_mesh_path
from simplify import read_mesh, spectral_report
from simplify.api import DEFAULT_MASS_WEIGHT, MASS_WEIGHT_SCALE, _coarse_spectrum
from simplify.eigen import laplacian_eigenpairs
from simplify.engine import CollapseEngine
from simplify.operators import laplacian_operators, normalize_area
from simplify.schedule import CollapsePhase, collapse_schedule

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MESHES = (REPO.parent / "shared" / "data" / "tosca_fullres" / "cat0.off",)


def parse_schedule(spec: str, n: int, target: int, k: int) -> tuple[CollapsePhase, ...]:
    if spec in ("auto", "single"):
        return collapse_schedule(n, target, k, schedule=spec)
    phases = []
    for part in spec.split(","):
        cost, radius, until = part.split(":")
        if int(until) < n:
            phases.append(CollapsePhase(cost, int(radius), int(until)))
    if not phases or phases[-1].until != target:
        raise SystemExit(f"schedule {spec!r} must end at the target ({target})")
    return tuple(phases)


def reduce(V, F, basis, phases, k: int):
    """Seconds of one reduction with the given phases, and its output (``EngineOutput``)."""
    t0 = time.perf_counter()
    engine = CollapseEngine(V, F, cost="spectral", basis=basis,
                            mass_weight=MASS_WEIGHT_SCALE * k * DEFAULT_MASS_WEIGHT)
    for phase in phases:
        engine.set_phase(phase.cost, eager_radius=phase.eager_radius)
        engine.run(phase.until)
    out = engine.output(True)
    return time.perf_counter() - t0, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("meshes", nargs="*", type=Path, help=f"default {DEFAULT_MESHES[0]}")
    ap.add_argument("--schedules", nargs="+", default=["single", "auto"],
                    help="'auto', 'single' or COST:RADIUS:UNTIL,... (default: single auto)")
    ap.add_argument("--vertices", type=int, default=600, help="target (default 600)")
    ap.add_argument("--k", type=int, default=100, help="eigenpairs K (default 100)")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    paths = [p for p in (args.meshes or DEFAULT_MESHES) if p.is_file()]
    if not paths:
        print("no mesh found (research data lives in ../shared/data); nothing done")
        return 0
    warnings.simplefilter("ignore")
    rows = []
    with threadpool_limits(limits=1):
        V0, F0 = read_mesh(example_mesh_path())  # compile the kernels (not timed)
        V0 = normalize_area(V0, F0)[0]
        _, B0 = laplacian_eigenpairs(*laplacian_operators(V0, F0), 10)
        for spec in ("auto", "single"):
            reduce(V0, F0, B0, collapse_schedule(V0.shape[0], 200, 10, schedule=spec), 10)
        for path in paths:
            V, F = read_mesh(path)
            V = normalize_area(V, F)[0]
            L, M = laplacian_operators(V, F)
            evals, evecs = laplacian_eigenpairs(L, M, args.k)
            base = None
            for spec in args.schedules:
                phases = parse_schedule(spec, V.shape[0], args.vertices, args.k)
                seconds, out = reduce(V, F, evecs, phases, args.k)
                ev_c, evecs_c, mc, _ = _coarse_spectrum(out, args.k)
                C = evecs_c.T @ (mc[:, None] * (out.restriction @ evecs))
                rep = spectral_report(C, evals, ev_c)
                cur = (seconds, rep.laplacian_norm, rep.orthogonality_norm)
                base = base or cur
                label = spec if spec in ("auto", "single") else spec.replace(",", " → ")
                rows.append([path.name, f"{V.shape[0]:,}", label, f"{seconds:.2f}",
                             f"{cur[1]:.1f}", f"{cur[2]:.3f}", f"{cur[0] / base[0]:.2f}",
                             f"{cur[1] / base[1]:.3f}", f"{cur[2] / base[2]:.3f}"])
                print("  " + "  ".join(rows[-1]), flush=True)
    print(table(rows, ["mesh", "n", "schedule", "reduction s", "‖C‖_L", "‖C‖_D", "time ×",
                       "‖C‖_L ×", "‖C‖_D ×"], args.markdown))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
