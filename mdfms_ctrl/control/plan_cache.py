"""The on-disk cache of minimum-time plans (and of the machine's limits, its linear programs'
answers): a problem is solved once, and what is read back is
always what solving it here would give.

A plan is kept in ``<folder>/<key>.npz`` (:func:`plan_cache_dir`), where the key is the SHA-256 of
the whole problem (stated by the planner) together with everything else the plan depends on
(:func:`cache_key`):

- the toolbox's version and a hash of the source of every module a plan is computed by
  (:data:`PLANNING_MODULES`: the design's derived values, the arm, the drive, the coupled model, the
  planning QPs and their solvers), so a changed formula or solver setting never finds an old plan;
- the versions of Clarabel, NumPy and SciPy, and the BLAS libraries loaded with the threads they use
  (a sum over two threads may round differently from one: a duration at the solver's edge can then
  differ by a sample).

A file is written to a temporary file in the folder and renamed over its name, so a reader (another
process planning at the same time) sees the whole file or none; the temporary file is removed when
the write fails. A file that cannot be read, is not a plan, or holds non-finite values is taken as
absent: the plan is solved again and replaces it. A folder that cannot be created or written only
turns the cache off for that plan. Every read marks the file used (its modification time); after a
write the least recently used files are removed until the folder is within its size bound
(:func:`cache_bound`).

Environment: ``MDFMS_CACHE_DIR`` (the folder's parent), ``MDFMS_NO_CACHE=1`` (no cache),
``MDFMS_CACHE_MAX_MB`` (the bound, MB). :func:`clear_plan_cache` and ``mdfms-ctrl cache --clear``
empty it.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError

__all__ = [
    "PLANNING_MODULES",
    "CacheUsage",
    "cache_bound",
    "cache_key",
    "cache_usage",
    "clear_plan_cache",
    "load_arrays",
    "plan_cache_dir",
    "store_arrays",
]

PLANNING_MODULES = (
    "mdfms_ctrl.model.parameters",
    "mdfms_ctrl.model.beam",
    "mdfms_ctrl.model.drive",
    "mdfms_ctrl.model.plant",
    "mdfms_ctrl.control.interior_point",
    "mdfms_ctrl.control.plan_cache",
    "mdfms_ctrl.control.band_planner",
    "mdfms_ctrl.control.planner",
    "mdfms_ctrl.control.limits",
    "mdfms_ctrl.model.induction",
    "mdfms_ctrl.model.simulate",
    "mdfms_ctrl.model.compiled_step",
    "mdfms_ctrl.control.vf_inversion",
)
"""The modules a plan (or a machine's limits) is computed by (their source is part of every
key)."""

DEFAULT_BOUND_MB = 256.0
"""The cache's default size bound, MB (a plan of 1,300 samples takes about 11 kB)."""

STALE_TEMPORARY_S = 3600.0
"""A temporary file older than this (s) is what a killed writer left: removed by the eviction."""

_SUFFIX = ".npz"
_TEMPORARY_PREFIX = ".writing-"


def plan_cache_dir() -> Path | None:
    """The cache's folder, or None when caching is off (``MDFMS_NO_CACHE=1``).

    ``$MDFMS_CACHE_DIR/plans`` if set, else ``$XDG_CACHE_HOME/mdfms-ctrl/plans`` (default
    ``~/.cache``)."""
    if os.environ.get("MDFMS_NO_CACHE", "") not in ("", "0"):
        return None
    base = os.environ.get("MDFMS_CACHE_DIR")
    if not base:
        base = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
                            "mdfms-ctrl")
    return Path(base) / "plans"


def cache_bound() -> int:
    """The cache's size bound, bytes: ``MDFMS_CACHE_MAX_MB`` (default :data:`DEFAULT_BOUND_MB`)."""
    text = os.environ.get("MDFMS_CACHE_MAX_MB", "")
    try:
        megabytes = float(text) if text else DEFAULT_BOUND_MB
    except ValueError:
        megabytes = -1.0
    if not (megabytes >= 0 and np.isfinite(megabytes)):
        raise ParameterError(f"MDFMS_CACHE_MAX_MB = {text!r} MB must be a number >= 0 MB")
    return int(megabytes * 1e6)


@functools.cache
def _code_hash() -> str | None:
    """SHA-256 of the source of :data:`PLANNING_MODULES` (None if one cannot be read)."""
    digest = hashlib.sha256()
    for name in PLANNING_MODULES:
        try:
            digest.update(Path(importlib.import_module(name).__file__ or "").read_bytes())
        except (OSError, ImportError):
            return None
    return digest.hexdigest()


