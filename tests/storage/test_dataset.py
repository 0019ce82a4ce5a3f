"""Datasets (``ipgsim generate``): shards, manifest, and the same bytes on every executor,
after an interruption too.

Every case here is a narrow-way IPG case of 0.8 s, so all runs share one solver shape; the
subprocesses and Dask workers share one persistent compilation cache (the test session's).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from ipgsim.runtime.executors import DaskExecutor, SerialExecutor
from ipgsim.scenarios.paper import random_narrow_way
from ipgsim.scenarios.schema import scenario_from_dict
from ipgsim.storage import run_folder
from ipgsim.storage.dataset import (
    EPISODE_SCHEMA,
    DatasetError,
    DatasetSpec,
    generate,
    load_dataset,
    read_manifest,
)

SPEC = DatasetSpec("narrow_way", count=5, seed=3, methods=("ipg",), batch=1, time_limit=0.8)
CLI_ARGS = [
    "generate",
    "narrow_way",
    "--count",
    "5",
    "--seed",
    "3",
    "--methods",
    "ipg",
    "--batch",
    "1",
    "--time-limit",
    "0.8",
]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The dataset computed here, in this process, one shard after another."""
    out = tmp_path_factory.mktemp("reference")
    generate(SPEC, out)
    return out


def _shas(out: Path) -> list[tuple[str, str, str]]:
    m = read_manifest(out)
    return [(e["name"], e["episodes"]["sha256"], e["trajectories"]["sha256"]) for e in m["shards"]]


def test_files_manifest_and_tables(reference):
    m = read_manifest(reference)
    assert m["complete"] and m["count"] == 5 and m["seed"] == 3 and m["methods"] == ["ipg"]
    assert m["batch"] == 1 and {"jax", "numpy", "pyarrow", "ipgsim"} <= set(m["versions"])
    names = [e["name"] for e in m["shards"]]
    assert names == [f"narrow_way-ipg-s3-{k:05d}-{k:05d}" for k in range(5)]
    for e in m["shards"]:
        for kind in ("episodes", "trajectories"):
            f = reference / e[kind]["file"]
            assert f.name == f"{kind}-{e['name']}.parquet"
            assert hashlib.sha256(f.read_bytes()).hexdigest() == e[kind]["sha256"]
            assert pq.read_metadata(f).num_rows == e[kind]["rows"]
    assert not list(reference.glob(".*tmp*"))
    eps, trs = load_dataset(reference)
    assert eps.schema == EPISODE_SCHEMA and trs.schema == run_folder.TRAJECTORY_SCHEMA
    rows = eps.to_pylist()
    assert [r["case_id"] for r in rows] == list(range(5))
    cases = random_narrow_way(5, 3)
    for r, sc in zip(rows, cases, strict=True):
        assert r["case_name"] == sc.name and r["method"] == "ipg" and r["n_agents"] == 2
        assert r["status"] in ("success", "deadlock", "collision", "solver_failure")
        assert r["n_steps"] == 8 and r["time_limit"] == 0.8
        assert len(r["time_to_goal"]) == 2 and len(r["path_length"]) == 2
        assert r["solver_iterations_mean"] > 0 and r["safety"] == [a.safety for a in sc.params]
        import yaml

        again = scenario_from_dict(yaml.safe_load(r["scenario_yaml"]))
        assert again.agents == sc.agents
    # trajectories: (K+1) * N rows per episode, keyed by the case name and case seed
    t = trs.to_pydict()
    assert len(t["step"]) == 5 * 9 * 2
    assert set(t["scenario"]) == {sc.name for sc in cases}
    assert set(t["seed"]) == {r["case_seed"] for r in rows}


def test_existing_dataset_needs_resume_or_force(reference, tmp_path):
    with pytest.raises(DatasetError, match="--resume"):
        generate(SPEC, reference)
    other = DatasetSpec("narrow_way", count=5, seed=4, methods=("ipg",), batch=1, time_limit=0.8)
    with pytest.raises(DatasetError, match="seed"):
        generate(other, reference, resume=True)
    m = generate(SPEC, reference, resume=True)  # nothing left to do
    assert m["complete"] and len(m["shards"]) == 5


