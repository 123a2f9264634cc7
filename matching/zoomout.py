"""ZoomOut spectral upsampling of a functional map (Melzi et al. 2019).

Starting from a (k0 × k0) map, each step converts the current (k × k) map to a point map and
fits the (k' × k') map of that point map, k' = min(k + step, k_final):

    p2p_21 = fmap_to_p2p(C_k)                         (nearest neighbours, Φ[:, :k])
    C_k'   = Φ2[:, :k']ᵀ M2 Φ1[p2p_21, :k']           (p2p_to_fmap)

then a last full-resolution point map is taken from C_{k_final}. The bases are M-orthonormal
(Φᵀ M Φ = I), so the fit is the M2-weighted least-squares solution of Φ2 C ≈ Φ1[p2p].

Accelerated variant (the paper's sampling speed-up): with ``subsample`` the nearest-neighbour step
runs on s1 ⊂ shape 1 and s2 ⊂ shape 2 samples only (s × s instead of n2 × n1 distances), and
the map is the weighted least-squares fit on the samples,

    C_k' = argmin_C Σ_{j∈s2} a_j ‖Φ2[j, :k'] C − Φ1[p2p[j], :k']‖²,

with a_j the mass of sample j's Voronoi cell (the M2 mass of the vertices nearest to it in the
spectral embedding Φ2[:, :k0], or in ``positions`` when given; also for explicit samples), so
the sample sum is a quadrature of the integral the full fit computes. The samples are
farthest-point samples of the spectral embeddings Φ[:, :k0], or of ``positions`` (pyFM's
``mesh_zoomout_refine`` samples in 3D), unless given explicitly. They are drawn once and kept
for every step, as in the paper. ``full_steps`` runs the last steps at full resolution instead
(a hybrid); the final point map is always computed at full resolution.

The variant ``matching.match_meshes`` uses by default — 2,500 spectral farthest-point samples,
step 2, every step on the samples with single-precision searches, then 2 final iterations and
the final map at full resolution in double precision — was chosen by measurement on TOSCA-5K
against pyFM's full-resolution ZoomOut and the other variants tried (docs/benchmarks.md,
"ZoomOut variants"): within 1 % of pyFM's error at 7.7× its speed.

``energies`` (one per step, in step order, of the map C_k' each step fits, then one per final
iteration): the orthogonality
defect ‖C_kᵀ C_k − I_k‖²_F / k, the per-scale term of the energy Σ_k ‖C_kᵀ C_k − I‖²_F / k to which
Melzi et al. relate ZoomOut. It is zero for an exact isometry (a permutation map) and is
*not* guaranteed to decrease step by step — ZoomOut is not a descent method of one fixed energy,
the dimension changes every step — but it does decrease on exactly isometric pairs refined from
a reasonable initial map (tests/matching/test_refine.py); on TOSCA cats it need not.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.errors import MatchingError
from matching.icp import RefineResult
from matching.knn import check_precision, nearest_neighbors
from matching.validation import check_basis, check_count, check_fmap, check_indices, check_weights


def farthest_point_sampling(X: np.ndarray, n: int, *, seed: int = 0) -> np.ndarray:
    """Greedy farthest-point sampling of ``n`` rows of X in Euclidean distance.

    The first sample is a row chosen by ``np.random.default_rng(seed)``; each next sample is
    the row farthest from the samples so far (ties → lowest index). Deterministic for a
    given seed; O(n · len(X) · d).

    Args:
        X: (m, d) points, e.g. vertex positions or a spectral embedding.
        n: number of samples, 1 ≤ n ≤ m.
        seed: seed of the first sample.

    Returns:
        (n,) int64 distinct row indices, in selection order.
    """
    X = check_basis("X", X)
    n = check_count("n", n, 1)
    if n > X.shape[0]:
        raise MatchingError(f"cannot sample {n} of {X.shape[0]} points")
    samples = np.empty(n, dtype=np.int64)
    samples[0] = np.random.default_rng(seed).integers(X.shape[0])
    # dist = squared distance of every point to its nearest sample so far, updated with
    # ‖x − s‖² = ‖x‖² − 2 x·s + ‖s‖² (one matrix-vector product, no (m, d) temporaries).
    # Chosen samples are set to −1 so they are never picked again (duplicates of a sample, at
    # distance 0, are only chosen once nothing farther is left).
    sq = np.einsum("ij,ij->i", X, X)
    dist = np.full(X.shape[0], np.inf)
    for j in range(n):
        if j:
            samples[j] = int(np.argmax(dist))
        s = samples[j]
        np.minimum(dist, np.maximum(sq - 2.0 * (X @ X[s]) + sq[s], 0.0), out=dist)
        dist[s] = -1.0  # stays −1: the update only takes minima with values >= 0
    return samples


def voronoi_masses(embedding: np.ndarray, samples: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """(s,) mass of each sample's Voronoi cell: Σ mass[i] over the rows i of ``embedding``
    (n, d) whose nearest sample (rows ``samples`` (s,), in double precision) it is; the
    weights of ZoomOut's sampled fit (module docstring). ``mass`` (n,)."""
    cell = nearest_neighbors(embedding, embedding[samples])
    return np.bincount(cell, weights=mass, minlength=samples.size)


