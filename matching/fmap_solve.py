r"""Functional-map estimation from descriptors (Ovsjanikov et al. 2012; pyFM's ``fit``).

Setting
    Shapes 1 and 2 with M-orthonormal Laplace–Beltrami bases Φ1 (n1 × k1), Φ2 (n2 × k2)
    (Φᵀ M Φ = I), eigenvalues Λ1, Λ2 and corresponding descriptors D1 (n1 × d), D2 (n2 × d).
    The unknown is the functional map C = C_12 (k2 × k1), which sends the coefficients of a
    function on shape 1 to those of its transfer to shape 2.

Energy (all terms quadratic in C)
    E(C) = w_descr E_descr + w_lap E_lap + w_dcomm E_dcomm + w_orient E_orient with

    * descriptor preservation  E_descr = ½‖C A − B‖²_F, A = Φ1ᵀ M1 D1 (k1 × d),
      B = Φ2ᵀ M2 D2 (k2 × d) (:func:`descriptor_coefficients`);
    * Laplacian commutativity  E_lap = ½‖C Λ̃1 − Λ̃2 C‖²_F = ½ Σ_ab C_ab² (λ̃1_b − λ̃2_a)², with
      the eigenvalues divided by one common scale, max(λ1_{k1}, λ2_{k2}) (the largest eigenvalue
      used on either shape). This makes the term independent of the meshes' units and of k, so
      the default weight means the same thing at any scale; pyFM normalises its squared
      eigenvalue differences likewise (by their norm);
    * descriptor commutativity  E_dcomm = Σ_j ½‖C O1_j − O2_j C‖²_F with the multiplicative
      operators O_j = Φᵀ M diag(d_j) Φ (:func:`multiplicative_operators`);
    * orientation  E_orient = Σ_j ½‖C G1_j − s G2_j C‖²_F with G_j = Φᵀ M 𝒪_{d_j} Φ the
      projected operators f ↦ ⟨n × ∇d_j, ∇f⟩ of Ren et al. 2018
      (:func:`matching.orientation.orientation_operators`); s = +1 favours orientation-
      preserving maps, s = −1 (``orient_reversing=True``) orientation-reversing ones.

    Every descriptor column is first scaled to unit M-norm on its shape (pyFM's default, so that
    the weights do not depend on the descriptors' units); ``normalize_descriptors=False`` keeps
    them as given.

Automatic orientation weight
    pyFM rescales the orientation weight by comparing the terms at the identity map; "the value
    at the initial point" cannot be used here because the orientation term and its gradient
    vanish at the default initial point (the constant function has zero gradient, and the
    rotated gradient fields are divergence-free, so row 0 and column 0 of every G_j are zero).
    The rule used instead compares the terms at a *random* map: the expected value of a
    quadratic term ½ vec(C)ᵀ H vec(C) over maps drawn uniformly from a sphere is proportional to
    tr(H), so ``w_orient=None`` sets

    .. math::  w_{orient} = \rho\,\frac{w_{descr}\,\mathrm{tr} H_{descr}
               + w_{lap}\,\mathrm{tr} H_{lap} + w_{dcomm}\,\mathrm{tr} H_{dcomm}}
               {\mathrm{tr} H_{orient}},

    i.e. for a typical map the orientation term weighs ρ times all the other terms together.
    Unlike the identity, the rule does not depend on the eigenvectors' signs; the traces are
    closed-form (:meth:`FmapEnergy.hessian_traces`). ρ = ``orient_ratio`` defaults to
    :data:`AUTO_ORIENT_RATIO` = 0.1, measured on 10 TOSCA 5K pairs (cats, centaurs, dogs,
    horses; WKS, 20 descriptors): the mean Euclidean point-map error (unit area) was
    0.100 / 0.077 / 0.074 / 0.075 / 0.106 for ρ = 0 / 0.003 / 0.01 / 0.1 / 1 at k = 30,
    0.110 / 0.066 / 0.066 / 0.086 for ρ = 0 / 0.03 / 0.1 / 1 at k = 50, and 0.181 / 0.093 / 0.090
    for ρ = 0 / 0.1 / 1 at k = 30 without descriptor commutativity — a broad optimum, with ρ = 0.1
    near-best in every setting; with ρ > 0 the direct truth beat the mirrored one on all 10 pairs.
    ``w_orient=0`` disables the term; with ``w_orient=None`` it is also disabled when the meshes
    are not given.

Optimisation
    scipy's L-BFGS-B on vec(C) with the analytic gradient. Gradients of the commutativity terms
    use precomputed Σ_j O1_j O1_jᵀ and Σ_j O2_jᵀ O2_j plus two stacked GEMMs per evaluation, so
    one evaluation costs O(p k³) for p descriptors regardless of the mesh size. Default initial
    point (pyFM's): C = 0 except C[0, 0] = b_0 / a_0, the ratio of the constant function's first
    coefficients on the two shapes, a_0 = Σ M1 φ1_0 and b_0 = Σ M2 φ2_0 — i.e. the map sends the
    constant to the constant with the sign of both first eigenvectors taken into account
    (= ±sqrt(area2 / area1) for a constant first eigenvector).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from matching.conversions import fmap_to_p2p
from matching.errors import MatchingError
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
    check_weights,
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

TERMS = ("descr", "lap", "dcomm", "orient")
#: ρ of the automatic orientation weight (module docstring).
AUTO_ORIENT_RATIO = 0.1


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------


def _check_basis(name: str, evecs: np.ndarray, mass: np.ndarray, k: int | None
                 ) -> tuple[np.ndarray, np.ndarray, int]:
    """(first k columns of the basis, its mass, k); k = None means all columns."""
    evecs = check_matrix(name, evecs)
    mass = check_weights(f"mass of {name}", mass, evecs.shape[0])
    k = evecs.shape[1] if k is None else check_count(f"k for {name}", k, 1, evecs.shape[1])
    return evecs[:, :k], mass, k


# ---------------------------------------------------------------------------------------------
# precomputation
# ---------------------------------------------------------------------------------------------


def normalize_descriptors(descr: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Scale every descriptor column to unit M-norm, d / sqrt(dᵀ M d); zero columns stay zero.

    Args:
        descr: (n, d) descriptors, mass: (n,) lumped mass diagonal.
    """
    descr = check_matrix("descr", descr)
    return _unit_m_norm(descr, check_weights("mass", mass, descr.shape[0]))