def test_a_dataset_of_another_format_is_not_resumed(reference, tmp_path):
    """Format 1 shards lack the episode table's ``jerk_mean`` and ``personal_space_time``
    (and format 2 its ``goal_distance_end``): resuming one would mix two tables; --force
    replaces it."""
    import shutil

    from ipgsim.storage.dataset import FORMAT_VERSION, MANIFEST

    out = tmp_path / "old"
    shutil.copytree(reference, out)
    m = json.loads((out / MANIFEST).read_text())
    assert m["format_version"] == FORMAT_VERSION == 3
    m["format_version"] = 1
    (out / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"holds a dataset of format 1, written by another"):
        generate(SPEC, out, resume=True)
    assert generate(SPEC, out, force=True)["complete"]


def test_resume_accepts_a_manifest_from_before_row_solves(reference, tmp_path):
    """Manifests written before ``PlannerConfig.row_solves`` and ``max_obstacle_agents``
    existed lack them in their definition; they were computed vmapped and without obstacle
    agents, so they resume with ``row_solves="vmap"`` (the default then) and not under
    today's default ``"auto"``, ``"map"`` or 2 obstacle agents."""
    import shutil

    from ipgsim.planning.planners import PlannerConfig
    from ipgsim.sim.loop import SimConfig
    from ipgsim.storage.dataset import MANIFEST

    out = tmp_path / "old"
    shutil.copytree(reference, out)
    m = json.loads((out / MANIFEST).read_text())
    del m["definition"]["sim"]["planner"]["row_solves"]
    del m["definition"]["sim"]["planner"]["max_obstacle_agents"]
    (out / MANIFEST).write_text(json.dumps(m))
    vmapped = dataclasses.replace(
        SPEC, sim=dataclasses.replace(SPEC.sim, planner=PlannerConfig(row_solves="vmap"))
    )
    assert generate(vmapped, out, resume=True)["complete"]
    for other, says in (
        (PlannerConfig(), 'sim.planner.row_solves: "vmap" in the dataset, "auto" now'),
        (
            PlannerConfig(row_solves="map"),
            'sim.planner.row_solves: "vmap" in the dataset, "map" now',
        ),
        (
            PlannerConfig(max_obstacle_agents=2),
            "sim.planner.max_obstacle_agents: 0 in the dataset, 2",
        ),
        (
            PlannerConfig(max_neighbors=None),
            "sim.planner.max_neighbors: 4 in the dataset, null now",
        ),
    ):
        changed = dataclasses.replace(SPEC, sim=dataclasses.replace(SPEC.sim, planner=other))
        assert isinstance(changed.sim, SimConfig)
        with pytest.raises(DatasetError, match=re.escape(says)):
            generate(changed, out, resume=True)


def test_dask_local_cluster_gives_the_same_bytes(reference, tmp_path, jax_cache, monkeypatch):
    monkeypatch.setenv("IPGSIM_CACHE", str(jax_cache))
    with DaskExecutor("local", jobs=2) as ex:
        assert ex.workers == 2
        generate(SPEC, tmp_path, ex)
    assert _shas(tmp_path) == _shas(reference)
    workers = {e["worker"] for e in read_manifest(tmp_path)["shards"]}
    # both worker processes ran shards (a worker is "host:pid"): the scheduler hands the five
    # tasks to both idle workers at once, and each task outlasts the hand-out
    assert len(workers) == 2 and all(w.rsplit(":", 1)[1] != str(os.getpid()) for w in workers)


def test_joining_a_dask_scheduler_by_address_gives_the_same_bytes(tmp_path, jax_cache):
    """``--dask tcp://host:port``: a scheduler someone else started (here a LocalCluster of two
    worker processes). Its workers send the shards' bytes back (no shared disk assumed) and
    this process checks and writes them: the same files as the in-process executor."""
    from distributed import LocalCluster

    spec = DatasetSpec("narrow_way", count=3, seed=1, methods=("ignore",), batch=1, time_limit=0.5)
    here = tmp_path / "here"
    generate(spec, here)
    env = {"IPGSIM_CACHE": str(jax_cache)}
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, env=env
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        with DaskExecutor(cluster.scheduler_address) as ex:
            assert ex.workers == 2 and not ex.shared_fs
            generate(spec, tmp_path / "joined", ex)
    assert _shas(tmp_path / "joined") == _shas(here)
    workers = {e["worker"] for e in read_manifest(tmp_path / "joined")["shards"]}
    # both of the cluster's workers ran them (a worker is "host:pid")
    assert len(workers) == 2 and all(w.rsplit(":", 1)[1] != str(os.getpid()) for w in workers)
    for f in sorted(p.name for p in here.glob("*.parquet")):
        assert (tmp_path / "joined" / f).read_bytes() == (here / f).read_bytes()


