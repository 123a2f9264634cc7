"""Fast dense shape correspondence with functional maps on spectrum-preserving coarse proxies.

This package holds the pipeline, storage and command line on top of the ``simplify`` and
``matching`` packages (which never import it).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__: str = version("fmap-hier")
except PackageNotFoundError:  # pragma: no cover - running from a tree that is not installed
    __version__ = "unknown"

from fmap_hier.storage import load_simplification, save_simplification  # noqa: E402

__all__ = ["__version__", "load_simplification", "save_simplification"]
