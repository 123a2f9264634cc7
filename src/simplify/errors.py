"""Exception types shared by the whole project.

Every error raised on purpose by ``simplify``, ``matching`` or ``fmap_hier`` derives from
:class:`FmapHierError`, so a caller can catch the project's errors in one place. They also derive
from ``ValueError`` where the cause is a bad argument or bad input data.
"""

from __future__ import annotations


class FmapHierError(Exception):
    """Base class of every error raised on purpose by this project."""


class MeshError(FmapHierError, ValueError):
    """A mesh file or array is malformed, or violates a precondition (manifoldness, ...)."""


class SimplificationError(FmapHierError, ValueError):
    """A simplification request cannot be honoured (bad target size, bad option, ...)."""


class EigenSolverError(FmapHierError, RuntimeError):
    """The generalized eigenproblem could not be solved to the requested accuracy."""


class StorageError(FmapHierError, ValueError):
    """An HDF5 result file is missing, malformed or of an unknown layout."""


class SimplificationWarning(UserWarning):
    """A simplification ran but its result deserves attention (target not reached, ...)."""