def _cli(out: Path, *extra: str, cache: Path) -> subprocess.Popen:
    env = {**os.environ, "IPGSIM_CACHE": str(cache)}
    cmd = [
        sys.executable,
        "-c",
        "from ipgsim.cli import main; main()",
        *CLI_ARGS,
        "--out",
        str(out),
        *extra,
    ]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_interrupted_generate_resumes_without_gaps_or_duplicates(
    reference, tmp_path, jax_cache, caplog
):
    out = tmp_path / "ds"
    # one process: a SIGKILL would leave a pool's workers holding the pipes open
    p = _cli(out, "--jobs", "1", cache=jax_cache)
    deadline = time.monotonic() + 600
    shards = 0
    while time.monotonic() < deadline and p.poll() is None:
        m = read_manifest(out) if (out / "manifest.json").exists() else None
        shards = len(m["shards"]) if m else 0
        if shards >= 1:
            break
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.communicate()
    m = read_manifest(out)
    assert 1 <= len(m["shards"]) < 5 and not m["complete"], "killed too late to test resume"
    # read as it is, it gives the finished episodes, and says it is incomplete
    with caplog.at_level("WARNING", logger="ipgsim.storage.dataset"):
        eps, _ = load_dataset(out)
    assert eps.num_rows == len(m["shards"])  # one episode per shard here
    assert f"incomplete dataset ({eps.num_rows} of 5 episodes)" in caplog.text
    caplog.clear()
    # finish it on a process pool: the remaining shards, nothing twice
    p = _cli(out, "--resume", "--jobs", "2", cache=jax_cache)
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    m = read_manifest(out)
    assert m["complete"]
    assert _shas(out) == _shas(reference)
    assert sorted(f.name for f in out.glob("*.parquet")) == sorted(
        f.name for f in reference.glob("*.parquet")
    )
    eps, _ = load_dataset(out)
    assert eps.column("case_id").to_pylist() == list(range(5))
    assert "incomplete" not in caplog.text


class _InterruptedAfter(SerialExecutor):
    """Runs ``n`` tasks in this process, then stops as Ctrl-C would."""

    def __init__(self, n: int):
        self.n = n

    def map_unordered(self, fn, items):
        for k, item in enumerate(items):
            if k == self.n:
                raise KeyboardInterrupt
            yield k, fn(item)
        raise KeyboardInterrupt


def test_generate_interrupted_before_its_first_shard_leaves_nothing(reference, tmp_path):
    """No partial output: a dataset folder this call made goes again when no shard was
    finished; after one, the folder stays with it (and --resume completes it); a folder that
    was there before stays."""
    out = tmp_path / "new" / "ds"
    with pytest.raises(KeyboardInterrupt):
        generate(SPEC, out, _InterruptedAfter(0))
    assert not (tmp_path / "new").exists()  # with the parent folder it made
    with pytest.raises(KeyboardInterrupt):
        generate(SPEC, out, _InterruptedAfter(1))
    assert len(read_manifest(out)["shards"]) == 1
    assert len(list(out.glob("episodes-*.parquet"))) == 1
    generate(SPEC, out, resume=True)
    assert _shas(out) == _shas(reference)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    (mine / "trajectories-my-export.parquet").write_text("mine too")  # named like a shard
    with pytest.raises(KeyboardInterrupt):
        generate(SPEC, mine, _InterruptedAfter(0))
    # the folder stays with the user's files, and holds no dataset to be refused or resumed
    assert sorted(p.name for p in mine.iterdir()) == [
        "notes.txt",
        "trajectories-my-export.parquet",
    ]
    (mine / "trajectories-my-export.parquet").unlink()
    generate(SPEC, mine)  # a plain generate is not refused: there is no dataset there
    assert _shas(mine) == _shas(reference)
    # --force replaces a dataset; interrupted before its first shard, none is left either
    with pytest.raises(KeyboardInterrupt):
        generate(SPEC, mine, _InterruptedAfter(0), force=True)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_corrupt_shard_is_recomputed_on_resume(reference, tmp_path):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    victim = out / read_manifest(out)["shards"][2]["episodes"]["file"]
    victim.write_bytes(b"garbage")
    m = generate(SPEC, out, resume=True)
    assert m["complete"] and _shas(out) == _shas(reference)


