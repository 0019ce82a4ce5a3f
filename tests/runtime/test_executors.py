"""Executors: every executor gives every task's result once, and workers run one thread."""

from __future__ import annotations

import inspect
import operator
import os
import subprocess
import sys

import pytest

from ipgsim.runtime import compile_cache, process
from ipgsim.runtime.executors import PoolExecutor, SerialExecutor, make_executor
from ipgsim.runtime.process import worker_cores, worker_env


def test_serial_in_order():
    with SerialExecutor() as ex:
        assert list(ex.map_unordered(operator.neg, [1, 2, 3])) == [(0, -1), (1, -2), (2, -3)]


def test_pool_runs_every_task_once_with_one_thread(tmp_path):
    before = {k: os.environ.get(k) for k in ("XLA_FLAGS", "IPGSIM_CACHE")}
    with PoolExecutor(2, cache=str(tmp_path)) as ex:
        got = dict(ex.map_unordered(operator.neg, range(7)))
        env = dict(ex.map_unordered(os.getenv, ["OMP_NUM_THREADS", "XLA_FLAGS", "IPGSIM_CACHE"]))
    assert got == {i: -i for i in range(7)}
    assert env[0] == "1" and "xla_cpu_multi_thread_eigen=false" in env[1]
    assert "xla_cpu_small_while_loop_byte_threshold" in env[1]
    assert ("xla_cpu_use_fusion_emitters=false" in env[1]) == (
        process._jaxlib_release() in process._ELEMENTAL_FUSIONS_JAXLIB
    )
    assert env[2] == str(tmp_path)
    # the workers' environment was set only while they started
    assert {k: os.environ.get(k) for k in before} == before


@pytest.mark.parametrize("task", [os._exit, sys.exit], ids=["os._exit", "sys.exit"])
def test_a_worker_that_dies_stops_the_pool_instead_of_hanging(tmp_path, task):
    """A task that ends its worker process (here os._exit; the system's out-of-memory kill
    or a crash in compiled code end it the same way) or calls sys.exit: the map raises
    WorkerDied at once, where a multiprocessing.Pool would wait for ever for the
    lost task; the other workers are killed, and the caller's process goes on."""
    from ipgsim.runtime.executors import WorkerDied

    ex = PoolExecutor(2, cache=str(tmp_path))
    with pytest.raises(WorkerDied, match="a worker process ended|called sys.exit\\(3\\)"), ex:
        list(ex.map_unordered(task, [3, 3, 3]))
    assert all(not p.is_alive() for p in ex._processes())


def test_make_executor_kinds():
    assert isinstance(make_executor(1), SerialExecutor)
    assert worker_env("x")["IPGSIM_CACHE"] == "x"


def test_elemental_fusions_only_on_the_measured_jaxlib_and_never_over_the_users_choice(
    monkeypatch,
):
    """The flag goes to XLA only on a jaxlib release it was measured on (XLA aborts on a flag
    it does not know), and an ``XLA_FLAGS`` that already sets it is kept as it is."""
    flag = "--xla_cpu_use_fusion_emitters=false"
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(process, "_jaxlib_release", lambda: (0, 10))
    assert flag in worker_env("x")["XLA_FLAGS"].split()
    for other in [(0, 9), (0, 11), (1, 0), None]:
        monkeypatch.setattr(process, "_jaxlib_release", lambda other=other: other)
        assert "fusion_emitters" not in worker_env("x")["XLA_FLAGS"]
    monkeypatch.setattr(process, "_jaxlib_release", lambda: (0, 10))
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    assert worker_env("x")["XLA_FLAGS"].split().count("--xla_cpu_use_fusion_emitters=true") == 1
    assert flag not in worker_env("x")["XLA_FLAGS"]
    # the release as installed, read without importing jaxlib
    from importlib import metadata

    monkeypatch.undo()
    major, minor = (int(v) for v in metadata.version("jaxlib").split(".")[:2])
    assert process._jaxlib_release() == (major, minor)


def _realloc_faults(n: int = 200) -> int:
    """Page faults of ``n`` allocations and frees of 1 MiB: about 256 each when glibc maps
    and unmaps every such block, ~0 when it reuses its heap."""
    import resource

    b = bytearray(4 << 20)  # one large free first: lets glibc's dynamic threshold rise
    del b
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(n):
        b = bytearray(1 << 20)
        del b
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0


