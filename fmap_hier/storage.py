"""Saving and loading a :class:`simplify.result.Simplification` as HDF5.

The file is readable with h5py alone. Layout (format version 1; n fine vertices, m coarse
vertices, g coarse faces, K fine eigenpairs, K̃ coarse eigenpairs, z non-zeros of P)::

    /coarse/vertices        (m, 3)   float64   coarse positions, input units
    /coarse/faces           (g, 3)   int64     coarse triangles
    /coarse/eigenvalues     (K̃,)     float64   λ̃ at unit area
    /coarse/eigenvectors    (m, K̃)   float64   Φ̃ (optional: only when the result has them)
    /fine/eigenvalues       (K,)     float64   λ at unit area
    /restriction/data       (z,)     float64   P in CSR form ...
    /restriction/indices    (z,)     int64
    /restriction/indptr     (m+1,)   int64
    /restriction            group attribute ``shape`` = [m, n] (int64)
    /assignment             (n,)     int64     coarse vertex of each fine vertex
    /fmap                   (K̃, K)   float64   C = Φ̃ᵀ M̃ P Φ

Root attributes:

* ``format`` = ``"fmap-hier/simplification"`` and ``format_version`` = 1 (int64);
* ``cost`` (str), ``k``, ``n_fine``, ``n_coarse``, ``n_collapses``, ``n_rejections``,
  ``n_reevaluations`` (int64), ``energy``, ``scale`` (float64), ``reached_target`` (bool);
* ``package_version`` (str): version of the installed ``fmap-hier`` distribution;
* ``prereduced_vertices`` (int64, 0 without QEM pre-reduction) and ``spectrum_of`` (str,
  ``"input"`` or ``"prereduced"``: the mesh the fine eigenvalues and ``fmap`` refer to) and
  ``prereducer`` (str, ``"fast"``, ``"replay"`` or ``"engine"``, ``""`` without
  pre-reduction); files without them read as 0, ``"input"`` and ``""``;
* ``input_file`` (str, base name only) and ``input_sha256`` (str, hex digest): present only when
  given to :func:`save_simplification`;
* timings: one float64 attribute ``timing_<stage>`` per entry of ``Simplification.timings``
  (seconds), e.g. ``timing_eigensolve``, ``timing_total``;
* any ``extra_attrs`` given to :func:`save_simplification`.

Strings are stored as variable-length UTF-8. The fine eigenvectors (n × K, possibly large) are
not stored; :func:`load_simplification` returns ``fine_eigenvectors=None``.

Files are written atomically: the data goes to a temporary file ``.<name>.tmp-<pid>-<hex>`` in the
target directory, which is closed, flushed to disk and then renamed over the target with
:func:`os.replace`. On any error the temporary file is deleted, so an interrupted run leaves no
partial file and never clobbers an existing good one.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

import h5py
import numpy as np
import scipy.sparse as sp

from simplify.atomic import atomic_path, write_atomic
from simplify.errors import FmapHierError, StorageError
from simplify.result import Simplification

FORMAT = "fmap-hier/simplification"
FORMAT_VERSION = 1
TIMING_PREFIX = "timing_"

#: Datasets every file must contain.
REQUIRED_DATASETS: tuple[str, ...] = (
    "coarse/vertices",
    "coarse/faces",
    "coarse/eigenvalues",
    "fine/eigenvalues",
    "restriction/data",
    "restriction/indices",
    "restriction/indptr",
    "assignment",
    "fmap",
)

#: Root attributes every file must contain (besides ``format`` and ``format_version``).
REQUIRED_ATTRS: tuple[str, ...] = (
    "cost",
    "k",
    "n_fine",
    "n_coarse",
    "energy",
    "reached_target",
    "n_collapses",
    "n_rejections",
)

_RESERVED_ATTRS = frozenset(
    {"format", "format_version", "n_reevaluations", "scale", "package_version", "input_file",
     "input_sha256", "placement", "mass_weight", "schedule", "prereduced_vertices",
     "spectrum_of", "prereducer", *REQUIRED_ATTRS}
)


def sha256_file(path: str | os.PathLike[str], *, chunk_size: int = 1 << 20) -> str:
    """Hex SHA-256 digest of a file's contents, read in chunks.

    Raises:
        StorageError: if the file cannot be read.
    """
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while chunk := fh.read(chunk_size):
                h.update(chunk)
    except OSError as exc:
        raise StorageError(f"cannot read {os.fspath(path)!r} to hash it: {exc}") from exc
    return h.hexdigest()


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fmap-hier")
    except PackageNotFoundError:
        return "unknown"


def _check_result(result: Simplification) -> None:
    """Refuse to write a result whose arrays disagree with one another."""
    m = result.vertices.shape[0] if np.ndim(result.vertices) == 2 else -1
    problems = []
    if np.ndim(result.vertices) != 2 or np.shape(result.vertices)[1] != 3:
        problems.append(f"vertices has shape {np.shape(result.vertices)}, expected (m, 3)")
    if np.ndim(result.faces) != 2 or np.shape(result.faces)[1] != 3:
        problems.append(f"faces has shape {np.shape(result.faces)}, expected (g, 3)")
    if not sp.issparse(result.restriction) or result.restriction.ndim != 2:
        problems.append("restriction is not a 2-D scipy.sparse matrix")
    else:
        rm, rn = result.restriction.shape
        if rm != m:
            problems.append(f"restriction has {rm} rows but there are {m} coarse vertices")
        if np.shape(result.assignment) != (rn,):
            problems.append(
                f"assignment has shape {np.shape(result.assignment)}, expected ({rn},)"
            )
    kf, kc = np.shape(result.fine_eigenvalues), np.shape(result.coarse_eigenvalues)
    if len(kf) != 1 or len(kc) != 1:
        problems.append("eigenvalue arrays must be 1-D")
    elif np.shape(result.fmap) != (kc[0], kf[0]):
        problems.append(f"fmap has shape {np.shape(result.fmap)}, expected {(kc[0], kf[0])}")
    if result.coarse_eigenvectors is not None and len(kc) == 1:
        if np.shape(result.coarse_eigenvectors) != (m, kc[0]):
            problems.append(
                f"coarse_eigenvectors has shape {np.shape(result.coarse_eigenvectors)}, "
                f"expected {(m, kc[0])}"
            )
    if problems:
        raise StorageError("refusing to save an inconsistent Simplification: "
                           + "; ".join(problems))


def _write(fh: h5py.File, result: Simplification, root_attrs: dict[str, Any]) -> None:
    P = sp.csr_matrix(result.restriction)
    fh.create_dataset("coarse/vertices", data=np.asarray(result.vertices, dtype=np.float64))
    fh.create_dataset("coarse/faces", data=np.asarray(result.faces, dtype=np.int64))
    fh.create_dataset("coarse/eigenvalues",
                      data=np.asarray(result.coarse_eigenvalues, dtype=np.float64))
    if result.coarse_eigenvectors is not None:
        fh.create_dataset("coarse/eigenvectors",
                          data=np.asarray(result.coarse_eigenvectors, dtype=np.float64))
    fh.create_dataset("fine/eigenvalues",
                      data=np.asarray(result.fine_eigenvalues, dtype=np.float64))
    grp = fh.create_group("restriction")
    grp.create_dataset("data", data=np.asarray(P.data, dtype=np.float64))
    grp.create_dataset("indices", data=np.asarray(P.indices, dtype=np.int64))
    grp.create_dataset("indptr", data=np.asarray(P.indptr, dtype=np.int64))
    grp.attrs["shape"] = np.asarray(P.shape, dtype=np.int64)
    fh.create_dataset("assignment", data=np.asarray(result.assignment, dtype=np.int64))
    fh.create_dataset("fmap", data=np.asarray(result.fmap, dtype=np.float64))
    for key, value in root_attrs.items():
        try:
            fh.attrs[key] = value
        except (TypeError, ValueError) as exc:
            raise StorageError(f"cannot store attribute {key!r} = {value!r} in HDF5: {exc}") \
                from exc


def _simplification_attrs(result: Simplification, *, input_path=None, input_sha256=None,
                          extra_attrs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    root_attrs: dict[str, Any] = {
        "format": FORMAT,
        "format_version": np.int64(FORMAT_VERSION),
        "cost": str(result.cost),
        "placement": str(result.placement),
        "mass_weight": np.float64(result.mass_weight),
        "schedule": str(result.schedule),
        "k": np.int64(result.k),
        "n_fine": np.int64(result.n_fine),
        "n_coarse": np.int64(result.n_coarse),
        "energy": np.float64(result.energy),
        "scale": np.float64(result.scale),
        "reached_target": np.bool_(result.reached_target),
        "n_collapses": np.int64(result.n_collapses),
        "n_rejections": np.int64(result.n_rejections),
        "n_reevaluations": np.int64(result.n_reevaluations),
        "package_version": _package_version(),
        "prereduced_vertices": np.int64(result.prereduced_vertices),
        "spectrum_of": str(result.spectrum_of),
        "prereducer": str(result.prereducer),
    }
    if input_path is not None:
        root_attrs["input_file"] = Path(input_path).name
    if input_sha256 is not None:
        root_attrs["input_sha256"] = str(input_sha256)
    for stage, seconds in result.timings.items():
        root_attrs[TIMING_PREFIX + str(stage)] = np.float64(seconds)
    for key, value in (extra_attrs or {}).items():
        if key in _RESERVED_ATTRS or key.startswith(TIMING_PREFIX):
            raise StorageError(f"extra attribute {key!r} collides with a reserved attribute")
        root_attrs[key] = value

    return root_attrs


def write_simplification(group: h5py.Group, result: Simplification) -> None:
    """Write ``result`` into an open HDF5 file or group (the module's layout, relative to it).

    Used to embed a simplification in another file (the shape cache); not atomic by itself.
    """
    _check_result(result)
    _write(group, result, _simplification_attrs(result))


def read_simplification(group: h5py.Group) -> Simplification:
    """Read a simplification written by :func:`write_simplification` (or a whole file's root).

    Raises:
        StorageError: a required dataset or attribute is missing or malformed.
    """
    return _load(group)


def save_simplification(
    path: str | os.PathLike[str],
    result: Simplification,
    *,
    input_path: str | os.PathLike[str] | None = None,
    input_sha256: str | None = None,
    extra_attrs: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``result`` to the HDF5 file ``path`` atomically (layout: module docstring).

    Args:
        path: destination file; its directory must exist. An existing file is replaced only once
            the new one is completely written.
        result: the simplification to store.
        input_path: the input mesh; only its base name is recorded (attribute ``input_file``).
        input_sha256: hex SHA-256 of the input mesh (see :func:`sha256_file`); not computed here.
        extra_attrs: additional root attributes (names must not collide with the reserved ones;
            values must be storable by h5py: numbers, strings, numeric arrays).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        StorageError: inconsistent ``result``, bad ``extra_attrs``, or the file cannot be written.
    """
    path = Path(path)
    _check_result(result)
    root_attrs = _simplification_attrs(result, input_path=input_path, input_sha256=input_sha256,
                                       extra_attrs=extra_attrs)
    return write_hdf5_atomic(path, lambda fh: _write(fh, result, root_attrs))


def write_hdf5_atomic(path: str | os.PathLike[str], fill: Callable[[h5py.File], None]) -> Path:
    """Create the HDF5 file ``path`` atomically: ``fill(fh)`` writes into a temporary file
    ``.<name>.tmp-<pid>-<random>`` in the same directory, which is closed, flushed to disk and
    renamed over ``path`` (:func:`simplify.atomic.atomic_path`). On any error or
    ``KeyboardInterrupt`` the temporary file is deleted; a process killed outright (SIGKILL)
    can leave it behind, never ``path`` itself: ``path`` is either the complete new file or
    untouched (dataset runs delete such leftovers of dead processes,
    :func:`fmap_hier.dataset.remove_stale_temporaries`).

    Raises:
        StorageError: the directory is missing, ``path`` is a directory, or writing fails.
    """
    try:
        with atomic_path(path, error=StorageError) as tmp, h5py.File(tmp, "w") as fh:
            fill(fh)
    except OSError as exc:
        raise StorageError(f"cannot write {os.fspath(path)!r}: {exc}") from exc
    return Path(path)


_T = TypeVar("_T")


def read_hdf5(path: str | os.PathLike[str], read: Callable[[h5py.File], _T], *,
              what: str = "an fmap-hier file") -> _T:
    """``read(fh)`` on the HDF5 file ``path`` opened read-only, every failure a StorageError.

    The one place where reading a project file turns h5py's and the reader's exceptions into a
    message that names the file: missing, not a regular file, not HDF5, a StorageError raised
    by ``read`` (prefixed with the path), or a low-level error (OSError, KeyError, ValueError,
    TypeError: "cannot read PATH as WHAT"). Other :class:`~simplify.errors.FmapHierError`
    subclasses raised by ``read`` pass through unchanged.
    """
    path = Path(path)
    if not path.exists():
        raise StorageError(f"no such file: {str(path)!r}")
    if not path.is_file():
        raise StorageError(f"not a regular file: {str(path)!r}")
    try:
        ok = h5py.is_hdf5(path)
    except OSError as exc:
        raise StorageError(f"cannot read {str(path)!r}: {exc}") from exc
    if not ok:
        raise StorageError(f"{str(path)!r} is not an HDF5 file")
    try:
        with h5py.File(path, "r") as fh:
            return read(fh)
    except StorageError as exc:
        raise StorageError(f"{str(path)!r}: {exc}") from exc
    except FmapHierError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise StorageError(f"cannot read {str(path)!r} as {what}: {exc}") from exc


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write a UTF-8 text file atomically (:func:`simplify.atomic.atomic_path`).

    Raises:
        StorageError: the file cannot be written.
    """
    data = text.encode("utf-8")
    try:
        write_atomic(path, lambda fh: fh.write(data), error=StorageError)
    except OSError as exc:
        raise StorageError(f"cannot write {os.fspath(path)!r}: {exc}") from exc
    return Path(path)


@contextlib.contextmanager
def file_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive ``fcntl.flock`` on ``path`` (created if missing; blocks while another
    process holds it; released when the block ends or the process dies)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)  # a plain open()'s mode
    except OSError as exc:
        raise StorageError(f"cannot create the lock file {os.fspath(path)!r}: {exc}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def attr_text(value: Any) -> str:
    """An HDF5 string attribute as ``str`` (h5py returns ``bytes`` for fixed-length strings)."""
    return str(_decode(value))


def _decode(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic) or (isinstance(value, np.ndarray) and value.shape == ()):
        return value.item()
    return value


def _read_dataset(fh: h5py.File, name: str, ndim: int, kind: str) -> np.ndarray:
    dset = fh[name]
    if not isinstance(dset, h5py.Dataset):
        raise StorageError(f"{name!r} is not a dataset")
    if dset.dtype.kind not in kind or dset.ndim != ndim:
        raise StorageError(
            f"dataset {name!r} has dtype {dset.dtype} and {dset.ndim} dimensions; "
            f"expected a {ndim}-D {'integer' if kind == 'iu' else 'numeric'} array"
        )
    out = dset[()]
    return out.astype(np.int64, copy=False) if kind == "iu" else out.astype(np.float64,
                                                                             copy=False)


def load_simplification(path: str | os.PathLike[str]) -> Simplification:
    """Read a file written by :func:`save_simplification`.

    Returns:
        A :class:`Simplification`; ``fine_eigenvectors`` is None, and so is
        ``coarse_eigenvectors`` when the file has none. ``n_reevaluations`` and ``scale`` default
        to 0 and 1.0 when absent.

    Raises:
        StorageError: the file is missing, is not HDF5, is of another format or version, or lacks
            a required dataset or attribute.
    """
    return read_hdf5(path, _load, what="a simplification file")


def _load(fh: h5py.File) -> Simplification:
    attrs = {key: _decode(fh.attrs[key]) for key in fh.attrs}
    fmt = attrs.get("format")
    if fmt != FORMAT:
        raise StorageError(f"not a {FORMAT!r} file (format attribute: {fmt!r})")
    version = attrs.get("format_version")
    if version != FORMAT_VERSION:
        raise StorageError(f"unsupported format_version {version!r} "
                           f"(this fmap-hier reads version {FORMAT_VERSION})")
    missing = [name for name in REQUIRED_DATASETS if name not in fh]
    if missing:
        raise StorageError("missing required dataset(s): " + ", ".join(missing))
    missing = [name for name in REQUIRED_ATTRS if name not in attrs]
    if "shape" not in fh["restriction"].attrs:
        missing.append("restriction/@shape")
    if missing:
        raise StorageError("missing required attribute(s): " + ", ".join(missing))

    vertices = _read_dataset(fh, "coarse/vertices", 2, "fiu")
    faces = _read_dataset(fh, "coarse/faces", 2, "iu")
    coarse_eigenvalues = _read_dataset(fh, "coarse/eigenvalues", 1, "fiu")
    fine_eigenvalues = _read_dataset(fh, "fine/eigenvalues", 1, "fiu")
    data = _read_dataset(fh, "restriction/data", 1, "fiu")
    indices = _read_dataset(fh, "restriction/indices", 1, "iu")
    indptr = _read_dataset(fh, "restriction/indptr", 1, "iu")
    shape = tuple(int(s) for s in np.asarray(fh["restriction"].attrs["shape"]).ravel())
    assignment = _read_dataset(fh, "assignment", 1, "iu")
    fmap = _read_dataset(fh, "fmap", 2, "fiu")
    coarse_eigenvectors = (_read_dataset(fh, "coarse/eigenvectors", 2, "fiu")
                           if "coarse/eigenvectors" in fh else None)

    if len(shape) != 2:
        raise StorageError(f"restriction/@shape must have 2 entries, got {shape}")
    try:
        restriction = sp.csr_matrix((data, indices, indptr), shape=shape)
    except ValueError as exc:
        raise StorageError(f"malformed CSR restriction: {exc}") from exc
    timings = {key[len(TIMING_PREFIX):]: float(value) for key, value in attrs.items()
               if key.startswith(TIMING_PREFIX)}
    return Simplification(
        vertices=vertices,
        faces=faces,
        restriction=restriction,
        assignment=assignment,
        fine_eigenvalues=fine_eigenvalues,
        coarse_eigenvalues=coarse_eigenvalues,
        fmap=fmap,
        energy=float(attrs["energy"]),
        cost=str(attrs["cost"]),
        placement=str(attrs.get("placement", "optimal")),
        mass_weight=float(attrs.get("mass_weight", 0.0)),
        schedule=str(attrs.get("schedule", "single")),
        k=int(attrs["k"]),
        n_collapses=int(attrs["n_collapses"]),
        n_rejections=int(attrs["n_rejections"]),
        n_reevaluations=int(attrs.get("n_reevaluations", 0)),
        reached_target=bool(attrs["reached_target"]),
        timings=timings,
        fine_eigenvectors=None,
        coarse_eigenvectors=coarse_eigenvectors,
        scale=float(attrs.get("scale", 1.0)),
        prereduced_vertices=int(attrs.get("prereduced_vertices", 0)),
        spectrum_of=str(attrs.get("spectrum_of", "input")),
        prereducer=str(attrs.get("prereducer", "")),
    )


def read_attributes(path: str | os.PathLike[str]) -> dict[str, Any]:
    """All root attributes of a result file (strings decoded, scalars as Python numbers).

    Useful for the provenance fields (``input_file``, ``input_sha256``, ``package_version``,
    ``extra_attrs``) that :class:`Simplification` does not carry.

    Raises:
        StorageError: the file is missing or not HDF5.
    """
    path = Path(path)
    if not path.is_file():
        raise StorageError(f"no such file: {str(path)!r}")
    try:
        with h5py.File(path, "r") as fh:
            return {key: _decode(fh.attrs[key]) for key in fh.attrs}
    except OSError as exc:
        raise StorageError(f"cannot read {str(path)!r} as HDF5: {exc}") from exc
