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
for XLA, OpenMP, MKL and OpenBLAS (``J`` workers on ``J`` cores do not oversubscribe them),
and the CLI's compilation cache (:mod:`ipgsim.runtime.compile_cache`; the parent's
``IPGSIM_CACHE`` and ``IPGSIM_CACHE_MAX_MB`` are passed on to local workers), so a solver
shape compiles once per machine. The cache is size-bounded, which also makes JAX lock each
entry's read and write (unbounded, it writes them unlocked: docs/performance.md, "Caches").
Local workers are each pinned to a CPU of their own when there are at least as many CPUs as
workers; workers of a remote scheduler are not pinned.

This module imports neither JAX nor Dask at import time.
"""

from __future__ import annotations

import contextlib
import logging
import os
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ipgsim.runtime.compile_cache import default_cache
from ipgsim.runtime.process import setup_done, worker_cores, worker_env, worker_setup

log = logging.getLogger(__name__)


# glibc ``mallopt`` parameters (malloc.h) and the values restored where a fixed trim threshold
# was imposed: the largest mmap threshold glibc accepts on 64-bit, and twice that for trimming
# (what its dynamic rule converges to for a process that frees large blocks).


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
    if (default_cache() if cache is None else cache) != setup_done():  # first task here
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
            from ipgsim.runtime.dask_worker import LeaveCtrlCToTheParent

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
