r"""Per-face gradients and the orientation-aware operators of Ren et al. 2018 (BCICP).

Gradients of piecewise-linear functions
    On a triangle t = (i, j, k) with unit normal n_t (right-hand rule on the vertex order) and
    area a_t, the hat function of corner i has the constant gradient
    ∇φ_i = n_t × (x_k − x_j) / (2 a_t): the edge opposite i rotated by 90° in the face plane,
    pointing towards i with length 1 / height. A vertex function f has ∇f|_t = Σ_c f(F[t,c]) ∇φ_c.

Orientation operator of a descriptor d
    With J the 90° rotation of the tangent plane, J v = n × v, the operator

    .. math::  (\mathcal{O}_d f)(x) = \langle J \nabla d, \nabla f \rangle (x)

    is evaluated per face and averaged to the vertices with area weights,
    (𝒪_d f)_i = Σ_{t∋i} a_t ⟨n_t × ∇d_t, ∇f_t⟩ / Σ_{t∋i} a_t. Projected into an M-orthonormal
    basis (Φᵀ M Φ = I), G_d = Φᵀ M 𝒪_d Φ (k × k). Under an isometry the Jacobian commutes with J
    when the map preserves orientation and anti-commutes with it when it reverses it, so a
    functional map of a direct isometry satisfies C G1_d = G2_d C and one of a mirror isometry
    C G1_d = −G2_d C: this is the term that lets intrinsic descriptors tell a shape from its
    mirror image. On a closed mesh the rotated gradient field is discretely divergence-free, so
    the row and the column of G_d that belong to the constant function vanish (up to rounding).

The operators need consistently oriented faces on both shapes (all normals outward, say).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from matching.errors import MatchingError
from matching.validation import check_count, check_matrix, check_mesh, check_weights

__all__ = [
    "face_gradients",
    "face_normals_and_areas",
    "gradient_operator",
    "hat_gradients",
    "image_orientation",
    "orientation_operator",
    "orientation_operators",
    "rotated_gradients",
    "vertex_normals",
]


def face_normals_and_areas(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (f, 3) (right-hand rule on F's vertex order) and face areas (f,).

    Degenerate (zero-area) faces get a zero normal.
    """
    V, F = check_mesh(V, F)
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    norm = np.linalg.norm(cross, axis=1)
    normals = np.divide(cross, norm[:, None], out=np.zeros_like(cross), where=norm[:, None] > 0)
    return normals, 0.5 * norm


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3): the normalised sum of the (area-scaled) normals
    of the faces around each vertex; zero for a vertex in no face or only in degenerate ones."""
    V, F = check_mesh(V, F)
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # 2 a_t n_t
    N = np.zeros_like(V)
    for c in range(3):
        np.add.at(N, F[:, c], cross)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, norm, out=np.zeros_like(N), where=norm > 0)


def image_orientation(V1: np.ndarray, normals1: np.ndarray, F2: np.ndarray,
                      p2p_21: np.ndarray) -> np.ndarray:
    """(f2,) signed orientation of the image of each triangle of shape 2 on shape 1.

    For a face (a, b, c) of F2 with images P = V1[p2p_21[(a, b, c)]]:
    o = ((P_b − P_a) × (P_c − P_a)) · (N_a + N_b + N_c), N = ``normals1`` at the images. With
    both meshes consistently oriented (outward normals, say), o > 0 where the map keeps the
    orientation, o < 0 where it mirrors it, 0 where the image is degenerate (two corners on one
    vertex). Arrays are trusted (callers validate: ``p2p_21`` indexes V1's rows).
    """
    T = p2p_21[F2]
    P = V1[T]
    return np.einsum("ij,ij->i", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]),
                     normals1[T].sum(axis=1))


def hat_gradients(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Gradients of the three hat functions of every face, (f, 3 corners, 3 coordinates).

    ``H[t, c]`` = ∇φ_{F[t, c]} on face t = n_t × (x_{c+2} − x_{c+1}) / (2 a_t) (corners mod 3);
    zero on degenerate faces.
    """
    V, F = check_mesh(V, F)
    normals, areas = face_normals_and_areas(V, F)
    P = V[F]  # (f, 3, 3)
    opposite = np.roll(P, -2, axis=1) - np.roll(P, -1, axis=1)  # x_{c+2} − x_{c+1}
    inv2a = np.divide(0.5, areas, out=np.zeros_like(areas), where=areas > 0)
    return np.cross(normals[:, None, :], opposite) * inv2a[:, None, None]


def gradient_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Sparse per-face gradient operator (3f, n), rows stacked [x; y; z] as in ``igl.grad``.

    ``(G @ f).reshape(3, f).T`` is the (f, 3) array of face gradients of the vertex function f.
    """
    V, F = check_mesh(V, F)
    H = hat_gradients(V, F)
    nf = F.shape[0]
    rows = (np.arange(3)[:, None, None] * nf + np.arange(nf)[None, :, None])  # (3, f, 1)
    rows = np.broadcast_to(rows, (3, nf, 3))
    cols = np.broadcast_to(F[None], (3, nf, 3))
    vals = H.transpose(2, 0, 1)  # (xyz, f, corner)
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * nf, len(V)))


def face_gradients(V: np.ndarray, F: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Face gradients of vertex functions: (f, 3) for values (n,), (f, 3, p) for values (n, p)."""
    V, F = check_mesh(V, F)
    squeeze = np.ndim(values) == 1
    values = check_matrix("values", values, V.shape[0])
    grads = np.einsum("tcx,tcp->txp", hat_gradients(V, F), values[F])
    return grads[:, :, 0] if squeeze else grads


def rotated_gradients(V: np.ndarray, F: np.ndarray, values: np.ndarray) -> np.ndarray:
    """J∇f = n × ∇f per face: (f, 3) for values (n,), (f, 3, p) for values (n, p)."""
    V, F = check_mesh(V, F)
    normals, _ = face_normals_and_areas(V, F)
    grads = face_gradients(V, F, values)
    if grads.ndim == 2:
        return np.cross(normals, grads)
    return _cross_fields(normals, grads)


def _vertex_average_weights(F: np.ndarray, areas: np.ndarray, n: int) -> np.ndarray:
    """w[t, c] = a_t / Σ_{s∋F[t,c]} a_s: the area-weighted face-to-vertex average."""
    total = np.bincount(F.ravel(), weights=np.repeat(areas, 3), minlength=n)
    inv = np.divide(1.0, total, out=np.zeros_like(total), where=total > 0)
    return areas[:, None] * inv[F]


def orientation_operator(V: np.ndarray, F: np.ndarray, field: np.ndarray) -> sp.csr_matrix:
    """Sparse (n, n) operator f ↦ vertex average of ⟨field, ∇f⟩ for a face vector field (f, 3).

    Per face the value is ⟨field_t, ∇f_t⟩; vertex i receives Σ_{t∋i} a_t (…)_t / Σ_{t∋i} a_t.
    With ``field = rotated_gradients(V, F, d)`` this is the orientation operator 𝒪_d of the
    module docstring (full resolution; :func:`orientation_operators` gives its projection
    without forming it).
    """
    V, F = check_mesh(V, F)
    field = np.asarray(field, dtype=np.float64)
    if field.shape != F.shape:
        raise MatchingError(f"field must have shape {F.shape} (one 3-vector per face), got "
                            f"{field.shape}")
    n, nf = V.shape[0], F.shape[0]
    _, areas = face_normals_and_areas(V, F)
    # Face-level operator: row t, column F[t, c] holds ⟨field_t, ∇φ_c⟩.
    per_face = sp.csr_matrix((np.einsum("tx,tcx->tc", field, hat_gradients(V, F)).ravel(),
                              (np.repeat(np.arange(nf), 3), F.ravel())), shape=(nf, n))
    w = _vertex_average_weights(F, areas, n)
    average = sp.csr_matrix((w.ravel(), (F.ravel(), np.repeat(np.arange(nf), 3))),
                            shape=(n, nf))
    return (average @ per_face).tocsr()


#: Faces per block of :func:`orientation_operators` are chosen so that each of its
#: (faces, k, p) and (faces, 3, k) temporaries holds at most this many doubles (32 MB).
_BLOCK_ELEMENTS = 1 << 22


def _cross_fields(normals: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """n_t × v_t[:, j] for (f, 3) normals and (f, 3, m) vectors: (f, 3, m)."""
    n0, n1, n2 = (normals[:, i, None] for i in range(3))
    out = np.empty_like(vectors)
    out[:, 0] = n1 * vectors[:, 2] - n2 * vectors[:, 1]
    out[:, 1] = n2 * vectors[:, 0] - n0 * vectors[:, 2]
    out[:, 2] = n0 * vectors[:, 1] - n1 * vectors[:, 0]
    return out


def orientation_operators(V: np.ndarray, F: np.ndarray, descr: np.ndarray, evecs: np.ndarray,
                          mass: np.ndarray, *, k: int | None = None) -> np.ndarray:
    """Projected orientation operators G_j = Φᵀ M 𝒪_{d_j} Φ, shape (p, k, k).

    Args:
        V: (n, 3), F: (f, 3) the mesh, faces consistently oriented.
        descr: (n, p) descriptors d_j (or (n,) for one).
        evecs: (n, ≥k) basis Φ, M-orthonormal (Φᵀ M Φ = I).
        mass: (n,) lumped mass diagonal M.
        k: basis size (default: all columns of ``evecs``).

    Returns:
        (p, k, k) float64; G_j[a, b] = Σ_i M_ii φ_a(i) (𝒪_{d_j} φ_b)(i).

    Cost: O(f k² p) dense arithmetic (one (k × f)(f × k·p) GEMM over blocks of faces) and
    O(f k) memory plus per-block temporaries of at most 32 MB each; the (n, n) operators are
    never formed.
    """
    V, F = check_mesh(V, F)
    n = V.shape[0]
    descr = check_matrix("descr", descr, n)
    evecs = check_matrix("evecs", evecs, n)
    k = evecs.shape[1] if k is None else check_count("k", k, 1, evecs.shape[1])
    basis = evecs[:, :k]
    mass = check_weights("mass", mass, n, allow_zero=True)

    normals, areas = face_normals_and_areas(V, F)
    H_t = np.ascontiguousarray(hat_gradients(V, F).transpose(0, 2, 1))  # (f, 3 xyz, 3 corners)
    # Φᵀ M (average) collapses to one weighted sum of basis rows per face:
    # left[t, a] = Σ_c M_{F[t,c]} w[t, c] φ_a(F[t, c]).
    w = _vertex_average_weights(F, areas, n) * mass[F]
    left = np.einsum("tc,tck->tk", w, basis[F])
    p = descr.shape[1]
    # G_j[a, b] = Σ_t left[t, a] ⟨n_t × ∇d_j, ∇φ_b⟩_t for all (b, j) at once: per face a
    # (k × 3)(3 × p) product, then one (k × f)(f × k·p) GEMM; blocks of faces bound the
    # (faces, k, p) and (faces, 3, k) temporaries to _BLOCK_ELEMENTS doubles each.
    acc = np.zeros((k, k * p))
    block = max(1, _BLOCK_ELEMENTS // (k * max(p, 3)))  # (b, 3, k) temporaries too
    for start in range(0, F.shape[0], block):
        t = slice(start, start + block)
        grad_basis = np.matmul(H_t[t], basis[F[t]])                        # (b, 3, k): ∇φ
        rot = _cross_fields(normals[t], np.matmul(H_t[t], descr[F[t]]))    # (b, 3, p): n × ∇d
        face_vals = np.matmul(grad_basis.transpose(0, 2, 1), rot)          # (b, k, p)
        acc += left[t].T @ face_vals.reshape(-1, k * p)
    return np.ascontiguousarray(acc.reshape(k, k, p).transpose(2, 0, 1))
