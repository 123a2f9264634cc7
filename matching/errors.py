"""The errors and warnings of the ``matching`` package (all errors derive from
:class:`simplify.errors.FmapHierError`)."""

from __future__ import annotations

from simplify.errors import FmapHierError

__all__ = ["MatchingError", "MirroredMapWarning"]


class MatchingError(FmapHierError, ValueError):
    """A matching request is malformed (shapes, NaNs, out-of-range indices, unknown names...)."""


class MirroredMapWarning(UserWarning):
    """A point map's orientation test says it is probably mirrored in part (left/right
    swapped); the result is delivered, flagged ``suspect``."""
