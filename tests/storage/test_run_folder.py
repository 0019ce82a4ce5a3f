"""Trajectory data (ipgsim.storage.run_folder): file formats, exact round trips, atomic writes,
and a short
smoke test of ``ipgsim run``.

Everything but the last test works on a small synthetic :class:`Episode` built by hand (no
simulator, no JAX compilation).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ipgsim.scenarios import schema
from ipgsim.sim.loop import Episode
from ipgsim.storage import run_folder
from support import HORIZON, N_STEPS, synthetic_episode


def _bits_equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_trajectory_columns_and_dtypes(tmp_path: Path) -> None:
    ep = synthetic_episode()
    p = run_folder.write_trajectories(ep, tmp_path / "t.parquet", method="mix", seed=7)
    table = pq.read_table(p)
    assert table.schema.equals(run_folder.TRAJECTORY_SCHEMA)
    assert table.column_names == [
        "scenario", "method", "seed", "step", "t", "agent", "planner",
        "x", "y", "theta", "v", "accel", "yaw_rate",
    ]  # fmt: skip
    assert table.schema.field("seed").type == pa.int64()
    assert table.schema.field("step").type == pa.int32()
    assert table.schema.field("agent").type == pa.int32()
    assert table.schema.field("x").type == pa.float64()
    assert table.num_rows == (N_STEPS + 1) * 2
    d = table.to_pydict()
    assert set(d["scenario"]) == {"synthetic"} and set(d["method"]) == {"mix"}
    assert set(d["seed"]) == {7}
    assert d["planner"][:2] == ["ipg", "vanilla"]
    step = np.array(d["step"])
    assert np.allclose(np.array(d["t"]), step * 0.1)
    last = step == N_STEPS
    assert np.isnan(np.array(d["accel"])[last]).all()
    assert np.isnan(np.array(d["yaw_rate"])[last]).all()
    assert np.isfinite(np.array(d["accel"])[~last]).all()
    # rows ordered by step then agent; values are the states and the applied controls
    k, i = 4, 1
    row = k * 2 + i
    assert d["step"][row] == k and d["agent"][row] == i
    assert d["x"][row] == ep.states[k, i, 0] and d["v"][row] == ep.states[k, i, 3]
    assert d["accel"][row] == ep.controls[k, i, 0]


def test_seed_is_null_when_not_given(tmp_path: Path) -> None:
    p = run_folder.write_trajectories(synthetic_episode(), tmp_path / "t.parquet")
    table = pq.read_table(p)
    assert table.column("seed").null_count == table.num_rows
    assert set(table.column("method").to_pylist()) == {"ipg+vanilla"}


def test_load_run_round_trips_exactly(tmp_path: Path) -> None:
    ep = synthetic_episode()
    ep.info["note"] = "hello"
    files = run_folder.write_run(ep, tmp_path / "run", method="ipg+vanilla", seed=3)
    assert {p.name for p in files.values()} == {
        "trajectories.parquet", "plans.npz", "eth_ucy.txt", "scenario.yaml", "summary.json",
    }  # fmt: skip
    back = run_folder.load_run(tmp_path / "run")
    for f in dataclasses.fields(Episode):
        a, b = getattr(ep, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            assert _bits_equal(a, b), f.name
    assert back.scenario == ep.scenario
    assert back.rules == ep.rules
    assert back.wall_s == ep.wall_s
    assert back.info["method"] == "ipg+vanilla" and back.info["seed"] == 3
    assert back.info["note"] == "hello"
    assert back.outcome() == ep.outcome()
    # a second write of the loaded run gives the same bytes
    run_folder.write_run(back, tmp_path / "again")
    for name in ("trajectories.parquet", "eth_ucy.txt", "scenario.yaml"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "again" / name).read_bytes()


def _damage(run: Path, how: str) -> None:
    traj = run / "trajectories.parquet"
    table = pq.read_table(traj)
    if how == "last row":
        pq.write_table(table.slice(0, table.num_rows - 1), traj)
    elif how == "last step":
        last = max(table.column("step").to_pylist())
        keep = pa.array([k < last for k in table.column("step").to_pylist()])
        pq.write_table(table.filter(keep), traj)
    elif how == "duplicated row":
        pq.write_table(
            pa.concat_tables([table.slice(0, table.num_rows - 1), table.slice(0, 1)]), traj
        )
    elif how == "truncated parquet":
        traj.write_bytes(traj.read_bytes()[:200])
    elif how == "no summary":
        (run / "summary.json").unlink()
    elif how == "bad json":
        (run / "summary.json").write_text("{")
    elif how == "short plans":
        with np.load(run / "plans.npz") as z:
            arrays = {k: z[k][:-1] if k == "plans" else z[k] for k in z.files}
        np.savez(run / "plans.npz", **arrays)


@pytest.mark.parametrize(
    "how, says",
    [
        ("last row", "rows, not one per agent and step"),
        ("last step", "rows, not one per agent and step"),
        ("duplicated row", "rows, not one per agent and step"),
        ("truncated parquet", "trajectories.parquet cannot be read"),
        ("no summary", "no summary.json"),
        ("bad json", "summary.json cannot be read"),
        ("short plans", "plans.npz holds plans of shape"),
    ],
)
def test_load_run_refuses_a_damaged_folder(tmp_path: Path, how: str, says: str) -> None:
    """A run folder whose files are damaged or disagree is refused in one line naming the
    folder and the file, never read back as a shorter or NaN-filled run."""
    run = tmp_path / "run"
    run_folder.write_run(synthetic_episode(), run, method="ipg")
    _damage(run, how)
    with pytest.raises(run_folder.RunFolderError) as e:
        run_folder.load_run(run)
    msg = str(e.value)
    assert says in msg and str(run) in msg and "\n" not in msg, msg


def test_load_run_refuses_what_is_not_a_run_folder(tmp_path: Path) -> None:
    with pytest.raises(run_folder.RunFolderError, match="no such run folder"):
        run_folder.load_run(tmp_path / "missing")
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(run_folder.RunFolderError, match="f.txt is a file, not a run folder"):
        run_folder.load_run(tmp_path / "f.txt")
    with pytest.raises(run_folder.RunFolderError, match="no summary.json"):
        run_folder.load_run(tmp_path)


def test_plans_npz_documented_arrays(tmp_path: Path) -> None:
    ep = synthetic_episode()
    run_folder.write_plans(ep, tmp_path / "plans.npz")
    with np.load(tmp_path / "plans.npz", allow_pickle=False) as z:
        assert z["plans"].shape == (N_STEPS, 2, HORIZON + 1, 4)
        assert z["predictions"].shape == (N_STEPS, 2, 2, HORIZON + 1, 4)
        assert z["visible"].dtype == bool and z["visible"].shape == (N_STEPS, 2, 2)
        assert z["iterations"].dtype == np.int32
        for name in run_folder.STAT_ARRAYS:
            assert z[name].shape == (N_STEPS, 2)
        assert np.isnan(z["predictions"][4, 1, 0]).all()


def test_round_trip_without_plans(tmp_path: Path) -> None:
    ep = synthetic_episode(record_plans=False)
    run_folder.write_run(ep, tmp_path)
    back = run_folder.load_run(tmp_path)
    assert back.plans is None and back.predictions is None
    assert _bits_equal(back.states, ep.states)


def test_eth_ucy_parses_back_to_states(tmp_path: Path) -> None:
    ep = synthetic_episode()
    p = run_folder.write_eth_ucy(ep, tmp_path / "eth.txt")
    lines = p.read_text().splitlines()
    assert len(lines) == (N_STEPS + 1) * 2
    assert all(len(line.split("\t")) == 4 for line in lines)
    a = np.loadtxt(p)
    assert a.shape == ((N_STEPS + 1) * 2, 4)
    frame, track = a[:, 0].astype(int), a[:, 1].astype(int)
    assert (frame == np.repeat(np.arange(N_STEPS + 1), 2)).all()
    assert (track == np.tile([0, 1], N_STEPS + 1)).all()
    assert np.array_equal(a[:, 2:].reshape(N_STEPS + 1, 2, 2), ep.states[..., :2])
    assert np.array_equal(run_folder.read_eth_ucy(p), ep.states[..., :2])


def test_summary_contents(tmp_path: Path) -> None:
    ep = synthetic_episode()
    p = run_folder.write_summary(ep, tmp_path / "summary.json", seed=5)
    text = p.read_text()
    s = json.loads(text)
    assert "NaN" not in text and "Infinity" not in text  # strict JSON
    o = ep.outcome()
    assert s["outcome"]["status"] == o.status
    assert s["outcome"]["time_limit"] == 1.2
    assert [a["arrival_time"] for a in s["agents"]] == list(o.arrival_times)
    # per-agent figures against plain numpy on the episode's arrays (the agent's own column)
    radii = np.array([a.radius for a in ep.scenario.params])
    d = np.linalg.norm(ep.states[:, 0, :2] - ep.states[:, 1, :2], axis=1).min() - radii.sum()
    for i, a in enumerate(s["agents"]):
        steps = np.linalg.norm(np.diff(ep.states[:, i, :2], axis=0), axis=1)
        assert a["path_length"] == pytest.approx(steps.sum(), rel=1e-12)
        assert a["min_clearance_agents"] == pytest.approx(d, rel=1e-12)
        it = ep.iterations[:, i].astype(float)
        assert a["solver"]["iterations"]["mean"] == pytest.approx(it.mean())
        assert a["solver"]["iterations"]["max"] == it.max()
        assert a["solver"]["fallback_steps"] == int(ep.fallback[:, i].sum())
        assert a["solver"]["solve_ms"]["p95"] == pytest.approx(np.percentile(ep.solve_ms[:, i], 95))
    assert s["solver"]["iterations"]["mean"] == pytest.approx(ep.iterations.mean())
    assert s["solver"]["fallback_steps"] == int(ep.fallback.sum())
    assert s["run"]["seed"] == 5 and s["run"]["n_steps"] == N_STEPS
    assert s["run"]["rules"]["success_tol"] == 1.0


def test_atomic_writes_leave_nothing_behind_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "x.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), run_folder.atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]
    run_folder.write_run(synthetic_episode(), tmp_path / "run")
    assert not [p for p in (tmp_path / "run").iterdir() if p.name.startswith(".")]


def test_cli_bad_input_is_one_line_exit_2(tmp_path, monkeypatch, capsys) -> None:
    from ipgsim import cli

    monkeypatch.setattr(cli.common, "setup", lambda: None)
    monkeypatch.chdir(tmp_path)
    cases = [
        ["run", "no_such_scenario"],
        ["run", "narrow_way", "--method", "nope"],
        ["run", "narrow_way", "--time-limit", "0"],
        ["sweep", "narrow_way", "--values", "10,abc"],
        ["sweep", "narrow_way", "--param", "R"],
        ["sweep", "narrow_way", "--agent", "7"],
    ]
    for args in cases:
        monkeypatch.setattr(sys, "argv", ["ipgsim", *args, "--out", str(tmp_path / "out")])
        with pytest.raises(SystemExit) as e:
            cli.main()
        assert e.value.code == 2, args
        errtext = capsys.readouterr().err
        assert errtext.startswith("error: "), errtext
        assert "Traceback" not in errtext
    assert list(tmp_path.iterdir()) == []


def test_cli_run_smoke(tmp_path, monkeypatch, capsys) -> None:
    """``ipgsim run`` on a YAML file (the narrow way cut to 0.5 s: the shapes of the published
    cases, which the closed-loop tests compile already): every file is written and reads
    back."""
    import dataclasses

    import imageio.v3 as iio
    import yaml

    from ipgsim import cli
    from ipgsim.scenarios.schema import load_scenario

    sc = dataclasses.replace(load_scenario("narrow_way"), name="tiny", time_limit=0.5)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(schema.scenario_to_dict(sc)))
    out = tmp_path / "out"
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    monkeypatch.setattr(sys, "argv", ["ipgsim", "run", str(path), "--seed", "4", "--out", str(out)])
    cli.main()
    names = {p.name for p in out.iterdir()}
    assert names == {
        "trajectories.parquet", "plans.npz", "eth_ucy.txt", "scenario.yaml", "summary.json",
        "snapshot.png", "animation.gif", "animation.mp4", ".ipgsim-run",
    }  # fmt: skip
    assert names == set(cli.RUN_FILES)  # what --force replaces is what a run writes
    ep = run_folder.load_run(out)
    assert ep.info["seed"] == 4 and ep.info["method"] == "ipg"
    assert ep.n_steps == 5
    assert ep.scenario == sc
    assert iio.imread(out / "animation.gif", index=None).shape[0] == ep.n_steps + 1
    assert "tiny" in capsys.readouterr().out


def test_cli_sweep_varies_the_named_parameter_of_the_named_agent(tmp_path, monkeypatch, capsys):
    """``ipgsim sweep`` of agent 1's ``s`` over two values: each value's recorded scenario has
    exactly that change (agent 0 and every other field as in the built-in), and the runs
    differ; --force then replaces the sweep, dropping a value no longer swept."""
    import json

    from ipgsim import cli
    from ipgsim.scenarios.schema import load_scenario

    base = load_scenario("narrow_way")
    out = tmp_path / "sw"
    monkeypatch.setattr(cli.common, "setup", lambda: None)

    def sweep(values, *extra):
        argv = ["ipgsim", "sweep", "narrow_way", "--param", "s"]
        argv += ["--values", values] if values else []
        argv += ["--agent", "1", "--time-limit", "0.5", "--out", str(out), *extra]
        monkeypatch.setattr(sys, "argv", argv)
        cli.main()

    sweep("0.8,2.0")
    runs = json.loads((out / "sweep.json").read_text())
    assert [r["value"] for r in runs["runs"]] == [0.8, 2.0] and runs["agent"] == 1
    eps = {}
    for v in (0.8, 2.0):
        ep = run_folder.load_run(out / f"s={v:g}")
        want = dataclasses.replace(
            base.agents[1], params=dataclasses.replace(base.agents[1].params, safety=v)
        )
        assert ep.scenario == dataclasses.replace(
            base, agents=(base.agents[0], want), time_limit=0.5
        )
        eps[v] = ep
    assert not np.array_equal(eps[0.8].states, eps[2.0].states)  # s changes the interaction
    sweep("0.8", "--force")
    assert sorted(p.name for p in out.iterdir()) == ["s=0.8", "sweep.json", "sweep.png"]
    assert "s = 0.8" in capsys.readouterr().out
    sweep(None, "--force", "--no-data")  # s's own default values, in metres
    runs = json.loads((out / "sweep.json").read_text())
    assert [r["value"] for r in runs["runs"]] == [0.8, 1.6, 2.4]


@pytest.mark.parametrize(
    ("param", "values", "want"),
    [
        # Q is a factor on the agent's own Q; D replaces the agent's D
        ("Q", "0.5,2", lambda p, v: dataclasses.replace(p, Q=tuple(v * q for q in p.Q))),
        ("D", "10,160", lambda p, v: dataclasses.replace(p, D=v)),
    ],
)
def test_cli_sweep_of_q_and_d(tmp_path, monkeypatch, param, values, want):
    """``--param Q`` scales agent 0's Q by each value, ``--param D`` sets its D to it: each
    recorded scenario has exactly that change and nothing else."""
    import json

    from ipgsim import cli
    from ipgsim.scenarios.schema import load_scenario

    base = load_scenario("narrow_way")
    out = tmp_path / param
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    argv = ["ipgsim", "sweep", "narrow_way", "--param", param, "--values", values]
    monkeypatch.setattr(sys, "argv", [*argv, "--time-limit", "0.3", "--out", str(out)])
    cli.main()
    runs = json.loads((out / "sweep.json").read_text())
    vals = [float(v) for v in values.split(",")]
    assert [r["value"] for r in runs["runs"]] == vals and runs["agent"] == 0
    for v in vals:
        ep = run_folder.load_run(out / f"{param}={v:g}")
        a0 = base.agents[0]
        changed = dataclasses.replace(a0, params=want(a0.params, v))
        assert ep.scenario == dataclasses.replace(
            base, agents=(changed, *base.agents[1:]), time_limit=0.3
        )


def test_cli_neighbors_sets_the_size_of_each_egos_game(tmp_path, monkeypatch, capsys) -> None:
    """``ipgsim run --neighbors 1`` on the 3-agent open area (every agent sees both others
    there at the start): each IPG ego predicts exactly one other agent, the nearest, and the
    run records the setting; the option's default is the library's."""
    import inspect

    import numpy as np

    from ipgsim import cli
    from ipgsim.planning.planners import PlannerConfig

    for command in (cli.run_cmd, cli.generate):
        params = inspect.signature(command).parameters
        assert params["neighbors"].default == str(PlannerConfig().max_neighbors)
        assert params["row_solves"].default == PlannerConfig().row_solves
    assert cli.common.planner_config("vmap", "2", "all") == PlannerConfig(
        row_solves="vmap", max_obstacle_agents=2, max_neighbors=None
    )
    out = tmp_path / "out"
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    argv = ["ipgsim", "run", "open_area", "--neighbors", "1", "--time-limit", "0.3"]
    monkeypatch.setattr(sys, "argv", [*argv, "--no-animation", "--out", str(out)])
    cli.main()
    ep = run_folder.load_run(out)
    assert ep.info["planner"] == {"neighbors": 1, "obstacle_agents": 0, "row_solves": "auto"}
    predicted = np.isfinite(ep.predictions[..., 0]).all(axis=-1)  # (K, N, N)
    assert (ep.visible[0] | np.eye(3, dtype=bool)).all()  # the limit binds at the start
    assert (predicted.sum(-1) == 1).all()
    p = ep.states[0, :, :2]
    for ego in range(3):
        d = np.linalg.norm(p - p[ego], axis=1)
        d[ego] = np.inf
        assert predicted[0, ego, np.argmin(d)]


def test_a_policys_agents_are_labelled_last_in_the_scenarios_order():
    """One experiment, one label: whichever agents are yours, the planners that still drive
    someone come in the scenario's order (its method label), then ``external``."""
    from types import SimpleNamespace

    from ipgsim.storage.run_folder import _drivers_label

    def label(planners, yours):
        sc = SimpleNamespace(planners=planners, n_agents=len(planners))
        return _drivers_label(
            SimpleNamespace(
                scenario=sc, planner_of=lambda i: "external" if i in yours else planners[i]
            )
        )

    three = ("ignore", "brake", "ignore")
    assert label(three, {0}) == label(three, {2}) == "ignore+brake+external"
    assert label(three, {1}) == "ignore+external" and label(three, set()) == "ignore+brake"
    assert label(("ipg", "vanilla"), {0}) == "vanilla+external"


