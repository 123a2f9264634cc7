"""Functional-map estimation from descriptors (Ovsjanikov et al. 2012; pyFM's ``fit``).

:func:`fit_fmap` estimates C = C_12 (k2 × k1), which sends the coefficients of a function on
shape 1 (M-orthonormal basis Φ1, n1 × k1, Φ1ᵀ M1 Φ1 = I; descriptors D1, n1 × d) to those of its
transfer to shape 2 (Φ2, n2 × k2; D2, n2 × d), by minimising the quadratic energy of
:mod:`matching.fmap_energy` over the per-shape terms of :mod:`matching.fmap_terms`
(:func:`fit_fmap_from_terms` takes those precomputed): scipy's L-BFGS-B on vec(C) with the
analytic gradient; ``w_orient=0`` disables the orientation term, and with ``w_orient=None`` (the
automatic weight) it is also disabled when the meshes are not given. The default initial point
is pyFM's (:func:`initial_fmap`): C = 0 except C[0, 0] = b_0 / a_0, the ratio of the constant
function's first coefficients on the two shapes, a_0 = Σ M1 φ1_0 and b_0 = Σ M2 φ2_0 — i.e. the
map sends the constant to the constant with the sign of both first eigenvectors taken into
account (= ±sqrt(area2 / area1) for a constant first eigenvector). :func:`fmap_from_descriptors`
adds the spectra and the point map. The public names of the two other modules are importable
from here as well.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from matching.conversions import fmap_to_p2p
from matching.errors import MatchingError
from matching.fmap_energy import AUTO_ORIENT_RATIO, FmapEnergy, automatic_orient_weight
from matching.fmap_energy import TERMS as TERMS  # re-exported: the energy term names
from matching.fmap_terms import (
    DescriptorTerms,
    _check_basis,
    _check_vertex_count,
    _descriptor_terms,
    check_terms,
    descriptor_coefficients,
    descriptor_terms,
    multiplicative_operators,
    normalize_descriptors,
)
from matching.orientation import orientation_operators
from matching.spectrum import mesh_spectrum
from matching.validation import (
    blas_threads,
    check_count,
    check_evals,
    check_fmap,
    check_matrix,
    check_mesh,
    check_nonnegative,
)
from simplify.errors import Fix

__all__ = [
    "AUTO_ORIENT_RATIO",
    "DescriptorTerms",
    "FmapEnergy",
    "FmapFit",
    "automatic_orient_weight",
    "descriptor_coefficients",
    "check_terms",
    "descriptor_terms",
    "fit_fmap",
    "fit_fmap_from_terms",
    "fmap_from_descriptors",
    "initial_fmap",
    "multiplicative_operators",
    "normalize_descriptors",
    "orientation_operators",
]

# The fix of orientation terms that cannot be used: fit without the orientation term.
_NO_ORIENTATION_TERM = Fix("w_orient", 0.0, "no orientation term")


def initial_fmap(evecs1: np.ndarray, mass1: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray,
                 *, k1: int, k2: int) -> np.ndarray:
    """pyFM's initial map: zeros except C[0, 0] = b_0 / a_0 (see the module docstring), (k2, k1).

    Falls back to C[0, 0] = 1 when the first basis function of shape 1 has (numerically) zero
    mean, i.e. when it is not the constant.
    """
    evecs1, mass1, k1 = _check_basis("evecs1", evecs1, mass1, k1)
    evecs2, mass2, k2 = _check_basis("evecs2", evecs2, mass2, k2)
    a0 = float(mass1 @ evecs1[:, 0])
    b0 = float(mass2 @ evecs2[:, 0])
    # |a0| <= sqrt(area1) by Cauchy–Schwarz, with equality for the constant function.
    x0 = np.zeros((k2, k1))
    x0[0, 0] = b0 / a0 if abs(a0) > 1e-8 * np.sqrt(mass1.sum()) else 1.0
    return x0



# ---------------------------------------------------------------------------------------------
# fitting
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FmapFit:
    """Result of :func:`fit_fmap`.

    Attributes:
        fmap_12: (k2, k1) functional map C_12 at the optimum.
        energy: weighted total energy at the optimum.
        energy_descr, energy_lap, energy_dcomm, energy_orient: unweighted term values there.
        w_descr, w_lap, w_dcomm, w_orient: the weights used (w_orient after the automatic rule).
        n_iterations: L-BFGS-B iterations; n_evaluations: energy evaluations.
        converged: scipy's success flag; message: its message.
        seconds: wall time of the whole fit (precomputation included);
        seconds_optimize: of the L-BFGS-B run alone.
    """

    fmap_12: np.ndarray
    energy: float
    energy_descr: float
    energy_lap: float
    energy_dcomm: float
    energy_orient: float
    w_descr: float
    w_lap: float
    w_dcomm: float
    w_orient: float
    n_iterations: int
    n_evaluations: int
    converged: bool
    message: str
    seconds: float
    seconds_optimize: float


def _meshes_given(V1, F1, V2, F2) -> bool:
    given = [x is not None for x in (V1, F1, V2, F2)]
    if any(given) and not all(given):
        raise MatchingError("the orientation term needs all of V1, F1, V2, F2 (or none)")
    return all(given)


def fit_fmap(descr1: np.ndarray, descr2: np.ndarray, evals1: np.ndarray, evecs1: np.ndarray,
             mass1: np.ndarray, evals2: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray, *,
             k1: int, k2: int, w_descr: float = 1e-1, w_lap: float = 1e-3, w_dcomm: float = 1.0,
             w_orient: float | None = None, orient_ratio: float = AUTO_ORIENT_RATIO,
             orient_reversing: bool = False,
             V1: np.ndarray | None = None, F1: np.ndarray | None = None,
             V2: np.ndarray | None = None, F2: np.ndarray | None = None,
             x0: np.ndarray | None = None, normalize_descriptors: bool = True,
             maxiter: int = 2000, gtol: float = 1e-6, threads: int | None = 1) -> FmapFit:
    """Estimate C_12 (k2 × k1) by minimising the energy of :mod:`matching.fmap_energy`.

    Args:
        descr1: (n1, d), descr2: (n2, d) corresponding descriptors (same columns).
        evals1: (≥k1,) eigenvalues, evecs1: (n1, ≥k1) M1-orthonormal eigenvectors (Φ1ᵀ M1 Φ1 = I),
            mass1: (n1,) lumped mass of shape 1; likewise for shape 2.
        k1, k2: basis sizes on shapes 1 and 2.
        w_descr, w_lap, w_dcomm: weights of descriptor preservation, Laplacian commutativity,
            descriptor commutativity (pyFM's defaults).
        w_orient: orientation weight; None = automatic (:func:`automatic_orient_weight`),
            0 = off. A positive value requires the meshes.
        orient_ratio: ρ of the automatic rule (used when ``w_orient`` is None).
        orient_reversing: favour orientation-reversing (mirror) maps instead.
        V1, F1, V2, F2: the meshes (faces consistently oriented on both), for the orientation
            term; same vertex order as the eigenvectors.
        x0: (k2, k1) initial map (default :func:`initial_fmap`).
        normalize_descriptors: scale descriptor columns to unit M-norm first.
        maxiter: L-BFGS-B iteration cap; gtol: its projected-gradient tolerance.
        threads: BLAS thread limit during the fit (None: leave unchanged). The default 1 is
            deliberate: every product is small (k ≲ 100) and L-BFGS-B's own BLAS calls are
            tiny, so thread synchronisation costs more than it saves (measured ~2–10× slower
            with 2 OpenBLAS threads on k = 20).

    Returns:
        :class:`FmapFit`.
    """
    with blas_threads(threads):
        return _fit_fmap(descr1, descr2, evals1, evecs1, mass1, evals2, evecs2, mass2, k1=k1,
                         k2=k2, w_descr=w_descr, w_lap=w_lap, w_dcomm=w_dcomm,
                         w_orient=w_orient, orient_ratio=orient_ratio,
                         orient_reversing=orient_reversing, V1=V1, F1=F1,
                         V2=V2, F2=F2, x0=x0, normalize_descriptors=normalize_descriptors,
                         maxiter=maxiter, gtol=gtol)


def _start(x0, evecs1, mass1, evecs2, mass2, k1, k2) -> np.ndarray:
    """The fit's starting map: ``x0`` checked, or :func:`initial_fmap`."""
    if x0 is None:
        return initial_fmap(evecs1, mass1, evecs2, mass2, k1=k1, k2=k2)
    return check_fmap(x0, name="x0", shape=(k2, k1))


def _check_fit_options(maxiter, gtol, w_descr, w_lap, w_dcomm, orient_ratio):
    """The scalar options of :func:`fit_fmap` but w_orient, checked."""
    return (check_count("maxiter", maxiter, 1), check_nonnegative("gtol", gtol),
            check_nonnegative("w_descr", w_descr), check_nonnegative("w_lap", w_lap),
            check_nonnegative("w_dcomm", w_dcomm), check_nonnegative("orient_ratio", orient_ratio))


def fit_fmap_from_terms(terms1: DescriptorTerms, terms2: DescriptorTerms, evals1: np.ndarray,
                        evecs1: np.ndarray, mass1: np.ndarray, evals2: np.ndarray,
                        evecs2: np.ndarray, mass2: np.ndarray, *, w_descr: float = 1e-1,
                        w_lap: float = 1e-3, w_dcomm: float = 1.0,
                        w_orient: float | None = None,
                        orient_ratio: float = AUTO_ORIENT_RATIO,
                        orient_reversing: bool = False, x0: np.ndarray | None = None,
                        maxiter: int = 2000, gtol: float = 1e-6,
                        threads: int | None = 1) -> FmapFit:
    """:func:`fit_fmap` from precomputed :class:`DescriptorTerms` (:func:`descriptor_terms`):
    the same fit, bit for bit, without recomputing the per-shape operators. The map's size is
    (terms2.k × terms1.k); the orientation term is used when both terms carry orientation
    operators (and ``w_orient`` is not 0), the descriptor-commutativity term needs both
    multiplicative operators when ``w_dcomm`` > 0.

    Args:
        terms1, terms2: the two shapes' terms (the same p descriptors).
        evals1, evecs1, mass1, evals2, evecs2, mass2: as in :func:`fit_fmap` (the bases the
            terms were computed in; their first k columns are used).
        w_descr, w_lap, w_dcomm, w_orient, orient_ratio, orient_reversing, x0, maxiter, gtol,
            threads: as in :func:`fit_fmap`.
    """
    with blas_threads(threads):
        t0 = time.perf_counter()
        terms1, terms2 = check_terms("terms1", terms1), check_terms("terms2", terms2)
        k1, k2 = terms1.k, terms2.k
        evecs1, mass1, k1 = _check_basis("evecs1", evecs1, mass1, k1)
        evecs2, mass2, k2 = _check_basis("evecs2", evecs2, mass2, k2)
        ev = [check_evals("evals1", evals1, k1), check_evals("evals2", evals2, k2)]
        if terms1.coefficients.shape[1] != terms2.coefficients.shape[1]:
            raise MatchingError(f"terms1 and terms2 hold {terms1.coefficients.shape[1]} and "
                                f"{terms2.coefficients.shape[1]} descriptors; they must match")
        maxiter, gtol, w_descr, w_lap, w_dcomm, orient_ratio = _check_fit_options(
            maxiter, gtol, w_descr, w_lap, w_dcomm, orient_ratio)
        present = [t.orientation is not None for t in (terms1, terms2)]
        has_orient = all(present)
        w_orient = None if w_orient is None else check_nonnegative("w_orient", w_orient)
        if any(present) and not has_orient and w_orient != 0:
            raise MatchingError("only one of the terms has orientation operators: compute "
                                "both with the meshes, or fit without the orientation term",
                                fixes=[_NO_ORIENTATION_TERM])
        if w_orient is not None and w_orient > 0 and not has_orient:
            raise MatchingError("a positive orientation weight needs orientation operators in "
                                "both terms", fixes=[_NO_ORIENTATION_TERM],
                                api_hint="descriptor_terms(..., V=V, F=F) computes them")
        if w_dcomm > 0 and (terms1.multiplicative is None or terms2.multiplicative is None):
            raise MatchingError("w_dcomm > 0 needs multiplicative operators in both terms")
        use_orient = has_orient and (w_orient is None or w_orient > 0)
        x0 = _start(x0, evecs1, mass1, evecs2, mass2, k1, k2)
        return _fit_terms(terms1, terms2, ev, w_descr=w_descr, w_lap=w_lap, w_dcomm=w_dcomm,
                          w_orient=w_orient, use_orient=use_orient, orient_ratio=orient_ratio,
                          orient_reversing=orient_reversing, x0=x0, maxiter=maxiter,
                          gtol=gtol, t0=t0)


def _fit_fmap(descr1, descr2, evals1, evecs1, mass1, evals2, evecs2, mass2, *, k1, k2, w_descr,
              w_lap, w_dcomm, w_orient, orient_ratio, orient_reversing, V1, F1, V2, F2, x0,
              normalize_descriptors, maxiter, gtol) -> FmapFit:
    t0 = time.perf_counter()
    evecs1, mass1, k1 = _check_basis("evecs1", evecs1, mass1, k1)
    evecs2, mass2, k2 = _check_basis("evecs2", evecs2, mass2, k2)
    ev = [check_evals("evals1", evals1, k1), check_evals("evals2", evals2, k2)]
    descr1 = check_matrix("descr1", descr1, evecs1.shape[0])
    descr2 = check_matrix("descr2", descr2, evecs2.shape[0])
    if descr1.shape[1] != descr2.shape[1]:
        raise MatchingError(f"descr1 and descr2 must have the same number of columns, got "
                            f"{descr1.shape[1]} and {descr2.shape[1]}")
    maxiter, gtol, w_descr, w_lap, w_dcomm, orient_ratio = _check_fit_options(
        maxiter, gtol, w_descr, w_lap, w_dcomm, orient_ratio)
    has_meshes = _meshes_given(V1, F1, V2, F2)
    if w_orient is not None:
        w_orient = check_nonnegative("w_orient", w_orient)
        if w_orient > 0 and not has_meshes:
            raise MatchingError("w_orient > 0 needs the meshes V1, F1, V2, F2")
    use_orient = has_meshes and (w_orient is None or w_orient > 0)
    x0 = _start(x0, evecs1, mass1, evecs2, mass2, k1, k2)
    if use_orient:  # both meshes before any operator is built
        _check_vertex_count("V1", V1, evecs1.shape[0])
        _check_vertex_count("V2", V2, evecs2.shape[0])

    orient = (V1, F1, V2, F2) if use_orient else (None,) * 4
    terms1 = _descriptor_terms("1", descr1, evecs1, mass1, k1, orient[0], orient[1],
                               w_dcomm > 0, normalize_descriptors)
    terms2 = _descriptor_terms("2", descr2, evecs2, mass2, k2, orient[2], orient[3],
                               w_dcomm > 0, normalize_descriptors)
    return _fit_terms(terms1, terms2, ev, w_descr=w_descr, w_lap=w_lap, w_dcomm=w_dcomm,
                      w_orient=w_orient, use_orient=use_orient, orient_ratio=orient_ratio,
                      orient_reversing=orient_reversing, x0=x0, maxiter=maxiter, gtol=gtol,
                      t0=t0)


def _fit_terms(terms1: DescriptorTerms, terms2: DescriptorTerms, ev, *, w_descr, w_lap, w_dcomm,
               w_orient, use_orient, orient_ratio, orient_reversing, x0, maxiter, gtol, t0
               ) -> FmapFit:
    """L-BFGS-B on the energy of checked terms (ev: the two eigenvalue arrays of sizes k)."""
    k1, k2 = terms1.k, terms2.k
    A, B = terms1.coefficients, terms2.coefficients
    dcomm_ops = None
    if w_dcomm > 0:
        dcomm_ops = (terms1.multiplicative, terms2.multiplicative)
    orient_ops = (terms1.orientation, terms2.orientation) if use_orient else None
    energy = FmapEnergy(A, B, ev[0], ev[1], dcomm_ops=dcomm_ops, orient_ops=orient_ops,
                        orient_reversing=orient_reversing, w_descr=w_descr, w_lap=w_lap,
                        w_dcomm=w_dcomm, w_orient=0.0)
    if use_orient:
        energy.weights["orient"] = (automatic_orient_weight(energy, orient_ratio)
                                    if w_orient is None else w_orient)

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = energy(x.reshape(k2, k1))
        return value, grad.ravel()

    t1 = time.perf_counter()
    res = minimize(fun, x0.ravel(), jac=True, method="L-BFGS-B",
                   options={"maxiter": int(maxiter), "gtol": gtol})
    t2 = time.perf_counter()
    C = res.x.reshape(k2, k1)
    values = energy.values(C)
    return FmapFit(fmap_12=C, energy=float(energy(C)[0]),
                   energy_descr=values["descr"], energy_lap=values["lap"],
                   energy_dcomm=values["dcomm"], energy_orient=values["orient"],
                   w_descr=energy.weights["descr"], w_lap=energy.weights["lap"],
                   w_dcomm=energy.weights["dcomm"], w_orient=energy.weights["orient"],
                   n_iterations=int(res.nit), n_evaluations=int(res.nfev),
                   converged=bool(res.success), message=str(res.message),
                   seconds=time.perf_counter() - t0, seconds_optimize=t2 - t1)


def fmap_from_descriptors(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray,
                          descr1: np.ndarray, descr2: np.ndarray, *, k1: int = 30, k2: int = 30,
                          orientation: bool = True, **fit_options) -> tuple[FmapFit, np.ndarray]:
    """Convenience: spectra of both meshes, :func:`fit_fmap`, and the point map.

    Both meshes are scaled to unit area, their cotangent Laplacians' first k eigenpairs are
    computed with the project's eigensolver, the map is fitted (with the orientation term unless
    ``orientation=False``; ``fit_options`` go to :func:`fit_fmap`) and converted to a point map
    with :func:`matching.conversions.fmap_to_p2p`.

    Args:
        V1, F1, V2, F2: the meshes (consistently oriented faces).
        descr1: (n1, d), descr2: (n2, d) corresponding descriptors.

    Returns:
        (fit, p2p_21) with p2p_21 (n2,) indices into shape 1.
    """
    V1, F1 = check_mesh(V1, F1, "mesh 1")
    V2, F2 = check_mesh(V2, F2, "mesh 2")
    Vu1, s1 = mesh_spectrum(V1, F1, k1)
    Vu2, s2 = mesh_spectrum(V2, F2, k2)
    meshes = dict(V1=Vu1, F1=F1, V2=Vu2, F2=F2) if orientation else {}
    fit = fit_fmap(descr1, descr2, s1.evals, s1.evecs, s1.mass, s2.evals, s2.evecs, s2.mass,
                   k1=k1, k2=k2, **meshes, **fit_options)
    return fit, fmap_to_p2p(fit.fmap_12, s1.evecs, s2.evecs)

