"""JAX's persistent compilation cache: where it is (``IPGSIM_CACHE``, default
``~/.cache/ipgsim/jax``), its size bound (``IPGSIM_CACHE_MAX_MB``, default 2048 MiB; the
least recently used entries go first), what it holds and how to clear it. The traced solver
functions of :mod:`ipgsim.planning.tracecache` live in its ``ipgsim-traced/`` folder.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from typing import NamedTuple

log = logging.getLogger(__name__)


CACHE_MAX_MB = 2048  # default bound on the compiled executables' size (MiB)


def cache_max_bytes() -> int:
    """The compilation cache's size bound in bytes: ``IPGSIM_CACHE_MAX_MB`` (a whole number of
    MiB, at least 1) if set, else :data:`CACHE_MAX_MB`; an unusable value is logged and the
    default used."""
    raw = os.environ.get("IPGSIM_CACHE_MAX_MB", "").strip()
    mb = CACHE_MAX_MB
    if raw:
        try:
            mb = int(raw)
            if mb < 1:
                raise ValueError
        except ValueError:
            log.warning(
                "IPGSIM_CACHE_MAX_MB=%r is not a whole number of MiB >= 1; using %d",
                raw,
                CACHE_MAX_MB,
            )
            mb = CACHE_MAX_MB
    return mb * 1024 * 1024


def default_cache() -> str:
    """The compilation cache directory: ``IPGSIM_CACHE`` if set (empty: none), else
    ``~/.cache/ipgsim/jax`` (the CLI's convention)."""
    return os.environ.get("IPGSIM_CACHE", str(Path.home() / ".cache" / "ipgsim" / "jax"))


# What the caches write into the folder, and nothing else (``clear_cache`` removes only
# these, so a cache pointed at a folder that holds other files leaves them be): JAX's
# compiled executables and their access times, and ipgsim's stored traces (with the
# temporary files of a store that was cut off).
_COMPILED_PATTERNS = ("*-cache", "*-atime")


LOCK_FILE = ".lockfile"  # JAX's lock on the bounded cache: held while clearing, never removed


TRACED_SUBDIR = "ipgsim-traced"  # ipgsim.planning.tracecache stores its traces here


_TRACED_PATTERNS = ("*.jaxexport", ".*.tmp")


class CacheUsage(NamedTuple):
    """What a compilation cache folder holds: compiled executables (JAX's persistent cache)
    and stored traces (:mod:`ipgsim.planning.tracecache`), as entry counts and bytes."""

    folder: Path
    compiled_entries: int
    compiled_bytes: int
    traced_entries: int
    traced_bytes: int


def _cache_files(folder: Path) -> tuple[list[Path], list[Path]]:
    """The cache's own files in ``folder``: (compiled, traced)."""

    def files(where: Path, patterns: tuple[str, ...]) -> list[Path]:
        if not where.is_dir():
            return []
        return sorted({p for pat in patterns for p in where.glob(pat) if p.is_file()})

    return files(folder, _COMPILED_PATTERNS), files(folder / TRACED_SUBDIR, _TRACED_PATTERNS)


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:  # removed meanwhile by another process's cache
        return 0


def cache_usage(folder: str | Path) -> CacheUsage:
    """Entry counts and sizes (bytes) of the compilation cache in ``folder`` (zero where it
    does not exist yet). A compiled entry is one executable (its access-time file, which JAX
    writes only under a size limit, ``jax_compilation_cache_max_size``, counts in its bytes)."""
    folder = Path(folder)
    compiled, traced = _cache_files(folder)
    return CacheUsage(
        folder,
        sum(1 for p in compiled if p.name.endswith("-cache")),
        sum(_size(p) for p in compiled),
        sum(1 for p in traced if p.suffix == ".jaxexport"),
        sum(_size(p) for p in traced),
    )


def clear_cache(folder: str | Path) -> CacheUsage:
    """Remove every compiled executable and stored trace from the cache in ``folder`` (and
    the traces' folder once empty); other files are left. Returns what was removed. Safe
    while other processes use the cache: a removed entry is compiled or traced again."""
    import filelock

    folder = Path(folder)
    before = cache_usage(folder)
    held: contextlib.AbstractContextManager = contextlib.nullcontext()
    if folder.is_dir():  # JAX's lock: no process reads or writes an entry meanwhile
        held = filelock.FileLock(folder / LOCK_FILE, timeout=30)
    with held:
        compiled, traced = _cache_files(folder)
        for p in compiled + traced:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        with contextlib.suppress(OSError):  # not empty (another process stored meanwhile)
            (folder / TRACED_SUBDIR).rmdir()
    log.info("compilation cache %s cleared", folder)
    return before


def backfill_access_times(folder: Path) -> None:
    """Give every compiled entry without one an access time (its file's modification time).

    A bounded cache prices its entries by their ``-atime`` files, and JAX fails every write
    into a folder holding an entry without one (one written while the cache was unbounded,
    by an older ipgsim or another program): it warns and keeps nothing. Since when ipgsim
    bounds it: docs/performance.md, "Moved from the docstrings"."""
    import filelock

    try:
        with filelock.FileLock(folder / LOCK_FILE, timeout=10):
            for entry in folder.glob("*-cache"):
                atime = entry.with_name(entry.name.removesuffix("-cache") + "-atime")
                if not atime.exists():
                    atime.write_bytes(entry.stat().st_mtime_ns.to_bytes(8, "little"))
    except (OSError, filelock.Timeout) as e:
        log.warning("could not date the compilation cache's entries in %s: %s", folder, e)


def usable_cache(cache: str) -> bool:
    """The cache folder exists or can be made, and is writable (else JAX warns at each
    compile with a traceback-like message)."""
    try:
        Path(cache).mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(cache, os.W_OK | os.X_OK)