def test_spec_validation():
    for kw, msg in (
        (dict(count=0), "count"),
        (dict(methods=("nope",)), "unknown method"),
        (dict(batch=0), "batch"),
        (dict(options=(("jitter", 1.0),)), "jitter"),
    ):
        spec = DatasetSpec(**{"scenario": "narrow_way", "count": 2, **kw})
        with pytest.raises(DatasetError, match=msg):
            spec.validate()
    SPEC.validate()  # a valid spec passes
    auto = DatasetSpec("narrow_way", count=2, batch=np.int64(4), engine="auto")  # resolved
    auto.validate()
    assert auto.engine == "loop" and auto.definition()["engine"] == "loop"  # on CPU
    json.dumps(SPEC.definition(), allow_nan=False)  # and its definition is strict JSON


def test_episode_row_of_a_hand_made_run():
    """The dataset row of a trajectory worked out by hand: two agents (r = 0.4 m) in a
    world with a post; agent 0 waits 0.3 s, then drives to its goal, passing 0.08 m from the post;
    agent 1 stands still far from its goal, then runs into agent 0's path."""
    from ipgsim.sim.loop import Episode
    from ipgsim.sim.outcome import OutcomeRules
    from ipgsim.storage.dataset import episode_record

    sc = scenario_from_dict(
        {
            "name": "hand",
            "world": {"boundary": [-10, -10, 10, 10], "circles": [{"center": [2, 2], "radius": 1}]},
            "time_limit": 1.0,
            "agents": [
                {"start": [0, 0, 0, 0], "goal": [2, 0, 0, 0], "planner": "ignore"},
                {"start": [5, 5, 0, 0], "goal": [-5, 5, 0, 0], "planner": "ignore"},
            ],
        }
    )
    K = 6
    x = np.zeros((K + 1, 2, 4))
    # agent 0: still for steps 1-3 (stuck: slow, 2 m from its goal), then (1, 0), (1.7, 0.55)
    # (0.63 m from the goal: not yet arrived; 1.48 m from the post's centre, a 0.08 m gap)
    # and (2, 0): arrived at step 6
    x[:, 0, 0] = [0, 0, 0, 0, 1.0, 1.7, 2.0]
    x[:, 0, 1] = [0, 0, 0, 0, 0, 0.55, 0]
    x[:, 0, 3] = [0, 0, 0, 0, 5.0, 7.0, 3.0]
    # agent 1: still (stuck) for all 6 steps, 10 m from its goal, then at step 6 it stands
    # 0.5 m from agent 0: bodies overlap by 0.3 m > 0.15 m (a collision)
    x[:, 1, :2] = [5, 5]
    x[6, 1, :2] = [2.5, 0.0]
    z = np.zeros((K, 2))
    # solver figures, each distinct: iterations 1..12 (mean 6.5, max 12); 9 of 12 rows
    # converged; violations up to 0.25; agent 0 fell back at steps 1 and 4, agent 1 at step 4
    # (two steps with a fallback); one fault (agent 1, step 2)
    fallback = np.zeros((K, 2), bool)
    fallback[[1, 4, 4], [0, 0, 1]] = True
    faults = np.zeros((K, 2), bool)
    faults[2, 1] = True
    converged = np.ones((K, 2), bool)
    converged[[0, 3, 5], [1, 0, 1]] = False
    violation = np.zeros((K, 2))
    violation[3] = [0.25, -0.5]
    ep = Episode(
        scenario=sc,
        states=x,
        controls=np.zeros((K, 2, 2)),
        plans=None,
        predictions=None,
        visible=np.ones((K, 2, 2), bool),
        iterations=np.arange(1, 2 * K + 1).reshape(K, 2).astype(float),
        converged=converged,
        violation=violation,
        cost=z,
        fallback=fallback,
        solve_ms=z,
        rules=OutcomeRules(),
        faults=faults,
    )
    spec = DatasetSpec("narrow_way", 1)
    row = episode_record(ep, spec, 0, "ignore")
    assert row["status"] == "collision" and row["collision_time"] == pytest.approx(0.6)
    assert row["collision_kind"] == "agents" and row["collisions"] == 1
    assert row["time_to_goal"] == [pytest.approx(0.6), None] and row["arrived"] == 1
    assert row["time_to_goal_mean"] == pytest.approx(0.6) and row["time_to_goal_max"] is None
    # where each agent ended: agent 0 at its goal (2, 0), agent 1 at (2.5, 0), its goal (-5, 5)
    assert row["goal_distance_end"] == pytest.approx([0.0, math.hypot(7.5, 5.0)])
    # stuck: agent 0 for steps 1-3 (0.3 s); agent 1 for all 6 steps (0.6 s), the most
    assert row["stuck_time"] == pytest.approx(0.6)
    assert row["min_distance"] == pytest.approx(0.5 - 0.8)
    assert row["min_obstacle_distance"] == pytest.approx(math.hypot(0.3, 1.45) - 1.0 - 0.4)
    lengths = [1.0 + math.hypot(0.7, 0.55) + math.hypot(0.3, 0.55), math.hypot(2.5, 5.0)]
    assert row["path_length"] == pytest.approx(lengths)
    assert row["path_length_total"] == pytest.approx(sum(lengths))
    # the run ends at the collision (step 6), before the 1.0 s limit
    assert row["end_time"] == pytest.approx(0.6) and row["completion_time"] is None
    assert row["n_steps"] == K and row["time_limit"] == 1.0
    assert row["solver_iterations_mean"] == pytest.approx(6.5)
    assert row["solver_iterations_max"] == 12
    assert row["converged_fraction"] == pytest.approx(9 / 12)
    assert row["fallback_steps"] == 2 and row["faults"] == 1
    assert row["violation_max"] == pytest.approx(0.25)
    assert row["safety"] == [a.safety for a in sc.params] and row["n_agents"] == 2


