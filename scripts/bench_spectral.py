#!/usr/bin/env python
"""Spectral distances and HKS on 600-vertex proxies against the fine mesh: speed and accuracy.

For each mesh (default: TOSCA cat0 at full resolution, 27,894 vertices, and the armadillo,
43,243 vertices), at unit area, with K = ``--k`` eigenpairs:

* fine reference: the fine mesh's own K eigenpairs (λ, Φ) and
  :func:`simplify.spectral_distances.spectral_distances` / ``heat_kernel_signature``;
* proxies: ``simplify_mesh(V, F, --coarse, k=K, cost=...)`` for cost = spectral and qem, their
  own K̃ = K eigenpairs (λ̃, Φ̃), evaluated with :mod:`fmap_hier.proxy_distances` and lifted to
  every fine vertex by "assignment", "weights" (row-normalised Pᵀ) or "barycentric" (closest
  point on the proxy), the query vertex moved to the proxy the same way.

Both sides use the same diffusion time (the fine default, 4 ln10 / √(λ₂ λ_K)) and the same HKS
times (the middle three of five automatic fine times).

What is timed (one BLAS thread, best of ``--repeats`` runs, same process):

* ``eval``: the query alone, eigenpairs given on both sides — fine: distances from one source to
  all n fine vertices from (λ, Φ); proxy: the same from (λ̃, Φ̃) on m vertices **plus** the move
  of the query to the proxy and the lift of the m values to all n fine vertices (the output has
  the fine size on both sides). Also for a batch of 100 sources and for the HKS at 3 times.
* ``eigen+eval``: adds each side's own eigensolve (fine: K pairs on n vertices; proxy: K̃ pairs on
  m vertices) — what a one-off query costs when the proxy exists but no spectrum is cached.
* not in either: building the proxy (``simplify_mesh``; the spectral cost itself needs the fine
  eigenpairs), reported separately as preprocessing, with the one-off barycentric table.

Accuracy, over ``--sources`` random source vertices (seed 0): relative L2 error
‖d̃ − d‖₂ / ‖d‖₂ over all fine vertices (unweighted), and Spearman's rank correlation of d̃ with
d, averaged over sources (per time for HKS).

On the proxy itself (no lift): the same two measures between the proxy's own field on its m
vertices and the P-restricted fine field (P d), which separates the proxy's field from the
lift.

Spurious local extrema (the paper's criterion, its Figure 13: "distances on meshes reduced
using [QEM] exhibit a lot more spurious local optima"), on the proxy itself: the field computed
from the proxy's eigenpairs on its m vertices (source = the query's coarse vertex) against the
fine field restricted by P (P d, rows of P sum to 1) on the same proxy; an extremum (strict
local minimum or maximum over the 1-ring) of the proxy field counts as spurious when the
restricted fine field has no extremum of the same kind in its closed 1-ring
(:func:`fmap_hier.proxy_distances.spurious_extrema`); "missed" swaps the two. Mean per field
over the sources (per time for HKS).

Examples::

    python scripts/bench_spectral.py                       # cat0 full-res and armadillo
    python scripts/bench_spectral.py --meshes single/bunny.off --coarse 400
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import rankdata
from threadpoolctl import threadpool_limits

from fmap_hier.proxy_distances import (
    LIFTS,
    lift_to_fine,
    local_extrema,
    proxy_distances,
    proxy_hks,
    proxy_spectrum,
    spurious_extrema,
)
from simplify import read_mesh, simplify_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.errors import SimplificationWarning
from simplify.operators import laplacian_operators
from simplify.spectral_distances import (
    DISTANCE_KINDS,
    default_diffusion_time,
    distance_weights,
    embedded_distances,
    heat_kernel_signature,
    hks_times,
    spectral_distances,
)

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
DEFAULT_MESHES = ("tosca_fullres/cat0.off", "single/armadillo.obj")


def best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = rankdata(a), rankdata(b)
    return float(np.corrcoef(ra, rb)[0, 1])


def rel_l2(approx: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(approx - ref) / np.linalg.norm(ref))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--meshes", nargs="+", default=list(DEFAULT_MESHES),
                    help="mesh paths relative to --data")
    ap.add_argument("--coarse", type=int, default=600)
    ap.add_argument("--k", type=int, default=100)
    ap.add_argument("--sources", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--costs", nargs="+", default=["spectral", "qem"])
    args = ap.parse_args()

    for rel in args.meshes:
        path = args.data / rel
        V, F = read_mesh(path)
        n = V.shape[0]
        print(f"\n## {rel}: {n} vertices -> {args.coarse}, K = {args.k}\n")
        with threadpool_limits(1):
            run_mesh(V, F, args)


def run_mesh(V: np.ndarray, F: np.ndarray, args: argparse.Namespace) -> None:
    n = V.shape[0]
    rng = np.random.default_rng(0)
    sources = rng.choice(n, size=args.sources, replace=False)
    batch = rng.choice(n, size=100, replace=False)
    results = {}
    fine = None
    for cost in args.costs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SimplificationWarning)
            t0 = time.perf_counter()
            s = simplify_mesh(V, F, args.coarse, k=args.k, cost=cost)
            t_simp = time.perf_counter() - t0
        if fine is None:
            ev, Phi = s.fine_eigenvalues, s.fine_eigenvectors
            # Time the fine eigensolve by itself (the simplifier's run included it too).
            Lf, mf = laplacian_operators(V * s.scale, F)
            t_eig_fine = best_time(lambda Lf=Lf, mf=mf: laplacian_eigenpairs(Lf, mf, args.k), 1)
            t = default_diffusion_time(ev)
            times = hks_times(ev, 5)[1:4]
            fine = dict(ev=ev, Phi=Phi, t=t, times=times, t_eig=t_eig_fine)
            ref = {kind: spectral_distances(ev, Phi, sources, kind=kind,
                                            t=t if kind == "diffusion" else None)
                   for kind in DISTANCE_KINDS}
            ref["hks"] = heat_kernel_signature(ev, Phi, times=times)
        t0 = time.perf_counter()
        proxy = proxy_spectrum(s, fine_vertices=V)
        t_bary = time.perf_counter() - t0
        Lc, mc = laplacian_operators(s.vertices * s.scale, s.faces)
        t_eig_coarse = best_time(lambda Lc=Lc, mc=mc: laplacian_eigenpairs(Lc, mc, args.k), 3)
        acc = {}
        for kind in DISTANCE_KINDS:
            tk = fine["t"] if kind == "diffusion" else None
            for lift in LIFTS:
                D = proxy_distances(proxy, sources, kind=kind, t=tk, source_map=lift, lift=lift)
                pairs = list(zip(D, ref[kind], strict=True))
                acc[kind, lift] = (np.mean([rel_l2(a, b) for a, b in pairs]),
                                   np.mean([spearman(a, b) for a, b in pairs]))
        for lift in LIFTS:
            H = proxy_hks(proxy, times=fine["times"], lift=lift)
            acc["hks", lift] = (np.mean([rel_l2(H[:, j], ref["hks"][:, j]) for j in range(3)]),
                                np.mean([spearman(H[:, j], ref["hks"][:, j]) for j in range(3)]))
        extrema, on_proxy = {}, {}
        coarse_src = proxy.assignment[sources]
        for kind in (*DISTANCE_KINDS, "hks"):
            if kind == "hks":
                mine = heat_kernel_signature(proxy.evals, proxy.evecs, times=fine["times"]).T
                fine_field = ref["hks"].T
            else:
                mine = spectral_distances(proxy.evals, proxy.evecs, coarse_src, kind=kind,
                                          t=fine["t"] if kind == "diffusion" else None)
                fine_field = ref[kind]
            restricted = (s.restriction @ fine_field.T).T
            n_ref = sum(e.sum(axis=1) for e in local_extrema(s.faces, restricted))
            extrema[kind] = (spurious_extrema(s.faces, mine, restricted).mean(),
                             spurious_extrema(s.faces, restricted, mine).mean(), n_ref.mean())
            both = list(zip(mine, restricted, strict=True))
            on_proxy[kind] = (np.mean([rel_l2(a, b) for a, b in both]),
                              np.mean([spearman(a, b) for a, b in both]))
        results[cost] = dict(simp=s, proxy=proxy, t_simp=t_simp, t_bary=t_bary,
                             t_eig_coarse=t_eig_coarse, acc=acc, extrema=extrema,
                             on_proxy=on_proxy)

    # ---- speed -----------------------------------------------------------------------------
    ev, Phi, t, times = fine["ev"], fine["Phi"], fine["t"], fine["times"]
    proxy = results["spectral"]["proxy"] if "spectral" in results else \
        next(iter(results.values()))["proxy"]
    src = int(sources[0])
    rows = []
    for kind in DISTANCE_KINDS:
        tk = t if kind == "diffusion" else None
        tf = best_time(lambda kind=kind, tk=tk: spectral_distances(ev, Phi, src, kind=kind, t=tk),
                       args.repeats)
        tfb = best_time(lambda kind=kind, tk=tk: spectral_distances(ev, Phi, batch, kind=kind,
                                                                    t=tk), 3)
        for lift in LIFTS:
            tp = best_time(lambda kind=kind, tk=tk, lift=lift: proxy_distances(
                proxy, src, kind=kind, t=tk, source_map=lift, lift=lift), args.repeats)
            tpb = best_time(lambda kind=kind, tk=tk, lift=lift: proxy_distances(
                proxy, batch, kind=kind, t=tk, source_map=lift, lift=lift), 3)
            rows.append((kind, lift, tf, tp, tfb, tpb))
    tf_h = best_time(lambda: heat_kernel_signature(ev, Phi, times=times), args.repeats)
    for lift in LIFTS:
        tp_h = best_time(lambda lift=lift: proxy_hks(proxy, times=times, lift=lift),
                         args.repeats)
        rows.append(("hks (3 times, all vertices)", lift, tf_h, tp_h, np.nan, np.nan))

    # Repeated queries would keep the embedding ψ = Φ √w and its squared norms: then a query is
    # one (K)·(K × n) product on each side (plus the lift on the proxy side).
    E_f = Phi * np.sqrt(distance_weights(ev, "biharmonic"))
    E_c = proxy.evecs * np.sqrt(distance_weights(proxy.evals, "biharmonic"))
    tf_c = best_time(lambda: embedded_distances(E_f, E_f[src:src + 1]), args.repeats)
    cached = []
    for lift in LIFTS:
        def q(lift=lift):
            pt = E_c[proxy.assignment[src:src + 1]] if lift == "assignment" else \
                proxy.transfer(lift)[src:src + 1] @ E_c
            return lift_to_fine(embedded_distances(E_c, pt), proxy, lift=lift)
        cached.append((lift, best_time(q, args.repeats)))

    m = proxy.n_coarse
    print(f"Speed (spectral proxy, m = {m}; one BLAS thread; best of {args.repeats}):\n")
    print("| quantity | lift | fine eval (ms) | proxy eval (ms) | eval speed-up | "
          "100 sources fine / proxy (ms) | speed-up | eigen+eval speed-up (1 source) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    tec = results["spectral" if "spectral" in results else args.costs[0]]["t_eig_coarse"]
    for kind, lift, tf, tp, tfb, tpb in rows:
        batch_txt = "–" if np.isnan(tfb) else f"{1e3 * tfb:.1f} / {1e3 * tpb:.2f}"
        bs = "–" if np.isnan(tfb) else f"{tfb / tpb:.1f}×"
        full = (fine["t_eig"] + tf) / (tec + tp)
        print(f"| {kind} | {lift} | {1e3 * tf:.2f} | {1e3 * tp:.3f} | {tf / tp:.1f}× | "
              f"{batch_txt} | {bs} | {full:.0f}× |")
    print("\nWith the embedding precomputed on both sides (biharmonic, 1 source, all n values): "
          f"fine {1e3 * tf_c:.2f} ms; proxy " + ", ".join(
              f"{lift} {1e3 * tp:.3f} ms ({tf_c / tp:.0f}×)" for lift, tp in cached) + ".")
    print(f"\nEigensolves: fine {fine['t_eig']:.2f} s (K = {args.k} on {len(V)} vertices), "
          f"proxy {tec * 1e3:.1f} ms (K̃ = {args.k} on {m} vertices).")
    print("Preprocessing (not in the speed-ups): " + "; ".join(
        f"simplify_mesh {c} {r['t_simp']:.1f} s, barycentric table {r['t_bary'] * 1e3:.0f} ms"
        for c, r in results.items()))

    print("\nAccuracy against the fine computation (mean over "
          f"{args.sources} sources; HKS: mean over 3 times):\n")
    header = "| quantity | lift | " + " | ".join(
        f"{c}: rel. L2 | {c}: Spearman" for c in results) + " |"
    print(header)
    print("|---|---|" + "---:|---:|" * len(results))
    for kind in (*DISTANCE_KINDS, "hks"):
        for lift in LIFTS:
            cells = " | ".join(f"{r['acc'][kind, lift][0]:.4f} | {r['acc'][kind, lift][1]:.4f}"
                               for r in results.values())
            print(f"| {kind} | {lift} | {cells} |")

    print("\nOn the proxy itself, no lift (the proxy's own field on its m vertices against the "
          "P-restricted fine field, as for the extrema below; mean over the same sources):\n")
    print(header)
    print("|---|---|" + "---:|---:|" * len(results))
    for kind in (*DISTANCE_KINDS, "hks"):
        cells = " | ".join(f"{r['on_proxy'][kind][0]:.4f} | {r['on_proxy'][kind][1]:.4f}"
                           for r in results.values())
        print(f"| {kind} | – | {cells} |")

    print("\nLocal extrema on the proxy (mean per field over "
          f"{args.sources} sources; HKS: 3 times): spurious = extrema of the proxy's own field "
          "with none of the same kind in their closed 1-ring in the P-restricted fine field; "
          "missed = the converse; reference = extrema of the restricted fine field:\n")
    print("| quantity | " + " | ".join(f"{c}: spurious | {c}: missed | {c}: reference"
                                       for c in results) + " |")
    print("|---|" + "---:|---:|---:|" * len(results))
    for kind in (*DISTANCE_KINDS, "hks"):
        cells = " | ".join("{:.2f} | {:.2f} | {:.2f}".format(*r["extrema"][kind])
                           for r in results.values())
        print(f"| {kind} | {cells} |")


if __name__ == "__main__":
    main()
