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

Sizes: 27,894 (level 0) → 111,500 (one level) → 445,848 (two) vertices.

    python scripts/make_large_pair.py /tmp/large --levels 1 2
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=Path, help="output folder (created)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA,
                   help="research data folder with tosca_fullres/ (default: %(default)s)")
    p.add_argument("--shapes", nargs=2, default=["cat0", "cat3"], metavar=("SOURCE", "TARGET"))
    p.add_argument("--levels", type=int, nargs="+", default=[1, 2],
                   help="subdivision levels, one pair each; 0: the meshes as they are, for "
                        "the error at full resolution (default: %(default)s)")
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
    for level in args.levels:
        names = []
        for name in args.shapes:
            V, F = subdivide(*meshes[name], level)
            tag = f"{name}_L{level}"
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
