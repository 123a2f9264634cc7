#!/usr/bin/env python
"""Benchmark :func:`matching.match_meshes` on the TOSCA 5K test pairs, with pyFM as a yardstick.

For every pair (A, B) of ``test_pairs.txt`` whose meshes and ground truth are present, A is
shape 1 and B shape 2: each method gives p2p_21 (B → A) and is judged on A, the shape the map
points into, against the ground truth ``corres/A.vts`` ↔ ``corres/B.vts``:

* **err** — mean over the ground-truth rows of ε_j = d_A(p2p_21[gt_B[j]], gt_A[j]) / sqrt(area_A),
  d_A the heat-method geodesic distance (:mod:`matching.geodesics`);
* **sym err** — mean of min(ε_j, ε_j^sym), ε_j^sym the same against the left/right-swapped truth
  ``corres/A.sym.vts`` (intrinsic methods cannot tell a shape from its mirror image);
* **flipped** — fraction of pairs whose map is the mirror image: mean ε > FLIP_RATIO (2) × mean
  ε^sym (the direct error is clearly larger than the error against the swapped truth);
* **s/pair** — ``MatchResult.timings["total"] − timings["eigensolve"]`` (descriptors, initial
  map, refinement), the eigenpairs being computed once per shape beforehand and passed as
  ``spectrum1``/``spectrum2``; **refine s** — the refinement stage alone.

Geodesic distances from the unique ground-truth vertices of shape 1 (∪ its symmetric truth) are
solved once per shape 1 and every method's map is evaluated from that table by lookup, so the
evaluation costs one heat-method solve per unique source per shape, not per map.

BCICP builds dense geodesic matrices, so it runs on ``--bcicp-vertices`` (600) vertex proxies
made by ``simplify.simplify_mesh(V, F, 600, k=50)``: the ground truth moves to the proxy through
the collapse assignment (gt ↦ ``assignment[gt]``) and the proxy map is evaluated on the proxy of
shape 1 (its own geodesics and area). Several fine truth rows can land on one proxy vertex, so
even a perfect proxy map has a small non-zero error floor; the BCICP row is not directly
comparable to the 5K rows. Its time includes the dense proxy geodesics BCICP computes itself.

ZoomOut runs twice: ``zoomout`` is ``match_meshes``'s default (the accelerated variant on
``zoomout_samples`` farthest-point samples with step ``zoomout_step``; ``--zoomout-samples`` and
``--zoomout-step`` override them) and ``zoomout-full`` every step at full resolution with step 1
(``zoomout_samples=None, zoomout_step=1``), the algorithm pyFM's ``zoomout_refine`` implements
(``--zoomout-precision double`` for bit-for-bit double-precision steps, as pyFM computes them;
both rows use it, and ``--zoomout-final-iterations`` applies to the ``zoomout`` row only).
``--stride S --offset O`` runs every S-th pair from the O-th, a subset spread over all classes
(``--stride 2`` with offsets 0 and 1 splits the 134 pairs into two runs of 67).

pyFM reference (``--pyfm``, on by default): pyFM's ``zoomout_refine`` runs on OUR eigenvectors
and OUR initial map (``MatchResult.fmap_init`` of the zoomout run) from k_init to k in steps of
1, with A2 = our lumped mass, on the same pairs in the same process; its row adds our
descriptor+init time to its refinement time, and the ratio column is each ZoomOut row's
refinement time / pyFM's on the same pairs. pyFM (distribution ``pyfmaps``) is a
benchmark-only dependency, never a runtime one. ``--pyfm-perturb EPS`` runs pyFM a second time
from the init with every entry × (1 + EPS·N(0, 1)) (seeded by the pair's names): how far the
mean moves when only a negligible change of the start does, i.e. the resolution at which two
ZoomOut implementations can be compared on these pairs. With a pyFM run, the report also
compares each ZoomOut row and the perturbed pyFM with pyFM pair by pair (mean difference with
a paired-bootstrap 95 % interval, median difference, share of pairs ≤ pyFM).
``--combine A.jsonl B.jsonl`` runs nothing and summarises the records of earlier runs together
(e.g. the two halves of ``--stride 2``).

Examples::

    python scripts/bench_matching.py --pairs 10
    python scripts/bench_matching.py --markdown | tee /tmp/bench_matching_full.txt
    python scripts/bench_matching.py --methods zoomout --no-pyfm --k 50 --k-init 20
    python scripts/bench_matching.py --methods zoomout,zoomout-full --zoomout-samples 1000
    python scripts/bench_matching.py --methods zoomout --pyfm-perturb 1e-4 --stride 2 \
        --offset 0 --records /tmp/a.jsonl          # and --offset 1 --records /tmp/b.jsonl
    python scripts/bench_matching.py --combine /tmp/a.jsonl /tmp/b.jsonl --markdown
"""

# pyFM reference version measured with: pyfmaps==1.3.1 (pip install pyfmaps==1.3.1).

from __future__ import annotations

import argparse
import importlib.metadata
import inspect
import json
import math
import signal
import sys
import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_info, threadpool_limits

