"""Executors: every executor gives every task's result once, and workers run one thread."""

from __future__ import annotations

import operator
import os

import pytest

from ipgsim.executors import (
    PoolExecutor,
    SerialExecutor,
    make_executor,
    worker_cores,
    worker_env,
)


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
    assert env[2] == str(tmp_path)
    # the workers' environment was set only while they started
    assert {k: os.environ.get(k) for k in before} == before


def test_make_executor_kinds():
    assert isinstance(make_executor(1), SerialExecutor)
    assert worker_env("x")["IPGSIM_CACHE"] == "x"


def _placement(_: int) -> tuple[int, list[int], int]:
    """A worker's pid, allowed CPUs and number of XLA pool threads after one computation."""
    import time

    import jax.numpy as jnp

    float(jnp.sum(jnp.arange(3.0)))
    time.sleep(0.3)  # let the other worker take a task too
    names = []
    for t in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{t}/comm") as f:
            names.append(f.read().strip())
    return os.getpid(), sorted(os.sched_getaffinity(0)), sum(n.startswith("tf_XLA") for n in names)


_LINUX_2CPUS = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity")
    or len(os.sched_getaffinity(0)) < 2
    or not os.path.isdir("/proc/self/task"),
    reason="needs Linux and at least 2 CPUs",
)


@_LINUX_2CPUS
@pytest.mark.parametrize("kind", ["pool", "dask"])
def test_local_workers_get_a_cpu_each_and_one_xla_thread(tmp_path, kind):
    from ipgsim.executors import DaskExecutor

    ex = (
        PoolExecutor(2, cache=str(tmp_path))
        if kind == "pool"
        else DaskExecutor("local", 2, cache=str(tmp_path))
    )
    with ex:
        got = [r for _, r in ex.map_unordered(_placement, range(6))]
    cpus = {pid: tuple(c) for pid, c, _ in got}
    assert len(cpus) == 2  # both workers took tasks
    assert all(len(c) == 1 for c in cpus.values())
    assert len(set(cpus.values())) == 2  # ... each on a CPU of its own
    assert {n for *_, n in got} == {1}  # XLA's pool has one thread


def test_worker_cores_are_distinct_or_none():
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    cores = worker_cores(n)
    assert len(set(cores)) == len(cores) == n
    assert worker_cores(n + 1) == []