def test_cli_scenarios_lists_every_shipped_file_with_its_agent_count(monkeypatch, capsys):
    """``ipgsim scenarios``: one line per YAML file shipped in the package (counted from
    the folder here, not from ``builtin_names``), each with its description and the number
    of agents its file lists."""
    from pathlib import Path

    import yaml

    import ipgsim
    from ipgsim import cli

    folder = Path(ipgsim.__file__).parent / "data" / "scenarios"
    files = sorted(folder.glob("*.yaml"))
    assert len(files) >= 9
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    monkeypatch.setattr(sys, "argv", ["ipgsim", "scenarios"])
    cli.main()
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert len(lines) == len(files)
    for line, f in zip(lines, files, strict=True):
        doc = yaml.safe_load(f.read_text())
        assert line.startswith(f"{f.stem}: ")
        assert line.endswith(f"({len(doc['agents'])} agents)")
        if doc.get("description"):
            assert " ".join(doc["description"].split())[:30] in line


def test_summary_of_a_collision_with_a_post(tmp_path: Path) -> None:
    """At step 4 agent 0's centre is put 0.5 m from the post at (2, 1.6) of radius 0.3: its
    body (0.4 m) overlaps the post by 0.2 m, so the run is a collision with the obstacle at
    0.4 s, 0.2 m deep, and agent 0's smallest clearance to obstacles is -0.2 m (agent 1's,
    by hand from its straight path, stays positive). The solver figures are those of the
    episode's arrays."""
    ep = synthetic_episode()
    states = ep.states.copy()
    states[4, 0] = [2.0, 1.1, 0.0, 0.2]
    ep = dataclasses.replace(ep, states=states)
    s = json.loads(run_folder.write_summary(ep, tmp_path / "summary.json").read_text())
    o = s["outcome"]
    assert o["status"] == "collision" and o["reason"] is None
    assert o["collision"]["step"] == 4 and o["collision"]["time"] == pytest.approx(0.4)
    assert o["collision"]["kind"] == "obstacle" and o["collision"]["agents"] == [0]
    assert o["collision"]["depth"] == pytest.approx(0.2, abs=1e-12)
    a0, a1 = s["agents"]
    assert a0["min_clearance_obstacles"] == pytest.approx(-0.2, abs=1e-12)
    assert 0.0 < a1["min_clearance_obstacles"] < 1.0
    for i, a in enumerate(s["agents"]):
        assert a["solver"]["converged_fraction"] == pytest.approx(ep.converged[:, i].mean())
        assert a["solver"]["violation_max"] == pytest.approx(ep.violation[:, i].max())
    assert s["solver"]["violation_max"] == pytest.approx(ep.violation.max())