from matching import MatchingError, Spectrum, match_meshes, mesh_spectrum, read_vts
from matching.api import REFINEMENTS
from matching.geodesics import geodesic_distances
from simplify import read_mesh, simplify_mesh, validate_mesh
from simplify.operators import surface_area

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "tosca_5k"
DEFAULT_METHODS = "none,icp,zoomout,zoomout-full,bcicp"
#: Key of the pyFM reference in the per-pair records.
PYFM = "pyFM"
#: Key of the pyFM run from the perturbed initial map (``--pyfm-perturb``).
PYFM_PERTURBED = "pyFM-perturbed"
#: Paired-bootstrap resamples of the per-pair error differences (seeded, so reproducible).
BOOTSTRAP = 10_000
#: ZoomOut variants: the default (possibly sample-accelerated) one and full resolution.
ZOOMOUT_METHODS = ("zoomout", "zoomout-full")
METHODS = REFINEMENTS + ("zoomout-full",)
PYFM_PIN = "pyfmaps==1.3.1"
#: A pair is "flipped" when its mean direct error exceeds this times its mean error against the
#: symmetric (left/right-swapped) truth of shape 1.
FLIP_RATIO = 2.0
#: Fine-shape geodesic tables kept in memory (each ~170 MB at 4,300 sources × 5,000 vertices);
#: test_pairs.txt is grouped by shape 1, so two suffice.
TABLE_CACHE = 2


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------


def shape_files(data: Path, name: str) -> tuple[Path, Path, Path]:
    """Mesh, ground truth and symmetric ground truth of one shape."""
    return (data / f"{name}.off", data / "corres" / f"{name}.vts",
            data / "corres" / f"{name}.sym.vts")


def read_pairs(data: Path) -> tuple[list[tuple[str, str]], int]:
    """Pairs of ``test_pairs.txt`` whose shapes have all their files; and the number listed."""
    listed = []
    for line in (data / "test_pairs.txt").read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2:
            listed.append((parts[0], parts[1]))
    present = [(a, b) for a, b in listed
               if all(p.is_file() for p in shape_files(data, a) + shape_files(data, b))]
    return present, len(listed)


@dataclass
class Proxy:
    """A ``--bcicp-vertices`` proxy of a shape: mesh, unit-area spectrum, fine → proxy map."""

    V: np.ndarray
    F: np.ndarray
    spectrum: Spectrum
    assignment: np.ndarray
    area: float
    t_simplify: float
    t_eigen: float


@dataclass
class Shape:
    """A fine shape, its unit-area spectrum (computed once) and its ground truth."""

    name: str
    V: np.ndarray
    F: np.ndarray
    spectrum: Spectrum
    area: float
    gt: np.ndarray
    gt_sym: np.ndarray
    t_eigen: float
    proxy: Proxy | None = None


def load_shape(data: Path, name: str, k: int) -> Shape:
    """Read a shape and solve its k smallest eigenpairs (timed)."""
    mesh, gt_path, sym_path = shape_files(data, name)
    V, F = validate_mesh(*read_mesh(mesh))
    t0 = time.perf_counter()
    _, spectrum = mesh_spectrum(V, F, k)
    t_eigen = time.perf_counter() - t0
    return Shape(name, V, F, spectrum, surface_area(V, F), read_vts(gt_path),
                 read_vts(sym_path), t_eigen)


def make_proxy(shape: Shape, n_vertices: int, k: int) -> Proxy:
    """Simplify a shape to ``n_vertices`` (spectral cost, K = 50) and solve the proxy's spectrum."""
    t0 = time.perf_counter()
    res = simplify_mesh(shape.V, shape.F, n_vertices, k=50)
    t_simplify = time.perf_counter() - t0
    Vp, Fp = validate_mesh(res.vertices, res.faces)
    t0 = time.perf_counter()
    _, spectrum = mesh_spectrum(Vp, Fp, min(k, Vp.shape[0] - 1))
    t_eigen = time.perf_counter() - t0
    return Proxy(Vp, Fp, spectrum, np.asarray(res.assignment, dtype=np.int64),
                 surface_area(Vp, Fp), t_simplify, t_eigen)


# ---------------------------------------------------------------------------------------------
# evaluation
# ---------------------------------------------------------------------------------------------