def _unit_m_norm(descr: np.ndarray, mass: np.ndarray) -> np.ndarray:
    norms = np.sqrt(mass @ np.square(descr))
    return descr / np.where(norms > 0, norms, 1.0)


def descriptor_coefficients(descr: np.ndarray, evecs: np.ndarray, mass: np.ndarray, *,
                            k: int | None = None) -> np.ndarray:
    """Spectral coefficients Φᵀ M D of descriptors, (k, d).

    Args:
        descr: (n, d) descriptors (or (n,) for one).
        evecs: (n, ≥k) basis Φ, M-orthonormal (Φᵀ M Φ = I).
        mass: (n,) lumped mass diagonal.
        k: basis size (default: all columns).
    """
    basis, mass, _ = _check_basis("evecs", evecs, mass, k)
    descr = check_matrix("descr", descr, basis.shape[0])
    return basis.T @ (mass[:, None] * descr)


def multiplicative_operators(descr: np.ndarray, evecs: np.ndarray, mass: np.ndarray, *,
                             k: int | None = None) -> np.ndarray:
    """Projected multiplication operators O_j = Φᵀ M diag(d_j) Φ, (d, k, k), each symmetric.

    Args as in :func:`descriptor_coefficients`. Cost O(n k² d).
    """
    basis, mass, k = _check_basis("evecs", evecs, mass, k)
    descr = check_matrix("descr", descr, basis.shape[0])
    weighted = mass[:, None] * descr
    ops = np.empty((descr.shape[1], k, k))
    for j in range(descr.shape[1]):
        ops[j] = basis.T @ (weighted[:, j, None] * basis)
    return ops


