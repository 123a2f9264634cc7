#!/usr/bin/env python
"""Our spectral simplifier side by side with the authors' reference C++ (Lescoat et al. 2020).

For every mesh and target, both simplifiers run and each output is scored by the project's
:func:`simplify.spectral_report` against the *same* fine eigenpairs (our eigensolver, unit
area): C = Φ̃ᵀ M̃ P Φ, with P each simplifier's own restriction (coarse × fine) and Φ̃, M̃ the
eigenpairs and lumped mass of each one's coarse mesh, computed by our code. Columns: ‖C‖_L,
‖C‖_D, the mean relative eigenvalue error, the wall time, and ours / reference ratios.

Ours runs twice: the paper's cost at every collapse (``mass_weight=0``, ``schedule="single"``:
the reference's algorithm) and the default (mass term, QEM-first schedule).
The reference is the binary ``spectral-collapsing`` of
``github.com/senliontec/spectral-mesh-simplification`` (MIT), built outside this repository
for measurement only (``--reference``; rows without it when the binary is absent). It is run
as ``spectral-collapsing IN OUT N stream lowpass eigenvectors=K`` in its own folder under
``--cache-dir`` (it writes ``projection.txt``, the 1-based triplets of P, into its working
directory), one folder per mesh content (hash) and target; outputs found there are reused.

Default set (``--data``, ``../shared/data``): the full-resolution TOSCA meshes, the ``single/``
meshes, and 12 TOSCA-5K shapes (3 per class), each to 600 vertices and to 3 % of its vertices.

``--perturb EPS`` also runs ours on the input moved by EPS × its bounding-box diagonal × a
standard normal per coordinate (seed 0): the rounding noise of a greedy order, against which a
difference to the reference is read. ``--json FILE`` appends one line per row; the last table
gives, per class (the data folder and the shape's name without its digits), the median of
ours / reference.

Examples::

    python scripts/bench_reference.py --reference /tmp/ref_sms/src/bin/spectral-collapsing
    python scripts/bench_reference.py --meshes ../shared/data/tosca_5k/cat0.off --targets 600
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from _report import table
from threadpoolctl import threadpool_limits

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
TOSCA_5K = ("cat0", "cat3", "cat8", "centaur0", "centaur2", "centaur4", "dog0", "dog3",
            "dog7", "horse0", "horse6", "horse15")


def default_meshes(data: Path) -> list[Path]:
    meshes = sorted((data / "tosca_fullres").glob("*.off"))
    meshes += sorted(p for p in (data / "single").iterdir() if p.suffix in (".off", ".obj"))
    meshes += [data / "tosca_5k" / f"{name}.off" for name in TOSCA_5K]
    return [m for m in meshes if m.is_file()]


def targets_for(n: int, spec: str) -> int:
    """'600' → 600; '3%' → 3 % of n (at least 101, so that K = 100 fits)."""
    return max(101, round(n * float(spec[:-1]) / 100)) if spec.endswith("%") else int(spec)


def read_projection(path: Path, n_coarse: int, n_fine: int) -> sp.csr_matrix:
    """P from the reference's ``projection.txt`` (1-based ``row col value`` lines)."""
    rows, cols, vals = np.loadtxt(path, unpack=True, ndmin=2)
    P = sp.coo_matrix((vals, (rows.astype(np.int64) - 1, cols.astype(np.int64) - 1)),
                      shape=(n_coarse, n_fine)).tocsr()
    P.eliminate_zeros()
    sums = np.asarray(P.sum(axis=1)).ravel()
    if not np.allclose(sums, 1.0, atol=1e-6):
        raise SystemExit(f"{path}: the rows of P do not sum to 1 (a stale or foreign output?)")
    return P


