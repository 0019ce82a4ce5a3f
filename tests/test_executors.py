"""Executors: every executor gives every task's result once, and workers run one thread."""

from __future__ import annotations

import operator
import os

from ipgsim.executors import PoolExecutor, SerialExecutor, make_executor, worker_env


def test_serial_in_order():
    with SerialExecutor() as ex:
        assert list(ex.map_unordered(operator.neg, [1, 2, 3])) == [(0, -1), (1, -2), (2, -3)]


def test_pool_runs_every_task_once_with_one_thread(tmp_path):
    with PoolExecutor(2, cache=str(tmp_path)) as ex:
        got = dict(ex.map_unordered(operator.neg, range(7)))
        env = dict(ex.map_unordered(os.getenv, ["OMP_NUM_THREADS", "XLA_FLAGS", "IPGSIM_CACHE"]))
    assert got == {i: -i for i in range(7)}
    assert env[0] == "1" and "intra_op_parallelism_threads=1" in env[1]
    assert env[2] == str(tmp_path)
    assert "XLA_FLAGS" not in os.environ or os.environ["XLA_FLAGS"] != env[1]


def test_make_executor_kinds():
    assert isinstance(make_executor(1), SerialExecutor)
    assert worker_env("x")["IPGSIM_CACHE"] == "x"
