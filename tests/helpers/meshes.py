"""Small generated test meshes (public domain by construction), shared by all test modules."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fmap_hier.demo import example_mesh_path

#: The bundled public-domain Spot mesh, read from the installed package (never the checkout).
SPOT = example_mesh_path()
#: The project's shared research data, beside the checkout (``../shared/data``); tests that use it
#: skip when it is absent.
SHARED_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"


def tetrahedron() -> tuple[np.ndarray, np.ndarray]:
    """Outward-oriented tetrahedron, (4, 3) and (4, 3)."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    return V, F


def orient_outward(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Flip faces of a star-shaped (around the origin) mesh so that normals point outward."""
    P = V[F]
    normal = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    flip = (normal * P.mean(axis=1)).sum(axis=1) < 0
    F = F.copy()
    F[flip] = F[flip][:, ::-1]
    return F


def octahedron() -> tuple[np.ndarray, np.ndarray]:
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array([[a, b, c] for a in (0, 1) for b in (2, 3) for c in (4, 5)])
    return V, orient_outward(V, F)


def icosphere(level: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: icosahedron with ``level`` midpoint subdivisions (20 * 4**level faces)."""
    t = (1 + 5**0.5) / 2
    V = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                 dtype=np.float64)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(level):
        E = np.sort(np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
        uniq, inv = np.unique(E, axis=0, return_inverse=True)
        mid = V[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = len(V) + inv.reshape(-1, 3)  # midpoint of edge (c, c+1) of each face
        V = np.vstack([V, mid])
        a, b, c = F.T
        ab, bc, ca = m.T
        F = np.concatenate([np.stack(x, axis=1) for x in
                            ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])])
    return V, F


def grid(m: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Planar m x m vertex grid (a disc with boundary), consistently oriented."""
    x, y = np.meshgrid(np.arange(m, dtype=float), np.arange(m, dtype=float), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(m * m)], axis=1)
    i, j = np.meshgrid(np.arange(m - 1), np.arange(m - 1), indexing="ij")
    v00 = (i * m + j).ravel()
    v10, v01, v11 = v00 + m, v00 + 1, v00 + m + 1
    F = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
    return V, F


def two_tetrahedra() -> tuple[np.ndarray, np.ndarray]:
    V, F = tetrahedron()
    return np.vstack([V, V + 3.0]), np.vstack([F, F + 4])


def icosphere_with_cap_removed(level: int = 3, z: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere with the faces above height ``z`` removed: a disc-like surface with one
    boundary loop. Unreferenced vertices are dropped."""
    V, F = icosphere(level)
    keep = V[F].mean(axis=1)[:, 2] < z
    F = F[keep]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def wavy_grid(m: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """An m × m grid on [0, 1]² lifted to a smooth height field (a disc with boundary)."""
    V, F = grid(m)
    V = V / (m - 1)
    V[:, 2] = 0.1 * np.sin(3 * V[:, 0]) * np.cos(2 * V[:, 1])
    return V, F


def two_spheres(level: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Two disjoint icospheres (two connected components)."""
    V, F = icosphere(level)
    return np.vstack([V, V + [3.0, 0.0, 0.0]]), np.vstack([F, F + len(V)])


def write_off(path: Path, V: np.ndarray, F: np.ndarray) -> Path:
    """Write an ASCII OFF file by hand (independently of simplify.mesh_io) and return its path."""
    lines = ["OFF", f"{len(V)} {len(F)} 0"]
    lines += [f"{x:.17g} {y:.17g} {z:.17g}" for x, y, z in V]
    lines += [f"3 {a} {b} {c}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def _bumps(P: np.ndarray, centres, heights, width: float = 0.08) -> np.ndarray:
    """Points P (n, 3) of the unit sphere pushed out radially by Gaussian bumps."""
    r = np.ones(len(P))
    for c, h in zip(centres, heights, strict=True):
        c = np.asarray(c, dtype=np.float64) / np.linalg.norm(c)
        r += h * np.exp(-((P - c) ** 2).sum(axis=1) / width)
    return P * r[:, None]


def bilateral_creature(level: int = 3, bend: float = 0.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A left/right-symmetric blob with two pairs of "limbs" and a "head", different front and
    back and top and bottom: (V, F, mirror) with mirror (n,) the exact x ↦ −x symmetry as a
    vertex map (the icosphere's vertex set is symmetric). ``bend`` rotates each point about the
    x axis by ``bend`` × its height: a near-isometric pose change that keeps the symmetry."""
    V0, F = icosphere(level)
    V = _bumps(V0, [(0.7, 0.3, -0.6), (-0.7, 0.3, -0.6), (0.6, -0.4, 0.5), (-0.6, -0.4, 0.5),
                    (0, 0.8, 0.5)], [0.9, 0.9, 0.5, 0.5, 0.6])
    V = V * np.array([1.0, 0.8, 1.4])
    V[:, 1] += 0.25 * V[:, 2] ** 2
    if bend:
        a = bend * V[:, 2]
        y, z = V[:, 1].copy(), V[:, 2].copy()
        V[:, 1] = np.cos(a) * y - np.sin(a) * z
        V[:, 2] = np.sin(a) * y + np.cos(a) * z
    reflected = V0 * np.array([-1.0, 1.0, 1.0])
    mirror = np.argmin(((reflected[:, None, :] - V0[None, :, :]) ** 2).sum(axis=2), axis=1)
    return V, F, mirror


def bilateral_creature_pair(level: int = 4, bend: float = 0.35
                            ) -> tuple[tuple[np.ndarray, np.ndarray],
                                       tuple[np.ndarray, np.ndarray], np.ndarray]:
    """((V, F) of the creature, (V, F) of a copy bent by ``bend``, mirror): a near-isometric
    pair with the identity as its truth and the creature's exact mirror map (n,)."""
    V1, F1, mirror = bilateral_creature(level=level)
    V2, F2, _ = bilateral_creature(level=level, bend=bend)
    return (V1, F1), (V2, F2), mirror


def chiral_blob(level: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """An elongated blob with three bumps of different sizes on a helix: no mirror symmetry."""
    V0, F = icosphere(level)
    angles, heights = (0.0, 2.1, 4.2), (-0.6, 0.0, 0.6)
    centres = [(np.cos(a), np.sin(a), z) for a, z in zip(angles, heights, strict=True)]
    return _bumps(V0, centres, [0.9, 0.6, 0.4]) * np.array([1.0, 1.0, 1.8]), F