def test_resume_with_another_count_leaves_no_stale_shard(tmp_path):
    """Batches of 2: 3 cases are shards [0, 1] and [2]; resumed to 4 cases, [2] becomes
    [2, 3] and the old shard [2] must go, or reading the folder counts case 2 twice."""
    spec = dataclasses.replace(SPEC, count=3, batch=2)
    out = tmp_path / "grow"
    generate(spec, out)
    old = {e["name"] for e in read_manifest(out)["shards"]}
    m = generate(dataclasses.replace(spec, count=4), out, resume=True)
    names = {e["name"] for e in m["shards"]}
    assert len(old - names) == 1 and len(names - old) == 1
    files = sorted(p.name for p in out.glob("*.parquet"))
    assert files == sorted(e[k]["file"] for e in m["shards"] for k in ("episodes", "trajectories"))
    eps = pq.read_table(sorted(out.glob("episodes-*.parquet"))).column("case_id").to_pylist()
    assert sorted(eps) == [0, 1, 2, 3]
    m = generate(dataclasses.replace(spec, count=2), out, resume=True)  # and back down
    assert len(list(out.glob("episodes-*.parquet"))) == len(m["shards"]) == 1
    # a shard written but not yet listed when the run was cut off, now out of the plan
    m = generate(spec, out, resume=True)  # [0, 1] and [2] again
    from ipgsim.storage.dataset import MANIFEST

    m["shards"] = m["shards"][:1]
    (out / MANIFEST).write_text(json.dumps(m))
    m = generate(dataclasses.replace(spec, count=4), out, resume=True)
    eps = pq.read_table(sorted(out.glob("episodes-*.parquet"))).column("case_id").to_pylist()
    assert sorted(eps) == [0, 1, 2, 3] and len(list(out.glob("*.parquet"))) == 4


