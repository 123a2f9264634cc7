"""The errors and warnings of the ``fmap_hier`` package, and the ones it re-raises from the
layers below, in one place (every error derives from :class:`FmapHierError`)."""

from __future__ import annotations

from matching.errors import MatchingError, MirroredMapWarning
from simplify.errors import (
    EigenSolverError,
    FmapHierError,
    MeshError,
    SimplificationError,
    SpectralDistanceError,
    StorageError,
)

__all__ = [
    "CacheWarning",
    "DatasetError",
    "EigenSolverError",
    "FmapHierError",
    "InsufficientMemoryError",
    "MatchingError",
    "MeshError",
    "MirroredMapWarning",
    "SimplificationError",
    "SpectralDistanceError",
    "StorageError",
]


class DatasetError(FmapHierError, ValueError):
    """A dataset run cannot start: bad folder, pairs file, option or scheduler address."""


class InsufficientMemoryError(FmapHierError, MemoryError):
    """The work asked for is estimated to need more memory than the machine has available
    (:mod:`fmap_hier.memory`); raised before it starts, with the options that lower it."""


class CacheWarning(UserWarning):
    """A cache file was found but not trusted (stale, corrupt, or of another version)."""
