"""Table I as a test: the paper's headline pattern on its 20 published narrow-way cases.

``ipgsim bench narrow_way --cases paper --jobs 2`` runs centralized, IPG, vanilla and brake on
all 20 cases at the published 10 s limit, exactly as a user runs it (two worker processes,
the session's shared compilation cache). The assertions are the paper's claims, not this
repository's recorded figures, which move in their last digits between CPUs:

* centralized and IPG succeed in all 20 cases (20/0/0);
* IPG's average extra time (AET, over centralized, on its successful cases) is the lowest of
  the three distributed methods and within ``AET_BAND`` (0.25 s) of the paper's +0.395 s
  (the runs recorded in docs/results.md measured +0.225 to +0.425 s);
* vanilla collides at least once; brake deadlocks at least once and never collides.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PAPER_AET_IPG = 0.395  # s, Table I
AET_BAND = 0.25  # s


@pytest.fixture(scope="module")
def table1(tmp_path_factory, jax_cache) -> dict:
    out = tmp_path_factory.mktemp("table1") / "results.json"
    cmd = [
        sys.executable,
        "-m",
        "ipgsim",
        "bench",
        "narrow_way",
        "--cases",
        "paper",
        "--time-limit",
        "10",
        "--max-time",
        "10",
        "--jobs",
        "2",
        "--json",
        str(out),
    ]
    env = {**os.environ, "IPGSIM_CACHE": str(jax_cache)}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(out.read_text())


def _counts(row: dict) -> tuple[int, int, int]:
    return row["success"], row["deadlock"], row["collision"]


def test_the_bench_ran_the_published_cases_at_the_published_limit(table1):
    assert table1["cases"] == "paper" and table1["trials"] == 20
    assert table1["time_limit"] == 10.0
    assert table1["terminal"] == "constraint"
    runs = {(r["case"], r["method"]) for r in table1["runs"]}
    assert len(runs) == 80
    assert {m for _, m in runs} == {"centralized", "ipg", "vanilla", "brake"}


def test_centralized_and_ipg_succeed_in_every_case(table1):
    m = table1["methods"]
    assert _counts(m["centralized"]) == (20, 0, 0)
    assert _counts(m["ipg"]) == (20, 0, 0), m["ipg"]
    assert m["ipg"]["solver_failure"] == 0


def test_ipg_is_the_fastest_distributed_method_and_near_the_paper(table1):
    m = table1["methods"]
    aet = m["ipg"]["aet_s"]
    assert m["ipg"]["aet_cases"] == 20
    assert aet < m["vanilla"]["aet_s"] and aet < m["brake"]["aet_s"], (
        aet,
        m["vanilla"]["aet_s"],
        m["brake"]["aet_s"],
    )
    assert abs(aet - PAPER_AET_IPG) <= AET_BAND, f"IPG's AET {aet:+.3f} s"


def test_vanilla_collides_and_brake_deadlocks_without_colliding(table1):
    m = table1["methods"]
    assert m["vanilla"]["collision"] >= 1, m["vanilla"]
    assert m["brake"]["deadlock"] >= 1 and m["brake"]["collision"] == 0, m["brake"]
    # the baselines fail where IPG does not: each has fewer successes
    assert m["vanilla"]["success"] < 20 and m["brake"]["success"] < 20
