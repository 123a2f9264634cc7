"""Atomic file replacement: the project's one mechanism for writing an output file.

Every writer (meshes, HDF5 results and caches, text summaries, PNG pictures) writes to a
temporary file ``.<name>.tmp-<pid>-<hex>`` next to the target and renames it over the target
only once it is complete and flushed to disk, so a reader never sees a partial file and an
interrupted write never clobbers a good one. The pid in the name lets a later run recognise the
leftovers of a process that was killed outright (``fmap_hier.dataset.remove_stale_temporaries``).

A new file gets the permissions a plain ``open()`` would give (0o666 filtered by the umask), a
replaced file keeps its own: outputs are as shareable as the user's umask says, never the
0o600 of :func:`tempfile.mkstemp`. Write through :func:`atomic_path` (or :func:`write_atomic`,
:func:`save_png`), never through a temporary file of your own.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from simplify.errors import FmapHierError

__all__ = ["atomic_path", "save_png", "temporary_name", "write_atomic"]


def temporary_name(target: Path) -> Path:
    """A fresh temporary path ``.<name>.tmp-<pid>-<hex>`` beside ``target``."""
    return target.with_name(f".{target.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *,
                error: type[FmapHierError]) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s new content to; on a normal exit it is
    flushed to disk and renamed over ``path`` (:func:`os.replace`), on any exception (including
    KeyboardInterrupt) deleted.

    The target is resolved through symlinks (like ``open()`` would write through them), a
    replaced file keeps its permissions, and the temporary file is created exclusively with the
    permissions a plain ``open()`` would give (0o666 filtered by the umask).

    Args:
        path: the file to (re)place; its directory must exist.
        error: the project error type raised when the directory is missing or ``path`` is a
            directory (``OSError`` from the writing itself propagates unchanged).

    Yields:
        The temporary :class:`~pathlib.Path` (an empty file, to be overwritten).
    """
    target = Path(os.path.realpath(path))
    if not target.parent.is_dir():
        raise error(f"cannot write {os.fspath(path)!r}: directory {str(target.parent)!r} "
                    "does not exist; create it first")
    if target.is_dir():
        raise error(f"cannot write {os.fspath(path)!r}: it is a directory")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = temporary_name(target)
        try:
            os.close(os.open(tmp, flags, 0o666))
            break
        except FileExistsError:
            continue
    try:
        yield tmp
        with open(tmp, "rb+") as raw:
            os.fsync(raw.fileno())
        if target.exists():
            shutil.copymode(target, tmp)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike[str], write: Callable[[BinaryIO], Any], *,
                 error: type[FmapHierError]) -> Path:
    """Call ``write(fh)`` on a binary file that becomes ``path`` once ``write`` returns
    (:func:`atomic_path`; ``error`` as there). Returns ``Path(path)``."""
    with atomic_path(path, error=error) as tmp, open(tmp, "wb") as fh:
        write(fh)
    return Path(path)


def save_png(fig: Any, path: str | os.PathLike[str], *, dpi: int,
             error: type[FmapHierError]) -> Path:
    """Write the matplotlib figure ``fig`` to ``path`` as a PNG of ``dpi`` (:func:`write_atomic`).
    Returns ``Path(path)``."""
    return write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi), error=error)
