"""scripts/make_large_pair.py's √3 subdivision: a valid mesh, the original vertices kept."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
from meshes import icosphere, wavy_grid

from simplify.operators import mesh_edges
from simplify.validation import validate_mesh

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "make_large_pair.py"
spec = importlib.util.spec_from_file_location("make_large_pair", SCRIPT)
make_large_pair = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_large_pair)


def _euler(V, F):
    return V.shape[0] - mesh_edges(F).shape[0] + F.shape[0]


def test_sqrt3_on_a_closed_mesh():
    V, F = icosphere(2)
    V2, F2 = make_large_pair.sqrt3(V, F)
    assert V2.shape == (V.shape[0] + F.shape[0], 3) and F2.shape == (3 * F.shape[0], 3)
    validate_mesh(V2, F2)  # manifold and consistently oriented (the flips kept orientation)
    assert _euler(V2, F2) == _euler(V, F) == 2
    # Face centroids appended in face order; originals smoothed towards their neighbours,
    # which on a sphere moves them inward only.
    np.testing.assert_allclose(V2[V.shape[0]:], V[F].mean(axis=1))
    assert (np.linalg.norm(V2[: V.shape[0]], axis=1) < 1.0).all()
    # Every original edge was flipped: no edge joins two original vertices any more.
    E = mesh_edges(F2)
    assert not ((E[:, 0] < V.shape[0]) & (E[:, 1] < V.shape[0])).any()


def test_sqrt3_with_a_boundary_and_refine_words():
    V, F = wavy_grid(8)
    V2, F2 = make_large_pair.sqrt3(V, F)
    validate_mesh(V2, F2)
    assert F2.shape[0] == 3 * F.shape[0] and _euler(V2, F2) == 1
    V3, F3 = make_large_pair.refine(V, F, "sl")
    validate_mesh(V3, F3)
    n_edges = mesh_edges(F2).shape[0]
    assert V3.shape[0] == V2.shape[0] + n_edges  # Loop adds one vertex per edge