def run_reference(binary: Path, mesh: Path, n: int, k: int, folder: Path
                  ) -> tuple[np.ndarray, np.ndarray, sp.csr_matrix, float] | None:
    """The reference's coarse mesh (V, F), P and seconds (cached in ``folder``)."""
    from simplify.mesh_io import read_mesh

    out = folder / "coarse.off"
    done = folder / "seconds.txt"
    if not done.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        proc = subprocess.run([str(binary), str(mesh.resolve()), str(out), str(n), "stream",
                               "lowpass", f"eigenvectors={k}"], cwd=folder,
                              capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if proc.returncode != 0 or not out.is_file():
            print(f"  reference failed on {mesh.name} → {n}: {proc.stderr.strip()[-300:]}")
            return None
        done.write_text(f"{seconds}\n")
    Vc, Fc = read_mesh(out)
    n_fine = read_mesh(mesh)[0].shape[0]
    P = read_projection(folder / "projection.txt", Vc.shape[0], n_fine)
    return Vc, Fc, P, float(done.read_text())


def score(Vc: np.ndarray, Fc: np.ndarray, P: sp.csr_matrix, scale: float, fine_evals: np.ndarray,
          fine_evecs: np.ndarray):
    """spectral_report of C = Φ̃ᵀ M̃ P Φ, the coarse eigenpairs computed here (unit area)."""
    from simplify import spectral_report
    from simplify.eigen import laplacian_eigenpairs
    from simplify.operators import laplacian_operators

    k = fine_evecs.shape[1]
    L, mass = laplacian_operators(Vc * scale, Fc)
    evals, evecs = laplacian_eigenpairs(L, mass, min(k, Vc.shape[0] - 1))
    C = evecs.T @ (mass[:, None] * (P @ fine_evecs))
    return spectral_report(C, fine_evals, evals)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--meshes", nargs="*", type=Path, help="meshes (default: the set above)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="shared data folder")
    p.add_argument("--targets", default="600,3%",
                   help="comma-separated vertex counts or percentages (default: %(default)s)")
    p.add_argument("--k", type=int, default=100, help="eigenpairs (default: %(default)s)")
    p.add_argument("--reference", type=Path, help="the reference's spectral-collapsing binary")
    p.add_argument("--cache-dir", type=Path, default=Path("/tmp/bench_reference"),
                   help="the reference's outputs (default: %(default)s)")
    p.add_argument("--perturb", type=float, default=0.0,
                   help="also run ours on the input moved by this × its diagonal (e.g. 1e-12)")
    p.add_argument("--mass-weights", default="",
                   help="comma-separated extra mass weights for ours with the default schedule "
                        "(e.g. 3,10: rows 'ours, mass weight 3', …)")
    p.add_argument("--only-extra", action="store_true",
                   help="run only the --mass-weights rows of ours (and the reference, cached)")
    p.add_argument("--json", type=Path, help="append one JSON line per row to this file")
    p.add_argument("--markdown", action="store_true", help="markdown table")
    args = p.parse_args()

    from simplify import read_mesh, simplify_mesh
    from simplify.eigen import laplacian_eigenpairs
    from simplify.operators import laplacian_operators, normalize_area

    meshes = args.meshes or default_meshes(args.data)
    if not meshes:
        raise SystemExit(f"no meshes (none given, none under {args.data}); pass --meshes")
    reference = args.reference
    if reference is not None and not (reference.is_file() or shutil.which(str(reference))):
        raise SystemExit(f"no reference binary at {reference}")
    if reference is None:
        print("no --reference: our simplifier only")
    rows = []
    records: list[dict] = []
    with threadpool_limits(1):
        for mesh in meshes:
            V, F = read_mesh(mesh)
            Vu, scale = normalize_area(V, F)
            L, mass = laplacian_operators(Vu, F)
            fine_evals, fine_evecs = laplacian_eigenpairs(L, mass, args.k)
            for spec in args.targets.split(","):
                n = targets_for(V.shape[0], spec)
                if n >= V.shape[0]:
                    continue
                results = {}
                if reference is not None:
                    digest = hashlib.sha256(mesh.read_bytes()).hexdigest()[:16]
                    folder = args.cache_dir / f"{mesh.stem}_{digest}_{n}_k{args.k}"
                    ref = run_reference(reference, mesh, n, args.k, folder)
                    if ref is not None:
                        Vc, Fc, P, seconds = ref
                        results["reference"] = (score(Vc, Fc, P, scale, fine_evals,
                                                      fine_evecs), seconds)
                variants = [] if args.only_extra else [
                    ("ours, paper's cost", V, {"mass_weight": 0.0, "schedule": "single"}),
                    ("ours, default", V, {})]
                variants += [(f"ours, mass weight {w:g}", V, {"mass_weight": w})
                             for w in map(float, filter(None, args.mass_weights.split(",")))]
                if args.perturb > 0:
                    diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
                    moved = V + args.perturb * diagonal * \
                        np.random.default_rng(0).standard_normal(V.shape)
                    variants += [(f"{label} (perturbed)", moved, kw)
                                 for label, _, kw in variants]
                for label, Vin, kw in variants:
                    t0 = time.perf_counter()
                    s = simplify_mesh(Vin, F, n, k=args.k, **kw)
                    seconds = time.perf_counter() - t0
                    results[label] = (score(s.vertices, s.faces, s.restriction, scale,
                                            fine_evals, fine_evecs), seconds)
                ref_report = results.get("reference", (None,))[0]
                for label, (rep, seconds) in results.items():
                    ratio = "" if ref_report is None or label == "reference" else (
                        f"{rep.laplacian_norm / ref_report.laplacian_norm:.2f} / "
                        f"{rep.orthogonality_norm / ref_report.orthogonality_norm:.2f}")
                    rows.append([mesh.stem, str(V.shape[0]), str(n), label,
                                 f"{rep.laplacian_norm:.0f}", f"{rep.orthogonality_norm:.3f}",
                                 f"{rep.eigenvalue_error_mean:.4f}", f"{seconds:.1f}", ratio])
                    print("  ".join(rows[-1]), flush=True)
                    record = {"mesh": str(mesh), "class": mesh_class(mesh), "n": V.shape[0],
                              "target": n, "simplifier": label,
                              "C_L": rep.laplacian_norm, "C_D": rep.orthogonality_norm,
                              "eigenvalue_error": rep.eigenvalue_error_mean,
                              "seconds": seconds}
                    records.append(record)
                    if args.json:
                        with args.json.open("a") as f:
                            f.write(json.dumps(record) + "\n")
    print(table(rows, ["mesh", "n", "target", "simplifier", "‖C‖_L", "‖C‖_D",
                       "eigenvalue error", "s", "‖C‖_L / ‖C‖_D vs reference"], args.markdown))
    summary = class_summary(records)
    if summary:
        print(table(summary, ["class", "target", "simplifier", "meshes",
                              "median ‖C‖_L / reference", "median ‖C‖_D / reference",
                              "worst ‖C‖_L / reference"], args.markdown))


