"""The eigenpairs of a mesh as the matching modules use them (a small module of its own, so
that every module can import it without importing :mod:`matching.api`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from matching.errors import MatchingError
from simplify.eigen import laplacian_eigenpairs
from simplify.operators import laplacian_operators, normalize_area

__all__ = ["Spectrum", "check_spectrum", "mesh_spectrum"]


@dataclass(frozen=True)
class Spectrum:
    """Eigenpairs of a mesh at unit area: ``evals`` (k,), ``evecs`` (n, k) M-orthonormal,
    ``mass`` (n,) lumped mass, all for the mesh scaled to unit total area."""

    evals: np.ndarray
    evecs: np.ndarray
    mass: np.ndarray


def mesh_spectrum(V: np.ndarray, F: np.ndarray, k: int) -> tuple[np.ndarray, Spectrum]:
    """Unit-area positions (n, 3) and the K = ``k`` smallest eigenpairs of a validated mesh."""
    Vu, _ = normalize_area(V, F)
    L, mass = laplacian_operators(Vu, F)
    evals, evecs = laplacian_eigenpairs(L, mass, k)
    return Vu, Spectrum(evals, evecs, mass)


def check_spectrum(name: str, spectrum: Spectrum, n: int, k: int) -> Spectrum:
    """``spectrum`` as float64 arrays, checked for a mesh of ``n`` vertices and at least ``k``
    eigenpairs (finite, positive mass), else MatchingError naming ``name``."""
    evals = np.asarray(spectrum.evals, dtype=np.float64)
    evecs = np.asarray(spectrum.evecs, dtype=np.float64)
    mass = np.asarray(spectrum.mass, dtype=np.float64)
    if evecs.ndim != 2 or evecs.shape[0] != n or evals.shape != (evecs.shape[1],):
        raise MatchingError(f"{name}: eigenvectors must be ({n}, k) with k eigenvalues, got "
                            f"{evecs.shape} and {evals.shape}")
    if evecs.shape[1] < k:
        raise MatchingError(f"{name}: {evecs.shape[1]} eigenpairs given, {k} are needed")
    if mass.shape != (n,) or not (mass > 0).all():
        raise MatchingError(f"{name}: mass must be ({n},) and positive")
    if not (np.isfinite(evals).all() and np.isfinite(evecs).all()):
        raise MatchingError(f"{name}: the eigenpairs contain NaN or inf")
    return Spectrum(evals, evecs, mass)