def orthogonality_defect(fmap: np.ndarray) -> float:
    """‖Cᵀ C − I‖²_F / k1 for a (k2, k1) map."""
    G = fmap.T @ fmap
    G[np.diag_indices_from(G)] -= 1.0
    return float(np.sum(G * G) / fmap.shape[1])


def zoomout(fmap_12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray, *,
            k_final: int, step: int = 1,
            subsample: int | tuple[np.ndarray, np.ndarray] | None = None,
            positions: tuple[np.ndarray, np.ndarray] | None = None, full_steps: int = 0,
            final_iterations: int = 0, search_precision: str = "single",
            adjoint: bool = False, seed: int = 0, final_cells: np.ndarray | None = None,
            n_probe: int = 16, final_subcells: np.ndarray | None = None, n_subprobe: int = 16,
            sample_masses: np.ndarray | None = None) -> RefineResult:
    """Refine a square functional map by ZoomOut up to size ``k_final`` (Melzi et al. 2019).

    Args:
        fmap_12: (k0, k0) initial map C_12, k0 ≤ k_final.
        evecs1: (n1, ≥k_final) M1-orthonormal eigenvectors of shape 1.
        evecs2: (n2, ≥k_final) M2-orthonormal eigenvectors of shape 2.
        mass2: (n2,) lumped masses of shape 2.
        k_final: size of the returned map.
        step: size increase per step (the last step is clipped to k_final).
        subsample: None (every vertex), an int s (s farthest-point samples per shape, s ≥
            k_final: of ``positions`` when given, else of the spectral embedding Φ[:, :k0]), or
            explicit sample indices ``(s1, s2)``; see the module docstring.
        positions: ((n1, 3), (n2, 3)) vertex positions of the two shapes (any per-vertex
            embedding works). With ``subsample`` they are the space of the farthest-point
            sampling (int ``subsample``) and of the Voronoi cells that weight the samples of
            shape 2; without them both use the spectral embedding Φ[:, :k0].
        final_iterations: after reaching ``k_final``, this many more fixed-point iterations at
            size k_final and full resolution (point map of every vertex, then the full M2
            fit), each one more full-resolution search (within ``final_cells`` when given).
            They undo most of what fitting the map on samples costs.
        search_precision: "single" or "double": the arithmetic of the nearest-neighbour
            searches whose point map only feeds the next fit (every step, and the final
            iterations without ``final_cells``; :func:`matching.knn.nearest_neighbors`). The
            returned point map is always searched in double precision. "single" is faster and
            changes only near-ties; "double" for bit-for-bit double-precision ZoomOut.
        full_steps: run the last ``full_steps`` steps at full resolution (every vertex) after
            the sampled ones (``subsample`` only; 0 = all steps on the samples).
        adjoint: nearest neighbours of rows of Φ2 C among rows of Φ1 (see ``fmap_to_p2p``).
        seed: seed of the farthest-point sampling (int ``subsample`` only).
        final_cells: (n1,) cell labels of shape 1's vertices (e.g. the proxy vertex each was
            merged into). When given, the final full-resolution point map searches only the
            ``n_probe`` nearest cells of each vertex of shape 2 (``fmap_to_p2p(..., cells1=)``)
            instead of all of shape 1. Not with ``adjoint``.
        n_probe: cells searched per vertex with ``final_cells``.
        sample_masses: with explicit samples, (s2,) the Voronoi masses of shape 2's samples
            (:func:`voronoi_masses` in ``positions[1]``, else Φ2[:, :k0]) when precomputed:
            they depend on shape 2 alone (None: computed here, an (n2 × s2) search).
        final_subcells, n_subprobe: sub-cells nested in ``final_cells`` and how many of them
            are scanned per vertex (``fmap_to_p2p(..., subcells1=)``); None: whole cells.

    Returns:
        :class:`RefineResult`: the (k_final × k_final) map, the full-resolution point map it
        induces, and ``energies`` = the orthogonality defect ‖C_kᵀ C_k − I‖²_F / k of the map
        each step fits (module docstring), ``n_iterations`` = number of steps.

    Raises:
        MatchingError: non-square or non-finite map, k0 > k_final, too few eigenvectors, NaNs,
            bad masses, step < 1, bad or too few samples.
    """
    fmap_12 = check_fmap(fmap_12, square=True)
    k0 = fmap_12.shape[0]
    k_final = check_count("k_final", k_final, 1)
    step = check_count("step", step, 1)
    if k0 > k_final:
        raise MatchingError(f"the initial map is {k0} × {k0}, larger than the final size "
                            f"{k_final} × {k_final}")
    evecs1 = check_basis("evecs1", evecs1, k_final)
    evecs2 = check_basis("evecs2", evecs2, k_final)
    mass2 = check_weights("mass2", mass2, evecs2.shape[0])
    full_steps = check_count("full_steps", full_steps, 0)
    final_iterations = check_count("final_iterations", final_iterations, 0)
    check_precision("search_precision", search_precision)
    sampled = _sampled_fit(evecs1, evecs2, mass2, k0, k_final, subsample=subsample,
                           positions=positions, sample_masses=sample_masses, seed=seed)
    C, energies = _zoom_steps(fmap_12, evecs1, evecs2, mass2, sampled, k_final, step,
                              full_steps, adjoint=adjoint, search_precision=search_precision)
    C, p2p_full = _final_maps(C, evecs1, evecs2, mass2, energies, final_iterations,
                              adjoint=adjoint, final_cells=final_cells, n_probe=n_probe,
                              final_subcells=final_subcells, n_subprobe=n_subprobe,
                              search_precision=search_precision)
    return RefineResult(fmap_12=C, p2p_21=p2p_full, energies=np.asarray(energies),
                        n_iterations=len(energies))