def _placement(_: int) -> tuple[int, list[int], int, int, bool]:
    """A worker's pid, allowed CPUs, number of XLA pool threads after one computation,
    page faults of reallocating 1 MiB blocks, and whether it ignores Ctrl-C."""
    import signal
    import time

    import jax.numpy as jnp

    float(jnp.sum(jnp.arange(3.0)))
    time.sleep(0.3)  # let the other worker take a task too
    names = []
    for t in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{t}/comm") as f:
            names.append(f.read().strip())
    xla = sum(n.startswith("tf_XLA") for n in names)
    ignores = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    return os.getpid(), sorted(os.sched_getaffinity(0)), xla, _realloc_faults(), ignores


_LINUX_2CPUS = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity")
    or len(os.sched_getaffinity(0)) < 2
    or not os.path.isdir("/proc/self/task"),
    reason="needs Linux and at least 2 CPUs",
)


@_LINUX_2CPUS
@pytest.mark.parametrize("kind", ["pool", "dask"])
def test_local_workers_get_a_cpu_each_and_one_xla_thread(tmp_path, kind):
    from ipgsim.runtime.executors import DaskExecutor

    ex = (
        PoolExecutor(2, cache=str(tmp_path))
        if kind == "pool"
        else DaskExecutor("local", 2, cache=str(tmp_path))
    )
    with ex:
        got = [r for _, r in ex.map_unordered(_placement, range(6))]
    cpus = {pid: tuple(c) for pid, c, *_ in got}
    assert len(cpus) == 2  # both workers took tasks
    assert all(len(c) == 1 for c in cpus.values())
    assert len(set(cpus.values())) == 2  # ... each on a CPU of its own
    assert {n for _, _, n, _, _ in got} == {1}  # XLA's pool has one thread
    # large blocks are reused, not mapped anew each time (Dask's nannies fix glibc's trim
    # threshold, which froze its mmap threshold: 200 x 256 faults)
    assert max(f for _, _, _, f, _ in got) < 2000
    # a terminal's Ctrl-C goes to the parent, which stops them (no traceback from each)
    assert all(ignores for *_, ignores in got)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc")
def test_fixed_trim_threshold_is_undone_in_workers():
    code = inspect.getsource(_realloc_faults) + (
        "import ipgsim.runtime.process as e\n"
        "a = _realloc_faults()\n"
        "print(a, e._restore_malloc_thresholds(), _realloc_faults())"
    )
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    before, ok, after = out.stdout.split()
    assert int(before) > 20000  # the variable alone: every 1 MiB block mapped and faulted in
    assert ok == "True" and int(after) < 2000


def test_worker_cores_are_distinct_or_none():
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    cores = worker_cores(n)
    assert len(set(cores)) == len(cores) == n
    assert worker_cores(n + 1) == []


def test_a_cache_path_that_is_a_file_is_not_used(tmp_path):
    """IPGSIM_CACHE naming a file: no persistent cache (one warning) instead of JAX's
    warning with a traceback at every compile; a missing folder is created."""
    from ipgsim.runtime.compile_cache import usable_cache

    (tmp_path / "f").write_text("")
    assert not usable_cache(str(tmp_path / "f"))
    assert not usable_cache(str(tmp_path / "f" / "sub"))
    assert usable_cache(str(tmp_path / "new" / "jax")) and (tmp_path / "new" / "jax").is_dir()


_COMPILE_INTO_CACHE = """
import sys
import jax.numpy as jnp, numpy as np
from ipgsim.runtime.process import worker_setup
from ipgsim.planning.tracecache import DiskJit
worker_setup(sys.argv[1])
print(float(DiskJit(lambda x: jnp.sum(jnp.sin(x)), "probe")(np.arange(3.0))))
"""


