r"""Lifting a correspondence between coarse proxies X̃, Ỹ back to the fine shapes X, Y.

Conventions (pyFM's, as everywhere in the project): a functional map C_{A,B} is (k_B × k_A) and
maps coefficients of functions on A to coefficients on B in M-orthonormal eigenbases; a point
map ``p2p_BA`` has one entry per vertex of B, a vertex of A.

Each shape's simplification gives its reduced functional map C_{X,X̃} = Φ̃ᵀ M̃ P Φ (K̃ × K): it
takes a fine function's coefficients to its restriction's coefficients on the proxy. With a
coarse map C_{X̃,Ỹ} between the proxies, the fine map C_{X,Y} should make the diagram commute,

.. math::  C_{Y,Ỹ}\, C_{X,Y} \approx C_{X̃,Ỹ}\, C_{X,X̃},

so (:func:`lift_fmap`) C_{X,Y} = argmin_C ‖C_{Y,Ỹ} C − C_{X̃,Ỹ} C_{X,X̃}‖²_F
+ α Σ_ij (λ^Y_i − λ^X_j)² C_ij², the second term an optional Laplacian-commutativity
regulariser (α = 0: plain least squares, C = C_{Y,Ỹ}⁺ C_{X̃,Ỹ} C_{X,X̃}). The fine point map
then comes from nearest neighbours in the spectral embedding (``matching.fmap_to_p2p``).

The converse (:func:`restrict_fmap`) takes a fine map to the proxies by the same relation,
C_{X̃,Ỹ} = argmin_C̃ ‖C̃ C_{X,X̃} − C_{Y,Ỹ} C_{X,Y}‖²_F = C_{Y,Ỹ} C_{X,Y} C_{X,X̃}⁺, solved with
all K̃ coarse rows and then truncated: the pipeline estimates its initial map on the fine
meshes, where the orientation term is reliable, and refines it on the proxies.

The other lift (:func:`lift_point_map`) carries the coarse point map through the binary
assignment: fine y → its proxy vertex ỹ → the matched proxy vertex x̃ → one representative fine
vertex of x̃ (the fine vertex merged into x̃ that lies closest to it).
"""

from __future__ import annotations

import numpy as np

from matching.errors import MatchingError
from matching.validation import check_evals, check_fmap, check_indices, check_point_map

__all__ = ["lift_fmap", "lift_point_map", "representative_vertices", "restrict_fmap"]


def lift_fmap(fmap_coarse: np.ndarray, reduction_source: np.ndarray,
              reduction_target: np.ndarray, *, regularization: float = 0.0,
              evals_source: np.ndarray | None = None,
              evals_target: np.ndarray | None = None) -> np.ndarray:
    r"""Fine functional map C_{X,Y} from a coarse one by least squares.

    Solves min_C ‖A C − B‖²_F + α Σ_ij (λ^Y_i − λ^X_j)² C_ij² with A = C_{Y,Ỹ} and
    B = C_{X̃,Ỹ} C_{X,X̃}; the regulariser is diagonal per column, so each column j solves
    (AᵀA + α diag((λ^Y − λ^X_j)²)) c_j = Aᵀ b_j. With α = 0 this is C = A⁺ B (minimum-norm
    least squares).

    Args:
        fmap_coarse: (k̃_Y, k̃_X) C_{X̃,Ỹ}, the map between the proxies.
        reduction_source: (≥k̃_X, k_X) C_{X,X̃} of the source; its first k̃_X rows are used.
        reduction_target: (≥k̃_Y, k_Y) C_{Y,Ỹ} of the target; its first k̃_Y rows are used.
        regularization: α ≥ 0.
        evals_source: (≥k_X,) fine eigenvalues of X (needed when α > 0).
        evals_target: (≥k_Y,) fine eigenvalues of Y (needed when α > 0).

    Returns:
        (k_Y, k_X) C_{X,Y}.

    Raises:
        MatchingError: shapes that do not chain, non-finite input, α < 0 or missing eigenvalues.
    """
    fmap_coarse = check_fmap(fmap_coarse, name="fmap_coarse")
    kc_y, kc_x = fmap_coarse.shape
    red_x = check_fmap(reduction_source, name="reduction_source")
    red_y = check_fmap(reduction_target, name="reduction_target")
    if red_x.shape[0] < kc_x or red_y.shape[0] < kc_y:
        raise MatchingError(
            f"the coarse map is {kc_y} × {kc_x} but the reduced maps have only "
            f"{red_y.shape[0]} (target) and {red_x.shape[0]} (source) coarse rows")
    if not (np.isfinite(regularization) and regularization >= 0):
        raise MatchingError(f"regularization must be a finite number ≥ 0, got {regularization!r}")
    A = red_y[:kc_y]
    B = fmap_coarse @ red_x[:kc_x]
    k_y, k_x = A.shape[1], B.shape[1]
    if regularization == 0:
        C, *_ = np.linalg.lstsq(A, B, rcond=None)
        return C
    if evals_source is None or evals_target is None:
        raise MatchingError("regularization > 0 needs evals_source and evals_target")
    lam_x = check_evals("evals_source", evals_source, k_x)[:k_x]
    lam_y = check_evals("evals_target", evals_target, k_y)[:k_y]
    AtA, AtB = A.T @ A, A.T @ B
    C = np.empty((k_y, k_x))
    for j in range(k_x):  # k_x small solves of size k_y: the regulariser differs per column
        C[:, j] = np.linalg.solve(AtA + regularization * np.diag((lam_y - lam_x[j]) ** 2),
                                  AtB[:, j])
    return C