@dataclass
class DistanceTable:
    """Geodesic distances from a set of source vertices of shape 1 to all its vertices.

    ``rows[v]`` is the row of source vertex v in ``D`` (−1 for non-sources); ``D`` is (s, n1),
    already divided by sqrt(area_1).
    """

    rows: np.ndarray
    D: np.ndarray
    seconds: float

    def lookup(self, targets: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """Normalised d_1(predicted[j], targets[j]) for (r,) arrays of shape-1 vertices."""
        return self.D[self.rows[targets], predicted]


def distance_table(V: np.ndarray, F: np.ndarray, area: float,
                   sources: np.ndarray) -> DistanceTable:
    """Heat-method distances from the unique ``sources`` (one solve each), normalised."""
    t0 = time.perf_counter()
    uniq = np.unique(sources)
    D = geodesic_distances(V, F, uniq, method="heat") / math.sqrt(area)
    rows = np.full(V.shape[0], -1, dtype=np.int64)
    rows[uniq] = np.arange(uniq.size)
    return DistanceTable(rows, D, time.perf_counter() - t0)


@dataclass
class PairErrors:
    direct: float   # mean ε_j
    sym: float      # mean min(ε_j, ε_j^sym)
    vs_sym: float   # mean ε_j^sym

    @property
    def flipped(self) -> bool:
        return self.direct > FLIP_RATIO * self.vs_sym


def pair_errors(table: DistanceTable, p2p_21: np.ndarray, gt_1: np.ndarray,
                gt_1_sym: np.ndarray, gt_2: np.ndarray) -> PairErrors:
    """Mean direct, symmetry-aware and vs-symmetric-truth errors of one map, by table lookup."""
    predicted = np.asarray(p2p_21)[gt_2]
    e = table.lookup(gt_1, predicted)
    e_sym = table.lookup(gt_1_sym, predicted)
    return PairErrors(float(e.mean()), float(np.minimum(e, e_sym).mean()), float(e_sym.mean()))


def proxy_error_floor(table: DistanceTable, q1: np.ndarray, q2: np.ndarray,
                      n2: int) -> float:
    """Smallest mean direct error any proxy map can reach given the moved truth (q1[j] ↔ q2[j]).

    Each proxy vertex v of shape 2 may carry several truth rows; the best single image c of v
    minimises Σ_{j: q2[j] = v} d_1(c, q1[j]). With the (n2 × s) count matrix N[v, row(q1[j])]
    that sum is (N D)[v, c], so the floor is Σ_v min_c (N D)[v, c] / r.
    """
    rows = table.rows[q1]
    N = sp.csr_matrix((np.ones(q1.size), (q2, rows)), shape=(n2, table.D.shape[0]))
    S = np.asarray(N @ table.D)
    return float(S.min(axis=1).sum() / q1.size)


# ---------------------------------------------------------------------------------------------
# pyFM reference
# ---------------------------------------------------------------------------------------------


def import_pyfm():
    """pyFM's ``zoomout_refine`` and the installed pyfmaps version, or (None, None)."""
    try:
        from pyFM.refine.zoomout import zoomout_refine
    except ImportError:
        return None, None
    try:
        version = importlib.metadata.version("pyfmaps")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    return zoomout_refine, version


def pyfm_zoomout(zoomout_refine, fmap_init: np.ndarray, s1: Spectrum, s2: Spectrum, k: int,
                 n_jobs: int) -> tuple[np.ndarray, float]:
    """pyFM ZoomOut from ``fmap_init`` (k_init × k_init) to k × k, step 1: (p2p_21, seconds).

    Uses the same M-orthonormal eigenvectors, and A2 = the lumped mass of shape 2, so each step
    is C = Φ2ᵀ M2 Φ1[p2p] exactly as ours.
    """
    nit = k - fmap_init.shape[0]
    t0 = time.perf_counter()
    _, p2p = zoomout_refine(fmap_init, s1.evecs[:, :k], s2.evecs[:, :k], nit=nit, step=1,
                            A2=s2.mass, return_p2p=True, n_jobs=n_jobs)
    return np.asarray(p2p), time.perf_counter() - t0


def perturbed_init(fmap_init: np.ndarray, eps: float, pair: tuple[str, str]) -> np.ndarray:
    """C ⊙ (1 + eps·N(0, 1)): every entry moved by a relative eps (seed from the pair names).

    pyFM from this map measures the benchmark's resolution: how far the mean error moves when
    nothing but rounding-level noise changes (a relative 1e-9 is far below anything that tells
    two implementations of the same map apart).
    """
    seed = zlib.crc32(f"{pair[0]}→{pair[1]}".encode())
    noise = np.random.default_rng(seed).standard_normal(fmap_init.shape)
    return fmap_init * (1.0 + eps * noise)


def paired_differences(ours: np.ndarray, ref: np.ndarray, *, seed: int = 0) -> dict[str, float]:
    """Per-pair error differences ours − ref: mean, paired-bootstrap 95 % interval of the mean
    (:data:`BOOTSTRAP` resamples of the pairs), median, share of pairs with ours ≤ ref, and share
    with equal errors (|difference| < 1e-12)."""
    d = np.asarray(ours, dtype=np.float64) - np.asarray(ref, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, size=(BOOTSTRAP, d.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return {"mean": float(d.mean()), "lo": float(lo), "hi": float(hi),
            "median": float(np.median(d)), "le": float(np.mean(d <= 1e-12)),
            "equal": float(np.mean(np.abs(d) < 1e-12))}


# ---------------------------------------------------------------------------------------------
# table
# ---------------------------------------------------------------------------------------------


@dataclass
class Run:
    """One method's result on one pair."""

    errors: PairErrors
    seconds: float  # descriptors + initial map + refinement
    refine: float   # refinement alone


def _run_record(err: PairErrors, seconds: float, refine: float) -> dict:
    return {"direct": err.direct, "sym": err.sym, "vs_sym": err.vs_sym, "seconds": seconds,
            "refine": refine}


@dataclass
class MethodStats:
    runs: list[Run] = field(default_factory=list)
    failures: int = 0


def format_table(headers: list[str], rows: list[list[str]], markdown: bool) -> str:
    """Markdown table, or plain columns (first column left-aligned, the rest right-aligned)."""
    if markdown:
        lines = ["| " + " | ".join(headers) + " |",
                 "|" + "|".join(["---"] + ["---:"] * (len(headers) - 1)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]

    def fmt(cells):
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True)))

    return "\n".join([fmt(headers), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows])


def mean(values) -> float:
    return float(np.mean(values)) if len(values) else math.nan


HEADERS = ["method", "pairs", "err ×1e3", "sym err ×1e3", "flipped %", "s/pair", "refine s",
           "zoomout/pyFM time"]


def summary_rows(stats: dict[str, MethodStats],
                 ratios: dict[str, float]) -> list[list[str]]:
    """One row per method: means over its pairs (errors ×1e3, flipped in %, seconds)."""
    rows = []
    for method, st in stats.items():
        n = len(st.runs)
        count = f"{n}" + (f" ({st.failures} failed)" if st.failures else "")
        if n == 0:
            rows.append([method, count, "-", "-", "-", "-", "-", ""])
            continue
        flipped = 100.0 * sum(r.errors.flipped for r in st.runs) / n
        ratio_cell = f"{ratios[method]:.2f}" if method in ratios else ""
        rows.append([method, count,
                     f"{1e3 * mean([r.errors.direct for r in st.runs]):.1f}",
                     f"{1e3 * mean([r.errors.sym for r in st.runs]):.1f}",
                     f"{flipped:.1f}", f"{mean([r.seconds for r in st.runs]):.2f}",
                     f"{mean([r.refine for r in st.runs]):.2f}", ratio_cell])
    return rows


# ---------------------------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------------------------


class Bench:
    """Shapes, spectra and geodesic tables cached across pairs, and the per-method statistics."""

    def __init__(self, args: argparse.Namespace, zoomout_refine, pyfm_version: str | None):
        self.args = args
        self.zoomout_refine = zoomout_refine
        self.pyfm_label = f"pyFM zoomout {pyfm_version}"
        self.perturbed_label = (f"pyFM zoomout {pyfm_version}, init ×(1 + "
                                f"{args.pyfm_perturb:g}·N(0,1))")
        self.shapes: dict[str, Shape] = {}
        self.tables: OrderedDict[str, DistanceTable] = OrderedDict()
        self.table_seconds: dict[str, float] = {}
        self.proxy_tables: dict[str, DistanceTable] = {}
        names = list(args.methods) + ([self.pyfm_label] if zoomout_refine else [])
        if zoomout_refine and args.pyfm_perturb:
            names.append(self.perturbed_label)
        self.stats = {m: MethodStats() for m in names}
        # Per pair with a pyFM run: refinement seconds of pyFM and of each ZoomOut variant.
        self.pyfm_pairs: list[dict[str, float]] = []
        self.pyfm_agreement: dict[str, list[float]] = {m: [] for m in ZOOMOUT_METHODS}
        self.proxy_floors: list[float] = []
        # Per pair with a pyFM run: direct error of pyFM and of every other row, for the
        # paired comparison.
        self.paired: list[dict[str, float]] = []

    def shape(self, name: str) -> Shape:
        if name not in self.shapes:
            self.shapes[name] = load_shape(self.args.data, name, self.args.k)
        shape = self.shapes[name]
        if "bcicp" in self.args.methods and shape.proxy is None:
            shape.proxy = make_proxy(shape, self.args.bcicp_vertices, self.args.k)
        return shape

    def table(self, shape: Shape) -> DistanceTable:
        """Geodesic table of a fine shape 1 from its truth ∪ symmetric truth (LRU cache)."""
        if shape.name in self.tables:
            self.tables.move_to_end(shape.name)
        else:
            self.tables[shape.name] = distance_table(
                shape.V, shape.F, shape.area, np.concatenate([shape.gt, shape.gt_sym]))
            self.table_seconds.setdefault(shape.name, self.tables[shape.name].seconds)
            while len(self.tables) > TABLE_CACHE:
                self.tables.popitem(last=False)
        return self.tables[shape.name]

    def proxy_table(self, shape: Shape) -> DistanceTable:
        if shape.name not in self.proxy_tables:
            p = shape.proxy
            self.proxy_tables[shape.name] = distance_table(p.V, p.F, p.area,
                                                           np.arange(p.V.shape[0]))
        return self.proxy_tables[shape.name]

    def run_method(self, method: str, s1: Shape, s2: Shape):
        """(errors, MatchResult, proxy error floor or None) of one method on one pair."""
        args = self.args
        if method != "bcicp":
            kw = {}
            if method in ZOOMOUT_METHODS:
                kw["zoomout_search_precision"] = args.zoomout_precision
            if method == "zoomout-full":
                kw["zoomout_samples"] = None
                kw["zoomout_step"] = 1  # the algorithm pyFM's zoomout_refine implements
                kw["zoomout_final_iterations"] = 0
            elif method == "zoomout":
                if args.zoomout_samples is not None:
                    kw["zoomout_samples"] = args.zoomout_samples
                if args.zoomout_step is not None:
                    kw["zoomout_step"] = args.zoomout_step
                if args.zoomout_final_iterations is not None:
                    kw["zoomout_final_iterations"] = args.zoomout_final_iterations
            res = match_meshes(s1.V, s1.F, s2.V, s2.F, refine=method.removesuffix("-full"),
                               k=args.k, k_init=args.k_init, spectrum1=s1.spectrum,
                               spectrum2=s2.spectrum, **kw)
            return pair_errors(self.table(s1), res.p2p_21, s1.gt, s1.gt_sym, s2.gt), res, None
        p1, p2 = s1.proxy, s2.proxy
        kp = min(args.k, p1.spectrum.evecs.shape[1], p2.spectrum.evecs.shape[1])
        res = match_meshes(p1.V, p1.F, p2.V, p2.F, refine="bcicp", k=kp,
                           k_init=min(args.k_init, kp), spectrum1=p1.spectrum,
                           spectrum2=p2.spectrum)
        table = self.proxy_table(s1)
        q1, q2 = p1.assignment[s1.gt], p2.assignment[s2.gt]
        err = pair_errors(table, res.p2p_21, q1, p1.assignment[s1.gt_sym], q2)
        return err, res, proxy_error_floor(table, q1, q2, p2.V.shape[0])

    def run_pair(self, a: str, b: str) -> dict:
        """Run every method on (a, b) and return the pair's record (JSON-serialisable)."""
        s1, s2 = self.shape(a), self.shape(b)
        if not s1.gt.size == s1.gt_sym.size == s2.gt.size:
            # Row j of A.vts matches row j of B.vts: unequal lengths mean broken ground truth.
            return {"pair": [a, b], "skipped": f"ground-truth lengths differ ({s1.gt.size}, "
                                               f"{s1.gt_sym.size} sym, {s2.gt.size})"}
        rec: dict = {"pair": [a, b], "runs": {}, "failed": [], "floor": None, "pyfm": None,
                     "agreement": {}}
        zoomout_res = {}
        for method in self.args.methods:
            try:
                err, res, floor = self.run_method(method, s1, s2)
            except MatchingError as exc:
                rec["failed"].append(method)
                print(f"  {a}→{b} {method}: {exc}", file=sys.stderr)
                continue
            if floor is not None:
                rec["floor"] = floor
            rec["runs"][method] = _run_record(err, res.timings["total"]
                                              - res.timings["eigensolve"], res.timings["refine"])
            if method in ZOOMOUT_METHODS:
                zoomout_res[method] = res
        if self.zoomout_refine is not None and zoomout_res:
            # The initial map does not depend on the refinement: any ZoomOut run's will do.
            ref = next(iter(zoomout_res.values()))
            p2p, seconds = pyfm_zoomout(self.zoomout_refine, ref.fmap_init, s1.spectrum,
                                        s2.spectrum, self.args.k, self.args.threads)
            err = pair_errors(self.table(s1), p2p, s1.gt, s1.gt_sym, s2.gt)
            # Same descriptors and initial map as our zoomout run, pyFM's refinement.
            t = ref.timings
            rec["runs"][PYFM] = _run_record(
                err, t["total"] - t["eigensolve"] - t["refine"] + seconds, seconds)
            rec["pyfm"] = {m: res.timings["refine"] for m, res in zoomout_res.items()}
            rec["pyfm"][PYFM] = seconds
            rec["agreement"] = {m: float(np.mean(p2p == res.p2p_21))
                                for m, res in zoomout_res.items()}
            if self.args.pyfm_perturb:
                p2p_p, seconds_p = pyfm_zoomout(
                    self.zoomout_refine, perturbed_init(ref.fmap_init, self.args.pyfm_perturb,
                                                        (a, b)),
                    s1.spectrum, s2.spectrum, self.args.k, self.args.threads)
                err = pair_errors(self.table(s1), p2p_p, s1.gt, s1.gt_sym, s2.gt)
                rec["runs"][PYFM_PERTURBED] = _run_record(
                    err, t["total"] - t["eigensolve"] - t["refine"] + seconds_p, seconds_p)
                rec["agreement"][PYFM_PERTURBED] = float(np.mean(p2p == p2p_p))
        return rec

    def commit(self, rec: dict) -> str:
        """Add a pair's record to the statistics; the pair's one-line summary."""
        if "skipped" in rec:
            return f"skipped, {rec['skipped']}"
        cells = [f"{m} failed" for m in rec["failed"]]
        for m in rec["failed"]:
            self.stats[m].failures += 1
        for key, d in rec["runs"].items():
            method = {PYFM: self.pyfm_label, PYFM_PERTURBED: self.perturbed_label}.get(key, key)
            r = Run(PairErrors(d["direct"], d["sym"], d["vs_sym"]), d["seconds"], d["refine"])
            self.stats[method].runs.append(r)
            cells.append(f"{key} {1e3 * r.errors.direct:.1f}/{1e3 * r.errors.sym:.1f}"
                         + ("F" if r.errors.flipped else ""))
        if rec["pyfm"] is not None:
            self.pyfm_pairs.append(rec["pyfm"])
            for m, value in rec["agreement"].items():
                self.pyfm_agreement.setdefault(m, []).append(value)
            if PYFM in rec["runs"]:
                self.paired.append({key: d["direct"] for key, d in rec["runs"].items()})
        if rec["floor"] is not None:
            self.proxy_floors.append(rec["floor"])
        return "  ".join(cells)

    def report(self, markdown: bool, seconds: float) -> None:
        args = self.args
        ratios = {}
        for m in ZOOMOUT_METHODS:
            both = [p for p in self.pyfm_pairs if m in p]
            theirs = sum(p[PYFM] for p in both)
            if both and theirs > 0:
                ratios[m] = sum(p[m] for p in both) / theirs
        print()
        print(format_table(HEADERS, summary_rows(self.stats, ratios), markdown))
        print()
        print("s/pair = descriptors + initial map + refinement (eigensolve excluded); refine s = "
              "refinement alone; zoomout/pyFM time = Σ our ZoomOut refinement time / Σ pyFM's "
              "(same pairs, same init).")
        for m, values in self.pyfm_agreement.items():
            if values:
                name = "pyFM from the perturbed init" if m == PYFM_PERTURBED else f"our {m}"
                print(f"pyFM vs {name}: identical point-map entries {100 * mean(values):.2f}% "
                      f"(mean over pairs)")
        self.report_paired(markdown)
        if self.proxy_floors:
            print(f"bcicp proxy error floor (best possible proxy map under the moved truth): "
                  f"mean err ×1e3 = {1e3 * mean(self.proxy_floors):.1f}")
        fine = list(self.shapes.values())
        if fine:
            sizes = sorted({s.V.shape[0] for s in fine})
            size_text = f"{sizes[0]}" if len(sizes) == 1 else f"{sizes[0]}–{sizes[-1]}"
            print(f"per-shape eigensolve (k = {args.k}, {size_text} vertices): mean "
                  f"{mean([s.t_eigen for s in fine]):.2f} s over {len(fine)} shapes "
                  f"(not in s/pair)")
        prox = [s.proxy for s in fine if s.proxy is not None]
        if prox:
            print(f"per-shape proxy ({args.bcicp_vertices} V): simplify_mesh mean "
                  f"{mean([p.t_simplify for p in prox]):.2f} s, proxy eigensolve mean "
                  f"{mean([p.t_eigen for p in prox]):.3f} s (not in s/pair)")
        if self.table_seconds:
            print(f"evaluation: geodesic table per shape 1 mean "
                  f"{mean(list(self.table_seconds.values())):.1f} s over "
                  f"{len(self.table_seconds)} shapes")
        if math.isfinite(seconds):
            print(f"whole run {seconds:.0f} s")

    def report_paired(self, markdown: bool) -> None:
        """Each ZoomOut row (and pyFM from the perturbed init) against pyFM, pair by pair."""
        keys = [k for k in (*ZOOMOUT_METHODS, PYFM_PERTURBED)
                if self.paired and all(k in p for p in self.paired)]
        if not keys:
            return
        ref = np.array([p[PYFM] for p in self.paired])
        rows = []
        for k in keys:
            st = paired_differences(np.array([p[k] for p in self.paired]), ref)
            name = self.perturbed_label if k == PYFM_PERTURBED else k
            rows.append([name, f"{len(ref)}", f"{1e3 * st['mean']:+.2f}",
                         f"{1e3 * st['lo']:+.2f} … {1e3 * st['hi']:+.2f}",
                         f"{1e3 * st['median']:+.2f}", f"{100 * st['le']:.0f}",
                         f"{100 * st['equal']:.0f}"])
        print()
        print(format_table(["vs pyFM", "pairs", "mean diff ×1e3", "95 % bootstrap ×1e3",
                            "median diff ×1e3", "≤ pyFM %", "equal %"], rows, markdown))
        print(f"(per pair: direct error − pyFM's; interval: paired bootstrap of the mean, "
              f"{BOOTSTRAP} resamples)")


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA,
                    help="folder with NAME.off, corres/NAME.vts, corres/NAME.sym.vts and "
                         "test_pairs.txt (default: %(default)s)")
    ap.add_argument("--pairs", type=int, default=None,
                    help="run only the first N available pairs of test_pairs.txt")
    ap.add_argument("--methods", default=DEFAULT_METHODS,
                    help=f"comma-separated methods among {','.join(METHODS)} "
                         f"(default: %(default)s)")
    ap.add_argument("--k", type=int, default=100, help="eigenpairs / ZoomOut final size")
    ap.add_argument("--k-init", type=int, default=20, help="size of the initial map")
    ap.add_argument("--zoomout-samples", type=int, default=None,
                    help="samples of the 'zoomout' row (default: match_meshes's default)")
    ap.add_argument("--zoomout-step", type=int, default=None,
                    help="step of the 'zoomout' row (default: match_meshes's default)")
    ap.add_argument("--zoomout-final-iterations", type=int, default=None, metavar="N",
                    help="full-resolution iterations at size k after the last step, 'zoomout' "
                         "row (default: match_meshes's default)")
    ap.add_argument("--zoomout-precision", choices=("single", "double"), default="single",
                    help="arithmetic of the ZoomOut step searches, both ZoomOut rows "
                         "(default: %(default)s, match_meshes's default)")
    ap.add_argument("--stride", type=int, default=1,
                    help="run every STRIDE-th available pair, starting at --offset (applied "
                         "before --pairs), for a subset spread over all shape classes")
    ap.add_argument("--offset", type=int, default=0,
                    help="0-based index of the first available pair --stride takes (default: 0; "
                         "--stride 2 --offset 1 is the complement of --stride 2)")
    ap.add_argument("--bcicp-vertices", type=int, default=600,
                    help="vertex count of the proxies BCICP runs on (default: %(default)s)")
    ap.add_argument("--pyfm", action=argparse.BooleanOptionalAction, default=True,
                    help="run pyFM's ZoomOut as a reference (default: on)")
    ap.add_argument("--pyfm-perturb", type=float, default=0.0, metavar="EPS",
                    help="also run pyFM from the initial map with every entry moved by a "
                         "relative EPS·N(0,1) (e.g. 1e-9): the benchmark's resolution "
                         "(default: off)")
    ap.add_argument("--combine", type=Path, nargs="+", default=None, metavar="RECORDS",
                    help="run nothing: summarise the --records files of earlier runs together "
                         "(e.g. the two halves --stride 2 --offset 0/1)")
    ap.add_argument("--records", type=Path, default=None,
                    help="write one JSON line per pair to this file (with --resume: skip the "
                         "pairs it already holds, from a run with the same settings)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run recorded in --records")
    ap.add_argument("--markdown", action="store_true", help="print markdown tables")
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (default: 1)")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        ap.error(f"unknown method(s) {unknown}; choose among {METHODS}")
    args.methods = list(dict.fromkeys(methods))
    if args.stride < 1 or args.offset < 0:
        ap.error("need --stride ≥ 1 and --offset ≥ 0")
    if args.zoomout_step is not None and args.zoomout_step < 1:
        ap.error("--zoomout-step must be ≥ 1")
    if args.zoomout_final_iterations is not None and args.zoomout_final_iterations < 0:
        ap.error("--zoomout-final-iterations must be ≥ 0")
    if args.pairs is not None and args.pairs < 1:
        ap.error("--pairs must be ≥ 1")
    if not 2 <= args.k_init <= args.k:
        ap.error("need 2 ≤ --k-init ≤ --k")
    if args.threads < 1:
        ap.error("--threads must be ≥ 1")
    if args.resume and args.records is None:
        ap.error("--resume needs --records FILE")
    if not (math.isfinite(args.pyfm_perturb) and args.pyfm_perturb >= 0):
        ap.error("--pyfm-perturb must be a finite number ≥ 0")
    if args.pyfm_perturb and not args.pyfm:
        ap.error("--pyfm-perturb needs the pyFM reference (not with --no-pyfm)")
    if args.combine and (args.records is not None or args.resume):
        ap.error("--combine reads records; it does not take --records/--resume")
    return args