def test_force_replaces_a_dataset_whose_manifest_is_unreadable(reference, tmp_path):
    import shutil

    from ipgsim.storage.dataset import MANIFEST

    for content in ("{truncated", "[]"):
        out = tmp_path / f"bad{len(content)}"
        shutil.copytree(reference, out)
        (out / MANIFEST).write_text(content)
        for resume in (False, True):
            with pytest.raises(DatasetError, match="cannot be read .*; use --force"):
                generate(SPEC, out, resume=resume)
        stray = out / "episodes-stray.parquet"
        stray.write_bytes(b"x")
        small = dataclasses.replace(SPEC, count=1)
        m = generate(small, out, force=True)
        assert m["complete"] and len(m["shards"]) == 1 and not stray.exists()
        assert len(list(out.glob("*.parquet"))) == 2


def test_a_folder_where_the_dataset_writes_a_file_is_refused_before_any_work(reference, tmp_path):
    """A folder named like the manifest or a planned shard is found by the first check, with
    --resume and --force too (not as an OS error once the shards before it are computed);
    a folder named like a shard outside the plan is left alone by --force."""
    import shutil

    from ipgsim.storage.dataset import MANIFEST, check_out

    first = SPEC.shards()[1].files["trajectories"]
    for name in (MANIFEST, first):
        out = tmp_path / f"blocked-{name}"
        shutil.copytree(reference, out)
        (out / name).unlink()
        (out / name).mkdir()
        for kw in ({}, {"resume": True}, {"force": True}):
            with pytest.raises(DatasetError, match=rf"{re.escape(name)} is a folder .*move it"):
                check_out(SPEC, out, **kw)
    out = tmp_path / "stray-folder"
    shutil.copytree(reference, out)
    (out / "episodes-mine.parquet").mkdir()
    m = generate(dataclasses.replace(SPEC, count=1), out, force=True)
    assert m["complete"] and (out / "episodes-mine.parquet").is_dir()


def test_a_dataset_of_an_older_sampler_is_not_resumed_with_the_new_one(tmp_path):
    """Manifests from before family versions were recorded hold version-1 cases: the
    narrow-way sampler is at version 2 (the same seed gives other cases), so such a dataset
    is refused for resume; a family still at version 1 resumes."""
    from ipgsim.storage.dataset import MANIFEST, check_out

    for scenario, refused in (("narrow_way", True), ("t_intersection", False)):
        spec = dataclasses.replace(SPEC, scenario=scenario)
        out = tmp_path / scenario
        out.mkdir()
        definition = spec.definition()
        assert definition["family_version"] == (2 if refused else 1)
        del definition["family_version"]
        (out / MANIFEST).write_text(json.dumps({"definition": definition, "shards": []}))
        if refused:
            with pytest.raises(DatasetError, match=r"dataset \(family_version: 1 in the data"):
                check_out(spec, out, resume=True)
        else:
            assert check_out(spec, out, resume=True)["shards"] == []


def test_resume_refuses_a_family_option_left_off_and_resume_with_force(tmp_path):
    """A dataset of 3-agent circle swaps resumed without --agents would mix in 8-agent
    swaps (the family's default): refused, naming the option; so is --resume with --force,
    which would delete the shards the resume was meant to keep."""
    from ipgsim.storage.dataset import MANIFEST, check_out

    spec = DatasetSpec("circle_swap", count=2, options=(("agents", 3),))
    out = tmp_path / "cs"
    out.mkdir()
    (out / MANIFEST).write_text(json.dumps({"definition": spec.definition(), "shards": []}))
    assert check_out(spec, out, resume=True)["shards"] == []
    plain = DatasetSpec("circle_swap", count=2)
    with pytest.raises(DatasetError, match=r"\(options\.agents: 3 in the dataset, not set now\)"):
        check_out(plain, out, resume=True)
    with pytest.raises(DatasetError, match="--resume keeps .* and --force deletes them"):
        check_out(spec, out, resume=True, force=True)


