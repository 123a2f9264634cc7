#!/usr/bin/env python
"""Accuracy of the BCICP-style refinement on 600-vertex spectral proxies of TOSCA-5K shapes.

For each pair (A, B) of ``test_pairs.txt`` (every ``--stride``-th line, shapes present), A is
the source X (shape 1) and B the target Y (shape 2). Per shape, once (cached as .npz in
``--cache``): fine mesh at unit area, K = 100 fine eigenpairs, the spectral proxy
``simplify_mesh(V, F, 600, k=100)`` (its Φ̃, C_{X,X̃}, assignment), and the proxy's dense
heat-method geodesic matrix.

Methods on the proxies, all from ONE initial map (``match_meshes(..., refine="none",
k_init=20)`` on the proxies with the simplifier's coarse spectrum):

* ``init`` — the 20 × 20 descriptor map, converted by nearest neighbours;
* ``icp`` — ICP at 20 (``matching.icp.icp_refine``);
* ``zoomout`` — ZoomOut 20 → ``--k`` on the proxies (full resolution);
* ``bcicp-k20`` — :func:`matching.bcicp.bcicp_refine` with ``k_final=20`` (iterations at the
  initial size only, the former behaviour);
* ``bcicp`` — the same with ``k_final=--k`` (bidirectional upsampling 20 → k, then the
  iterations at k).

Coarse ground truth (protocol "per-vertex"): for coarse target vertex ỹ, among the fine target
vertices assigned to ỹ that carry a ground-truth row, take the one nearest to ỹ's position, its
first row j, the fine source vertex x = gt_A[j], and x̃ = assignment_A[x]. The error of a proxy
map p̃ (ỹ ↦ source proxy vertex) is D̃_A(p̃[ỹ], x̃) / sqrt(area Ã), D̃_A the proxy's dense
heat-method geodesics, averaged over the ỹ that have a truth (all of them on TOSCA). "sym" is
the minimum with the same against A's left/right-swapped truth. Protocol "rows" is the one of
scripts/bench_matching.py: mean over all fine truth rows j of D̃_A(p̃[a_B(gt_B[j])], a_A(gt_A[j]));
its floor (the best any proxy map can do, several rows landing on one ỹ) is reported.

Lifted to the fine meshes (what the hierarchy produces): C_{X,Y} = pinv(C_{Y,Ỹ}) C_{X̃,Ỹ}
C_{X,X̃}, all truncated to ``--k-lift`` (C_{X̃,Ỹ} = Φ̃_Yᵀ M̃_Y Φ̃_X[p̃] of the proxy point map at
that size), then p2p_21 = fmap_to_p2p(C_{X,Y}, Φ_X, Φ_Y); errors measured on the fine source
against the fine .vts truth (``--fine-rows`` random truth rows, heat-method geodesics, divided
by sqrt(area) = 1). Compared with ZoomOut run directly on the 5K meshes (``match_meshes``,
k = 100, k_init = 20, same settings as the project's baseline).

Examples::

    python scripts/bench_bcicp.py --verbose           # 20 pairs, all methods, k = 80
    python scripts/bench_bcicp.py --k 100 --k-lift 50 --no-fine
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from matching import Spectrum, match_meshes, read_vts
from matching.bcicp import BCICPOptions, bcicp_refine
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.geodesics import geodesic_distances, geodesic_matrix
from matching.icp import icp_refine
from matching.zoomout import zoomout
from simplify import read_mesh, simplify_mesh, validate_mesh
from simplify.atomic import write_atomic
from simplify.errors import FmapHierError
from simplify.operators import vertex_masses

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "tosca_5k"
DEFAULT_CACHE = Path("/tmp/bcicp_proxies")
N_COARSE = 600
K_FINE = 100


@dataclass
class ShapeData:
    name: str
    V: np.ndarray          # fine, unit area
    F: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray      # (n, K) M-orthonormal
    mass: np.ndarray
    gt: np.ndarray
    gt_sym: np.ndarray
    Vc: np.ndarray         # proxy, scaled by the fine scale (area ≈ 1)
    Fc: np.ndarray
    cevals: np.ndarray
    cevecs: np.ndarray
    cmass: np.ndarray
    assignment: np.ndarray
    fmap: np.ndarray       # C_{X,X̃} (K̃, K)
    Dc: np.ndarray         # proxy geodesics

    @property
    def carea(self) -> float:
        return float(self.cmass.sum())


def load_pairs(data: Path, stride: int) -> list[tuple[str, str]]:
    rows = [ln.split() for ln in (data / "test_pairs.txt").read_text().splitlines()]
    rows = [r[:2] for r in rows if len(r) >= 2]
    pairs = [tuple(r) for i, r in enumerate(rows) if i % stride == 0]
    return [p for p in pairs if all((data / f"{n}.off").is_file() for n in p)]


def load_shape(data: Path, name: str, cache: Path = DEFAULT_CACHE) -> ShapeData:
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"{name}_{N_COARSE}_k{K_FINE}.npz"
    V, F = validate_mesh(*read_mesh(data / f"{name}.off"))
    gt = read_vts(data / "corres" / f"{name}.vts")
    gt_sym = read_vts(data / "corres" / f"{name}.sym.vts")
    if path.is_file():
        z = np.load(path)
        d = {key: z[key] for key in z.files}
    else:
        s = simplify_mesh(V, F, N_COARSE, k=K_FINE)
        Vc = np.asarray(s.vertices) * s.scale
        Fc = np.asarray(s.faces)
        d = dict(evals=s.fine_eigenvalues, evecs=s.fine_eigenvectors,
                 Vc=Vc, Fc=Fc, cevals=s.coarse_eigenvalues, cevecs=s.coarse_eigenvectors,
                 assignment=np.asarray(s.assignment), fmap=s.fmap, scale=s.scale,
                 Dc=geodesic_matrix(Vc, Fc))
        write_atomic(path, lambda fh: np.savez(fh, **d), error=FmapHierError)
    Vu = V * float(d["scale"])
    return ShapeData(name=name, V=Vu, F=F, evals=d["evals"], evecs=d["evecs"],
                     mass=vertex_masses(Vu, F), gt=gt, gt_sym=gt_sym, Vc=d["Vc"],
                     Fc=d["Fc"].astype(np.int64), cevals=d["cevals"], cevecs=d["cevecs"],
                     cmass=vertex_masses(d["Vc"], d["Fc"]),
                     assignment=d["assignment"].astype(np.int64), fmap=d["fmap"], Dc=d["Dc"])


# ------------------------------------------------------------------------------ ground truth


def coarse_truth(A: ShapeData, B: ShapeData, gtA: np.ndarray) -> np.ndarray:
    """(m_B,) source proxy vertex for each target proxy vertex (-1 without truth); see the
    module docstring (protocol "per-vertex")."""
    nB = B.V.shape[0]
    first_row = np.full(nB, -1)
    rows = np.arange(B.gt.size)[::-1]
    first_row[B.gt[rows]] = rows                # last write wins → the first row
    has = first_row >= 0
    Vc_B = B.Vc
    d = np.linalg.norm(B.V - Vc_B[B.assignment], axis=1)
    d[~has] = np.inf
    mB = Vc_B.shape[0]
    best = np.full(mB, -1)
    order = np.lexsort((d, B.assignment))        # by coarse vertex, then distance
    a_sorted = B.assignment[order]
    starts = np.r_[0, np.flatnonzero(np.diff(a_sorted)) + 1]
    cand = order[starts]
    ok = np.isfinite(d[cand])
    best[a_sorted[starts][ok]] = cand[ok]
    out = np.full(mB, -1)
    valid = best >= 0
    out[valid] = A.assignment[gtA[first_row[best[valid]]]]
    return out


def coarse_errors(p2p_21: np.ndarray, A: ShapeData, truth: np.ndarray,
                  truth_sym: np.ndarray) -> tuple[float, float]:
    """Mean direct and symmetry-aware (per-vertex minimum) proxy errors."""
    ok = (truth >= 0) & (truth_sym >= 0)
    e = A.Dc[p2p_21[ok], truth[ok]]
    es = A.Dc[p2p_21[ok], truth_sym[ok]]
    s = np.sqrt(A.carea)
    return float(e.mean() / s), float(np.minimum(e, es).mean() / s)


def rows_error(p2p_21: np.ndarray, A: ShapeData, B: ShapeData) -> float:
    return float(A.Dc[p2p_21[B.assignment[B.gt]], A.assignment[A.gt]].mean()
                 / np.sqrt(A.carea))


def rows_floor(A: ShapeData, B: ShapeData) -> float:
    """Best mean "rows" error of any proxy map (one image per target proxy vertex)."""
    yb = B.assignment[B.gt]
    xa = A.assignment[A.gt]
    mB = B.Vc.shape[0]
    total = 0.0
    # cost[c, ỹ] = Σ_{rows j at ỹ} D̃(c, x̃_j): one sparse product.
    import scipy.sparse as sp
    S = sp.csr_matrix((np.ones(yb.size), (xa, yb)), shape=(A.Vc.shape[0], mB))
    cost = A.Dc @ S.toarray()
    total = cost.min(axis=0).sum()
    return float(total / yb.size / np.sqrt(A.carea))


class FineTable:
    """Geodesic distances on the fine source from a fixed random subset of truth rows."""

    def __init__(self, A: ShapeData, n_rows: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.rows = np.sort(rng.choice(A.gt.size, min(n_rows, A.gt.size), replace=False))
        src = np.unique(np.r_[A.gt[self.rows], A.gt_sym[self.rows]])
        self.index = np.full(A.V.shape[0], -1)
        self.index[src] = np.arange(src.size)
        self.D = geodesic_distances(A.V, A.F, src)
        self.A = A

    def errors(self, p2p_21: np.ndarray, B: ShapeData) -> tuple[float, float]:
        r = self.rows
        img = p2p_21[B.gt[r]]
        e = self.D[self.index[self.A.gt[r]], img]
        es = self.D[self.index[self.A.gt_sym[r]], img]
        return float(e.mean()), float(np.minimum(e, es).mean())


# ------------------------------------------------------------------------------ methods


def lift(A: ShapeData, B: ShapeData, p2p_c: np.ndarray, k: int) -> np.ndarray:
    """Fine p2p_21 from a proxy p2p_21 through C_{X,Y} = pinv(C_{Y,Ỹ}) C_{X̃,Ỹ} C_{X,X̃}."""
    Cc = p2p_to_fmap(p2p_c, A.cevecs[:, :k], B.cevecs[:, :k], B.cmass)
    C = np.linalg.pinv(B.fmap[:k, :k]) @ Cc @ A.fmap[:k, :k]
    return fmap_to_p2p(C, A.evecs[:, :k], B.evecs[:, :k])


def run_pair(A: ShapeData, B: ShapeData, args, table: FineTable) -> dict:
    spec = lambda S: Spectrum(S.cevals, S.cevecs, S.cmass)  # noqa: E731
    k = args.k
    r = match_meshes(A.Vc, A.Fc, B.Vc, B.Fc, refine="none", k=max(k, 20), k_init=20,
                     spectrum1=spec(A), spectrum2=spec(B), threads=None)
    C0 = r.fmap_init
    out = {}
    t0 = time.perf_counter()
    p_init = fmap_to_p2p(C0, A.cevecs[:, :20], B.cevecs[:, :20])
    out["init"] = (p_init, time.perf_counter() - t0)
    t0 = time.perf_counter()
    res = icp_refine(C0, A.cevecs[:, :20], B.cevecs[:, :20])
    out["icp"] = (res.p2p_21, time.perf_counter() - t0)
    t0 = time.perf_counter()
    res = zoomout(C0, A.cevecs, B.cevecs, B.cmass, k_final=k)
    out["zoomout"] = (res.p2p_21, time.perf_counter() - t0)
    if "bcicp" in args.methods:
        t0 = time.perf_counter()
        res = bcicp_refine(A.Vc, A.Fc, A.cevals, A.cevecs, A.cmass, B.Vc, B.Fc, B.cevals,
                           B.cevecs, B.cmass, fmap_12=C0, geodesics1=A.Dc, geodesics2=B.Dc,
                           options=BCICPOptions(k_final=k))
        out["bcicp"] = (res.p2p_21, time.perf_counter() - t0)
    if "bcicp-k20" in args.methods:
        # the refinement at the initial size only (k_final = 20, no upsampling): the old default
        t0 = time.perf_counter()
        res = bcicp_refine(A.Vc, A.Fc, A.cevals, A.cevecs, A.cmass, B.Vc, B.Fc, B.cevals,
                           B.cevecs, B.cmass, fmap_12=C0, geodesics1=A.Dc, geodesics2=B.Dc,
                           options=BCICPOptions(k_final=20))
        out["bcicp-k20"] = (res.p2p_21, time.perf_counter() - t0)
    truth = coarse_truth(A, B, A.gt)
    truth_sym = coarse_truth(A, B, A.gt_sym)
    rec = {"floor_rows": rows_floor(A, B)}
    for name, (p, sec) in out.items():
        e, es = coarse_errors(p, A, truth, truth_sym)
        rec[name] = dict(err=e, err_sym=es, rows=rows_error(p, A, B), sec=sec)
        for kl in (args.k_lift if args.lift else []):
            fine = lift(A, B, p, kl)
            rec[name][f"lift{kl}"], rec[name][f"lift{kl}_sym"] = table.errors(fine, B)
    if args.fine:
        spec_f = lambda S: Spectrum(S.evals, S.evecs, S.mass)  # noqa: E731
        t0 = time.perf_counter()
        rf = match_meshes(A.V, A.F, B.V, B.F, refine="zoomout", k=K_FINE, k_init=20,
                          spectrum1=spec_f(A), spectrum2=spec_f(B), threads=None)
        e, es = table.errors(rf.p2p_21, B)
        rec["fine_zoomout"] = dict(fine=e, fine_sym=es, sec=time.perf_counter() - t0)
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--stride", type=int, default=7, help="every n-th test pair (7 → 20 pairs)")
    ap.add_argument("--max-pairs", type=int, default=None)
    ap.add_argument("--k", type=int, default=80,
                    help="final basis size of ZoomOut and BCICP on the proxies")
    ap.add_argument("--k-lift", default="50,80",
                    help="basis sizes of the lift, comma-separated")
    ap.add_argument("--fine-rows", type=int, default=1000)
    ap.add_argument("--methods", default="init,icp,zoomout,bcicp-k20,bcicp")
    ap.add_argument("--bcicp-kw", default="", help="extra bcicp_refine options, 'a=1, b=2'")
    ap.add_argument("--no-lift", dest="lift", action="store_false")
    ap.add_argument("--no-fine", dest="fine", action="store_false")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    args.k_lift = [int(x) for x in args.k_lift.split(",") if x]
    pairs = load_pairs(args.data, args.stride)[: args.max_pairs]
    recs = []
    shapes: dict[str, ShapeData] = {}
    tables: dict[str, FineTable] = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for a, b in pairs:
            for n in (a, b):
                if n not in shapes:
                    shapes[n] = load_shape(args.data, n, args.cache)
            A, B = shapes[a], shapes[b]
            if a not in tables:
                tables.clear()
                tables[a] = FineTable(A, args.fine_rows) if (args.lift or args.fine) else None
            rec = run_pair(A, B, args, tables[a])
            recs.append(rec)
            if args.verbose:
                print(a, b, {m: round(v["err"] * 1e3, 1) for m, v in rec.items()
                             if isinstance(v, dict) and "err" in v}, flush=True)
    methods = [m for m in ("init", "icp", "zoomout", "bcicp-k20", "bcicp", "fine_zoomout")
               if m in recs[0]]
    print(f"{len(recs)} pairs, proxies {N_COARSE} vertices, proxy k = {args.k}; "
          f"errors ×10⁻³ (direct / symmetry-aware)")
    print(f"rows-protocol floor: {1e3 * np.mean([r['floor_rows'] for r in recs]):.1f}")
    lifts = [f"lift{kl}" for kl in args.k_lift] + ["fine"]
    print("| method | proxy err | proxy rows | " + " | ".join(
        f"5K {x.replace('lift', 'lift k=')}" for x in lifts) + " | s/pair |")
    print("|---" * (4 + len(lifts)) + "|")
    for m in methods:
        def col(key, scale=1e3, fmt=".1f", m=m):
            vals = [r[m][key] for r in recs if key in r[m]]
            vs = [r[m][key + "_sym"] for r in recs if key + "_sym" in r[m]]
            if not vals:
                return "–"
            txt = f"{scale * np.mean(vals):{fmt}}"
            return txt + (f" / {scale * np.mean(vs):{fmt}}" if vs else "")
        cells = [col("err", 1e3) if "err" in recs[0][m] else "–", col("rows")]
        cells += [col(x) for x in lifts] + [col("sec", 1, ".2f")]
        print(f"| {m} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