def combine(args: argparse.Namespace) -> int:
    """``--combine``: one summary of several records files written with the same settings
    (their ``offset`` may differ, e.g. the two halves of ``--stride 2``)."""
    settings, recs = None, []
    for path in args.combine:
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        if not lines or "settings" not in lines[0]:
            raise SystemExit(f"{path} is not a records file of this benchmark (no settings line)")
        here = {k: v for k, v in lines[0]["settings"].items() if k != "offset"}
        if settings is not None and here != settings:
            raise SystemExit(f"{path} was written with other settings than {args.combine[0]}: "
                             f"{here} against {settings}")
        settings = here
        recs += lines[1:]
    run_args = argparse.Namespace(**vars(args))
    run_args.methods = settings["methods"]
    run_args.k = settings["k"]
    run_args.bcicp_vertices = settings["bcicp_vertices"]
    run_args.pyfm_perturb = settings.get("pyfm_perturb", 0.0)
    bench = Bench(run_args, True if settings["pyfm"] else None, settings["pyfm"])
    print(f"combined: {len(recs)} pair records from {len(args.combine)} files; settings "
          f"{settings}")
    for rec in recs:
        bench.commit(rec)
    bench.report(args.markdown, float("nan"))
    return 0


def run(args: argparse.Namespace, pyfm: tuple) -> int:
    """The benchmark; ``pyfm`` is :func:`import_pyfm`'s result (imported before the thread
    limits were set, so that they apply to its libraries too)."""
    data: Path = args.data
    if not (data / "test_pairs.txt").is_file():
        print(f"data folder {data} (with test_pairs.txt) not found; nothing to benchmark. "
              f"Pass --data DIR with the TOSCA 5K shapes.")
        return 0
    pairs, n_listed = read_pairs(data)
    if not pairs:
        print(f"none of the {n_listed} pairs of {data / 'test_pairs.txt'} has its meshes and "
              f"ground truth in {data}; nothing to benchmark.")
        return 0
    pairs = pairs[args.offset::args.stride]
    if args.pairs is not None:
        pairs = pairs[:args.pairs]

    zoomout_refine, pyfm_version = pyfm
    if args.pyfm:
        if zoomout_refine is None:
            print(f"pyFM not available (benchmark-only: pip install {PYFM_PIN}); skipping the "
                  f"pyFM reference")
        elif not set(ZOOMOUT_METHODS) & set(args.methods):
            print("pyFM reference skipped: it is compared with ZoomOut, not in --methods")
            zoomout_refine = None

    print(f"data: {data}  ({len(pairs)} of {n_listed} listed pairs)")
    pools = ", ".join(f"{i['internal_api']} {i['num_threads']}" for i in threadpool_info())
    print(f"methods: {', '.join(args.methods)}   k = {args.k}, k_init = {args.k_init}, "
          f"BLAS/OpenMP threads = {args.threads} (thread pools: {pools})")
    defaults = inspect.signature(match_meshes).parameters
    zoomout_samples = args.zoomout_samples
    if zoomout_samples is None:
        zoomout_samples = defaults["zoomout_samples"].default
    zoomout_step = args.zoomout_step
    if zoomout_step is None:
        zoomout_step = defaults["zoomout_step"].default
    zoomout_final = args.zoomout_final_iterations
    if zoomout_final is None:
        zoomout_final = defaults["zoomout_final_iterations"].default
    if "zoomout" in args.methods:
        print(f"zoomout: zoomout_samples = {zoomout_samples}, zoomout_step = {zoomout_step}, "
              f"zoomout_final_iterations = {zoomout_final}, step searches in "
              f"{args.zoomout_precision} precision "
              f"(match_meshes's accelerated variant; full resolution on meshes not larger than "
              f"the sample count); zoomout-full: every step at full resolution, step 1")
    if zoomout_refine is not None:
        print(f"pyFM reference: pyfmaps {pyfm_version} (pinned {PYFM_PIN}), zoomout_refine on "
              f"our eigenvectors and our initial map, k {args.k_init} → {args.k}, step 1")
    if "bcicp" in args.methods:
        print(f"bcicp: on {args.bcicp_vertices}-vertex proxies (simplify_mesh(V, F, "
              f"{args.bcicp_vertices}, k=50)); ground truth moved to the proxy by "
              f"assignment[gt]; errors measured on the proxy of shape 1 (not comparable to "
              f"the 5K rows)")
    print(f"flipped: mean direct error > {FLIP_RATIO:g} × mean error against the symmetric "
          f"truth NAME.sym.vts of shape 1 (per-pair cells marked F)")
    print("errors: heat-method geodesics on shape 1 (the shape p2p_21 points into) / "
          "sqrt(area_1), ×1e3; per pair: direct/sym")
    print()

    bench = Bench(args, zoomout_refine, pyfm_version)
    settings = {"data": str(data.resolve()), "methods": args.methods, "k": args.k,
                "k_init": args.k_init, "bcicp_vertices": args.bcicp_vertices,
                "zoomout_samples": zoomout_samples, "zoomout_step": zoomout_step,
                "zoomout_final_iterations": zoomout_final,
                "zoomout_precision": args.zoomout_precision,
                "stride": args.stride, "offset": args.offset, "threads": args.threads,
                "pyfm": pyfm_version if zoomout_refine is not None else None,
                "pyfm_perturb": args.pyfm_perturb if zoomout_refine is not None else 0.0}
    done = load_records(args.records, settings) if args.resume else {}
    if args.resume:
        print(f"resuming: {len(done)} pair records read from {args.records}")
    records = None
    if args.records is not None:
        records = open(args.records, "a" if args.resume and done else "w")
        if not (args.resume and done):
            records.write(json.dumps({"settings": settings}) + "\n")
    t_run = time.perf_counter()
    status = 0
    try:
        for ip, (a, b) in enumerate(pairs, start=1):
            rec = done.get((a, b))
            if rec is None:
                rec = bench.run_pair(a, b)
                if records is not None:
                    records.write(json.dumps(rec) + "\n")
                    records.flush()
            line = bench.commit(rec)
            print(f"[{ip}/{len(pairs)}] {a}→{b}: {line}", flush=True)
    except KeyboardInterrupt:
        # Ctrl-C / SIGTERM: summarise the pairs finished so far instead of losing them.
        print(f"interrupted ({_SIGNAL[0]}): the summary covers the pairs completed so far")
        status = 128 + signal.Signals[_SIGNAL[0]].value  # the shell's convention: 130, 143
    finally:
        if records is not None:
            records.close()
    bench.report(args.markdown, time.perf_counter() - t_run)
    return status


def load_records(path: Path | None, settings: dict) -> dict[tuple[str, str], dict]:
    """Per-pair records of an earlier run with the same settings, keyed by pair."""
    if path is None or not path.is_file():
        return {}
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if not lines or lines[0].get("settings") != settings:
        raise SystemExit(f"{path} was written with other settings ({lines[0] if lines else {}}); "
                         f"not resuming. Now: {settings}")
    return {tuple(rec["pair"]): rec for rec in lines[1:]}


_SIGNAL = ["SIGINT"]


def _raise_interrupt(signum, frame):
    _SIGNAL[0] = signal.Signals(signum).name
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.combine:
        return combine(args)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    # threadpool_limits only reaches the libraries loaded when it is entered: import pyFM (and
    # with it scikit-learn's OpenMP runtime) first, or its kNN runs on every core.
    pyfm = import_pyfm() if args.pyfm else (None, None)
    with threadpool_limits(limits=args.threads):
        return run(args, pyfm)


if __name__ == "__main__":
    sys.exit(main())