@functools.cache
def _solver_versions() -> dict[str, str]:
    import clarabel
    import scipy

    return {"clarabel": clarabel.__version__, "numpy": np.__version__, "scipy": scipy.__version__}


def _blas() -> list[list[Any]]:
    """The BLAS and OpenMP libraries loaded, their versions and the threads they use now."""
    from ..threads import thread_pools

    return sorted([[pool.get("internal_api"), pool.get("version"), pool.get("num_threads")]
                   for pool in thread_pools().info()], key=repr)


def cache_key(problem: dict[str, Any]) -> str | None:
    """The key of a plan of ``problem`` (the planner's statement of it), or None when the code
    cannot be hashed (then nothing is cached)."""
    from .. import __version__

    code = _code_hash()
    if code is None:
        return None
    text = json.dumps({"problem": problem, "version": __version__, "code": code,
                       "solvers": _solver_versions(), "blas": _blas()},
                      sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def load_arrays(key: str | None, names: tuple[str, ...]) -> dict[str, NDArray] | None:
    """The arrays ``names`` stored under ``key``, all finite, or None: not there, unreadable,
    damaged, or not such a file (then the caller solves again and stores over it)."""
    folder = plan_cache_dir()
    if folder is None or key is None:
        return None
    path = folder / f"{key}{_SUFFIX}"
    try:
        with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as data:
            arrays = {name: np.array(data[name]) for name in names}
    except Exception:  # any damage: a truncated zip, a foreign file, names missing
        return None
    if not all(a.dtype.kind in "biuf" and np.all(np.isfinite(a)) for a in arrays.values()):
        return None
    with contextlib.suppress(OSError):  # used now (least recently used eviction)
        os.utime(path)
    return arrays


def store_arrays(key: str | None, arrays: dict[str, NDArray | float | bool]) -> bool:
    """Keep ``arrays`` under ``key``, atomically; then evict to the bound. False (and nothing
    left behind) when the folder cannot be created or written."""
    folder = plan_cache_dir()
    if folder is None or key is None:
        return False
    temporary: str | None = None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=_TEMPORARY_PREFIX, suffix=_SUFFIX,
                                         delete=False) as handle:
            temporary = handle.name
            np.savez(handle, **arrays)
        os.replace(temporary, folder / f"{key}{_SUFFIX}")
        temporary = None
    except OSError:
        return False
    finally:
        if temporary is not None:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
    _evict(folder, cache_bound())
    return True


class CacheUsage(NamedTuple):
    """The cache's folder (None: off), its plans and their size in bytes, and its bound."""

    folder: Path | None
    files: int
    size: int
    bound: int


def _entries(folder: Path) -> list[os.DirEntry[str]]:
    try:
        with os.scandir(folder) as found:
            return [e for e in found if e.name.endswith(_SUFFIX) and e.is_file()]
    except OSError:
        return []


def cache_usage() -> CacheUsage:
    """What the cache holds now."""
    folder = plan_cache_dir()
    entries = [] if folder is None else _entries(folder)
    plans = [e for e in entries if not e.name.startswith(_TEMPORARY_PREFIX)]
    return CacheUsage(folder, len(plans), sum(e.stat().st_size for e in plans), cache_bound())


def clear_plan_cache() -> int:
    """Remove every plan (and temporary file) from the cache; the number removed."""
    folder = plan_cache_dir()
    removed = 0
    for entry in [] if folder is None else _entries(folder):
        with contextlib.suppress(OSError):
            os.unlink(entry.path)
            removed += 1
    return removed


def _evict(folder: Path, bound: int) -> None:
    """Remove the least recently used plans until the folder is within ``bound`` bytes, and the
    temporary files writers that were killed left."""
    now = time.time()
    plans = []
    for entry in _entries(folder):
        try:
            info = entry.stat()
        except OSError:
            continue
        if entry.name.startswith(_TEMPORARY_PREFIX):
            if now - info.st_mtime > STALE_TEMPORARY_S:
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)
            continue
        plans.append((info.st_mtime, info.st_size, entry.path))
    total = sum(size for _, size, _ in plans)
    for _, size, path in sorted(plans):
        if total <= bound:
            break
        with contextlib.suppress(OSError):
            os.unlink(path)
        total -= size
