"""Spectrum-preserving mesh simplification (Lescoat et al., CGF 2020).

Mesh I/O and validation, Laplace–Beltrami operators, the project's one eigensolver wrapper, and
the greedy edge-collapse engine with ``spectral``, ``qem`` and ``edge_length`` costs.

Conventions: meshes are scaled to unit total area for every spectral quantity; the stiffness is
L = −cotmatrix (PSD), the mass M is barycentric lumped; eigenvectors are M-orthonormal; the
reduced functional map C_{X,X̃} = Φ̃ᵀ M̃ P Φ is (K̃ × K) and maps fine coefficients to coarse ones.
"""

from simplify.api import simplify_mesh
from simplify.eigen import laplacian_eigenpairs
from simplify.errors import (
    EigenSolverError,
    FmapHierError,
    MeshError,
    SimplificationError,
    SimplificationWarning,
    StorageError,
)
from simplify.mesh_io import read_mesh, write_mesh
from simplify.operators import cotangent_stiffness, lumped_mass, normalize_area, vertex_masses
from simplify.report import SpectralReport, spectral_report
from simplify.result import Simplification
from simplify.validation import validate_mesh

__all__ = [
    "EigenSolverError",
    "FmapHierError",
    "MeshError",
    "Simplification",
    "SimplificationError",
    "SimplificationWarning",
    "SpectralReport",
    "StorageError",
    "cotangent_stiffness",
    "laplacian_eigenpairs",
    "lumped_mass",
    "normalize_area",
    "read_mesh",
    "simplify_mesh",
    "spectral_report",
    "validate_mesh",
    "vertex_masses",
    "write_mesh",
]
