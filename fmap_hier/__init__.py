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

from fmap_hier.correspondence import Correspondence, Evaluation  # noqa: E402
from fmap_hier.dataset import DatasetRun, RunOptions, run_dataset  # noqa: E402
from fmap_hier.pipeline import PairOptions, match, match_shapes  # noqa: E402
from fmap_hier.shape import PreparedShape, ShapeOptions, prepare_shape  # noqa: E402
from fmap_hier.storage import load_simplification, save_simplification  # noqa: E402

__all__ = [
    "Correspondence",
    "DatasetRun",
    "Evaluation",
    "PairOptions",
    "PreparedShape",
    "RunOptions",
    "ShapeOptions",
    "__version__",
    "load_simplification",
    "match",
    "match_shapes",
    "prepare_shape",
    "run_dataset",
    "save_simplification",
]
