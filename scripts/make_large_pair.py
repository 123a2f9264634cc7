"""Build large pairs with known truth: TOSCA cat0 and cat3 Loop-subdivided (issue 19).

The full-resolution TOSCA cats share their vertex order (vertex i is the same point on every
cat) but not their triangulations, so each mesh is subdivided with its own faces
(``igl.loop``): the original vertices keep their indices (moved by Loop's smoothing rule,
identically on both shapes up to the pose) and every edge adds one vertex. The truth is
therefore the identity on the original vertices; a ``corres/NAME.vts`` per mesh lists a fixed
sample of them (1-based, the ``--gt vts`` layout), with no ``.sym.vts`` (the symmetric-aware
error needs a mirror truth that the full-resolution data lacks).

Output (a dataset folder for ``fmap-hier run --gt vts``, outside the repository; research-use
data, never ship it)::

    OUT/cat0_L1.off  OUT/cat3_L1.off  ...  OUT/corres/cat0_L1.vts ...  OUT/pairs.txt

Sizes: 27,894 (level 0) → 111,500 (one level) → 445,848 (two) vertices. Loop multiplies the
vertex count by 4; ``--steps`` builds the sizes between from Kobbelt's √3 subdivision (each
step inserts the centroid of every face, flips the original edges and smooths the original
vertices: ×3 vertices), one pair per word of ``l`` (Loop) and ``s`` (√3) steps: ``ss`` gives
250,742 vertices (the ~220K scans of the issue), ``ssl`` 1,002,854 (above the ~890K).

    python scripts/make_large_pair.py /tmp/large --levels 1 2
    python scripts/make_large_pair.py /tmp/large --levels --steps ss ssl
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parent.parent / "shared" / "data"


def subdivide(V: np.ndarray, F: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """``levels`` Loop subdivisions (libigl); the first n vertices stay the original ones."""
    import igl

    if levels == 0:
        return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)

    V2, F2 = igl.loop(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), levels)
    return np.asarray(V2), np.asarray(F2)


def sqrt3(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One √3-subdivision step (Kobbelt 2000) of a manifold, consistently oriented mesh.

    Returns (V' (n + f, 3), F' (3f, 3)): the n original vertices first (smoothed with
    p ← (1 − a) p + a · mean of its neighbours, a = (4 − 2 cos(2π/d)) / 9 for valence d;
    boundary vertices stay), then one vertex per face at its centroid. Every interior
    original edge (a, b), with the centroids m_f of its face holding a → b and m_g of the
    other, becomes the two triangles (a, m_g, m_f) and (m_g, b, m_f); a boundary edge keeps
    its face's triangle (a, b, m_f). Orientation is kept.
    """
    from simplify.operators import edge_adjacency

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n, f = V.shape[0], F.shape[0]
    centroid = n + np.arange(f)
    tail = F.ravel()                       # half edge h = 3·face + c runs F[c] → F[c+1]
    head = F[:, [1, 2, 0]].ravel()
    face = np.repeat(np.arange(f), 3)
    key = tail * n + head
    order = np.argsort(key)
    twin_key = head * n + tail
    pos = np.minimum(np.searchsorted(key[order], twin_key), key.size - 1)
    has_twin = key[order][pos] == twin_key
    twin = np.where(has_twin, order[pos], -1)
    first = has_twin & (tail < head)       # each interior edge once
    t, h, mf = tail[first], head[first], centroid[face[first]]
    mg = centroid[face[twin[first]]]
    boundary = ~has_twin
    faces = np.concatenate([
        np.stack([t, mg, mf], axis=1), np.stack([mg, h, mf], axis=1),
        np.stack([tail[boundary], head[boundary], centroid[face[boundary]]], axis=1)])
    A = edge_adjacency(F, n)
    valence = np.asarray(A.sum(axis=1)).ravel()
    a = (4.0 - 2.0 * np.cos(2.0 * np.pi / valence)) / 9.0
    smoothed = (1.0 - a)[:, None] * V + (a / valence)[:, None] * (A @ V)
    on_boundary = np.zeros(n, dtype=bool)
    on_boundary[tail[boundary]] = True
    on_boundary[head[boundary]] = True
    smoothed[on_boundary] = V[on_boundary]
    return np.concatenate([smoothed, V[F].mean(axis=1)]), faces


def refine(V: np.ndarray, F: np.ndarray, steps: str) -> tuple[np.ndarray, np.ndarray]:
    """Apply the steps of a word of ``l`` (one Loop level) and ``s`` (one √3 step), in
    order; the original vertices keep their indices through both."""
    for step in steps:
        if step == "l":
            V, F = subdivide(V, F, 1)
        elif step == "s":
            V, F = sqrt3(V, F)
        else:
            raise ValueError(f"unknown subdivision step {step!r} (l: Loop, s: sqrt3)")
    return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=Path, help="output folder (created)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA,
                   help="research data folder with tosca_fullres/ (default: %(default)s)")
    p.add_argument("--shapes", nargs=2, default=["cat0", "cat3"], metavar=("SOURCE", "TARGET"))
    p.add_argument("--levels", type=int, nargs="*", default=[1, 2],
                   help="Loop subdivision levels, one pair each; 0: the meshes as they are, "
                        "for the error at full resolution (default: %(default)s)")
    p.add_argument("--steps", nargs="*", default=[], metavar="WORD",
                   help="one pair per word of subdivision steps, l (Loop) and s (sqrt3), "
                        "e.g. ss (250,742 vertices from the cats) or ssl")
    p.add_argument("--truth-points", type=int, default=1000,
                   help="original vertices listed in the .vts truth (default: %(default)s)")
    args = p.parse_args(argv)

    from simplify.mesh_io import read_mesh, write_mesh

    folder = args.data / "tosca_fullres"
    if not folder.is_dir():
        print(f"no {folder}: give --data (the research data folder)", file=sys.stderr)
        return 2
    meshes = {name: read_mesh(folder / f"{name}.off")[:2] for name in args.shapes}
    n = {meshes[name][0].shape[0] for name in args.shapes}
    if len(n) != 1:
        print(f"{args.shapes} differ in vertex count {sorted(n)}: the identity truth needs "
              "meshes with one vertex order", file=sys.stderr)
        return 2
    n_original = n.pop()
    rng = np.random.default_rng(0)
    truth = np.sort(rng.choice(n_original, size=min(args.truth_points, n_original),
                               replace=False))
    (args.out / "corres").mkdir(parents=True, exist_ok=True)
    pairs = []
    jobs = [(f"L{level}", "l" * level) for level in args.levels]
    jobs += [(word, word) for word in args.steps]
    for suffix, steps in jobs:
        names = []
        for name in args.shapes:
            V, F = refine(*meshes[name], steps)
            tag = f"{name}_{suffix}"
            write_mesh(args.out / f"{tag}.off", V, F)
            np.savetxt(args.out / "corres" / f"{tag}.vts", truth + 1, fmt="%d")
            print(f"{tag}: {V.shape[0]:,} vertices, {F.shape[0]:,} faces", flush=True)
            names.append(tag)
        pairs.append(" ".join(names))
    (args.out / "pairs.txt").write_text("\n".join(pairs) + "\n")
    print(f"pairs: {args.out / 'pairs.txt'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
