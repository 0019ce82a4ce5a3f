"""Process settings every ipgsim process runs with (:func:`worker_setup`, also
:func:`ipgsim.setup`): one thread for XLA, OpenMP, MKL and OpenBLAS, XLA's flags (loops
compiled whole), a CPU of its own for a local worker, glibc's malloc thresholds, and the
compilation cache of :mod:`ipgsim.runtime.compile_cache`.

This module imports neither JAX nor Dask at import time.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from pathlib import Path

from ipgsim.runtime.compile_cache import (
    backfill_access_times,
    cache_max_bytes,
    default_cache,
    usable_cache,
)

log = logging.getLogger(__name__)


THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
}


XLA_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false"


# XLA:CPU compiles a while loop (a ``scan``, a line search) into one function instead of
# running its body op by op when the loop touches fewer bytes than this (default 1 KiB).
# The solver's loops are small but touch more, and run faster compiled whole, with the same
# outcomes (measured in docs/performance.md, "Moved from the docstrings").
XLA_SMALL_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=100000000"


# XLA:CPU's older (elemental) fusion emitters instead of its MLIR fusion emitters. A solver
# compiles into hundreds of tiny fusions, each its own kernel; the older emitters compile
# them faster and run them at least as fast (measured in docs/performance.md, "Compiling").
XLA_ELEMENTAL_FUSIONS = "--xla_cpu_use_fusion_emitters=false"


# jaxlib releases that get that flag (those it was tried on). XLA aborts a process whose
# XLA_FLAGS name a flag it does not know, so on any other release XLA's default stays.
_ELEMENTAL_FUSIONS_JAXLIB = ((0, 10),)


_SETUP_DONE: str | None = None


def worker_env(cache: str | None = None) -> dict[str, str]:
    """Environment of a worker process: one thread per library, the compilation cache."""
    env = dict(THREAD_ENV)
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        flags = f"{flags} {XLA_SINGLE_THREAD}".strip()
    if "xla_backend_extra_options" not in flags:
        flags = f"{flags} {XLA_SMALL_LOOPS}".strip()
    if (
        "xla_cpu_use_fusion_emitters" not in flags
        and _jaxlib_release() in _ELEMENTAL_FUSIONS_JAXLIB
    ):
        flags = f"{flags} {XLA_ELEMENTAL_FUSIONS}".strip()
    env["XLA_FLAGS"] = flags
    env["IPGSIM_CACHE"] = default_cache() if cache is None else cache
    return env


def _jaxlib_release() -> tuple[int, int] | None:
    """``(major, minor)`` of the installed jaxlib, read without importing it; None if unknown."""
    from importlib import metadata

    try:
        major, minor = metadata.version("jaxlib").split(".")[:2]
        return int(major), int(minor)
    except (metadata.PackageNotFoundError, ValueError):
        return None


def _affinity() -> set[int] | None:
    """This process's allowed CPUs (``None`` where the OS does not say, e.g. macOS)."""
    try:
        return set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None


def _set_affinity_all_threads(cpus: set[int]) -> None:
    """``sched_setaffinity`` of one thread id sets that thread only (Linux): set every one."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(tid, cpus)


def _start_cpu_backend(core: int | None) -> None:
    """Start JAX's CPU backend with a thread pool of one thread.

    XLA sizes the pool that runs every computation by the CPUs this process may use. With
    two or more, consecutive small computations of a step hop between pool threads on
    different cores, which is slower than one thread (measured in docs/performance.md,
    "Moved from the docstrings"). So the backend starts while this thread may use one CPU
    only; afterwards the process gets its CPUs back, unless ``core`` pins it to that CPU
    (a local worker with a core of its own: no migration, no sharing).
    """
    import jax
    from jax._src import xla_bridge

    cpus = _affinity()
    if not cpus or xla_bridge.backends_are_initialized():
        if cpus and core is not None:
            _set_affinity_all_threads({core})
        return
    first = core if core is not None and core in cpus else min(cpus)
    try:
        os.sched_setaffinity(0, {first})
        jax.devices()
    finally:
        _set_affinity_all_threads({first} if core is not None else cpus)


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD = 32 << 20


_TRIM_THRESHOLD = 64 << 20


def _restore_malloc_thresholds() -> bool:
    """Undo a fixed ``MALLOC_TRIM_THRESHOLD_`` (Dask's nannies set 64 KiB) in this process.

    glibc normally raises its mmap threshold once large blocks are freed, so the buffers of
    repeated computations are reused from the heap. Fixing the trim threshold by environment
    variable also freezes the mmap threshold at 128 KiB: every solver call then maps and
    unmaps its larger buffers and page-faults them in again (what that cost Dask workers:
    docs/performance.md, "Moved from the docstrings"). Returns whether the thresholds were
    changed (glibc only; elsewhere nothing is done).
    """
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ and "MALLOC_MMAP_THRESHOLD_" not in os.environ:
        return False
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        ok = libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
        return bool(ok and libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1)
    except (OSError, AttributeError):
        return False


def worker_cores(n: int) -> list[int]:
    """A distinct allowed CPU id for each of ``n`` local workers; empty when there are fewer
    CPUs than workers (they then share all CPUs) or the OS does not report affinity."""
    cpus = sorted(_affinity() or ())
    return cpus[:n] if n <= len(cpus) else []


def setup_done() -> str | None:
    """The cache folder this process was last set up with by :func:`worker_setup` (``""``:
    no cache), or None before its first setup."""
    return _SETUP_DONE


def worker_setup(cache: str | None = None, threads: bool = True, core: int | None = None) -> None:
    """Prepare this process to run tasks (idempotent): one thread per library (``threads``:
    the environment variables, and JAX's CPU pool when its backend is not yet started, see
    :func:`_start_cpu_backend`), pinned to CPU ``core`` if given, and the persistent
    compilation cache (``cache``; default :func:`default_cache`)."""
    global _SETUP_DONE
    cache = default_cache() if cache is None else cache
    if cache == _SETUP_DONE:
        return
    requested = cache
    if threads and _SETUP_DONE is None and "jax" in sys.modules:  # a first setup, too late
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            log.warning(
                "JAX started before worker_setup(): its XLA settings (one thread, loops "
                "compiled whole) apply only in a new process; call ipgsim.setup() first"
            )
    if threads:
        for k, v in worker_env(cache).items():
            if k == "XLA_FLAGS":
                os.environ[k] = v
            elif k != "IPGSIM_CACHE":
                os.environ.setdefault(k, v)
    import jax

    import ipgsim  # noqa: F401  (float64)

    if cache and not usable_cache(cache):
        log.warning(
            "IPGSIM_CACHE %s is not a folder that can be written; no compilation cache", cache
        )
        cache = ""
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        # every executable, not only those over JAX's default second: a step compiles ~45,
        # most in well under a second, which together cost a cached run's start much
        # (docs/performance.md, "Caches")
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        # a bound makes JAX lock each entry's read and write (ipgsim.runtime.executors)
        backfill_access_times(Path(cache))
        jax.config.update("jax_compilation_cache_max_size", cache_max_bytes())
    if threads and jax.config.jax_platforms in (None, "", "cpu"):
        _start_cpu_backend(core)
    if threads:
        _restore_malloc_thresholds()
    _SETUP_DONE = requested
