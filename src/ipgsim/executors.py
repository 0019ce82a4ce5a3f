"""Where the work runs: in this process, in a local process pool, or on a Dask cluster.

Every executor maps a picklable module-level function over small task specs and yields
``(index, result)`` pairs as tasks finish (in any order), so the caller never depends on the
order of completion:

* :class:`SerialExecutor` (``jobs = 1``): in this process, in order.
* :class:`PoolExecutor` (``jobs = J > 1``): a process pool of ``J`` *spawned* processes
  (never forked: JAX is multithreaded), each limited to one thread; a worker that dies
  mid-task stops the map with :class:`WorkerDied` instead of leaving it waiting.
* :class:`DaskExecutor`: ``dask.distributed``. ``"local"`` starts a ``LocalCluster`` of ``J``
  process workers with one thread each; ``"tcp://host:port"`` (or any scheduler address)
  joins a running scheduler, e.g. one started by ``dask-jobqueue`` on SLURM/PBS. Tasks are
  submitted with ``pure=False`` (identical specs never collapse into one task).

Worker processes are set up by :func:`worker_setup` before they compute anything: one thread
for XLA, OpenMP, MKL and OpenBLAS (so ``J`` workers on ``J`` cores do not oversubscribe them),
and JAX's persistent compilation cache in ``IPGSIM_CACHE`` (default ``~/.cache/ipgsim/jax``; an
empty value switches it off), the directory the CLI uses, so each worker compiles a solver
shape once per machine, not once per process. The cache is size-bounded
(``IPGSIM_CACHE_MAX_MB``, default 2048; least recently used entries go first), which also makes
JAX take a file lock around each read and write: unbounded, JAX writes entries unlocked, and a
process reading an entry another is still writing warned and compiled it again. The parent's
``IPGSIM_CACHE`` (and ``IPGSIM_CACHE_MAX_MB``) is passed on to local workers. Local workers
(the pool's, a ``LocalCluster``'s) are each pinned to a CPU of their own when there are at
least as many CPUs as workers; workers of a remote scheduler are not pinned.

This module imports neither JAX nor Dask at import time.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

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
# The solver's loops are small but touch more; measured on 2 cores, 5 narrow-way IPG
# episodes ran ~20 % faster with the loops compiled whole (same outcomes).
XLA_SMALL_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=100000000"
# XLA:CPU's older (elemental) fusion emitters instead of its MLIR fusion emitters. A solver
# compiles into hundreds of tiny fusions, each its own kernel; the older emitters compile
# them ~40 % faster (a 2-agent solver 4.2 s instead of 7.5 s) and ran the circle swap's
# 4- to 16-agent steps 10-25 % faster, 2-agent steps as fast (docs/performance.md, "Compiling").
XLA_ELEMENTAL_FUSIONS = "--xla_cpu_use_fusion_emitters=false"
# jaxlib releases on which that flag was measured. XLA aborts a process whose XLA_FLAGS name
# a flag it does not know, so on any other release XLA's default stays.
_ELEMENTAL_FUSIONS_JAXLIB = ((0, 10),)

_SETUP_DONE: str | None = None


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
TRACED_SUBDIR = "ipgsim-traced"  # ipgsim.tracecache stores its traces here
_TRACED_PATTERNS = ("*.jaxexport", ".*.tmp")


class CacheUsage(NamedTuple):
    """What a compilation cache folder holds: compiled executables (JAX's persistent cache)
    and stored traces (:mod:`ipgsim.tracecache`), as entry counts and bytes."""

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
    different cores; measured on 2 cores (5 narrow-way IPG episodes), that made the run
    1.2-1.4x slower than one thread. So the backend starts while this thread may use one CPU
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


# glibc ``mallopt`` parameters (malloc.h) and the values restored where a fixed trim threshold
# was imposed: the largest mmap threshold glibc accepts on 64-bit, and twice that for trimming
# (what its dynamic rule converges to for a process that frees large blocks).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD = 32 << 20
_TRIM_THRESHOLD = 64 << 20


def _restore_malloc_thresholds() -> bool:
    """Undo a fixed ``MALLOC_TRIM_THRESHOLD_`` (Dask's nannies set 64 KiB) in this process.

    glibc normally raises its mmap threshold once large blocks are freed, so the buffers of
    repeated computations are reused from the heap. Fixing the trim threshold by environment
    variable also freezes the mmap threshold at 128 KiB: every solver call then maps and
    unmaps its larger buffers and page-faults them in again. Measured on 2 cores, Dask
    workers spent 27 % more CPU than pool workers in XLA's compute thread on the same
    narrow-way episodes; with the variable unset they were within 5-10 %. Returns whether
    the thresholds were changed (glibc only; elsewhere nothing is done).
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

    if cache and not _usable_cache(cache):
        log.warning(
            "IPGSIM_CACHE %s is not a folder that can be written; no compilation cache", cache
        )
        cache = ""
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        # every executable, not only those over JAX's default second: a step compiles ~45,
        # most in well under a second, and together they were half of a cached run's start
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        # a bound makes JAX lock each entry's read and write (see the module's docstring)
        _backfill_access_times(Path(cache))
        jax.config.update("jax_compilation_cache_max_size", cache_max_bytes())
    if threads and jax.config.jax_platforms in (None, "", "cpu"):
        _start_cpu_backend(core)
    if threads:
        _restore_malloc_thresholds()
    _SETUP_DONE = requested


def _backfill_access_times(folder: Path) -> None:
    """Give every compiled entry without one an access time (its file's modification time).

    A bounded cache prices its entries by their ``-atime`` files, and JAX fails every write
    into a folder holding an entry without one (one written while the cache was unbounded,
    as ipgsim's was until 2026-12-18, or by another program): it warns and keeps nothing."""
    import filelock

    try:
        with filelock.FileLock(folder / LOCK_FILE, timeout=10):
            for entry in folder.glob("*-cache"):
                atime = entry.with_name(entry.name.removesuffix("-cache") + "-atime")
                if not atime.exists():
                    atime.write_bytes(entry.stat().st_mtime_ns.to_bytes(8, "little"))
    except (OSError, filelock.Timeout) as e:
        log.warning("could not date the compilation cache's entries in %s: %s", folder, e)


def _usable_cache(cache: str) -> bool:
    """The cache folder exists or can be made, and is writable (else JAX warns at each
    compile with a traceback-like message)."""
    try:
        Path(cache).mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(cache, os.W_OK | os.X_OK)


def _pool_init(cache: str, cores) -> None:
    """Pool initializer: each worker takes a CPU of its own from the queue ``cores``, and
    leaves Ctrl-C to the parent (a terminal sends it to the whole process group): the parent
    stops the pool, and the workers do not each print a KeyboardInterrupt traceback."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    core = None
    if cores is not None:
        with contextlib.suppress(Exception):
            core = cores.get(timeout=5)
    worker_setup(cache, core=core)


def _dask_local_core() -> int | None:
    """The CPU of a ``LocalCluster`` worker: its name is its index 0..J-1."""
    try:
        from distributed import get_worker

        name = get_worker().name
    except Exception:
        return None
    cores = worker_cores(name + 1) if isinstance(name, int) and name >= 0 else []
    return cores[-1] if cores else None


def _call(job: tuple[int, Callable, Any, str | None, bool]) -> tuple[int, Any]:
    i, fn, item, cache, pin = job
    if (default_cache() if cache is None else cache) != _SETUP_DONE:  # first task here
        worker_setup(cache, core=_dask_local_core() if pin else None)
    try:
        return i, fn(item)
    except SystemExit as e:  # sent back as it is, it would end the caller's process
        raise WorkerDied(f"a task called sys.exit({e.code!r}) in its worker") from None


@contextlib.contextmanager
def _environ(env: dict[str, str]) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Executor:
    """Maps a function over tasks; use as a context manager (``close`` on exit)."""

    kind = "base"
    workers = 1
    shared_fs = True  # workers can write into the caller's output folder

    def map_unordered(self, fn: Callable, items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "workers": self.workers}

    @property
    def label(self) -> str:
        """``1 process``, ``4 processes``, ``dask, 4 workers``."""
        if self.kind == "dask":
            return f"dask, {self.workers} worker{'s' if self.workers != 1 else ''}"
        return f"{self.workers} process{'es' if self.workers != 1 else ''}"

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, in order (the caller configures JAX itself)."""

    kind = "serial"

    def map_unordered(self, fn, items):
        for i, item in enumerate(items):
            yield i, fn(item)


class WorkerDied(RuntimeError):
    """A worker process ended while it ran a task (killed by the system for memory, a crash
    in compiled code, or a task that called ``os._exit`` or ``sys.exit``): its task's
    result will never come, so the map stops instead of waiting for it."""


class PoolExecutor(Executor):
    """A pool of ``jobs`` spawned worker processes, one thread each.

    Built on :class:`concurrent.futures.ProcessPoolExecutor`, which notices a worker that
    died (a ``multiprocessing.Pool`` starts a new one and waits forever for the lost task):
    the map then raises :class:`WorkerDied`. On any exception, Ctrl-C and SIGTERM included,
    the workers are killed, not joined."""

    kind = "pool"

    def __init__(self, jobs: int, cache: str | None = None):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        if jobs < 1:
            raise ValueError("jobs must be at least 1")
        self.workers = jobs
        self.cache = default_cache() if cache is None else cache
        ctx = mp.get_context("spawn")
        cores = worker_cores(jobs)
        queue = None
        if cores:
            queue = ctx.Queue()
            for c in cores:
                queue.put(c)
        self._pool = ProcessPoolExecutor(
            jobs, mp_context=ctx, initializer=_pool_init, initargs=(self.cache, queue)
        )
        self._closed = False

    def map_unordered(self, fn, items):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        jobs = [(i, fn, item, self.cache, False) for i, item in enumerate(items)]
        try:
            # workers start as tasks are submitted, and take the environment of that moment
            with _environ(worker_env(self.cache)):
                pending = {self._pool.submit(_call, job) for job in jobs}
            while pending:
                # a timeout, so that signals reach this thread while it waits
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for fut in done:
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        raise WorkerDied(self._death()) from None
        except BaseException:
            self.terminate()
            raise

    def _death(self) -> str:
        codes = sorted(
            {p.exitcode for p in self._processes() if p.exitcode not in (None, 0)},
            key=str,
        )
        how = f" (exit code {', '.join(map(str, codes))})" if codes else ""
        return (
            f"a worker process ended while it ran a task{how}: out of memory, a crash, or "
            "code that exits its process"
        )

    def _processes(self) -> list:
        return list((getattr(self._pool, "_processes", None) or {}).values())

    def terminate(self) -> None:
        if not self._closed:
            self._closed = True
            procs = self._processes()
            with contextlib.suppress(Exception):
                self._pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:  # kill, not join: a worker may be deep in a long solve
                with contextlib.suppress(Exception):
                    proc.kill()
            for proc in procs:
                with contextlib.suppress(Exception):
                    proc.join(5)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._pool.shutdown(wait=True)


class DaskExecutor(Executor):
    """``dask.distributed``: ``address = "local"`` starts a ``LocalCluster`` of ``jobs``
    process workers (one thread each); any other address joins that scheduler, giving up
    after ``timeout`` seconds (Dask's own default is 30 s) when nobody answers there."""

    kind = "dask"

    def __init__(
        self,
        address: str = "local",
        jobs: int = 2,
        cache: str | None = None,
        timeout: float = 10.0,
    ):
        try:
            from distributed import Client, LocalCluster
        except ImportError as e:  # pragma: no cover - dask is a dependency
            raise RuntimeError("the Dask executor needs 'distributed' installed") from e
        self.address = address
        self._cluster = None
        if address == "local":
            self.cache = default_cache() if cache is None else cache
            env = worker_env(self.cache)
            with _environ(env):
                self._cluster = LocalCluster(
                    n_workers=jobs,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    env=env,
                    # a task's error comes back to the caller, which reports it in one
                    # line; the workers' own log of it (the task's whole spec and a
                    # traceback) would bury that line
                    silence_logs=logging.CRITICAL,
                )
            # local workers get a CPU each when there are enough (see _start_cpu_backend)
            self._pin = bool(worker_cores(jobs))
            self._client = Client(self._cluster)
            from ipgsim.dask_worker import LeaveCtrlCToTheParent

            self._client.register_plugin(LeaveCtrlCToTheParent())
        else:
            # remote workers use their own IPGSIM_CACHE unless the caller names one, and
            # return what they computed instead of writing files (no shared disk assumed)
            self.cache = cache
            self.shared_fs = False
            self._pin = False  # someone else's machines: their owner decides placement
            self._client = Client(address, timeout=timeout)
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def map_unordered(self, fn, items):
        from distributed import as_completed

        tag = uuid.uuid4().hex[:8]
        futures = [
            self._client.submit(
                _call, (i, fn, item, self.cache, self._pin), pure=False, key=f"ipgsim-{tag}-{i:06d}"
            )
            for i, item in enumerate(items)
        ]
        try:
            for fut in as_completed(futures):
                yield fut.result()
                fut.release()
        except BaseException:
            self._client.cancel(futures)
            raise

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "workers": self.workers,
            "scheduler": "LocalCluster" if self._cluster else self.address,
        }

    def close(self) -> None:
        # closing after a task failed or an interrupt, Dask logs the connections it drops
        # as errors (CommClosedError tracebacks): the caller has said what happened
        quiet = logging.getLogger("distributed")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)
        try:
            with contextlib.suppress(Exception):
                self._client.close()
            if self._cluster is not None:
                with contextlib.suppress(Exception):
                    self._cluster.close()
        finally:
            quiet.setLevel(level)