def test_cli_sweep_takes_runs_planner_options(tmp_path, monkeypatch, capsys):
    """``sweep`` takes ``run``'s planner options for every run and records them in each run's
    summary; a bad value is refused in one line before any run."""
    import json

    from ipgsim import cli

    monkeypatch.setattr(cli.common, "setup", lambda: None)
    out = tmp_path / "sw"
    argv = ["ipgsim", "sweep", "narrow_way", "--param", "s", "--values", "1.0,2.0"]
    argv += ["--time-limit", "0.3", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", [*argv, "--neighbors", "1", "--row-solves", "vmap"])
    cli.main()
    for v in ("1", "2"):
        s = json.loads((out / f"s={v}" / "summary.json").read_text())
        assert s["run"]["info"]["planner"] == {
            "neighbors": 1,
            "obstacle_agents": 0,
            "row_solves": "vmap",
        }
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", [*argv, "--force", "--row-solves", "loop"])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 2
    assert capsys.readouterr().err.startswith("error: --row-solves must be one of")


def test_a_scenario_built_from_numpy_values_is_the_literal_one(tmp_path):
    """NumPy numbers and arrays (a sampler's draws) in a scenario built in Python become
    plain Python numbers and tuples: the scenario equals and hashes like the one written
    with literals, and its run writes and reads back (YAML cannot hold NumPy scalars)."""
    from ipgsim.core.agents import AgentParams
    from ipgsim.core.world import Circle, World
    from ipgsim.scenarios.model import AgentSpec, Scenario

    def build(f, arr):
        return Scenario(
            name="np",
            world=World(arr([-5.0, -5, 5, 5]), circles=[Circle(arr([0.0, 2.5]), f(0.8))]),
            agents=[
                AgentSpec(AgentParams(goal=arr([3.5, 0, 0, 0])), start=arr([-3.5, 0.1, 0, 0])),
                AgentSpec(AgentParams(goal=(-3.5, 0, 3.0, 0)), (f(3.5), 0, 3.0, 0), "vanilla"),
            ],
            ts=f(0.1),
            horizon=np.int64(40) if f is np.float64 else 40,
            time_limit=f(0.3),
        )

    literal = build(float, tuple)
    sc = build(np.float64, np.array)
    assert sc == literal and hash(sc) == hash(literal)
    assert build(np.array, np.array) == literal  # 0-d arrays too
    assert type(sc.horizon) is int and type(sc.world.circles[0].radius) is float
    assert all(type(v) is float for a in sc.agents for v in a.start)
    from ipgsim.sim.loop import run

    ep = run(sc)
    run_folder.write_run(ep, tmp_path / "r")
    assert run_folder.load_run(tmp_path / "r").scenario == sc


def test_write_run_is_all_or_nothing(tmp_path, monkeypatch):
    """A failure while writing a run's files (here the summary, the last) leaves nothing: a
    folder the call made goes again, and a folder that was there keeps only what it had."""
    ep = synthetic_episode()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(run_folder, "write_summary", boom)
    with pytest.raises(RuntimeError):
        run_folder.write_run(ep, tmp_path / "new" / "run")
    assert not (tmp_path / "new").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(RuntimeError):
        run_folder.write_run(ep, mine)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    monkeypatch.undo()
    paths = run_folder.write_run(ep, mine)
    assert sorted(p.name for p in mine.iterdir()) == sorted(
        ["notes.txt", *(p.name for p in paths.values())]
    )


def test_write_run_refuses_a_bad_label_or_seed_before_writing(tmp_path):
    ep = synthetic_episode()
    for kw, err, message in (
        ({"seed": -1}, ValueError, "seed must be a whole number in 0..9223372036854775807"),
        ({"seed": 2**63}, ValueError, "seed must be a whole number"),
        ({"seed": 1.5}, ValueError, "seed must be a whole number"),
        ({"method": 5}, TypeError, "method must be text"),
    ):
        with pytest.raises(err, match=message):
            run_folder.write_run(ep, tmp_path / "r", **kw)
        assert not (tmp_path / "r").exists()
    run_folder.write_run(ep, tmp_path / "r", seed=np.int64(7), method="mine")
    assert run_folder.load_run(tmp_path / "r").info["seed"] == 7