@dataclass(frozen=True)
class DescriptorTerms:
    """The per-shape part of the energy: everything :func:`fit_fmap` derives from one shape's
    descriptors and basis, computed once and reusable for every pair the shape is in
    (:func:`fit_fmap_from_terms`).

    Attributes:
        coefficients: (k, p) Φᵀ M D of the descriptors (M-normalised first by default).
        multiplicative: (p, k, k) Φᵀ M diag(d_j) Φ (:func:`multiplicative_operators`), or None.
        orientation: (p, k, k) G_j = Φᵀ M 𝒪_{d_j} Φ (:func:`orientation_operators`), or None.
    """

    coefficients: np.ndarray
    multiplicative: np.ndarray | None = None
    orientation: np.ndarray | None = None

    @property
    def k(self) -> int:
        return int(self.coefficients.shape[0])

    def truncated(self, k: int) -> DescriptorTerms:
        """The terms at a smaller basis size k ≤ :attr:`k`: their leading blocks (the bases
        are nested, Φ_k = the first k columns, so every term is the same projection)."""
        k = check_count("k", k, 1, self.k)
        return DescriptorTerms(
            coefficients=self.coefficients[:k],
            multiplicative=None if self.multiplicative is None else self.multiplicative[:, :k, :k],
            orientation=None if self.orientation is None else self.orientation[:, :k, :k])


def descriptor_terms(descr: np.ndarray, evecs: np.ndarray, mass: np.ndarray, *, k: int,
                     V: np.ndarray | None = None, F: np.ndarray | None = None,
                     multiplicative: bool = True, normalize: bool = True) -> DescriptorTerms:
    """One shape's :class:`DescriptorTerms` at basis size k.

    Args:
        descr: (n, p) descriptors; evecs: (n, ≥k) M-orthonormal basis; mass: (n,) lumped mass.
        k: basis size.
        V, F: the mesh (faces consistently oriented), for the orientation operators; without
            them ``orientation`` is None.
        multiplicative: compute the multiplicative operators (needed when w_dcomm > 0).
        normalize: scale descriptor columns to unit M-norm first (as :func:`fit_fmap` does).
    """
    return _descriptor_terms("", descr, evecs, mass, k, V, F, multiplicative, normalize)


def check_terms(name: str, terms: DescriptorTerms) -> DescriptorTerms:
    """``terms`` with float64 arrays, checked for consistency: (k, p) finite coefficients,
    k ≥ 1, and operators (when present) of shape (p, k, k) and finite."""
    if not isinstance(terms, DescriptorTerms):
        raise MatchingError(f"{name} must be a DescriptorTerms (see descriptor_terms), got "
                            f"{type(terms).__name__}")
    A = np.asarray(terms.coefficients, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] < 1 or not np.isfinite(A).all():
        raise MatchingError(f"{name}.coefficients must be a finite (k, p) array, got shape "
                            f"{A.shape}")
    k, p = A.shape
    ops = {}
    for field in ("multiplicative", "orientation"):
        value = getattr(terms, field)
        if value is None:
            ops[field] = None
            continue
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (p, k, k) or not np.isfinite(arr).all():
            raise MatchingError(f"{name}.{field} must be a finite ({p}, {k}, {k}) array for "
                                f"coefficients of shape {A.shape}, got shape {arr.shape}")
        ops[field] = arr
    return DescriptorTerms(coefficients=A, **ops)


def _check_vertex_count(name: str, V, n: int) -> None:
    if np.shape(V)[0] != n:
        raise MatchingError(f"{name} has {np.shape(V)[0]} vertices, the basis {n}")