def test_cache_command_counts_and_clears_only_the_caches_files(tmp_path):
    """A real process compiles into a cache folder of its own; ``ipgsim cache`` counts its
    compiled functions and stored trace, ``--clear`` removes them and leaves a file of the
    user's that shares the folder."""
    cache = tmp_path / "cache"
    env = {**os.environ, "IPGSIM_CACHE": str(cache)}
    r = subprocess.run(
        [sys.executable, "-c", _COMPILE_INTO_CACHE, str(cache)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    (cache / "notes.txt").write_text("mine")
    use = compile_cache.cache_usage(cache)
    assert use.compiled_entries >= 1 and use.traced_entries == 1
    assert use.compiled_bytes > 0 and use.traced_bytes > 0
    assert use.compiled_entries == len(list(cache.glob("*-cache")))
    # the cache is size-bounded, so JAX locked it and recorded each entry's last use
    assert (cache / ".lockfile").is_file()
    assert len(list(cache.glob("*-atime"))) == use.compiled_entries

    def ipgsim(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "ipgsim", "cache", *args],
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
        )

    shown = ipgsim()
    assert shown.returncode == 0, shown.stderr
    assert f"compilation cache: {cache} (IPGSIM_CACHE)" in shown.stdout
    assert f"compiled functions: {use.compiled_entries} (" in shown.stdout
    assert "stored traces:      1 (" in shown.stdout
    cleared = ipgsim("--clear")
    assert cleared.returncode == 0, cleared.stderr
    assert f"removed {use.compiled_entries} compiled functions and 1 stored traces" in (
        cleared.stdout
    )
    # JAX's lock file stays: another process may hold it
    assert sorted(p.name for p in cache.iterdir()) == [compile_cache.LOCK_FILE, "notes.txt"]
    assert compile_cache.cache_usage(cache) == (cache, 0, 0, 0, 0)
    env["IPGSIM_CACHE"] = ""
    off = ipgsim()
    assert (off.returncode, off.stdout) == (
        0,
        "the compilation cache is switched off (IPGSIM_CACHE is empty)\n",
    )
    env["IPGSIM_CACHE"] = str(cache / "notes.txt")
    bad = ipgsim("--clear")
    assert (bad.returncode, bad.stderr) == (
        2,
        f"error: the compilation cache {cache / 'notes.txt'} is not a folder\n",
    )


def test_cache_size_bound_from_the_environment(monkeypatch, caplog):
    """``IPGSIM_CACHE_MAX_MB`` bounds the compilation cache; a value that is not a whole
    number of MiB >= 1 is logged and the default used."""
    mib = 1024 * 1024
    monkeypatch.delenv("IPGSIM_CACHE_MAX_MB", raising=False)
    assert compile_cache.cache_max_bytes() == compile_cache.CACHE_MAX_MB * mib
    monkeypatch.setenv("IPGSIM_CACHE_MAX_MB", " 64 ")
    assert compile_cache.cache_max_bytes() == 64 * mib
    for bad in ("0", "-1", "1.5", "lots"):
        monkeypatch.setenv("IPGSIM_CACHE_MAX_MB", bad)
        caplog.clear()
        assert compile_cache.cache_max_bytes() == compile_cache.CACHE_MAX_MB * mib
        assert f"IPGSIM_CACHE_MAX_MB={bad!r}" in caplog.text


def test_a_cache_written_unbounded_still_takes_new_entries(tmp_path):
    """An entry without an access time (written while the cache was unbounded) would make
    JAX's bounded cache refuse every new entry; ``worker_setup`` dates it first."""
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "jit_old-0123-cache").write_bytes(b"an entry from an unbounded cache")
    r = subprocess.run(
        [sys.executable, "-c", _COMPILE_INTO_CACHE, str(cache)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "IPGSIM_CACHE": str(cache)},
    )
    assert r.returncode == 0, r.stderr
    assert "persistent compilation cache" not in r.stderr, r.stderr
    assert (cache / "jit_old-0123-atime").is_file()
    assert compile_cache.cache_usage(cache).compiled_entries >= 2


def test_clearing_the_cache_waits_for_its_lock(tmp_path):
    """A process holding JAX's cache lock is reading or writing an entry: clearing waits for
    it, and leaves the lock file (removing it would let a third process in meanwhile)."""
    import threading
    import time

    import filelock

    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "jit_f-0a-cache").write_bytes(b"x")
    (cache / "jit_f-0a-atime").write_bytes(b"\0" * 8)
    held = threading.Event()

    def hold() -> None:  # another holder of the lock, for half a second
        with filelock.FileLock(cache / compile_cache.LOCK_FILE):
            held.set()
            time.sleep(0.5)

    holder = threading.Thread(target=hold)
    holder.start()
    held.wait()
    t0 = time.monotonic()
    gone = compile_cache.clear_cache(cache)
    assert time.monotonic() - t0 >= 0.4
    holder.join()
    assert gone.compiled_entries == 1
    assert sorted(p.name for p in cache.iterdir()) == [compile_cache.LOCK_FILE]
