"""The per-shape terms of the functional-map energy, computed once and reusable for every pair.

For one shape with an M-orthonormal basis Φ (n × k, Φᵀ M Φ = I), lumped mass m (n,) and p
descriptors D (n × p), every column first scaled to unit M-norm d / sqrt(dᵀ M d) by default
(:func:`normalize_descriptors`, pyFM's default, so that the weights do not depend on the
descriptors' units), the energy of :mod:`matching.fmap_energy` needs the coefficients
A = Φᵀ M D (k × p) (:func:`descriptor_coefficients`), the multiplicative operators
O_j = Φᵀ M diag(d_j) Φ (p, k, k), each symmetric (:func:`multiplicative_operators`), and the
orientation operators G_j = Φᵀ M 𝒪_{d_j} Φ (p, k, k) of
:func:`matching.orientation.orientation_operators`; :class:`DescriptorTerms` holds the three
(:func:`descriptor_terms`, checked by :func:`check_terms`), and its leading blocks are the terms
at a smaller k, the bases being nested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from matching.errors import MatchingError
from matching.orientation import orientation_operators
from matching.validation import check_count, check_matrix, check_weights

__all__ = [
    "DescriptorTerms",
    "check_terms",
    "descriptor_coefficients",
    "descriptor_terms",
    "multiplicative_operators",
    "normalize_descriptors",
]


def _check_basis(name: str, evecs: np.ndarray, mass: np.ndarray, k: int | None
                 ) -> tuple[np.ndarray, np.ndarray, int]:
    """(first k columns of the basis, its mass, k); k = None means all columns."""
    evecs = check_matrix(name, evecs)
    mass = check_weights(f"mass of {name}", mass, evecs.shape[0])
    k = evecs.shape[1] if k is None else check_count(f"k for {name}", k, 1, evecs.shape[1])
    return evecs[:, :k], mass, k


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
    """The per-shape part of the energy: everything :func:`~matching.fmap_solve.fit_fmap`
    derives from one shape's descriptors and basis, computed once and reusable for every pair the
    shape is in (:func:`~matching.fmap_solve.fit_fmap_from_terms`).

    Attributes:
        coefficients: (k, p) Φᵀ M D of the descriptors (M-normalised first by default).
        multiplicative: (p, k, k) Φᵀ M diag(d_j) Φ (:func:`multiplicative_operators`), or None.
        orientation: (p, k, k) G_j = Φᵀ M 𝒪_{d_j} Φ
            (:func:`~matching.orientation.orientation_operators`), or None.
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
        normalize: scale descriptor columns to unit M-norm first (as
            :func:`~matching.fmap_solve.fit_fmap` does).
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