def _descriptor_terms(suffix, descr, evecs, mass, k, V, F, multiplicative, normalize
                      ) -> DescriptorTerms:
    evecs, mass, k = _check_basis(f"evecs{suffix}", evecs, mass, k)
    descr = check_matrix(f"descr{suffix}", descr, evecs.shape[0])
    if (V is None) != (F is None):
        raise MatchingError(f"the orientation operators need both V{suffix} and F{suffix}")
    if normalize:
        descr = _unit_m_norm(descr, mass)
    orientation = None
    if V is not None:
        _check_vertex_count(f"V{suffix}", V, evecs.shape[0])
        orientation = orientation_operators(V, F, descr, evecs, mass)
    return DescriptorTerms(
        coefficients=descriptor_coefficients(descr, evecs, mass),
        multiplicative=multiplicative_operators(descr, evecs, mass) if multiplicative else None,
        orientation=orientation)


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
# energy
# ---------------------------------------------------------------------------------------------


class _Commutation:
    """Σ_j ½‖C P_j − s Q_j C‖²_F for stacks P (p, k1, k1), Q (p, k2, k2), s = ±1.

    Gradient: C S_P + S_Q C − s Σ_j (Q_j C P_jᵀ + Q_jᵀ C P_j), S_P = Σ P_j P_jᵀ,
    S_Q = Σ Q_jᵀ Q_j; the sums over j are single GEMMs on horizontally stacked operators.
    The term is a homogeneous quadratic, so its value is ½⟨C, ∇⟩.
    """

    def __init__(self, P: np.ndarray, Q: np.ndarray, sign: float = 1.0):
        p, k1, _ = P.shape
        k2 = Q.shape[1]
        self.P, self.Q, self.sign = P, Q, float(sign)
        self.shape = (p, k2, k1)
        self.S_P = np.einsum("jab,jcb->ac", P, P)
        self.S_Q = np.einsum("jba,jbc->ac", Q, Q)
        self.PT_h = np.ascontiguousarray(P.transpose(2, 0, 1).reshape(k1, p * k1))  # [P_jᵀ]
        self.Q_h = np.ascontiguousarray(Q.transpose(1, 0, 2).reshape(k2, p * k2))  # [Q_j]
        # Multiplicative operators are symmetric: then both cross sums are equal.
        self.symmetric = bool(np.array_equal(P, P.transpose(0, 2, 1))
                              and np.array_equal(Q, Q.transpose(0, 2, 1)))
        if not self.symmetric:
            self.P_h = np.ascontiguousarray(P.transpose(1, 0, 2).reshape(k1, p * k1))
            self.QT_h = np.ascontiguousarray(Q.transpose(2, 0, 1).reshape(k2, p * k2))

    def _stack(self, X: np.ndarray) -> np.ndarray:
        # (k2, p·k1) = [X_1 … X_p] → (p·k2, k1) = [X_1; …; X_p]
        p, k2, k1 = self.shape
        return X.reshape(k2, p, k1).transpose(1, 0, 2).reshape(p * k2, k1)

    def gradient(self, C: np.ndarray) -> np.ndarray:
        cross = self.Q_h @ self._stack(C @ self.PT_h)
        if self.symmetric:
            cross = 2.0 * cross
        else:
            cross = cross + self.QT_h @ self._stack(C @ self.P_h)
        return C @ self.S_P + self.S_Q @ C - self.sign * cross

    def hessian_trace(self) -> float:
        p, k2, k1 = self.shape
        trP = np.trace(self.P, axis1=1, axis2=2)
        trQ = np.trace(self.Q, axis1=1, axis2=2)
        return float(k2 * np.sum(self.P ** 2) + k1 * np.sum(self.Q ** 2)
                     - 2.0 * self.sign * trP @ trQ)


