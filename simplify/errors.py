"""Exception types shared by the whole project.

Every error raised on purpose by ``simplify``, ``matching`` or ``fmap_hier`` derives from
:class:`FmapHierError`, so a caller can catch the project's errors in one place. They also derive
from ``ValueError`` where the cause is a bad argument or bad input data.

An error that a different argument would avoid carries that remedy as data, not as text: a
tuple of :class:`Fix` (keyword argument, value, what it does). ``str(error)`` spells them as
Python (``pass drop_unreferenced=True (...)``); the command line spells the same fixes as its
own options (``--drop-unreferenced``), looked up by keyword among the ``dest`` of the argparse
declarations of the subcommand that failed (:func:`fmap_hier.cli.main`). The message itself
names no keyword: it says what is wrong in the terms of the data. Advice that only makes sense
in Python (a numpy snippet, another function to call) is the error's ``api_hint``, which the
command line leaves out.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = ["EigenSolverError", "Fix", "FmapHierError", "MeshError", "SimplificationError",
           "SimplificationWarning", "StorageError", "describe_fixes", "python_spelling"]

_E = TypeVar("_E", bound="FmapHierError")


@dataclass(frozen=True)
class Fix:
    """One keyword argument whose value, given instead, removes the cause of an error.

    Attributes:
        keyword: the keyword argument; the command-line option that sets it has it as its
            argparse ``dest``.
        value: the value to give (``True`` for a switch).
        effect: what it does, in words that name no keyword ("remove them and reindex the
            faces"); "" when the setting speaks for itself.
    """

    keyword: str
    value: Any = True
    effect: str = ""


#: Spells one :class:`Fix` in some interface (Python, the command line), or returns None when
#: that interface has no way to set it.
Spelling = Callable[[Fix], "str | None"]


def python_spelling(fix: Fix) -> str:
    """``keyword=value`` (the value's repr): how a Python caller passes the fix."""
    return f"{fix.keyword}={fix.value!r}"


def describe_fixes(fixes: Iterable[Fix], spell: Spelling, *, verb: str) -> str:
    """``"<verb> A (effect) or B (effect)"`` for the fixes ``spell`` can spell (each spelling
    once), or "" when it can spell none."""
    parts: list[str] = []
    seen: set[str] = set()
    for fix in fixes:
        text = spell(fix)
        if text is None or text in seen:
            continue
        seen.add(text)
        parts.append(f"{text} ({fix.effect})" if fix.effect else text)
    return f"{verb} {' or '.join(parts)}" if parts else ""


class FmapHierError(Exception):
    """Base class of every error raised on purpose by this project.

    Args:
        message: what is wrong (and, in words that name no keyword, what to do about it).
        fixes: keyword arguments that would avoid the error (:class:`Fix`).
        api_hint: advice for Python callers only (code, other functions); the command line
            does not show it.

    ``str()`` is the Python rendering: the message, ``"pass A (effect) or B (effect)"`` and
    the hint, joined by "; ". The errors pickle with their fixes.
    """

    def __init__(self, message: str = "", *, fixes: Iterable[Fix] = (), api_hint: str = ""):
        super().__init__(message)
        self.message = message
        self.fixes: tuple[Fix, ...] = tuple(fixes)
        self.api_hint = api_hint

    def __str__(self) -> str:
        parts = (self.message, describe_fixes(self.fixes, python_spelling, verb="pass"),
                 self.api_hint)
        return "; ".join(p for p in parts if p)

    def with_fixes(self: _E, *fixes: Fix, prefix: str = "") -> _E:
        """A copy of this error (same type and attributes) with ``prefix`` before its message
        and ``fixes`` after its own; raise it ``from`` this one."""
        new = copy.copy(self)
        new.message = prefix + self.message
        new.args = (new.message,)
        new.fixes = self.fixes + tuple(f for f in fixes if f not in self.fixes)
        return new


class MeshError(FmapHierError, ValueError):
    """A mesh file or array is malformed, or violates a precondition (manifoldness, ...).

    ``repairable``: :func:`simplify.repair.repair_mesh` removes the cause (NaN vertices,
    collapsed, duplicate or zero-area faces, unreferenced vertices, non-manifold edges or
    vertices, inconsistent orientation); a caller that offers the repair adds it as a fix.
    """

    def __init__(self, message: str = "", *, repairable: bool = False, **kwargs: Any):
        super().__init__(message, **kwargs)
        self.repairable = repairable


class SimplificationError(FmapHierError, ValueError):
    """A simplification request cannot be honoured (bad target size, bad option, ...)."""


class EigenSolverError(FmapHierError, RuntimeError):
    """The generalized eigenproblem could not be solved to the requested accuracy."""


class SpectralDistanceError(FmapHierError, ValueError):
    """Invalid input to a spectral distance or signature."""


class StorageError(FmapHierError, ValueError):
    """An HDF5 result file is missing, malformed or of an unknown layout."""


class SimplificationWarning(UserWarning):
    """A simplification ran but its result deserves attention (target not reached, ...)."""