def representative_vertices(vertices: np.ndarray, coarse_vertices: np.ndarray,
                            assignment: np.ndarray) -> np.ndarray:
    """For each coarse vertex, the fine vertex merged into it that lies closest to it.

    Args:
        vertices: (n, 3) fine positions.
        coarse_vertices: (m, 3) coarse positions, same units.
        assignment: (n,) coarse vertex of each fine vertex; every coarse vertex must occur.

    Returns:
        (m,) int64 fine vertex indices.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    coarse_vertices = np.asarray(coarse_vertices, dtype=np.float64)
    m = coarse_vertices.shape[0]
    assignment = check_indices("assignment", assignment, m)
    if assignment.shape != (vertices.shape[0],):
        raise MatchingError(f"assignment has shape {assignment.shape}, expected "
                            f"({vertices.shape[0]},)")
    dist = np.einsum("ij,ij->i", vertices - coarse_vertices[assignment],
                     vertices - coarse_vertices[assignment])
    order = np.lexsort((dist, assignment))  # by coarse vertex, nearest first
    groups = assignment[order]
    first = np.ones(order.size, dtype=bool)
    first[1:] = groups[1:] != groups[:-1]
    if np.count_nonzero(first) != m:
        raise MatchingError("some coarse vertex has no fine vertex assigned to it")
    return order[first].astype(np.int64)


def restrict_fmap(fmap_fine: np.ndarray, reduction_source: np.ndarray,
                  reduction_target: np.ndarray, *, size: tuple[int, int] | None = None
                  ) -> np.ndarray:
    r"""Coarse functional map C_{X̃,Ỹ} of a fine one: the least-squares inverse of
    :func:`lift_fmap` (α = 0).

    C_{X̃,Ỹ} = (A_Y C_{X,Y} A_X⁺)[:k̃_Y, :k̃_X] with A_X = C_{X,X̃}[:, :k_X] and
    A_Y = C_{Y,Ỹ}[:, :k_Y] (all K̃ coarse rows): the minimiser of ‖C̃ A_X − A_Y C_{X,Y}‖²_F over
    K̃ × K̃ maps, truncated to the requested size. All rows, not the leading square block:
    near-repeated eigenvalues on either side of index k mix the k-th fine and coarse
    eigenvectors, which makes C_{X,X̃}[:k, :k] nearly singular (condition number 61 on the
    demo target at k = 20; its pseudo-inverse amplified a 20 × 20 map's norm 11×), while its
    full column block stays well conditioned. When A_X has full column rank and the size is
    the full K̃_Y × K̃_X, ``lift_fmap(restrict_fmap(C), ...)`` returns C.

    Args:
        fmap_fine: (k_Y, k_X) C_{X,Y}.
        reduction_source: (≥k̃_X, ≥k_X) C_{X,X̃}. reduction_target: (≥k̃_Y, ≥k_Y) C_{Y,Ỹ}.
        size: (k̃_Y, k̃_X) of the result; default (k_Y, k_X).

    Returns:
        (k̃_Y, k̃_X) C_{X̃,Ỹ}.
    """
    fmap_fine = check_fmap(fmap_fine, name="fmap_fine")
    k_y, k_x = fmap_fine.shape
    kc_y, kc_x = (k_y, k_x) if size is None else (int(size[0]), int(size[1]))
    red_x = check_fmap(reduction_source, name="reduction_source")
    red_y = check_fmap(reduction_target, name="reduction_target")
    if kc_x < 1 or kc_y < 1 or red_x.shape[0] < kc_x or red_x.shape[1] < k_x \
            or red_y.shape[0] < kc_y or red_y.shape[1] < k_y:
        raise MatchingError(
            f"cannot restrict a {k_y} × {k_x} map to {kc_y} × {kc_x} with reduced maps of "
            f"shapes {red_y.shape} (target) and {red_x.shape} (source)")
    full = red_y[:, :k_y] @ fmap_fine @ np.linalg.pinv(red_x[:, :k_x])
    return np.ascontiguousarray(full[:kc_y, :kc_x])


def lift_point_map(p2p_coarse: np.ndarray, assignment_target: np.ndarray,
                   representatives_source: np.ndarray) -> np.ndarray:
    """Fine point map p2p_YX (n_Y,) from a coarse one through the binary assignment.

    p2p_YX[y] = representatives_source[p2p_coarse[assignment_target[y]]].

    Args:
        p2p_coarse: (m_Y,) for each proxy vertex of Y a proxy vertex of X.
        assignment_target: (n_Y,) proxy vertex of each fine vertex of Y.
        representatives_source: (m_X,) a fine vertex of X for each proxy vertex of X
            (:func:`representative_vertices`).
    """
    reps = np.asarray(representatives_source)
    m_x = reps.shape[0]
    p2p_coarse = np.asarray(p2p_coarse)
    m_y = p2p_coarse.shape[0] if p2p_coarse.ndim == 1 else -1
    p2p_coarse = check_point_map(p2p_coarse, m_y, m_x)
    assignment_target = check_indices("assignment_target", assignment_target, m_y)
    return reps[p2p_coarse[assignment_target]].astype(np.int64)