class FmapEnergy:
    """The functional-map energy of the module docstring with its analytic gradient.

    Args:
        A: (k1, d) descriptor coefficients on shape 1, B: (k2, d) on shape 2.
        evals1: (k1,), evals2: (k2,) eigenvalues (rescaled internally by their common maximum).
        dcomm_ops: (O1 (p, k1, k1), O2 (p, k2, k2)) multiplicative operators, or None.
        orient_ops: (G1 (q, k1, k1), G2 (q, k2, k2)) orientation operators, or None.
        orient_reversing: use the orientation-reversing sign.
        w_descr, w_lap, w_dcomm, w_orient: term weights (terms whose operators are None are 0).
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, evals1: np.ndarray, evals2: np.ndarray, *,
                 dcomm_ops: tuple[np.ndarray, np.ndarray] | None = None,
                 orient_ops: tuple[np.ndarray, np.ndarray] | None = None,
                 orient_reversing: bool = False, w_descr: float = 1e-1, w_lap: float = 1e-3,
                 w_dcomm: float = 1.0, w_orient: float = 0.0):
        A, B = check_matrix("A", A), check_matrix("B", B)
        if A.shape[1] != B.shape[1]:
            raise MatchingError(f"A and B must have the same number of descriptors, got "
                                f"{A.shape} and {B.shape}")
        k1, k2 = A.shape[0], B.shape[0]
        evals1 = np.asarray(evals1, dtype=np.float64)
        evals2 = np.asarray(evals2, dtype=np.float64)
        if evals1.shape != (k1,) or evals2.shape != (k2,):
            raise MatchingError(f"evals1/evals2 must have shapes ({k1},)/({k2},), got "
                                f"{evals1.shape}/{evals2.shape}")
        if not (np.isfinite(evals1).all() and np.isfinite(evals2).all()):
            raise MatchingError("eigenvalues contain NaN or inf")
        self.k1, self.k2 = k1, k2
        self.A, self.B = A, B
        scale = max(np.abs(evals1).max(), np.abs(evals2).max())
        scale = scale if scale > 0 else 1.0
        self.ev_sqdiff = np.square(evals1[None, :] / scale - evals2[:, None] / scale)
        self.terms = {}
        for name, ops, sign in (("dcomm", dcomm_ops, 1.0),
                                ("orient", orient_ops, -1.0 if orient_reversing else 1.0)):
            if ops is None:
                continue
            P, Q = (np.asarray(o, dtype=np.float64) for o in ops)
            if (P.ndim != 3 or Q.ndim != 3 or P.shape[0] != Q.shape[0]
                    or P.shape[1:] != (k1, k1) or Q.shape[1:] != (k2, k2)):
                raise MatchingError(f"{name} operators must have shapes (p, {k1}, {k1}) and "
                                    f"(p, {k2}, {k2}), got {P.shape} and {Q.shape}")
            if not (np.isfinite(P).all() and np.isfinite(Q).all()):
                raise MatchingError(f"{name} operators contain NaN or inf")
            self.terms[name] = _Commutation(P, Q, sign)
        self.weights = {
            "descr": check_nonnegative("w_descr", w_descr),
            "lap": check_nonnegative("w_lap", w_lap),
            "dcomm": check_nonnegative("w_dcomm", w_dcomm) if "dcomm" in self.terms else 0.0,
            "orient": check_nonnegative("w_orient", w_orient) if "orient" in self.terms else 0.0,
        }

    def _check_C(self, C: np.ndarray) -> np.ndarray:
        C = np.asarray(C, dtype=np.float64)
        if C.shape != (self.k2, self.k1):
            raise MatchingError(f"C must have shape ({self.k2}, {self.k1}), got {C.shape}")
        return C

    def term(self, name: str, C: np.ndarray) -> tuple[float, np.ndarray]:
        """Unweighted value and gradient (k2, k1) of one term ("descr", "lap", "dcomm",
        "orient"); a term without operators is (0, 0)."""
        C = self._check_C(C)
        if name == "descr":
            R = C @ self.A - self.B
            return 0.5 * float(np.sum(R * R)), R @ self.A.T
        if name == "lap":
            G = self.ev_sqdiff * C
            return 0.5 * float(np.sum(G * C)), G
        if name not in TERMS:
            raise MatchingError(f"unknown energy term {name!r}; choose one of {TERMS}")
        if name not in self.terms:
            return 0.0, np.zeros_like(C)
        G = self.terms[name].gradient(C)
        return 0.5 * float(np.sum(G * C)), G

    def values(self, C: np.ndarray) -> dict[str, float]:
        """Unweighted value of every term at C."""
        return {name: self.term(name, C)[0] for name in TERMS}

    def __call__(self, C: np.ndarray) -> tuple[float, np.ndarray]:
        """Weighted total energy and its gradient (k2, k1)."""
        C = self._check_C(C)
        total, grad = 0.0, np.zeros_like(C)
        for name, w in self.weights.items():
            if w > 0:
                v, g = self.term(name, C)
                total += w * v
                grad += w * g
        return total, grad

    def hessian_traces(self) -> dict[str, float]:
        """tr of each term's (constant) Hessian in vec(C): k2‖A‖² for descr, Σ(λ̃1−λ̃2)² for
        lap, k2‖P‖² + k1‖Q‖² − 2s Σ_j tr P_j tr Q_j for the commutativity terms."""
        out = {"descr": float(self.k2 * np.sum(self.A ** 2)),
               "lap": float(np.sum(self.ev_sqdiff))}
        for name in ("dcomm", "orient"):
            out[name] = self.terms[name].hessian_trace() if name in self.terms else 0.0
        return out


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


def automatic_orient_weight(energy: FmapEnergy, ratio: float = AUTO_ORIENT_RATIO) -> float:
    """The automatic orientation weight ρ Σ w tr H / tr H_orient of the module docstring, from
    the weights of the other terms set in ``energy`` (0 without orientation operators)."""
    ratio = check_nonnegative("orient_ratio", ratio)
    tr = energy.hessian_traces()
    if tr["orient"] <= 0:
        return 0.0
    native = sum(energy.weights[name] * tr[name] for name in ("descr", "lap", "dcomm"))
    return ratio * native / tr["orient"]


def fit_fmap(descr1: np.ndarray, descr2: np.ndarray, evals1: np.ndarray, evecs1: np.ndarray,
             mass1: np.ndarray, evals2: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray, *,
             k1: int, k2: int, w_descr: float = 1e-1, w_lap: float = 1e-3, w_dcomm: float = 1.0,
             w_orient: float | None = None, orient_ratio: float = AUTO_ORIENT_RATIO,
             orient_reversing: bool = False,
             V1: np.ndarray | None = None, F1: np.ndarray | None = None,
             V2: np.ndarray | None = None, F2: np.ndarray | None = None,
             x0: np.ndarray | None = None, normalize_descriptors: bool = True,
             maxiter: int = 2000, gtol: float = 1e-6, threads: int | None = 1) -> FmapFit:
    """Estimate C_12 (k2 × k1) by minimising the energy of the module docstring.

    Args:
        descr1: (n1, d), descr2: (n2, d) corresponding descriptors (same columns).
        evals1: (≥k1,) eigenvalues, evecs1: (n1, ≥k1) M1-orthonormal eigenvectors (Φ1ᵀ M1 Φ1 = I),
            mass1: (n1,) lumped mass of shape 1; likewise for shape 2.
        k1, k2: basis sizes on shapes 1 and 2.
        w_descr, w_lap, w_dcomm: weights of descriptor preservation, Laplacian commutativity,
            descriptor commutativity (pyFM's defaults).
        w_orient: orientation weight; None = automatic (module docstring), 0 = off. A positive
            value requires the meshes.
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
