r"""Mirror flips: a ground-truth-free orientation test, intrinsic self-symmetry, region repair.

Conventions: a point map ``p2p_21`` (n2,) gives for each vertex of shape 2 a vertex of shape 1
(as everywhere in :mod:`matching`); a self-map ``symmetry`` (n,) gives each vertex of a shape its
mirror vertex on the same shape. Both meshes must be consistently oriented the same way
(outward normals, say): the tests below compare orientations across the two.

Orientation score
    A continuous map between two consistently oriented surfaces either keeps or reverses the
    orientation everywhere; a left/right-symmetric shape has one of each that fit intrinsic
    descriptors equally well. For each triangle (a, b, c) of shape 2 the sign of
    ((P_b − P_a) × (P_c − P_a)) · (N_a + N_b + N_c), with P the images on shape 1 and N shape
    1's vertex normals there (:func:`matching.orientation.image_orientation`), says which one
    the map does locally. The score is the area share of shape 2 (among non-degenerate images)
    whose image keeps the orientation: near 1 for a direct map, near 0 for its mirror image, in
    between for a map that swaps some parts only (an arm, a leg).

Self-symmetry
    The intrinsic left/right symmetry of a shape is an orientation-*reversing* isometry S of the
    shape to itself, an involution (S∘S = id). It is fitted like any functional map (descriptor
    preservation, Laplacian commutativity) from the shape to itself with the orientation term's
    reversing sign (:func:`matching.fmap_solve.fit_fmap`, ``orient_reversing=True``), which
    rules out the identity, then refined by ZoomOut. On a coarse mesh (a proxy) the reversing
    fits are better made on the finer mesh of the same shape and carried over
    (:func:`reversing_fits`, ``self_symmetry(starts=)``): the orientation term of a 600-vertex
    proxy tells the mirror from the identity poorly, and its fits leave limbs mapped onto
    themselves. Beside the fits, the parity of the leading eigenfunctions gives diagonal starts
    (:func:`sign_starts`): an isometric symmetry changes the sign of the odd eigenfunctions,
    which intrinsic descriptors do not see; these are what finds the symmetry of most TOSCA
    people, whose fits mirror a limb or nothing (docs/benchmarks.md). Of the refined
    candidates that behave like a symmetry, the one with the lowest spectral residual
    (:func:`matching.conversions.spectral_residual`: the most nearly band-limited map, as
    an isometry is) wins. It is accepted only when it behaves like a
    symmetry: it reverses the orientation of most of the surface (score ≤ ½), is close to an
    involution (S(S(x)) lands nearer to x than half the distance S moves points) and keeps the
    intrinsic descriptors (residual ≤ ¼ of an arbitrary map's). A shape without such a symmetry
    gets ``None``.

Repair
    Given a map and the source's symmetry S1, the composition S1 ∘ p2p (first the map, then the
    mirror on shape 1) is the other candidate of a globally mirrored map; for a map that
    mirrors only some parts, those parts are found as the places where it agrees with its
    mirrored counterpart (:func:`mirrored_regions`), and only they are sent through S1
    (:func:`flip_regions`), after which the caller refines the map again
    (:mod:`matching.orientation_search`). With the target's symmetry S2 as well, a correct map
    T commutes with the two (S1 ∘ T = T ∘ S2); a map that sends one part to its mirror image
    and the part's mirrored partner correctly does not, on both parts
    (:func:`commutation_regions`), which gives one region per part to try.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from matching.conversions import spectral_residual
from matching.errors import MatchingError, MirroredMapWarning
from matching.fmap_solve import fit_fmap_from_terms
from matching.fmap_terms import DescriptorTerms, descriptor_terms
from matching.orientation import face_normals_and_areas, image_orientation, vertex_normals
from matching.validation import (
    check_count,
    check_fmap,
    check_matrix,
    check_mesh,
    check_point_map,
)
from matching.zoomout import zoomout
from simplify.operators import edge_adjacency, vertex_masses
from simplify.threads import blas_threads

__all__ = [
    "SUSPECT_SCORE",
    "MirroredMapWarning",
    "OrientationScore",
    "SelfSymmetry",
    "commutation_regions",
    "flip_regions",
    "mirrored_regions",
    "orientation_score",
    "reversing_fits",
    "self_symmetry",
    "sign_starts",
    "symmetry_quality",
    "symmetry_starts",
]

#: Below this orientation score a point map is reported as suspect (probably mirrored in part):
#: less than three quarters of the surface keeps its orientation, i.e. a mirrored region
#: larger than a limb's share (correct maps keep 0.84–0.93 on the 134 TOSCA-5K pairs; a global
#: mirror ~0.1; docs/benchmarks.md has the classification counts).
SUSPECT_SCORE = 0.75

#: Largest orientation score of an accepted self-symmetry: it must reverse more of the surface
#: than it keeps (a mirror reverses all of it).
MAX_SYMMETRY_SCORE = 0.5
#: Largest involution error of an accepted self-symmetry, relative to its mean displacement:
#: S(S(x)) must land nearer to x than half the distance that S moves points.
MAX_INVOLUTION_RATIO = 0.5
#: Largest descriptor residual of an accepted self-symmetry, relative to an arbitrary map's: an
#: isometry keeps intrinsic descriptors up to discretisation noise (an arbitrary map: 1).
MAX_DESCRIPTOR_RATIO = 0.25


@dataclass(frozen=True)
class OrientationScore:
    """How a point map p2p_21 treats the orientation of shape 2's triangles.

    Attributes:
        score: area share of shape 2 (non-degenerate images only) whose image on shape 1 keeps
            the orientation, in [0, 1]; NaN when every image is degenerate.
        face_signs: (f2,) int8: +1 kept, −1 reversed, 0 degenerate image.
        degenerate: area share of shape 2 whose image is degenerate (two corners on one vertex).
    """

    score: float
    face_signs: np.ndarray
    degenerate: float

    @property
    def reversed_share(self) -> float:
        """Area share of the non-degenerate images that are reversed, 1 − score."""
        return 1.0 - self.score


def _score(face_signs: np.ndarray, areas2: np.ndarray) -> OrientationScore:
    total = float(areas2.sum())
    valid = float(areas2[face_signs != 0].sum())
    kept = float(areas2[face_signs > 0].sum())
    score = kept / valid if valid > 0 else float("nan")
    degenerate = 1.0 - valid / total if total > 0 else 1.0
    return OrientationScore(score=score, face_signs=face_signs, degenerate=degenerate)


def orientation_score(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                      p2p_21: np.ndarray) -> OrientationScore:
    """The orientation test of the module docstring for the map p2p_21 from shape 2 to shape 1.

    Args:
        V1: (n1, 3), F1: (f1, 3) shape 1 (the map's image side).
        V2: (n2, 3), F2: (f2, 3) shape 2 (the map's domain), oriented like shape 1.
        p2p_21: (n2,) for each vertex of shape 2 a vertex of shape 1.

    Returns:
        :class:`OrientationScore`; ``score`` ≈ 1 for an orientation-preserving map, ≈ 0 for a
        mirrored one. Scale- and rigid-motion-invariant.
    """
    V1, F1 = check_mesh(V1, F1, "shape 1")
    V2, F2 = check_mesh(V2, F2, "shape 2")
    p2p_21 = check_point_map(p2p_21, V2.shape[0], V1.shape[0])
    signs = np.sign(image_orientation(V1, vertex_normals(V1, F1), F2, p2p_21)).astype(np.int8)
    return _score(signs, face_normals_and_areas(V2, F2)[1])


@dataclass(frozen=True)
class SelfSymmetry:
    """An intrinsic orientation-reversing symmetry of a shape, as a vertex map.

    Attributes:
        p2p: (n,) int64: vertex i ↦ its mirror vertex ``p2p[i]``.
        score: orientation score of ``p2p`` as a map of the shape to itself (≈ 0: a mirror).
        involution_error: mean (mass-weighted) ‖x_{S(S(i))} − x_i‖ / √area.
        displacement: mean (mass-weighted) ‖x_{S(i)} − x_i‖ / √area.
        descriptor_residual: mean ‖d(S(i)) − d(i)‖ of the unit-norm descriptors, relative to
            the same mean for a fixed random permutation of the vertices (0: preserved
            exactly; about 1: no better than an arbitrary map).
    """

    p2p: np.ndarray
    score: float
    involution_error: float
    displacement: float
    descriptor_residual: float

    @property
    def accepted(self) -> bool:
        """Whether the map behaves like a symmetry (the module docstring's rules)."""
        return bool(self.score <= MAX_SYMMETRY_SCORE
                    and self.involution_error <= MAX_INVOLUTION_RATIO * self.displacement
                    and self.descriptor_residual <= MAX_DESCRIPTOR_RATIO)


def symmetry_quality(V: np.ndarray, F: np.ndarray, p2p: np.ndarray, descr: np.ndarray,
                     mass: np.ndarray | None = None) -> SelfSymmetry:
    """Measure a self-map ``p2p`` (n,) of the mesh (V, F) as a candidate symmetry.

    ``descr`` (n, d): intrinsic descriptors of the vertices; ``mass`` (n,): vertex weights of
    the means (default: lumped masses from the face areas).
    """
    V, F = check_mesh(V, F)
    n = V.shape[0]
    p2p = check_point_map(p2p, n, n)
    areas = face_normals_and_areas(V, F)[1]
    mass = vertex_masses(V, F) if mass is None else np.asarray(mass, dtype=np.float64)
    if mass.shape != (n,) or not np.all(np.isfinite(mass)) or mass.sum() <= 0:
        raise MatchingError(f"mass must be ({n},) finite non-negative weights with a positive "
                            "sum")
    w = mass / mass.sum()
    scale = np.sqrt(areas.sum())
    displacement = float(w @ np.linalg.norm(V[p2p] - V, axis=1)) / scale
    involution = float(w @ np.linalg.norm(V[p2p[p2p]] - V, axis=1)) / scale
    score = orientation_score(V, F, V, F, p2p).score
    d = check_matrix("descr", descr, n)
    d = d / np.maximum(np.sqrt(mass @ d**2), 1e-300)  # unit M-norm columns
    arbitrary = np.random.default_rng(0).permutation(n)
    residual = float(w @ np.linalg.norm(d[p2p] - d, axis=1))
    baseline = float(w @ np.linalg.norm(d[arbitrary] - d, axis=1))
    return SelfSymmetry(p2p=p2p, score=score, involution_error=involution,
                        displacement=displacement,
                        descriptor_residual=residual / baseline if baseline > 0 else np.inf)


#: Orientation weights ρ (``fit_fmap``'s ``orient_ratio``) of the reversing fits that
#: :func:`self_symmetry` tries: the fit's basin varies with it from shape to shape, and a
#: mirror's quality can be checked without the truth, so trying several costs little.
SYMMETRY_ORIENT_RATIOS = (0.1, 0.5, 2.0)


def reversing_fits(terms: DescriptorTerms, evals: np.ndarray, evecs: np.ndarray,
                   mass: np.ndarray, *, threads: int | None = 1) -> list[np.ndarray]:
    """The reversing maps that :func:`self_symmetry` fits, one per ρ of
    :data:`SYMMETRY_ORIENT_RATIOS`, from a mesh's precomputed terms
    (:func:`matching.fmap_terms.descriptor_terms` with orientation operators, e.g. the fine
    init's): a list of (k, k) C_S, k = ``terms.k``, in that mesh's basis.

    Args:
        terms: the mesh's terms; they must hold the orientation operators (the term that
            rules out the identity).
        evals: (≥k,), evecs: (n, ≥k) M-orthonormal eigenpairs at unit area, mass: (n,).
        threads: BLAS threads of the fits (None: unchanged).
    """
    if terms.orientation is None:
        raise MatchingError("a reversing fit needs the orientation operators (the term that "
                            "rules out the identity), and these terms hold none: compute the "
                            "terms with the orientation term")
    return [fit_fmap_from_terms(terms, terms, evals, evecs, mass, evals, evecs, mass,
                                orient_reversing=True, orient_ratio=ratio,
                                threads=threads).fmap_12
            for ratio in SYMMETRY_ORIENT_RATIOS]


#: Relative gap (λ_i − λ_{i−1}) / λ_i below which two consecutive eigenvalues count as repeated
#: for :func:`sign_starts`: a symmetry then acts on the pair as a rotation, not as two signs (on
#: TOSCA people the first such pair, λ_8 and λ_9 within 2 %, is mixed half and half).
SIGN_MIN_GAP = 0.05
#: Largest size of a sign start; fewer than :data:`SIGN_MIN_K` simple eigenvalues give none.
SIGN_MAX_K = 12
SIGN_MIN_K = 4
#: Meshes above this many vertices refine their symmetry's starts on a sample of this many
#: (ZoomOut's ``subsample``), and each start then ends in a full n × n point-map search: there
#: :func:`self_symmetry` keeps :data:`SIGN_STARTS_LARGE` parity starts, not all of them.
SYMMETRY_SAMPLES = 2500
#: Parity starts of a large mesh's own search: the split at the largest gap of ‖a_i‖. Each
#: start costs a full-size refinement there (TOSCA cat0, 27,894 vertices: the 3 fits 14 s, with
#: 3 parity starts 30 s); on the TOSCA men the clearest split finds the symmetry on 6 of 7
#: shapes, as the 3 clearest do (docs/benchmarks.md).
SIGN_STARTS_LARGE = 1


def sign_starts(coefficients: np.ndarray, evals: np.ndarray, *, min_gap: float = SIGN_MIN_GAP,
                max_k: int = SIGN_MAX_K, max_starts: int | None = None) -> list[np.ndarray]:
    """Diagonal reversing maps from the parity of the leading eigenfunctions (Ovsjanikov et al.,
    "Global intrinsic symmetries of shapes", 2008): a list of (k_s, k_s) diag(±1), k_s the size
    below, in the basis of ``coefficients``.

    An isometric self-map S keeps the Laplace–Beltrami operator, so on a simple eigenvalue it
    acts on the eigenfunction as a sign, φ_i∘S = ±φ_i, and C_S is diagonal there. Intrinsic
    descriptors are kept by S (d∘S = d), so their coefficient on an odd eigenfunction vanishes,
    a_i = ⟨φ_i, d⟩_M = ⟨φ_i∘S, d∘S⟩_M = −a_i. The eigenfunctions 1 … k_s − 1 (φ_0 is constant,
    always even) are ranked by ‖a_i‖ over the descriptors, and the m least seen get −1, for
    every m = 1 … k_s − 1: the split between the odd and the even ones is left to the caller's
    refinement and quality test rather than to a threshold. k_s is the index of the first
    eigenvalue within ``min_gap`` (relative) of its predecessor, at most ``max_k``; none when
    k_s < :data:`SIGN_MIN_K`.

    Args:
        coefficients: (≥k_s, p) A = Φᵀ M D of the descriptors (``DescriptorTerms.coefficients``).
        evals: (≥k_s,) the ascending eigenvalues of the same basis.
        min_gap: the relative gap of repeated eigenvalues. max_k: the largest k_s.
        max_starts: keep only the splits at this many largest gaps of log ‖a_i‖ (where odd
            and even part most clearly), in increasing m; None: every split.
    """
    A = check_matrix("coefficients", coefficients)
    evals = np.asarray(evals, dtype=np.float64)
    if evals.ndim != 1 or not np.all(np.isfinite(evals)):
        raise MatchingError("evals must be a 1-D array of finite eigenvalues")
    if not 0 <= min_gap < 1:
        raise MatchingError(f"min_gap must be a relative gap in [0, 1), got {min_gap!r}")
    k = min(check_count("max_k", max_k, 2), A.shape[0], evals.size)
    for i in range(2, k):
        if evals[i] - evals[i - 1] < min_gap * abs(evals[i]):
            k = i
            break
    if k < SIGN_MIN_K:
        return []
    norms = np.linalg.norm(A[1:k], axis=1)
    order = 1 + np.argsort(norms, kind="stable")
    splits = range(1, k)
    if max_starts is not None:
        gaps = np.diff(np.log(np.maximum(norms[order - 1], np.finfo(float).tiny)))
        largest = np.argsort(-gaps, kind="stable")[:check_count("max_starts", max_starts, 1)]
        splits = sorted(int(m) + 1 for m in largest)
    starts = []
    for m in splits:
        signs = np.ones(k)
        signs[order[:m]] = -1.0
        starts.append(np.diag(signs))
    return starts


def symmetry_starts(terms: DescriptorTerms, evals: np.ndarray, evecs: np.ndarray,
                    mass: np.ndarray, *, threads: int | None = 1,
                    max_starts: int | None = None) -> list[np.ndarray]:
    """Every start of :func:`self_symmetry` from a mesh's precomputed terms, in that mesh's
    basis: the reversing fits (:func:`reversing_fits`, (k, k) each) and then the parity starts
    (:func:`sign_starts` of ``terms.coefficients``, ``max_starts`` of them; (k_s, k_s) each)."""
    return (reversing_fits(terms, evals, evecs, mass, threads=threads)
            + sign_starts(terms.coefficients, evals, max_starts=max_starts))


def self_symmetry(V: np.ndarray, F: np.ndarray, evals: np.ndarray, evecs: np.ndarray,
                  mass: np.ndarray, descr: np.ndarray, *, k_init: int = 20,
                  k_final: int | None = None, threads: int | None = 1,
                  starts: Sequence[np.ndarray] | None = None) -> SelfSymmetry | None:
    """The shape's intrinsic orientation-reversing symmetry (module docstring), or None.

    One reversing fit per ρ of :data:`SYMMETRY_ORIENT_RATIOS` and the parity starts of
    :func:`sign_starts` (on a mesh above :data:`SYMMETRY_SAMPLES` vertices, the
    :data:`SIGN_STARTS_LARGE` clearest; or the given ``starts``), each refined by ZoomOut; of
    the accepted candidates (:attr:`SelfSymmetry.accepted`), the one with the lowest spectral
    residual in the first ``k_init`` eigenvectors wins
    (:func:`matching.conversions.spectral_residual`; ties keep the earlier start).

    Args:
        V: (n, 3), F: (f, 3) the mesh, consistently oriented.
        evals: (≥k,), evecs: (n, ≥k) M-orthonormal eigenpairs at unit area, mass: (n,) lumped
            masses.
        descr: (n, d) intrinsic descriptors (WKS, say) of the shape.
        k_init: size of the fitted reversing maps, and of the basis that ranks the candidates.
        k_final: ZoomOut's final size (default: all eigenpairs given, at most 40: a symmetry is
            a smooth map, and higher frequencies pull the map back towards the identity, which
            fits them exactly).
        threads: BLAS threads of the fits (None: unchanged).
        starts: square maps C_S (this mesh's bases, at most ``k_final`` wide) to refine instead
            of fitting them here, e.g. fitted on a finer mesh of the same shape and carried
            over (:func:`reversing_fits`, :func:`sign_starts`): on a coarse mesh the orientation
            term tells a mirror from the identity poorly, and a fit there leaves limbs mapped
            onto themselves (docs/benchmarks.md).

    Returns:
        :class:`SelfSymmetry` of the winner, or None when no candidate is accepted.
    """
    V, F = check_mesh(V, F)
    V = V / np.sqrt(face_normals_and_areas(V, F)[1].sum())  # unit area, as the spectrum
    n = V.shape[0]
    k_avail = min(np.shape(evecs)[1], np.shape(evals)[0])
    k_init = check_count("k_init", k_init, 2, k_avail)
    k_final = (min(k_avail, 40) if k_final is None
               else check_count("k_final", k_final, k_init, k_avail))
    if starts is None:
        # one shape's terms serve both sides of every fit (fit_fmap would build them twice a fit)
        with blas_threads(threads):
            terms = descriptor_terms(descr, evecs, mass, k=k_init, V=V, F=F)
        starts = symmetry_starts(terms, evals, evecs, mass, threads=threads,
                                 max_starts=None if n <= SYMMETRY_SAMPLES else SIGN_STARTS_LARGE)
    else:
        starts = [_check_start(C, i, k_final) for i, C in enumerate(starts)]
    basis = np.asarray(evecs)[:, :k_init]
    best, best_residual = None, np.inf
    for start in starts:
        refined = zoomout(start, evecs, evecs, mass, k_final=k_final, step=2,
                          subsample=None if n <= SYMMETRY_SAMPLES else SYMMETRY_SAMPLES)
        quality = symmetry_quality(V, F, refined.p2p_21, descr, mass)
        if not quality.accepted:
            continue
        residual = spectral_residual(refined.p2p_21, basis, basis, mass)
        if residual < best_residual:
            best, best_residual = quality, residual
    return best


def _check_start(C: np.ndarray, i: int, k_final: int) -> np.ndarray:
    """A given start of :func:`self_symmetry`: square, finite, at most ``k_final`` wide."""
    C = check_fmap(C, name=f"starts[{i}]")
    if C.shape[0] != C.shape[1] or not 2 <= C.shape[0] <= k_final:
        raise MatchingError(f"starts[{i}] must be a square map of 2 to k_final = {k_final} "
                            f"eigenvectors a side, got shape {C.shape}: restrict it to this "
                            "mesh's basis first")
    return C


def mirrored_regions(V1: np.ndarray, V2: np.ndarray, F2: np.ndarray, mass2: np.ndarray,
                     p2p_21: np.ndarray, mirrored_21: np.ndarray, symmetry1: np.ndarray, *,
                     smoothing: int = 2, min_area: float = 0.02) -> np.ndarray:
    """Vertices of shape 2 where ``p2p_21`` agrees with a mirrored map: (n2,) bool.

    ``mirrored_21`` is a map of the other orientation class (for a direct ``p2p_21``, one whose
    orientation score is low), e.g. the refined composition with the symmetry. Where the two
    maps are both right up to the symmetry, p2p(j) ≈ S1(mirrored(j)); where ``p2p_21`` sends a
    part to its mirror image, it lands near mirrored(j) instead. Per vertex the nearer of the
    two (Euclidean, on shape 1) votes −1 (agrees with the mirror) or +1; the votes are averaged
    with mass weights over each vertex's 1-ring ``smoothing`` times, negative averages form
    regions by edge adjacency, and regions below ``min_area`` of shape 2's area are dropped.

    Measured on TOSCA-5K proxies: the parts that a map sends to their mirror image mostly keep
    their orientation (a left leg mapped onto the right leg with a twist), so the sign of the
    orientation test alone does not find them (docs/benchmarks.md).
    """
    V1, F2, mass2, p2p_21, symmetry1 = _region_inputs(V1, V2, F2, mass2, p2p_21, symmetry1,
                                                      smoothing, min_area)
    n2 = mass2.shape[0]
    mirrored_21 = check_point_map(mirrored_21, n2, V1.shape[0])
    near_mirror = np.linalg.norm(V1[p2p_21] - V1[mirrored_21], axis=1)
    near_direct = np.linalg.norm(V1[p2p_21] - V1[symmetry1[mirrored_21]], axis=1)
    vote = np.where(near_mirror < near_direct, -1.0, 1.0)
    out = np.zeros(n2, dtype=bool)
    for part in _negative_parts(F2, mass2, vote, smoothing, min_area):
        out[part] = True
    return out


def commutation_regions(V1: np.ndarray, V2: np.ndarray, F2: np.ndarray, mass2: np.ndarray,
                        p2p_21: np.ndarray, symmetry1: np.ndarray, symmetry2: np.ndarray, *,
                        smoothing: int = 2, min_area: float = 0.02) -> list[np.ndarray]:
    """Parts of shape 2 where ``p2p_21`` does not commute with the two symmetries: a list of
    (n_i,) vertex index arrays of shape 2, largest first.

    A map T = ``p2p_21`` between two symmetric shapes sends mirror points to mirror points,
    S1(T(j)) = T(S2(j)), whether it is the direct map or its global mirror image. Where T sends
    a part R to its mirror image while R's mirrored partner S2(R) is mapped right, the two sides
    differ by the symmetry's displacement, on R and on S2(R) alike: one of the two regions is
    the flipped part (which one is for the caller's tests to tell, :func:`flip_regions` and a
    refinement per region). Per vertex j the vote is −1 where |S1(T(j)) − T(S2(j))| exceeds
    half of |T(j) − S1(T(j))| (Euclidean on shape 1; near the symmetry plane both vanish), +1
    elsewhere; votes are averaged over 1-rings ``smoothing`` times with mass weights, negative
    averages split into connected parts, parts under ``min_area`` of shape 2's area dropped.
    A map that sends both parts of a pair to their mirror images commutes and is not found
    here (:func:`mirrored_regions` looks for those).
    """
    V1, F2, mass2, p2p_21, symmetry1 = _region_inputs(V1, V2, F2, mass2, p2p_21, symmetry1,
                                                      smoothing, min_area)
    n2 = mass2.shape[0]
    symmetry2 = check_point_map(symmetry2, n2, n2)
    image = V1[p2p_21]
    mirrored = V1[symmetry1[p2p_21]]
    mismatch = np.linalg.norm(mirrored - V1[p2p_21[symmetry2]], axis=1)
    vote = np.where(mismatch > 0.5 * np.linalg.norm(image - mirrored, axis=1), -1.0, 1.0)
    return _negative_parts(F2, mass2, vote, smoothing, min_area)


def _region_inputs(V1, V2, F2, mass2, p2p_21, symmetry1, smoothing, min_area):
    """The checked inputs that :func:`mirrored_regions` and :func:`commutation_regions` share:
    (V1 float, F2, mass2 (n2,), p2p_21 (n2,), symmetry1 (n1,))."""
    V1 = np.asarray(V1, dtype=np.float64)
    V2, F2 = check_mesh(V2, F2, "shape 2")
    n1, n2 = V1.shape[0], V2.shape[0]
    p2p_21 = check_point_map(p2p_21, n2, n1)
    symmetry1 = check_point_map(symmetry1, n1, n1)
    check_count("smoothing", smoothing, 0)
    if not 0 <= min_area < 1:
        raise MatchingError(f"min_area must be a share of the area in [0, 1), got {min_area!r}")
    mass2 = np.asarray(mass2, dtype=np.float64)
    if mass2.shape != (n2,) or not np.all(mass2 >= 0) or mass2.sum() <= 0:
        raise MatchingError(f"mass2 must be ({n2},) non-negative weights with a positive sum")
    return V1, F2, mass2, p2p_21, symmetry1


def _negative_parts(F2: np.ndarray, mass2: np.ndarray, vote: np.ndarray, smoothing: int,
                    min_area: float) -> list[np.ndarray]:
    """The regions of shape 2 that the ±1 ``vote`` (n2,) marks, as :func:`mirrored_regions`
    and :func:`commutation_regions` define them: votes averaged over 1-rings ``smoothing``
    times with mass weights, negative averages split into connected parts by edge adjacency,
    parts under ``min_area`` of the area dropped; (n_i,) vertex indices, largest first."""
    n2 = mass2.shape[0]
    A = edge_adjacency(F2, n2)
    W = (A + sp.identity(n2, format="csr")).multiply(mass2[None, :]).tocsr()
    norm = np.asarray(W.sum(axis=1)).ravel()
    for _ in range(smoothing):
        vote = np.divide(W @ vote, norm, out=np.zeros(n2), where=norm > 0)
    region = np.flatnonzero(vote < 0)
    if region.size == 0:
        return []
    n_comp, labels = connected_components(A[region][:, region], directed=False)
    comp_area = np.bincount(labels, weights=mass2[region], minlength=n_comp)
    order = [c for c in np.argsort(-comp_area, kind="stable")
             if comp_area[c] >= min_area * mass2.sum()]
    return [region[labels == c] for c in order]


def flip_regions(p2p_21: np.ndarray, symmetry1: np.ndarray, region2: np.ndarray) -> np.ndarray:
    """The point map with the images of ``region2``'s vertices sent through shape 1's
    symmetry: (n2,) with p[j] = symmetry1[p2p_21[j]] where region2[j], else p2p_21[j]."""
    symmetry1 = np.asarray(symmetry1, dtype=np.int64)
    n1 = symmetry1.shape[0]
    p2p_21 = check_point_map(p2p_21, np.shape(region2)[0], n1)
    check_point_map(symmetry1, n1, n1)
    region2 = np.asarray(region2, dtype=bool)
    out = p2p_21.copy()
    out[region2] = symmetry1[p2p_21[region2]]
    return out
