"""Nearest-neighbour search in spectral embeddings: ours (blocked GEMM) against KD-trees.

Prints, for spectral embeddings in d = 30, 60, 100 dimensions, the time of
``matching.knn.nearest_neighbors`` (double precision, and ``precision="single"`` with the share
of queries whose neighbour it finds exactly), scipy's cKDTree and scikit-learn's
NearestNeighbors (brute and kd-tree), best of ``--repeat`` runs in the same process, with ratios
to ours. The embeddings are the eigenvectors of two different shapes (TOSCA-5K cat0 and cat1
from ``../shared/data`` when present, else two random 5,000-point sets), as in ZoomOut's steps.

    python scripts/bench_knn.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from sklearn.neighbors import NearestNeighbors
from threadpoolctl import threadpool_limits

from matching.knn import nearest_neighbors


def best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def embeddings() -> tuple[np.ndarray, np.ndarray, str]:
    data = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tosca_5k"
    if (data / "cat0.off").is_file() and (data / "cat1.off").is_file():
        from matching.api import mesh_spectrum
        from simplify import read_mesh

        phis = [mesh_spectrum(*read_mesh(data / f"{name}.off"), 100)[1].evecs
                for name in ("cat0", "cat1")]
        return phis[0], phis[1], "eigenvectors of TOSCA-5K cat0 (references) and cat1 (queries)"
    rng = np.random.default_rng(0)
    return (rng.standard_normal((5000, 100)), rng.standard_normal((5000, 100)),
            "random Gaussian points (TOSCA data not found)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per method (default: 3)")
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (default: 1)")
    args = ap.parse_args()
    X_all, Y_all, source = embeddings()
    print(f"{source}; best of {args.repeat}, BLAS threads = {args.threads}")
    print("| d | ours (GEMM) s | ours single s (same NN) | cKDTree s | sklearn brute s | "
          "sklearn kd_tree s |")
    print("|---:|---:|---:|---:|---:|---:|")
    with threadpool_limits(args.threads):
        for d in (30, 60, 100):
            X = np.ascontiguousarray(X_all[:, :d])
            Y = np.ascontiguousarray(Y_all[:, :d])
            ours = best_of(lambda X=X, Y=Y: nearest_neighbors(Y, X), args.repeat)
            single = best_of(lambda X=X, Y=Y: nearest_neighbors(Y, X, precision="single"),
                             args.repeat)
            same = np.mean(nearest_neighbors(Y, X, precision="single") == nearest_neighbors(Y, X))
            tree = best_of(lambda X=X, Y=Y: cKDTree(X).query(Y), args.repeat)
            brute = best_of(lambda X=X, Y=Y: NearestNeighbors(n_neighbors=1, algorithm="brute")
                            .fit(X).kneighbors(Y), args.repeat)
            kd = best_of(lambda X=X, Y=Y: NearestNeighbors(n_neighbors=1, algorithm="kd_tree")
                         .fit(X).kneighbors(Y), args.repeat)
            assert np.array_equal(nearest_neighbors(Y, X), cKDTree(X).query(Y)[1])
            print(f"| {d} | {ours:.3f} | {single:.3f} ({single / ours:.2f}×; {100 * same:.2f} %) | "
                  f"{tree:.3f} ({tree / ours:.1f}×) | "
                  f"{brute:.3f} ({brute / ours:.1f}×) | {kd:.3f} ({kd / ours:.1f}×) |")


if __name__ == "__main__":
    main()