def _sampled_fit(evecs1, evecs2, mass2, k0, k_final, *, subsample, positions, sample_masses,
                 seed) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The sampled fit of :func:`zoomout` (module docstring), arguments as there (bases and
    masses checked): None without ``subsample``, else (basis1 (s1, K) = Φ1[s1], basis2
    (s2, K) = Φ2[s2], R (K, K), Qw (s2, K)) with Q R the QR factorisation of √w Φ2[s2] and
    Qw = √w Q, w the Voronoi masses of shape 2's samples."""
    cells2 = evecs2[:, :k0]  # the embedding of shape 2's Voronoi cells
    pos1 = None
    if positions is not None:
        if subsample is None or len(positions) != 2:
            raise MatchingError("positions must be a pair (V1, V2) and needs subsample")
        pos1 = check_basis("positions[0]", positions[0])
        pos2 = check_basis("positions[1]", positions[1])
        if pos1.shape[0] != evecs1.shape[0] or pos2.shape[0] != evecs2.shape[0]:
            raise MatchingError(f"positions have {pos1.shape[0]} and {pos2.shape[0]} rows, the "
                                f"bases {evecs1.shape[0]} and {evecs2.shape[0]}")
        cells2 = pos2

    if subsample is None:
        if sample_masses is not None:
            raise MatchingError("sample_masses go with explicit samples (s1, s2)")
        return None
    sub1, sub2, sample_masses = _samples(evecs1, evecs2, k0, subsample, pos1, cells2,
                                         sample_masses, seed)
    if sub2.size < k_final:
        raise MatchingError(f"{sub2.size} samples on shape 2 cannot determine a "
                            f"{k_final} × {k_final} map; use at least k_final samples")
    basis1, basis2 = evecs1[sub1], evecs2[sub2]
    # √(cell mass) row scaling turns the weighted least squares into a plain one, solved by
    # one QR of the sample basis: the QR of its leading k columns is the leading block of
    # Q and R, so every step's fit is a product and a triangular solve.
    if sample_masses is None:
        sample_masses = voronoi_masses(cells2, sub2, mass2)
    root_w = np.sqrt(sample_masses)[:, None]
    Q, R = np.linalg.qr(root_w * basis2)
    Qw = Q * root_w  # ((√w Φ2s)[:, :k] C = √w Φ1[p2p]) ⟺ R_k C = (Q_k √w)ᵀ Φ1[p2p]
    diag = np.abs(np.diag(R))
    if diag.min() <= 1e-10 * diag.max():
        raise MatchingError(f"the {sub2.size} samples do not determine a {k_final} × "
                            f"{k_final} map (rank-deficient sample basis); use more "
                            f"or better spread samples")
    return basis1, basis2, R, Qw


