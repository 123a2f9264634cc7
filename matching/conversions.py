"""Conversions between functional maps and point-to-point maps (pyFM's conventions).

A functional map ``C_12`` is (k2 × k1): it maps coefficients of a function on shape 1 (in the
M1-orthonormal basis Φ1, n1 × k1) to coefficients on shape 2 (Φ2, n2 × k2). A point map
``p2p_21`` has length n2: vertex i of shape 2 corresponds to vertex ``p2p_21[i]`` of shape 1;
it pulls functions back, f2 = f1[p2p_21], so its functional map is C_12 = Φ2ᵀ M2 Φ1[p2p_21].
"""

from __future__ import annotations

import numpy as np

from matching.knn import (
    MatchingError,
    check_precision,
    nearest_neighbors,
    partitioned_nearest_neighbors,
)
from matching.validation import check_basis, check_fmap, check_point_map, check_weights

# check_point_map lives in matching.validation with the other validators; it is also imported
# from here, where the point-map conventions are defined.
__all__ = ["check_point_map", "fmap_to_p2p", "p2p_to_fmap", "spectral_residual"]


def p2p_to_fmap(p2p_21: np.ndarray, basis1: np.ndarray, basis2: np.ndarray,
                mass2: np.ndarray) -> np.ndarray:
    """Functional map C_12 = Φ2ᵀ M2 Φ1[p2p_21] (k2 × k1) of a point map p2p_21 (n2,).

    Args:
        p2p_21: (n2,) indices into shape 1.
        basis1: (n1, k1) Φ1, M1-orthonormal.
        basis2: (n2, k2) Φ2, M2-orthonormal.
        mass2: (n2,) lumped mass of shape 2 (positive).
    """
    basis1 = check_basis("basis1", basis1)
    basis2 = check_basis("basis2", basis2)
    p2p_21 = check_point_map(p2p_21, basis2.shape[0], basis1.shape[0])
    mass2 = check_weights("mass2", mass2, basis2.shape[0])
    return basis2.T @ (mass2[:, None] * basis1[p2p_21])


def fmap_to_p2p(fmap_12: np.ndarray, basis1: np.ndarray, basis2: np.ndarray, *,
                adjoint: bool = False, cells1: np.ndarray | None = None,
                n_probe: int = 16, subcells1: np.ndarray | None = None,
                n_subprobe: int = 16, precision: str = "double") -> np.ndarray:
    """Point map p2p_21 (n2,) from a functional map C_12 (k2 × k1).

    Default (pyFM's): each vertex of shape 2, embedded as its row of Φ2, is matched to the
    nearest row of Φ1 C_12ᵀ. ``adjoint=True`` matches rows of Φ2 C_12 to rows of Φ1 instead
    (the adjoint map; equivalent when C_12 is orthogonal, more robust when it is not).

    ``cells1``: (n1,) cell labels of shape 1's vertices (e.g. the proxy vertex each was merged
    into); each vertex of shape 2 is then compared with the rows of its ``n_probe`` nearest
    cells only (:func:`matching.knn.partitioned_nearest_neighbors`). Not with ``adjoint``.
    ``subcells1``: (n1,) finer labels nested in ``cells1`` (:func:`matching.knn.split_cells`):
    then only the ``n_subprobe`` nearest sub-cells of those cells are scanned.

    ``precision``: "double" or "single", the arithmetic of the search
    (:func:`matching.knn.nearest_neighbors`); "single" not with ``cells1``.
    """
    check_precision("precision", precision)
    fmap_12 = check_fmap(fmap_12)
    k2, k1 = fmap_12.shape
    basis1 = check_basis("basis1", basis1, k1)
    basis2 = check_basis("basis2", basis2, k2)
    if cells1 is not None and precision != "double":
        raise MatchingError("the partitioned search (cells1) runs in double precision only")
    if adjoint:
        if cells1 is not None:
            raise MatchingError("cells1 partitions the rows of Φ1 Cᵀ; it does not apply to the "
                                "adjoint conversion")
        return nearest_neighbors(basis2 @ fmap_12, basis1, precision=precision)
    if subcells1 is not None and cells1 is None:
        raise MatchingError("subcells1 refines cells1; give both")
    if cells1 is not None:
        return partitioned_nearest_neighbors(basis2, basis1 @ fmap_12.T, cells1,
                                             n_probe=n_probe, subcells=subcells1,
                                             n_subprobe=n_subprobe)
    return nearest_neighbors(basis2, basis1 @ fmap_12.T, precision=precision)


def spectral_residual(p2p_21: np.ndarray, basis1: np.ndarray, basis2: np.ndarray,
                      mass2: np.ndarray) -> float:
    """‖Φ2 C − Φ1[p2p]‖²_{M2} with C = Φ2ᵀ M2 Φ1[p2p] (k2 × k1): how far the point map is from
    a map of the k-dimensional bases (0: every image row lies in the span; unit-area bases).

    Args:
        p2p_21: (n2,) into shape 1. basis1: (n1, k1), basis2: (n2, k2) M-orthonormal.
        mass2: (n2,) lumped masses of shape 2.
    """
    C = p2p_to_fmap(p2p_21, basis1, basis2, mass2)
    R = basis2 @ C - basis1[p2p_21]
    return float(mass2 @ np.einsum("ij,ij->i", R, R))
