"""Memory of this process and of the machine: what runs report and check before large work.

``peak_memory_mb`` reads the kernel's high-water marks (``getrusage``): the calling process's
peak resident set and the largest peak of its finished child processes (worker pools), in MB.
``available_memory_mb`` is the memory a new allocation can get without swapping
(``MemAvailable`` of ``/proc/meminfo`` on Linux), or None where the platform does not say.
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["available_memory_mb", "peak_memory_mb"]


def _rss_mb(maxrss: int) -> float:
    # ru_maxrss is in kilobytes on Linux and in bytes on macOS
    return maxrss / (2**20 if sys.platform == "darwin" else 2**10)


def peak_memory_mb() -> dict[str, float]:
    """{"process": peak RSS of this process, "children": largest peak RSS of its finished
    children} in MB (0.0 where the platform has no ``resource`` module)."""
    try:
        import resource
    except ImportError:  # Windows
        return {"process": 0.0, "children": 0.0}
    return {"process": _rss_mb(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss),
            "children": _rss_mb(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)}


def available_memory_mb(meminfo: str | Path = "/proc/meminfo") -> float | None:
    """MB that can be allocated without swapping (Linux ``MemAvailable``), None if unknown."""
    try:
        for line in Path(meminfo).read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None