JOBS_PER_CPU = 4  # more local workers than this only queue, and each is a JAX process


def max_jobs() -> int:
    """The most worker processes a local executor (pool, ``--dask local``) starts:
    :data:`JOBS_PER_CPU` per CPU of this machine. Each worker is a Python process with JAX
    of its own and one thread, so more workers than CPUs only wait their turn, and tens of
    thousands of them exhaust the machine's memory before the first result."""
    return JOBS_PER_CPU * (os.cpu_count() or 1)


def check_jobs(jobs: int, option: str = "--jobs") -> None:
    """Refuse a number of local workers below 1 or above :func:`max_jobs`."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"{option} must be at least 1, not {jobs!r}")
    if jobs > max_jobs():
        raise ValueError(
            f"{option} {jobs} is more than {max_jobs()} ({JOBS_PER_CPU} per CPU of this "
            f"machine's {os.cpu_count() or 1}): every worker is a process of its own"
        )


def make_executor(
    jobs: int = 1,
    dask: str | None = None,
    cache: str | None = None,
    dask_timeout: float = 10.0,
) -> Executor:
    """``dask`` given: a :class:`DaskExecutor` (``"local"`` with ``jobs`` workers, or a
    scheduler address, waited for at most ``dask_timeout`` seconds); else
    :class:`SerialExecutor` for ``jobs = 1`` and :class:`PoolExecutor` for more."""
    if not dask or dask == "local":  # a remote scheduler's workers are its own
        check_jobs(jobs)
    if dask:
        return DaskExecutor(dask, max(jobs, 1), cache, dask_timeout)
    if jobs == 1:
        return SerialExecutor()
    return PoolExecutor(jobs, cache)
