"""The dataset folder and the pairs of a run: mesh files by name, pairs files, result file names."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from fmap_hier.errors import DatasetError
from simplify.errors import Fix

#: Mesh file extensions looked up for a name, in this order (the first that exists is used).
MESH_EXTENSIONS = (".off", ".obj", ".ply")


_NAME = re.compile(r"^[^/\\\s]+$")


def find_meshes(dataset_dir: str | os.PathLike[str]) -> dict[str, Path]:
    """``{stem: path}`` of the mesh files directly in ``dataset_dir`` (sorted by stem; for a
    stem with several files, the first extension of :data:`MESH_EXTENSIONS`)."""
    folder = Path(dataset_dir)
    found: dict[str, Path] = {}
    for ext in MESH_EXTENSIONS:
        for path in folder.iterdir():
            if path.is_file() and path.suffix.lower() == ext and not path.name.startswith("."):
                found.setdefault(path.stem, path)
    return dict(sorted(found.items()))


def _resolve_mesh(folder: Path, name: str) -> Path | None:
    for ext in MESH_EXTENSIONS:
        for candidate in (folder / f"{name}{ext}", folder / f"{name}{ext.upper()}"):
            if candidate.is_file():
                return candidate
    return None


def read_pairs_file(path: str | os.PathLike[str]) -> list[tuple[str, str]]:
    """The pairs of a pairs file: one pair per line, two names (file stems) separated by
    whitespace or a tab; ``#`` starts a comment; blank lines are ignored.

    Raises:
        DatasetError: unreadable file, a line without exactly two names, or no pair at all.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read the pairs file {str(path)!r}: {exc}") from exc
    pairs = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].split()
        if not tokens:
            continue
        if len(tokens) != 2:
            raise DatasetError(f"{path}, line {lineno}: expected two shape names (SOURCE TARGET),"
                               f" got {len(tokens)} field(s): {line.strip()[:60]!r}")
        pairs.append((tokens[0], tokens[1]))
    if not pairs:
        raise DatasetError(f"the pairs file {str(path)!r} lists no pair")
    return pairs


def pair_file_name(source: str, target: str) -> str:
    """File name of a pair's result: ``<source>__<target>.h5``."""
    return f"{source}__{target}.h5"


def _normalise_pairs(pairs: Any, all_pairs: bool, dataset: Path) -> list[tuple[str, str]]:
    if all_pairs and pairs is not None:
        raise DatasetError("give either a list of pairs or all pairs, not both",
                           fixes=[Fix("all_pairs", False, "match the listed pairs")])
    if all_pairs:
        names = list(find_meshes(dataset))
        if len(names) < 2:
            raise DatasetError(f"all pairs of {str(dataset)!r} need at least two mesh files "
                               f"({', '.join(MESH_EXTENSIONS)}); found {len(names)}")
        out = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    elif pairs is None:
        raise DatasetError("say which pairs to match: a pairs file (--pairs) or all pairs "
                           "(--all-pairs)")
    elif isinstance(pairs, (str, os.PathLike)):
        out = read_pairs_file(pairs)
    else:
        try:
            out = [(str(a), str(b)) for a, b in pairs]
        except (TypeError, ValueError):
            raise DatasetError("pairs must be a pairs file path or a list of (source, target) "
                               "names") from None
        if not out:
            raise DatasetError("the list of pairs is empty")
    for a, b in out:
        for name in (a, b):
            if not _NAME.match(name) or name in (".", ".."):
                raise DatasetError(f"{name!r} is not a shape name (a file stem without a "
                                   "folder or spaces)")
    seen: set[tuple[str, str]] = set()
    unique = []
    for p in out:  # a pair listed twice would be two writers of one file
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique
