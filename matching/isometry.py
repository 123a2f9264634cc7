r"""How far a pair of shapes is from an isometry, from their spectra alone.

Isometric shapes have the same Laplace–Beltrami spectrum, so at unit area the eigenvalues of two
near-isometric shapes (one animal in two poses, remeshed independently) agree up to meshing and
pose noise, while shapes of different build (a gorilla and a man) do not. The *spectral
distortion* of a pair is the mean absolute log-ratio of their first ``n`` non-zero eigenvalues,

.. math:: \delta = \frac1n \sum_{i=1}^{n} \left|\log \frac{\lambda^{(1)}_i}{\lambda^{(2)}_i}\right|,

(0 for isospectral shapes; 0.2 means the eigenvalues differ by about 20 % on average). It needs
no correspondence, costs nothing once the spectra are known, and decides which initial map and
polish the pipeline uses (:mod:`fmap_hier.pipeline`): descriptors and spectral upsampling that
assume eigenfunctions correspond in order are right for near-isometric pairs and wrong for the
others.

:data:`NONISOMETRIC_DISTORTION` = 0.2 sits halfway (geometrically) between the most distorted
pair measured that still matches better as near-isometric and the least distorted pair of
different builds (docs/design.md, "Non-isometric pairs", with the values): the non-isometric
treatment is for pairs that clearly need it.
"""

from __future__ import annotations

import numpy as np

from matching.errors import MatchingError
from matching.validation import check_count, check_evals

__all__ = ["NONISOMETRIC_DISTORTION", "SPECTRUM_SIZE", "is_near_isometric",
           "spectral_distortion"]

#: Eigenvalues compared (the lowest non-zero ones: the most stable under remeshing).
SPECTRUM_SIZE = 10
#: A pair whose spectral distortion exceeds this is treated as non-isometric.
NONISOMETRIC_DISTORTION = 0.2


def spectral_distortion(evals1: np.ndarray, evals2: np.ndarray, *,
                        n: int = SPECTRUM_SIZE) -> float:
    """Mean |log(λ1_i / λ2_i)| over the first ``n`` non-zero eigenvalues (module docstring).

    Args:
        evals1, evals2: (k1,), (k2,) ascending Laplacian eigenvalues of the two shapes at unit
            area, the first one (the constant eigenfunction's) zero; both need ≥ n + 1.
        n: number of non-zero eigenvalues compared.

    Returns:
        δ ≥ 0 (0 for equal spectra).
    """
    n = check_count("n", n, 1)
    e1, e2 = check_evals("evals1", evals1), check_evals("evals2", evals2)
    for name, e in (("evals1", e1), ("evals2", e2)):
        if e.size < n + 1:
            raise MatchingError(f"{name} has {e.size} eigenvalues; the spectral distortion "
                                f"compares {n} non-zero ones after the first (zero) one")
        if not (e[1:n + 1] > 0).all():
            raise MatchingError(f"{name}: eigenvalues 1..{n} must be positive (a connected "
                                "mesh has a single zero eigenvalue)")
    return float(np.mean(np.abs(np.log(e1[1:n + 1] / e2[1:n + 1]))))


def is_near_isometric(evals1: np.ndarray, evals2: np.ndarray, *, n: int = SPECTRUM_SIZE,
                      threshold: float = NONISOMETRIC_DISTORTION) -> bool:
    """Whether the spectral distortion of the pair is at most ``threshold``."""
    return spectral_distortion(evals1, evals2, n=n) <= threshold
