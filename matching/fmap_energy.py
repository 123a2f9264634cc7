r"""The functional-map energy E(C) with its analytic gradient (Ovsjanikov et al. 2012; pyFM's).

The unknown C = C_12 (k2 × k1) sends the coefficients of a function on shape 1 to those of its
transfer to shape 2, in M-orthonormal Laplace–Beltrami bases Φ1 (n1 × k1), Φ2 (n2 × k2) with
eigenvalues Λ1, Λ2, and E(C) = w_descr E_descr + w_lap E_lap + w_dcomm E_dcomm
+ w_orient E_orient, every term quadratic in C: descriptor preservation
E_descr = ½‖C A − B‖²_F with the coefficients A (k1 × d), B (k2 × d) of
:mod:`matching.fmap_terms`; Laplacian commutativity E_lap = ½‖C Λ̃1 − Λ̃2 C‖²_F
= ½ Σ_ab C_ab² (λ̃1_b − λ̃2_a)², the eigenvalues divided by one common scale,
max(λ1_{k1}, λ2_{k2}), which makes the term independent of the meshes' units and of k (pyFM
normalises its squared eigenvalue differences likewise, by their norm); descriptor
commutativity E_dcomm = Σ_j ½‖C O1_j − O2_j C‖²_F with the multiplicative operators O_j; and
orientation E_orient = Σ_j ½‖C G1_j − s G2_j C‖²_F with the operators G_j of f ↦ ⟨n × ∇d_j, ∇f⟩
(Ren et al. 2018), s = +1 favouring orientation-preserving maps and s = −1
(``orient_reversing=True``) orientation-reversing ones. Gradients of the commutativity terms use
precomputed Σ_j O1_j O1_jᵀ and Σ_j O2_jᵀ O2_j plus two stacked GEMMs per evaluation, so one
evaluation costs O(p k³) for p descriptors regardless of the mesh size. The automatic
orientation weight compares the terms at a *random* map rather than at the initial point, where
the orientation term and its gradient vanish (the constant function has zero gradient and the
rotated gradient fields are divergence-free, so row 0 and column 0 of every G_j are zero): the
expected value of ½ vec(C)ᵀ H vec(C) over maps drawn uniformly from a sphere is proportional to
tr(H), so :func:`automatic_orient_weight` sets

.. math::  w_{orient} = \rho\,\frac{w_{descr}\,\mathrm{tr} H_{descr}
           + w_{lap}\,\mathrm{tr} H_{lap} + w_{dcomm}\,\mathrm{tr} H_{dcomm}}
           {\mathrm{tr} H_{orient}},

i.e. for a typical map the orientation term weighs ρ (:data:`AUTO_ORIENT_RATIO`) times all the
other terms together; unlike pyFM's value at the identity it does not depend on the
eigenvectors' signs, and the traces are closed-form (:meth:`FmapEnergy.hessian_traces`).
"""

from __future__ import annotations

import numpy as np

from matching.errors import MatchingError
from matching.validation import check_matrix, check_nonnegative

__all__ = ["AUTO_ORIENT_RATIO", "TERMS", "FmapEnergy", "automatic_orient_weight"]

TERMS = ("descr", "lap", "dcomm", "orient")
#: ρ of the automatic orientation weight (module docstring; measured in docs/benchmarks.md,
#: "Automatic orientation weight": a broad optimum, 0.1 near-best in every setting tried).
AUTO_ORIENT_RATIO = 0.1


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


def automatic_orient_weight(energy: FmapEnergy, ratio: float = AUTO_ORIENT_RATIO) -> float:
    """The automatic orientation weight ρ Σ w tr H / tr H_orient of the module docstring, from
    the weights of the other terms set in ``energy`` (0 without orientation operators)."""
    ratio = check_nonnegative("orient_ratio", ratio)
    tr = energy.hessian_traces()
    if tr["orient"] <= 0:
        return 0.0
    native = sum(energy.weights[name] * tr[name] for name in ("descr", "lap", "dcomm"))
    return ratio * native / tr["orient"]