def mesh_class(mesh: Path) -> str:
    """The data folder and the shape's name without digits: 'tosca_5k/cat', 'single/bunny'."""
    return f"{mesh.parent.name}/{re.sub(r'[0-9_]+$', '', mesh.stem) or mesh.stem}"


def class_summary(records: list[dict]) -> list[list[str]]:
    """Per class, target ("600" or "other": the percentage's) and simplifier: the medians (and
    the worst) of ours / reference over the meshes that have a reference row."""
    ref = {(r["mesh"], r["target"]): r for r in records if r["simplifier"] == "reference"}
    groups: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for r in records:
        base = ref.get((r["mesh"], r["target"]))
        if base is None or r["simplifier"] == "reference":
            continue
        kind = "600" if r["target"] == 600 else "other"
        groups.setdefault((r["class"], kind, r["simplifier"]), []).append(
            (r["C_L"] / base["C_L"], r["C_D"] / base["C_D"]))
    out = []
    for (cls, kind, label), ratios in sorted(groups.items()):
        q = np.array(ratios)
        out.append([cls, kind, label, str(len(q)), f"{np.median(q[:, 0]):.2f}",
                    f"{np.median(q[:, 1]):.2f}", f"{q[:, 0].max():.2f}"])
    return out


if __name__ == "__main__":
    main()