def test_the_scenario_method_keeps_each_agents_own_planner(tmp_path):
    """``methods=("scenario", "ipg")`` on ``hetero_vanilla`` (an IPG and a vanilla agent):
    the ``scenario`` shards keep that mix, agent by agent, in the trajectories' planner column
    and in each episode's scenario file; the ``ipg`` shards drive both agents with IPG."""
    import yaml

    spec = DatasetSpec(
        "hetero_vanilla", count=2, seed=0, methods=("scenario", "ipg"), batch=2, time_limit=0.3
    )
    generate(spec, tmp_path / "ds")
    episodes, trajectories = load_dataset(tmp_path / "ds")
    for method, want in (("scenario", ["ipg", "vanilla"]), ("ipg", ["ipg", "ipg"])):
        t = trajectories.filter(pc.equal(trajectories["method"], method)).to_pylist()
        per_agent = {(r["scenario"], r["agent"]): r["planner"] for r in t}
        assert len(per_agent) == 4
        assert [per_agent[(name, a)] for name, a in sorted(per_agent)] == want * 2
        rows = episodes.filter(pc.equal(episodes["method"], method)).to_pylist()
        assert len(rows) == 2
        for r in rows:
            sc = yaml.safe_load(r["scenario_yaml"])
            assert [a["planner"] for a in sc["agents"]] == want
    with pytest.raises(DatasetError, match="unknown method 'mix'; valid: .*, scenario"):
        DatasetSpec("hetero_vanilla", count=1, methods=("mix",)).validate()


def test_a_dataset_of_a_scenario_file(tmp_path, monkeypatch, capsys):
    """``generate FILE.yaml``: jittered copies of the file's scenario, its text kept in the
    definition. A copy of the built-in ``hetero_vanilla`` gives the built-in's own dataset
    shard for shard, from Python and from the command line; a resume with an edited file is
    refused, and a file that is not a valid scenario is refused in one line."""
    import shutil

    from ipgsim import cli
    from ipgsim.scenarios.schema import builtin_path

    mine = tmp_path / "mine.yaml"
    shutil.copy(builtin_path("hetero_vanilla"), mine)
    kw = dict(count=2, seed=1, methods=("scenario",), batch=1, time_limit=0.3)
    spec = DatasetSpec.from_file(mine, options=(("jitter", 0.1),), **kw)
    assert spec.scenario == "hetero_vanilla" and spec.base == mine.read_text()
    ref = DatasetSpec("hetero_vanilla", options=(("jitter", 0.1),), **kw)
    generate(spec, tmp_path / "file")
    generate(ref, tmp_path / "builtin")
    assert _shas(tmp_path / "file") == _shas(tmp_path / "builtin")
    assert read_manifest(tmp_path / "file")["definition"]["base"] == mine.read_text()
    # the CLI, and a resume that needs no file but refuses another one
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    monkeypatch.chdir(tmp_path)

    def gen(*args):
        argv = ["ipgsim", "generate", *args, "--count", "2", "--seed", "1", "--batch", "1"]
        argv += ["--methods", "scenario", "--time-limit", "0.3", "--jitter", "0.1"]
        monkeypatch.setattr(sys, "argv", argv)
        with pytest.raises(SystemExit) as e:
            cli.main()
            sys.exit(0)
        return e.value.code, capsys.readouterr().err

    code, err = gen("mine.yaml", "--out", "cli", "--resume")
    assert code == 0, err
    assert _shas(tmp_path / "cli") == _shas(tmp_path / "builtin")
    mine.write_text(mine.read_text().replace("safety: 1.1", "safety: 1.2"))
    code, err = gen("mine.yaml", "--out", "cli", "--resume")
    assert code == 2 and "base: the scenario file is not the one the dataset was drawn" in err
    mine.write_text("name: broken\nagents: []\n")
    code, err = gen("mine.yaml", "--out", "other")
    # as run says it: the first problem, how many more, and what lists them
    assert code == 2 and err.startswith("error: mine.yaml: world: required, but missing (and 1")
    assert "'ipgsim validate mine.yaml' lists them all" in err
    assert err.count("\n") == 1  # one line
    assert not (tmp_path / "other").exists()


def test_a_family_name_wins_over_a_file_of_that_name(tmp_path, monkeypatch):
    from ipgsim.storage.dataset import spec_from_options

    monkeypatch.chdir(tmp_path)
    (tmp_path / "narrow_way").write_text("my notes, not a scenario\n")
    spec = spec_from_options("narrow_way", 1, 0, "ipg", 1)
    assert spec.base is None and spec.scenario == "narrow_way"