def _samples(evecs1, evecs2, k0, subsample, pos1, cells2, sample_masses, seed
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(s1,) and (s2,) sample indices of :func:`zoomout`'s ``subsample`` (explicit, checked, or
    farthest-point samples of ``pos1`` (n1, 3), else Φ1[:, :k0], and of ``cells2`` (n2, d))
    and the checked ``sample_masses`` (s2,) or None."""
    if not isinstance(subsample, (int, np.integer)):
        if len(subsample) != 2:
            raise MatchingError("subsample must be an int or a pair (s1, s2) of index arrays")
        sub1 = check_indices("subsample[0]", subsample[0], evecs1.shape[0], unique=True)
        sub2 = check_indices("subsample[1]", subsample[1], evecs2.shape[0], unique=True)
        if sample_masses is not None:
            sample_masses = check_weights("sample_masses", sample_masses, sub2.size)
    else:
        if sample_masses is not None:
            raise MatchingError("sample_masses go with explicit samples (s1, s2)")
        s = check_count("subsample", subsample, 1)
        if s > min(evecs1.shape[0], evecs2.shape[0]):
            raise MatchingError(f"{s} samples exceed the vertex count "
                                f"({min(evecs1.shape[0], evecs2.shape[0])})")
        space1 = evecs1[:, :k0] if pos1 is None else pos1
        sub1 = farthest_point_sampling(space1, s, seed=seed)
        sub2 = farthest_point_sampling(cells2, s, seed=seed)
    return sub1, sub2, sample_masses


def _zoom_steps(C, evecs1, evecs2, mass2, sampled, k_final, step, full_steps, *, adjoint,
                search_precision) -> tuple[np.ndarray, list[float]]:
    """:func:`zoomout`'s steps from the (k0, k0) map ``C`` to size ``k_final``, on the samples
    of ``sampled`` (:func:`_sampled_fit`; None: every vertex) but for the last ``full_steps``:
    (C_{k_final} (k_final, k_final), the orthogonality defect of each step's map)."""
    if sampled is not None:
        basis1, basis2, R, Qw = sampled
    k = C.shape[0]
    energies: list[float] = []
    # Steps are numbered from the end: k_final − k ≤ full_steps · step ⟺ one of the last
    # full_steps steps (the last one may be clipped).
    while k < k_final:
        k_next = min(k + step, k_final)
        if sampled is None or k_final - k <= full_steps * step:
            p2p = fmap_to_p2p(C, evecs1[:, :k], evecs2[:, :k], adjoint=adjoint,
                              precision=search_precision)
            C = p2p_to_fmap(p2p, evecs1[:, :k_next], evecs2[:, :k_next], mass2)
        else:
            p2p = fmap_to_p2p(C, basis1[:, :k], basis2[:, :k], adjoint=adjoint,
                              precision=search_precision)
            rhs = Qw[:, :k_next].T @ basis1[p2p, :k_next]
            C = solve_triangular(R[:k_next, :k_next], rhs, lower=False)
        energies.append(orthogonality_defect(C))
        k = k_next
    return C, energies


def _final_maps(C, evecs1, evecs2, mass2, energies, final_iterations, *, adjoint, final_cells,
                n_probe, final_subcells, n_subprobe, search_precision
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`zoomout`'s ``final_iterations`` from the (k_final, k_final) map ``C`` (each map's
    orthogonality defect appended to ``energies``), then the returned full-resolution point
    map: (C (k_final, k_final), p2p_21 (n2,))."""
    k_final = C.shape[0]
    for _ in range(final_iterations):
        p2p = fmap_to_p2p(C, evecs1[:, :k_final], evecs2[:, :k_final], adjoint=adjoint,
                          cells1=final_cells, n_probe=n_probe, subcells1=final_subcells,
                          n_subprobe=n_subprobe,
                          precision="double" if final_cells is not None else search_precision)
        C = p2p_to_fmap(p2p, evecs1[:, :k_final], evecs2[:, :k_final], mass2)
        energies.append(orthogonality_defect(C))
    p2p_full = fmap_to_p2p(C, evecs1, evecs2, adjoint=adjoint, cells1=final_cells,
                           n_probe=n_probe, subcells1=final_subcells, n_subprobe=n_subprobe)
    return C, p2p_full
