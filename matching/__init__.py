"""Functional-map matching between two triangle meshes.

Conventions (pyFM's, followed everywhere): a functional map ``C_12`` is a (k2 × k1) array that
maps coefficients of functions on shape 1 to shape 2, in eigenbases that are M-orthonormal
(Φᵀ M Φ = I, lumped mass, unit-area meshes); a point map ``p2p_21`` has length n2 and gives,
for each vertex of shape 2, a vertex of shape 1 (it pulls functions back: f2 = f1[p2p_21]).

``matching`` may use ``simplify``'s mesh, operator and eigensolver helpers, never its collapse
engine, and never imports ``fmap_hier``.
"""

from matching.api import (
    REFINEMENTS,
    MatchResult,
    fit_initial_map,
    initial_map_terms,
    match_meshes,
)
from matching.bcicp import BCICPOptions, BCICPResult, bcicp_refine
from matching.conversions import fmap_to_p2p, p2p_to_fmap
from matching.descriptors import descriptors, hks, wks
from matching.errors import MatchingError
from matching.evaluation import (
    MatchEvaluation,
    bijectivity,
    coverage,
    cumulative_error_curve,
    evaluate_map,
    geodesic_errors,
    read_vts,
    symmetric_geodesic_errors,
)
from matching.fmap_solve import DescriptorTerms, FmapFit, fit_fmap
from matching.geodesics import geodesic_distances, geodesic_matrix
from matching.icp import RefineResult, icp_refine
from matching.isometry import is_near_isometric, spectral_distortion
from matching.knn import nearest_neighbors
from matching.orientation_search import OrientationSearch, search_orientation
from matching.pmf import PMFResult, pmf
from matching.spectrum import Spectrum, mesh_spectrum
from matching.symmetry import (
    OrientationScore,
    SelfSymmetry,
    orientation_score,
    self_symmetry,
    symmetry_quality,
)
from matching.zoomout import zoomout

__all__ = [
    "REFINEMENTS",
    "BCICPOptions",
    "BCICPResult",
    "DescriptorTerms",
    "FmapFit",
    "MatchEvaluation",
    "MatchResult",
    "MatchingError",
    "OrientationScore",
    "OrientationSearch",
    "PMFResult",
    "RefineResult",
    "SelfSymmetry",
    "Spectrum",
    "bcicp_refine",
    "bijectivity",
    "coverage",
    "cumulative_error_curve",
    "descriptors",
    "evaluate_map",
    "fit_fmap",
    "fit_initial_map",
    "fmap_to_p2p",
    "geodesic_distances",
    "geodesic_errors",
    "geodesic_matrix",
    "hks",
    "icp_refine",
    "initial_map_terms",
    "is_near_isometric",
    "match_meshes",
    "mesh_spectrum",
    "nearest_neighbors",
    "orientation_score",
    "p2p_to_fmap",
    "pmf",
    "read_vts",
    "search_orientation",
    "self_symmetry",
    "spectral_distortion",
    "symmetric_geodesic_errors",
    "symmetry_quality",
    "wks",
    "zoomout",
]