def test_a_datasets_episode_loads_back_as_the_run_that_made_it(tmp_path, monkeypatch, capsys):
    """``load_episode`` gives the run the dataset recorded: its states and controls bit for
    bit, the visibility the closed loop computed (recomputed from the states), the outcome
    the episode table records; it reads the episode by case id or case name. ``ipgsim plot
    DATASET --episode`` draws it, legend without the plans a dataset does not record; wrong
    picks are one line, exit 2, and leave no file."""
    from ipgsim import cli, viz
    from ipgsim.sim.loop import run
    from ipgsim.storage.dataset import load_episode

    spec = DatasetSpec(
        "narrow_way", count=3, seed=2, methods=("ipg", "ignore"), batch=2, time_limit=1.5
    )
    out = tmp_path / "ds"
    generate(spec, out)
    episodes, _ = load_dataset(out)
    for k, method in ((2, "ignore"), (1, "ipg")):  # the second shard's case, the first's
        ep = load_episode(out, k, method)
        direct = run(spec.case(k).with_method(method), dataclasses.replace(spec.sim, max_time=None))
        assert np.array_equal(ep.states, direct.states)
        assert np.array_equal(ep.controls, direct.controls)
        assert np.array_equal(ep.visible, direct.visible)
        assert ep.plans is None and ep.predictions is None and (ep.iterations == -1).all()
        row = next(r for r in episodes.to_pylist() if r["case_id"] == k and r["method"] == method)
        assert ep.outcome().status == row["status"] == ep.info["status"]
        assert list(ep.scenario.planners) == [method] * 2 and ep.info["case_id"] == k
        by_name = load_episode(out, f"narrow_way_s2_{k:04d}", method)
        assert np.array_equal(by_name.states, ep.states)
    assert not direct.visible.all()  # the check above compared some unseen agent too
    labels = [h.get_label() for h in viz.legend_handles(ep)]
    assert "past path" in labels and not any("plan" in x or "prediction" in x for x in labels)
    for args, says in [
        ((out, 1), "holds the methods ipg, ignore; name one"),
        ((out, 3, "ipg"), "no episode 3 of ipg in"),
        ((out, "narrow_way_s9_0001", "ipg"), "no episode 'narrow_way_s9_0001' in"),
        ((out, 0, "brake"), "holds no method 'brake'"),
        ((tmp_path, 0, "ipg"), "no manifest.json; not a dataset folder"),
        ((out, "\u00b2", "ipg"), "no episode '\u00b2' in"),  # a digit to str.isdigit only
        ((out, True, "ipg"), "an episode is a case id or name, not True"),
    ]:
        with pytest.raises(DatasetError, match=re.escape(says)):
            load_episode(*args)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("IPGSIM_CACHE", "")
    monkeypatch.setattr(cli.entry, "_exit_now", sys.exit)

    def plot(*args: str) -> tuple[int, str]:
        monkeypatch.setattr(sys, "argv", ["ipgsim", "plot", *args])
        with pytest.raises(SystemExit) as e:
            cli.main()
            sys.exit(0)
        return e.value.code, capsys.readouterr().err

    code, err = plot("ds", "--episode", "2", "--method", "ignore", "--agent", "1")
    assert code == 0, err
    assert (tmp_path / "narrow_way_s2_0002-ignore.png").stat().st_size > 10_000
    for args, says in [
        (["ds"], "error: ds is a dataset; pick an episode with --episode"),
        (["ds", "--episode", "x", "--method", "ipg"], "error: no episode 'x' in ds"),
        (["ds", "--episode", "1"], "error: ds holds the methods ipg, ignore; name one"),
        (["nothing", "--episode", "1"], "error: nothing: no such folder"),
        ([".", "--episode", "1"], "error: --episode picks from a dataset; . is not a dataset"),
    ]:
        code, err = plot(*args)
        assert code == 2 and err.startswith(says) and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["narrow_way_s2_0002-ignore.png"]
    # a manifest whose shards lack their fields is refused in one line, not a KeyError
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    m = json.loads((out / "manifest.json").read_text())
    for e in m["shards"]:
        del e["episodes"]
    (damaged / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="manifest.json is damaged .its shards lack 'episodes'"):
        load_episode(damaged, 0, "ipg")
    # a damaged shard is refused, not drawn
    shard = sorted(out.glob("trajectories-*ignore*"))[0]
    shard.write_bytes(shard.read_bytes()[:-10])
    with pytest.raises(DatasetError, match="is missing or corrupt"):
        load_episode(out, 0, "ignore")
