"""Dataset runs: match many pairs of shapes of one folder, resumably and crash-safely.

:func:`run_dataset` runs the hierarchical pipeline over a list of pairs in three stages:

0. **read** (in the calling process): every mesh a pair needs is read, validated (or repaired,
   with ``repair``: :func:`fmap_hier.shape.load_mesh`) and hashed
   (:func:`fmap_hier.shape.mesh_hash`). A pair whose result file already exists with the same
   parameters and the same two mesh hashes is *skipped* (``skipped-existing``), so a rerun only
   does what is missing. A mesh that cannot be read fails its own pairs, with the reason.
1. **shapes** (parallel tasks): every shape a remaining pair needs is prepared once
   (:func:`fmap_hier.shape.prepare_shape`). The shape cache is the hand-off to the next stage:
   tasks return only a small record, never the arrays. It defaults to ``RESULTS_DIR/cache`` so
   a results folder is self-contained (give ``cache_dir`` to share a cache between runs;
   ``cache=False`` uses a private temporary folder inside the results folder, deleted at the
   end).
2. **pairs** (parallel tasks): each pair loads its two shapes from the cache, is matched
   (:func:`fmap_hier.pipeline.match_shapes`), optionally evaluated against ground truth, and
   written to ``RESULTS_DIR/pairs/<source>__<target>.h5``
   (:class:`~fmap_hier.correspondence.Correspondence` layout).

Finally ``RESULTS_DIR/summary.csv`` and ``summary.json`` (one row per pair, see
:data:`SUMMARY_FIELDS`) are written.

Workers: ``jobs`` local processes (``concurrent.futures.ProcessPoolExecutor`` with the *spawn*
start method: numba and BLAS thread pools do not survive ``fork``; each worker is limited to
one BLAS thread and dies with its parent), ``jobs=1`` runs every task in the calling process,
and ``scheduler="tcp://HOST:PORT"`` submits the same task functions to a Dask distributed
cluster (the dataset, results and cache folders must then be visible to every worker at the
same paths).

Guarantees
    * Every file is written atomically (temporary name in the same folder, then
      :func:`os.replace`): a pair file, a cache file and the summary are complete or absent.
      Temporary files of processes that were killed (SIGKILL leaves them behind) are deleted
      at the start and at the end of the next run (those of processes still alive are kept).
    * No two processes write the same pair file: a pair is computed under an exclusive
      ``flock`` of ``RESULTS_DIR/.locks/<source>__<target>.lock`` and skipped if it is already
      there once the lock is held; shapes likewise (:mod:`fmap_hier.cache`). Lock files are
      empty and stay (they are not data).
    * Deterministic: every task uses one BLAS thread and seeded starts, so identical inputs and
      parameters give bit-identical result arrays whatever the worker count or executor
      (timings differ, of course).
    * One bad mesh, or any error of one pair, fails that pair (status ``failed`` and the
      reason in the summary, with the options that would avoid it: ``PairRow.fixes``); the run
      goes on. A local worker process that dies (killed, out of memory, a crash) breaks the
      pool: it is restarted, the tasks it was running are rerun one at a time to find the one
      that kills its worker, which fails after :data:`MAX_ATTEMPTS` deaths; the others are
      done normally.
"""

from fmap_hier.dataset.evaluate import evaluate_results
from fmap_hier.dataset.executors import MAX_ATTEMPTS
from fmap_hier.dataset.files import remove_stale_temporaries
from fmap_hier.dataset.pairs import MESH_EXTENSIONS, find_meshes, pair_file_name, read_pairs_file
from fmap_hier.dataset.results import (
    FLIP_RATIO,
    SUMMARY_FIELDS,
    DatasetRun,
    PairRow,
    ShapeRow,
    orientation_fields,
)
from fmap_hier.dataset.run import GT_MODES, RunOptions, run_dataset
from fmap_hier.errors import DatasetError

__all__ = [
    "FLIP_RATIO",
    "GT_MODES",
    "MAX_ATTEMPTS",
    "MESH_EXTENSIONS",
    "SUMMARY_FIELDS",
    "DatasetError",
    "DatasetRun",
    "PairRow",
    "RunOptions",
    "ShapeRow",
    "evaluate_results",
    "find_meshes",
    "orientation_fields",
    "pair_file_name",
    "read_pairs_file",
    "remove_stale_temporaries",
    "run_dataset",
]
