"""Where the tasks run: in this process, in local spawn-context worker processes that survive a
worker's death, or on a Dask cluster."""

from __future__ import annotations

import re
import sys
from collections.abc import Iterator, Sequence
from typing import Any

from fmap_hier.dataset.results import _failure
from fmap_hier.errors import DatasetError
from fmap_hier.process_pool import MAX_ATTEMPTS, Fail, LocalPool, Task  # noqa: F401 (public)


class _InProcess:
    def map_unordered(self, fn: Task, specs: Sequence[dict[str, Any]], fail: Fail
                      ) -> Iterator[tuple[int, dict[str, Any]]]:
        for i, spec in enumerate(specs):
            yield i, fn(spec)

    def close(self) -> None:
        pass


class _DaskPool:
    """The same tasks on a Dask distributed cluster."""

    def __init__(self, address: str):
        try:
            from dask.distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise DatasetError("--scheduler needs dask[distributed] installed") from exc
        try:
            self.client = Client(address, set_as_default=False, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise DatasetError(f"cannot connect to the Dask scheduler at {address!r}: {exc}; "
                               "start one (dask scheduler / dask worker) or drop --scheduler"
                               ) from exc

    def map_unordered(self, fn: Task, specs: Sequence[dict[str, Any]], fail: Fail
                      ) -> Iterator[tuple[int, dict[str, Any]]]:
        from dask.distributed import as_completed

        futures = {self.client.submit(fn, spec, pure=False): i for i, spec in enumerate(specs)}
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                i = futures[fut]
                try:
                    result = fut.result()
                except Exception as exc:  # KilledWorker, lost connection, ...
                    result = fail(specs[i], _failure(exc)["reason"])
                yield i, result
        finally:
            self.client.cancel(list(futures))

    def close(self) -> None:
        self.client.close()


def _executor(jobs: int, scheduler: str | None):
    if scheduler is not None:
        if not isinstance(scheduler, str) or not re.match(r"^[a-z+]+://.+", scheduler):
            raise DatasetError(f"scheduler must be an address like tcp://HOST:PORT, got "
                               f"{scheduler!r}")
        return _DaskPool(scheduler)
    return _InProcess() if jobs == 1 else LocalPool(jobs)


def _progress(total: int, desc: str, unit: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled or total == 0,
                file=sys.stderr, leave=False, dynamic_ncols=True)
