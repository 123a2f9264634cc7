"""The on-disk shape cache: one HDF5 file per prepared shape, ``<cache_dir>/<key>.h5``.

The key (:func:`fmap_hier.shape.shape_key`) hashes the mesh content, every option that changes
the result and :data:`fmap_hier.shape.PIPELINE_VERSION`. Layout (format
``"fmap-hier/shape"``, version 1; n fine vertices, m proxy vertices, K / K̃ eigenpairs, d
descriptors)::

    /mesh/vertices          (n, 3)  float64  input units
    /mesh/faces             (f, 3)  int64
    /fine/eigenvalues       (K,)    float64  unit area
    /fine/eigenvectors      (n, K)  float64  M-orthonormal
    /fine/mass              (n,)    float64  lumped mass at unit area
    /fine/zoomout_samples   (s,)    int64    ZoomOut's farthest-point samples (only for
                                             meshes larger than s with K ≥ their dimension;
                                             attributes ``dim``, ``seed``;
                                             PreparedShape.fine_samples)
    /fine/zoomout_sample_masses (s,) float64 their Voronoi masses (with the samples;
                                             PreparedShape.fine_sample_masses)
    /fine/init_terms/coefficients   (k, p)     float64  the fine init's per-shape terms
    /fine/init_terms/multiplicative (p, k, k)  float64  (PreparedShape.init_terms; only with
    /fine/init_terms/orientation    (p, k, k)  float64  a proxy; files without them stay valid)
    /simplification/...     the layout of :mod:`fmap_hier.storage` (only with a proxy)
    /coarse/mass            (m,)    float64  proxy lumped mass (only with a proxy)
    /descriptors            (m or n, d) float64
    /symmetry               (m or n,) int64  the matched mesh's self-symmetry (vertex ↦ mirror
                                             vertex; attributes ``score``, ``involution_error``,
                                             ``displacement``, ``descriptor_residual``); absent
                                             when the shape has none (PreparedShape.symmetry)

Root attributes: ``format``, ``format_version``, ``key``, ``mesh_hash``, ``options`` (JSON),
``pipeline_version``, ``package_version``, ``name``, ``scale``, ``timing_<stage>`` and
``checksum``: the SHA-256 of the other root attributes and of every dataset's name, shape,
dtype and bytes, in sorted order.

A file is trusted only if it opens as HDF5, has this format and version, its key and pipeline
version are the expected ones and its checksum matches its data; otherwise it is a miss (the
shape is recomputed and the file replaced), never an error and never silently used. Files are
written atomically; a per-key lock file (``<key>.lock``, ``fcntl.flock``) makes concurrent
processes that need the same shape compute it once: the others wait and then read it.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path

import h5py
import numpy as np

from fmap_hier.errors import CacheWarning
from fmap_hier.shape_data import (
    FINE_SAMPLES_DIM,
    FINE_SAMPLES_SEED,
    PIPELINE_VERSION,
    PreparedShape,
    ShapeOptions,
)
from fmap_hier.storage import (
    _package_version,
    attr_text,
    file_lock,
    read_simplification,
    write_hdf5_atomic,
    write_simplification,
)
from matching.fmap_solve import DescriptorTerms, check_terms
from matching.spectrum import Spectrum
from matching.symmetry import SelfSymmetry
from matching.validation import check_indices, check_point_map, check_weights
from simplify.errors import Fix, StorageError

FORMAT = "fmap-hier/shape"
FORMAT_VERSION = 1
TIMING_PREFIX = "timing_"
ENV_CACHE_DIR = "FMAP_HIER_CACHE_DIR"
#: The fix of a cache folder that cannot be used: no cache (``cache=False``).
NO_CACHE = Fix("cache", False, "no shape cache")

__all__ = ["CacheWarning", "default_cache_dir", "entry_lock", "load_shape", "resolve_cache_dir",
           "save_shape", "shape_path"]


def default_cache_dir() -> Path:
    """``$FMAP_HIER_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/fmap-hier``, else
    ``~/.cache/fmap-hier``."""
    env = os.environ.get(ENV_CACHE_DIR)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "fmap-hier"


def resolve_cache_dir(cache_dir: str | os.PathLike[str] | None) -> Path:
    """The cache folder to use, created if missing.

    Raises:
        StorageError: it cannot be created or is not a folder.
    """
    folder = default_cache_dir() if cache_dir is None else Path(cache_dir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot create the cache folder {str(folder)!r}: {exc}; choose "
                           "another cache folder, or none",
                           fixes=[NO_CACHE]) from exc
    if not folder.is_dir():
        raise StorageError(f"cache folder {str(folder)!r} is not a folder")
    return folder


def shape_path(folder: Path, key: str) -> Path:
    return Path(folder) / f"{key}.h5"


def entry_lock(folder: Path, key: str):
    """Exclusive lock on the cache entry ``key`` (a context manager; blocks while another
    process holds it)."""
    return file_lock(Path(folder) / f"{key}.lock")


def _datasets(fh: h5py.File) -> list[tuple[str, h5py.Dataset]]:
    out: list[tuple[str, h5py.Dataset]] = []
    fh.visititems(lambda name, obj: out.append((name, obj))
                  if isinstance(obj, h5py.Dataset) else None)
    return sorted(out, key=lambda item: item[0])


def checksum(fh: h5py.File) -> str:
    """SHA-256 over an open file's root attributes (but ``checksum``) and every dataset (path,
    shape, dtype, bytes), in sorted order."""
    h = hashlib.sha256()
    for key in sorted(k for k in fh.attrs if k != "checksum"):
        h.update(f"@{key}={attr_text(fh.attrs[key])}|".encode())
    for name, dset in _datasets(fh):
        data = np.ascontiguousarray(dset[()])
        h.update(f"{name}|{data.shape}|{data.dtype.str}|".encode())
        h.update(data.tobytes())
    return h.hexdigest()


def save_shape(folder: Path, shape) -> Path:
    """Write a :class:`~fmap_hier.shape.PreparedShape` to its cache file, atomically."""
    def fill(fh: h5py.File) -> None:
        fh.create_dataset("mesh/vertices", data=np.asarray(shape.vertices, dtype=np.float64))
        fh.create_dataset("mesh/faces", data=np.asarray(shape.faces, dtype=np.int64))
        fh.create_dataset("fine/eigenvalues", data=shape.fine.evals)
        fh.create_dataset("fine/eigenvectors", data=shape.fine.evecs)
        fh.create_dataset("fine/mass", data=shape.fine.mass)
        if shape.fine_samples is not None:
            ds = fh.create_dataset("fine/zoomout_samples",
                                   data=np.asarray(shape.fine_samples, dtype=np.int64))
            ds.attrs["dim"] = np.int64(FINE_SAMPLES_DIM)
            ds.attrs["seed"] = np.int64(FINE_SAMPLES_SEED)
            if shape.fine_sample_masses is not None:
                fh.create_dataset("fine/zoomout_sample_masses",
                                  data=np.asarray(shape.fine_sample_masses, dtype=np.float64))
        t = shape.init_terms
        if t is not None and t.multiplicative is not None and t.orientation is not None:
            fh.create_dataset("fine/init_terms/coefficients", data=t.coefficients)
            fh.create_dataset("fine/init_terms/multiplicative", data=t.multiplicative)
            fh.create_dataset("fine/init_terms/orientation", data=t.orientation)
        if shape.simplification is not None:
            write_simplification(fh.create_group("simplification"), shape.simplification)
            fh.create_dataset("coarse/mass", data=shape.coarse.mass)
        fh.create_dataset("descriptors", data=shape.descriptors)
        if shape.symmetry is not None:
            ds = fh.create_dataset("symmetry", data=np.asarray(shape.symmetry.p2p, np.int64))
            for name in SYMMETRY_FIELDS:
                ds.attrs[name] = np.float64(getattr(shape.symmetry, name))
        attrs = {"format": FORMAT, "format_version": np.int64(FORMAT_VERSION),
                 "key": shape.key, "mesh_hash": shape.mesh_hash,
                 "options": json.dumps(shape.options.as_dict(), sort_keys=True),
                 "pipeline_version": np.int64(PIPELINE_VERSION),
                 "package_version": _package_version(), "name": shape.name,
                 "scale": np.float64(shape.scale)}
        for stage, seconds in shape.timings.items():
            attrs[TIMING_PREFIX + stage] = np.float64(seconds)
        fh.attrs.update(attrs)
        fh.flush()
        fh.attrs["checksum"] = checksum(fh)

    return write_hdf5_atomic(shape_path(folder, shape.key), fill)


def _read_init_terms(fh: h5py.File, K: int) -> DescriptorTerms | None:
    """The stored fine-init terms, or None when absent; arrays of the wrong shape or with
    non-finite values make the file a miss (ValueError)."""
    g = fh.get("fine/init_terms")
    if g is None:
        return None
    # (a MatchingError is a ValueError: inconsistent arrays make the file a miss)
    terms = check_terms("fine/init_terms", DescriptorTerms(
        coefficients=g["coefficients"][()], multiplicative=g["multiplicative"][()],
        orientation=g["orientation"][()]))
    if not 2 <= terms.k <= K:
        raise ValueError(f"fine/init_terms has k = {terms.k}, the shape {K} eigenpairs")
    return terms


#: The measures of a stored self-symmetry (attributes of ``/symmetry``).
SYMMETRY_FIELDS = ("score", "involution_error", "displacement", "descriptor_residual")


def _read_symmetry(fh: h5py.File, n: int) -> SelfSymmetry | None:
    """The stored self-symmetry, or None when the shape has none; a bad array or missing
    measure makes the file a miss (ValueError / KeyError)."""
    ds = fh.get("symmetry")
    if ds is None:
        return None
    p2p = check_point_map(ds[()], n, n)
    return SelfSymmetry(p2p=p2p, **{name: float(ds.attrs[name]) for name in SYMMETRY_FIELDS})


def load_shape(folder: Path, key: str, *, name: str | None = None):
    """The cached :class:`~fmap_hier.shape.PreparedShape` for ``key``, or None on a miss.

    A file that is unreadable, of another format or version, of another key, or whose checksum
    does not match is a miss (with a :class:`CacheWarning` saying why), so it gets rebuilt.
    """
    path = shape_path(folder, key)
    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as fh:
            attrs = fh.attrs
            problem = None
            if attr_text(attrs.get("format", "")) != FORMAT:
                problem = "not a shape cache file"
            elif int(attrs.get("format_version", -1)) != FORMAT_VERSION:
                problem = f"format version {attrs.get('format_version')}"
            elif int(attrs.get("pipeline_version", -1)) != PIPELINE_VERSION:
                problem = f"pipeline version {attrs.get('pipeline_version')} (stale)"
            elif attr_text(attrs.get("key", "")) != key:
                problem = "its key does not match its name"
            elif attr_text(attrs.get("checksum", "")) != checksum(fh):
                problem = "checksum mismatch (corrupt)"
            if problem is not None:
                warnings.warn(f"ignoring cache file {str(path)!r}: {problem}; recomputing",
                              CacheWarning, stacklevel=2)
                return None
            options = ShapeOptions(**json.loads(attr_text(attrs["options"])))
            fine = Spectrum(fh["fine/eigenvalues"][()], fh["fine/eigenvectors"][()],
                            fh["fine/mass"][()])
            simp, coarse = None, None
            if "simplification" in fh:
                simp = read_simplification(fh["simplification"])
                coarse = Spectrum(simp.coarse_eigenvalues, simp.coarse_eigenvectors,
                                  fh["coarse/mass"][()])
            timings = {k[len(TIMING_PREFIX):]: float(v) for k, v in attrs.items()
                       if k.startswith(TIMING_PREFIX)}
            samples = sample_masses = None
            ds = fh.get("fine/zoomout_samples")
            if ds is not None and (int(ds.attrs.get("dim", -1)) == FINE_SAMPLES_DIM
                                   and int(ds.attrs.get("seed", -1)) == FINE_SAMPLES_SEED):
                # samples drawn with other settings are not used (the pair stage redraws)
                # (a MatchingError is a ValueError: a bad array makes the file a miss)
                samples = check_indices("fine/zoomout_samples", ds[()], fine.evecs.shape[0],
                                        unique=True)
                if "fine/zoomout_sample_masses" in fh:
                    sample_masses = check_weights("fine/zoomout_sample_masses",
                                                  fh["fine/zoomout_sample_masses"][()],
                                                  samples.size)
            return PreparedShape(
                name=name or attr_text(attrs["name"]), vertices=fh["mesh/vertices"][()],
                faces=fh["mesh/faces"][()], mesh_hash=attr_text(attrs["mesh_hash"]),
                options=options, key=key, scale=float(attrs["scale"]), fine=fine,
                simplification=simp, coarse=coarse, descriptors=fh["descriptors"][()],
                timings=timings, from_cache=True, fine_samples=samples,
                fine_sample_masses=sample_masses,
                init_terms=_read_init_terms(fh, fine.evecs.shape[1]),
                symmetry=_read_symmetry(fh, fh["descriptors"].shape[0]))
    except (OSError, KeyError, ValueError, TypeError, StorageError) as exc:
        warnings.warn(f"ignoring unreadable cache file {str(path)!r}: {exc}; recomputing",
                      CacheWarning, stacklevel=2)
        return None
