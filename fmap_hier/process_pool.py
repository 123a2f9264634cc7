"""A spawn-context process pool that survives the death of a worker process: the one local
pool of the package (the shape stage of :func:`fmap_hier.shape.prepare_shapes` and the tasks
of a dataset run, :mod:`fmap_hier.dataset.executors`)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

#: Times a task is submitted again after its local worker process died.
MAX_ATTEMPTS = 3


def init_worker(parent_pid: int) -> None:
    """Local worker start: one BLAS thread, and die with the parent (so a killed run leaves
    no orphan computing or writing behind)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - exotic libc
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)


Task = Callable[[dict[str, Any]], dict[str, Any]]


Fail = Callable[[dict[str, Any], str], dict[str, Any]]


class LocalPool:
    """A spawn-context process pool that survives the death of a worker process.

    When a worker dies (SIGKILL, out of memory, a crash in compiled code) the pool is broken
    and every unfinished task of it errs. The tasks that had been handed to the workers are
    then *suspects*: each runs again alone in a fresh pool, so that a task that kills its
    worker is found and failed after ``max_attempts`` solo deaths, while the innocent tasks
    that merely shared the broken pool are done normally.
    """

    def __init__(self, jobs: int, max_attempts: int = MAX_ATTEMPTS, *,
                 retry_alone: bool = True):
        self.jobs = jobs
        self.max_attempts = max_attempts
        #: False: when the pool breaks, every unfinished task is failed at once (``fail``),
        #: for callers that rather finish the work themselves than look for the culprit.
        self.retry_alone = retry_alone
        self._pool = None

    def _get(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                initializer=init_worker, initargs=(os.getpid(),))
        return self._pool

    def _discard(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def map_unordered(self, fn: Task, specs: Sequence[dict[str, Any]], fail: Fail
                      ) -> Iterator[tuple[int, dict[str, Any]]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        pending = dict(enumerate(specs))
        deaths = dict.fromkeys(pending, 0)
        suspects: list[int] = []
        breaks = 0
        while pending:
            if suspects:  # one suspect alone: a death is its own
                i = suspects.pop(0)
                fut = self._get().submit(fn, pending[i])
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    self._discard()
                    deaths[i] += 1
                    if deaths[i] < self.max_attempts:
                        suspects.append(i)
                        continue
                    result = fail(pending[i], f"its worker process died {deaths[i]} times "
                                              "(killed, out of memory, or crashed)")
                del pending[i]
                yield i, result
                continue
            pool = self._get()
            futures = {pool.submit(fn, spec): i for i, spec in pending.items()}
            not_done, handed_out, broken = set(futures), set(), False
            while not_done and not broken:
                done, not_done = wait(not_done, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    if isinstance(fut.exception(), BrokenProcessPool):
                        broken = True
                        continue
                    i = futures[fut]
                    del pending[i]
                    yield i, fut.result()
                # "running" = handed to the workers' call queue (≤ jobs + 1 tasks)
                handed_out |= {futures[f] for f in not_done if f.running()}
            if broken:
                self._discard()
                if not self.retry_alone:
                    for i in sorted(pending):
                        yield i, fail(pending[i], "the worker processes stopped (killed, out "
                                                  "of memory, crashed, or could not start)")
                    return
                breaks += 1
                suspects = sorted(handed_out & set(pending))
                if not suspects or breaks >= self.max_attempts:  # culprit unknown: all alone
                    suspects = sorted(pending)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


