"""The Gymnasium and PettingZoo environments: the ecosystems' own checkers, and behaviour
against the closed loop run by :func:`ipgsim.sim.run`."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from ipgsim import scenarios
from ipgsim.env import ENV_CONFIG, NavEnv, ParallelNavEnv
from ipgsim.scenarios.schema import load_scenario, scenario_from_dict
from ipgsim.sim.loop import run
from ipgsim.sim.observation import observation


def test_gymnasium_checker_passes_and_make_works():
    env = NavEnv("hetero_vanilla", agent=1, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # advice on unbounded / unnormalised boxes
        check_env(env, skip_render_check=False)
    frame = env.render()
    assert env.metadata["render_fps"] == 10  # one frame per step of 0.1 s
    slow = NavEnv(scenario_from_dict(_two_ignore_agents([3, 0, 0, 0], ts=0.2)))
    assert slow.metadata["render_fps"] == 5 and NavEnv.metadata["render_fps"] == 10
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert min(frame.shape[:2]) == 720  # the default render_size: the short side
    made = gymnasium.make("ipgsim/Nav-v0", scenario="hetero_vanilla", agent=1)
    obs, _ = made.reset(seed=0)
    assert made.observation_space.contains(obs) and obs.shape == (13,)


def test_pettingzoo_checker_passes_with_planning_agents_around():
    parallel_api_test(ParallelNavEnv("narrow_way"), num_cycles=20)  # both agents yours
    env = ParallelNavEnv("hetero_vanilla", controlled=[1])  # the IPG agent plans around you
    parallel_api_test(env, num_cycles=20)
    assert env.possible_agents == ["agent_1"]


def test_replaying_the_closed_loops_controls_reproduces_it():
    """Your agent replays what the vanilla agent did in ``sim.run``: the IPG agent, which
    plans in both from the same states, does exactly what it did there."""
    sc = load_scenario("hetero_vanilla")
    ep = run(sc)
    env = NavEnv(sc, agent=1)
    obs, _ = env.reset(seed=0)
    total = 0.0
    for k in range(ep.n_steps):
        np.testing.assert_array_equal(obs[:4], ep.states[k, 1].astype(np.float32))
        obs, r, terminated, truncated, info = env.step(ep.controls[k, 1])
        total += r
        if terminated or truncated:
            break
    mine = env.episode()
    np.testing.assert_array_equal(mine.states, ep.states[: len(mine.states)])
    np.testing.assert_array_equal(mine.plans[:, 0], ep.plans[: mine.n_steps, 0])
    assert np.isnan(mine.plans[:, 1]).all()  # your agent made no plan
    # the rewards add up to the progress made, plus the arrival bonus if it arrived
    d0 = np.linalg.norm(sc.starts[1, :2] - sc.goals[1, :2])
    d1 = np.linalg.norm(mine.states[-1, 1, :2] - sc.goals[1, :2])
    assert total == pytest.approx(d0 - d1 + 10.0 * info["arrived"], abs=1e-9)


def test_the_recorded_episode_names_your_agent_external(tmp_path):
    from ipgsim import viz
    from ipgsim.storage import run_folder

    env = NavEnv("hetero_vanilla", agent=1)
    env.reset(seed=0)
    for _ in range(3):
        env.step([1.0, 0.0])
    ep = env.episode()
    assert [ep.planner_of(i) for i in range(2)] == ["ipg", "external"]
    table = run_folder.trajectory_table(ep)
    assert set(table.column("planner").to_pylist()) == {"ipg", "external"}
    assert set(table.column("method").to_pylist()) == {"ipg+external"}  # as summary.json says
    # times rounded as everywhere in the files: step 3 is t == 0.3 exactly (3 * 0.1 is not)
    assert table.column("t").to_pylist()[-1] == 0.3 != 3 * 0.1
    assert viz.legend_handles(ep)[1].get_label() == "agent 1 (external, s = 1.7 m)"
    run_folder.write_run(ep, tmp_path / "run")
    back = run_folder.load_run(tmp_path / "run")
    assert back.planner_of(1) == "external"
    np.testing.assert_array_equal(back.states, ep.states)
    s = run_folder.summary(ep)  # summary.json: your agent is no IPG run, and has no solver figures
    assert [a["planner"] for a in s["agents"]] == ["ipg", "external"]
    assert s["run"]["method"] == "ipg+external" and s["agents"][1]["solver"] is None
    assert s["solver"]["iterations"]["mean"] == ep.iterations[:, 0].mean() > 0
    assert s["run"]["seed"] == 0  # the reset's seed, as the trajectories' seed column has it
    assert set(table.column("seed").to_pylist()) == {0}
    # driving agent 0 instead (against the vanilla agent): external still comes last
    mine0 = NavEnv("hetero_vanilla", agent=0)
    _, info = mine0.reset()
    mine0.step([1.0, 0.0])
    assert run_folder.summary(mine0.episode())["run"]["method"] == "vanilla+external"
    assert run_folder.summary(mine0.episode())["run"]["seed"] is None  # none given
    assert info["scenario"] == "hetero_vanilla"
    par = ParallelNavEnv("hetero_vanilla", controlled=[1])
    _, infos = par.reset(seed=3)
    assert infos["agent_1"]["scenario"] == "hetero_vanilla"  # both environments' info keys
    assert par.episode().info["seed"] == 3


def test_the_planning_agent_keeps_clear_of_a_policy_that_ignores_it():
    """Your agent drives straight for its goal at 1 m/s, blind to the IPG agent crossing its
    path; the IPG agent gets out of its way: no collision, and it still arrives."""
    env = NavEnv("hetero_ignore", agent=1)
    obs, _ = env.reset(seed=0)
    closest = np.inf
    for _ in range(150):
        v = obs[3]
        obs, r, terminated, truncated, info = env.step([np.clip(1.0 - v, -2, 2) / 0.1, 0.0])
        closest = min(closest, float(np.linalg.norm(obs[:2] - env.episode().states[-1, 0, :2])))
        if terminated or truncated:
            break
    ep = env.episode()
    # the run ends at the success rule (sum of goal distances < 1 m), as sim.run's does
    assert terminated and info["stop"] == "success" and info["is_success"]
    assert not info["collision"]
    o = ep.outcome(30.0)
    assert o.collision is None and o.arrival_times[0] is not None  # the IPG agent arrived too
    assert closest > 0.8 - 0.15  # two radii of 0.4 m, less the collision tolerance
    assert ep.states[:, 1, 3].max() <= 1.0 + 1e-6  # yours kept to the policy's 1 m/s
    assert ep.states[:, 0, 3].min() < 0.05  # the IPG agent waited for it


def test_actions_are_applied_through_the_unicycle_step_and_clipped():
    env = NavEnv("hetero_ignore", agent=1)
    obs, _ = env.reset(seed=0)
    x = obs[:4].astype(float)  # [-4, 0, 0, 0]
    obs, *_ = env.step([10.0, 0.5])  # accel above its 2 m/s^2 limit
    ts = 0.1
    expect = x + ts * np.array([x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), 0.5, 2.0])
    np.testing.assert_allclose(obs[:4], expect, atol=1e-6)
    x = env.episode().states[-1, 1]
    obs, *_ = env.step([-1.0, -3.0])  # yaw rate below its -pi/2 rad/s limit
    expect = x + ts * np.array([x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), -np.pi / 2, -1.0])
    np.testing.assert_allclose(obs[:4], expect, atol=1e-6)


def _blind_area_case() -> dict:
    """Agent 1 sits 3 m behind agent 0 (heading +x): in its blind area (sensing range 1.5 m)."""
    return {
        "name": "blind",
        "world": {"boundary": [-10, -10, 10, 10]},
        "agents": [
            {"start": [0, 0, 0, 0], "goal": [5, 0, 0, 0], "planner": "ipg"},
            {"start": [-3, 0, 0, 0], "goal": [-6, 0, 3.14159, 0], "planner": "ipg"},
        ],
    }


def test_observations_hide_what_perception_hides():
    sc = scenario_from_dict(_blind_area_case())
    penv = ParallelNavEnv(sc)
    obs, _ = penv.reset(seed=0)
    # agent 0 does not see agent 1 behind it: zeros and seen = 0
    np.testing.assert_array_equal(obs["agent_0"][:8], [0, 0, 0, 0, 5, 0, 0, 0])
    np.testing.assert_array_equal(obs["agent_0"][8:], np.zeros(5))
    # agent 1 faces +x too, so agent 0 is 3 m ahead of it: seen
    np.testing.assert_allclose(obs["agent_1"][8:], [0, 0, 0, 0, 1])
    x = np.array([[1.0, 2.0, 0.5, 1.5], [3.0, 4.0, -0.5, 0.0], [5.0, 6.0, 1.0, 2.0]])
    g = np.arange(12.0).reshape(3, 4)
    o = observation(x, g, np.array([True, False, True]), 0)
    np.testing.assert_array_equal(o, [1, 2, 0.5, 1.5, 0, 1, 2, 3, 0, 0, 0, 0, 0, 5, 6, 1, 2, 1])


def test_seen_flags_are_those_of_the_current_state():
    """Agent 1 closes in from behind at 2 m/s: agent 0 sees it once the centres are within
    the 1.5 m sensing range (by hand: 3 m - 0.2 m per step <= 1.5 m from step 8 on), in the
    observation of that very step."""
    case = _blind_area_case()
    case["agents"][1]["start"] = [-3, 0, 0, 2]
    penv = ParallelNavEnv(scenario_from_dict(case))
    obs, _ = penv.reset(seed=0)
    for k in range(1, 12):
        obs, *_ = penv.step({a: [0.0, 0.0] for a in penv.agents})
        gap = 3.0 - 0.2 * k
        assert obs["agent_0"][12] == float(gap <= 1.5 + 1e-9), (k, gap)
        if gap <= 1.5 + 1e-9:
            np.testing.assert_allclose(obs["agent_0"][8:10], [-gap, 0.0], atol=1e-5)


def test_a_refused_step_changes_nothing_and_a_finished_episode_takes_no_step():
    """Bad controls are refused before anyone plans, so retrying gives the same run; after
    the end, NavEnv refuses to step and ParallelNavEnv stands still."""
    a, b = NavEnv("narrow_way", agent=1), NavEnv("narrow_way", agent=1)
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(3):
        a.step([1.0, 0.0])
        b.step([1.0, 0.0])
    for bad in ([np.nan, 0.0], [1.0, 0.0, 5.0], "ab"):
        with pytest.raises(ValueError, match="control of agent_1"):
            a.step(bad)
    for _ in range(3):
        a.step([1.0, 0.0])
        b.step([1.0, 0.0])
    np.testing.assert_array_equal(a.episode().states, b.episode().states)
    env = NavEnv("narrow_way")  # full throttle into the boundary
    env.reset(seed=0)
    for _ in range(100):
        _, r, terminated, truncated, info = env.step([2.0, 1.5])
        if terminated or truncated:
            break
    assert terminated and info["collision"] and info["stop"] == "collision"
    assert r < -9.0
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step([0.0, 0.0])
    penv = ParallelNavEnv("narrow_way")
    penv.reset(seed=0)
    while penv.agents:
        penv.step({a: [2.0, 1.5] for a in penv.agents})
    k = penv.episode().n_steps
    assert penv.step({}) == ({}, {}, {}, {}, {}) and penv.episode().n_steps == k


def test_a_collision_ends_the_episode_even_when_the_loop_runs_on():
    from ipgsim.sim.loop import SimConfig

    env = NavEnv("narrow_way", config=SimConfig(stop_on_collision=False))
    env.reset(seed=0)
    hits = 0
    for _ in range(100):
        _, r, terminated, truncated, info = env.step([2.0, 1.5])
        hits += info["collision"]
        if terminated or truncated:
            break
    assert terminated and hits == 1 and info["stop"] == "collision"


def test_sampled_cases_follow_the_seed():
    sampler = scenarios.NarrowWaySampler()
    env = NavEnv(sampler.sample)
    a, _ = env.reset(seed=3)
    sc3 = env.scenario  # the case being run, with its world, which observations leave out
    assert sc3 == sampler.sample(np.random.default_rng(3))  # gymnasium seeds a default_rng
    b, _ = env.reset(seed=3)
    assert env.scenario == sc3
    c, info = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and env.scenario != sc3
    # each sampled case has a name of its own (from its draw), so episodes can be told apart
    assert info["scenario"] == env.scenario.name != sc3.name
    assert sc3.name.startswith("narrow_way_") and len(sc3.name) == len("narrow_way_") + 12
    assert env.unwrapped.episode().scenario == env.scenario
    penv = ParallelNavEnv(sampler.sample)
    penv.reset(seed=3)
    assert penv.scenario == sc3  # the same draw from the same seed
    # both report the case as it is run: with config.max_time as its time limit
    config = dataclasses.replace(ENV_CONFIG, max_time=0.5)
    for e in (NavEnv(sampler.sample, config=config), ParallelNavEnv(sampler.sample, config=config)):
        e.reset(seed=3)
        assert e.scenario == dataclasses.replace(sc3, time_limit=0.5)


def test_bad_arguments_are_refused():
    for agent in (2, 1.5, True):
        with pytest.raises(ValueError, match=r"agent must be agent indices in 0..1 \(whole"):
            NavEnv("narrow_way", agent=agent)
    with pytest.raises(ValueError, match="render_mode"):
        NavEnv("narrow_way", render_mode="human")
    for controlled in ([5], [0.7]):  # 0.7 is not agent 0
        with pytest.raises(ValueError, match="controlled must be agent indices in 0..1"):
            ParallelNavEnv("narrow_way", controlled=controlled)
    with pytest.raises(ValueError, match="controlled must name at least one agent"):
        ParallelNavEnv("narrow_way", controlled=[])
    with pytest.raises(ValueError, match="collision_penalty must be a finite number"):
        NavEnv("narrow_way", collision_penalty=np.nan)
    with pytest.raises(RuntimeError, match="reset"):
        NavEnv("narrow_way").step([0.0, 0.0])
    env = NavEnv("narrow_way")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])
    from ipgsim.sim.loop import ClosedLoop

    sc = load_scenario("narrow_way")
    with pytest.raises(ValueError, match="indices in 0..1"):
        ClosedLoop(sc, external=[1.9])
    loop = ClosedLoop(sc, external=[1])
    with pytest.raises(ValueError, match=r"agent\(s\) \[0\] are not controlled from outside"):
        loop.step({1: [0.0, 0.0], 0: [0.0, 0.0]})
    with pytest.raises(ValueError, match="no control given"):
        loop.step({})
    assert loop.k == 0


def _two_ignore_agents(goal_1: list[float], **extra) -> dict:
    return {
        "name": "two",
        "world": {"boundary": [-20, -20, 20, 20]},
        **extra,
        "agents": [
            {"start": [0, 5, 0, 0], "goal": [0, 5, 0, 0], "planner": "ignore"},
            {"start": [0, 0, 0, 0], "goal": goal_1, "planner": "ignore"},
        ],
    }


def test_success_waits_for_your_agent_and_is_success_means_it_arrived():
    """The other agent stands on its goal and yours is 0.95 m from its own: the published sum
    rule (< 1 m) would call that a success; an environment's default (each agent within
    0.5 m) does not, and ``is_success`` is your agent's arrival under either rule."""
    from ipgsim.sim.loop import SimConfig
    from ipgsim.sim.outcome import OutcomeRules

    sc = scenario_from_dict(_two_ignore_agents([0.95, 0, 0, 0]))
    env = NavEnv(sc, agent=1)
    env.reset(seed=0)
    _, _, terminated, _, info = env.step([0.0, 0.0])
    assert not terminated and info["stop"] is None and not info["is_success"]
    for _ in range(20):  # creep up to the goal: arrival ends it, now a success for everyone
        _, _, terminated, _, info = env.step(
            [0.5, 0.0] if info["distance_to_goal_m"] > 0.6 else [-0.5, 0.0]
        )
        if terminated:
            break
    assert terminated and info["arrived"] and info["is_success"] and info["stop"] == "success"
    assert info["distance_to_goal_m"] < 0.5
    # the published sum rule, chosen: the run ends as a success, but yours has not arrived
    env = NavEnv(sc, agent=1, config=SimConfig(rules=OutcomeRules()))
    env.reset(seed=0)
    _, _, terminated, _, info = env.step([0.0, 0.0])
    assert terminated and info["stop"] == "success"
    assert not info["arrived"] and not info["is_success"]
    penv = ParallelNavEnv(sc)
    penv.reset(seed=0)
    assert penv.agents == ["agent_1"]  # agent 0 starts on its goal: it has arrived
    # an action for an agent of yours that has finished is ignored
    _, _, term, _, infos = penv.step({"agent_0": [1.0, 0.0], "agent_1": [0.0, 0.0]})
    assert list(infos) == ["agent_1"] and not term["agent_1"]
    assert not infos["agent_1"]["is_success"] and not infos["agent_1"]["arrived"]
    assert penv.episode().states[-1, 0, 3] == 0.0


def test_your_agents_speed_stays_within_its_bounds():
    """Accelerating flat out for 3 s would reach 6 m/s; ``v_bounds`` (-2, 3) stop it at 3 m/s,
    and braking from there stops at -2 m/s."""
    case = _two_ignore_agents([0, -15, 0, 0], time_limit=10.0)
    case["agents"][1]["v_bounds"] = [-2.0, 3.0]
    env = NavEnv(scenario_from_dict(case), agent=1)
    obs, _ = env.reset(seed=0)
    speeds = []
    for a in [2.0] * 30 + [-2.0] * 40:
        obs, *_ = env.step([a, 0.0])
        speeds.append(float(obs[3]))
    speeds = np.array(speeds)
    assert speeds.max() == pytest.approx(3.0, abs=1e-6) and speeds[14] == pytest.approx(3.0)
    assert speeds.min() == pytest.approx(-2.0, abs=1e-6)
    assert np.all(np.diff(speeds[:15]) > 0.19)  # below the bound it accelerates at 2 m/s^2


def test_scenario_paths_actions_and_agent_names_are_checked(tmp_path):
    import pathlib

    from ipgsim.scenarios.schema import builtin_path

    assert NavEnv(pathlib.Path(builtin_path("narrow_way"))).n_agents == 2
    env = NavEnv("hetero_ignore", agent=1)
    env.reset(seed=0)
    for bad in ([[1.0, 0.0]], np.zeros((2, 1)), [1.0, 0.0, 0.0]):
        with pytest.raises(ValueError, match=r"must be 2 numbers \[accel, yaw_rate\], not an"):
            env.step(bad)
    assert env.episode().n_steps == 0
    penv = ParallelNavEnv("hetero_ignore", controlled=[1])
    penv.reset(seed=0)
    with pytest.raises(ValueError, match="no agent named agent_9; yours are agent_1"):
        penv.step({"agent_1": [0.0, 0.0], "agent_9": [1.0, 1.0]})
    # a bad action is named as the environment names the agent
    with pytest.raises(ValueError, match=r"^the control of agent_1 must be finite numbers"):
        penv.step({"agent_1": [np.nan, 0.0]})
    assert penv.episode().n_steps == 0
    with pytest.raises(ValueError, match="no agent named 'agent_0'; yours are agent_1"):
        penv.observation_space("agent_0")
    penv.close()
    assert penv.agents == []


def test_render_draws_the_latest_plans_mid_episode(monkeypatch):
    """Mid-episode the frame shows the planning agent's latest plan (dark dotted), and the
    frame is not titled as the end of the run; once the episode is over it is."""
    from ipgsim import viz

    drawn = []
    update = viz.Panel.update

    def spy(self, k):  # what render draws, read off its panel
        update(self, k)
        ax = self.ax
        lines = {ln.get_gid(): len(ln.get_xdata()) for ln in ax.get_lines() if ln.get_gid()}
        drawn.append((ax.get_title().split(": ", 1)[1], lines))

    monkeypatch.setattr(viz.Panel, "update", spy)

    config = dataclasses.replace(ENV_CONFIG, max_time=0.6)
    env = NavEnv("hetero_vanilla", agent=1, config=config, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step([0.5, 0.0])
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    title, lines = drawn[-1]
    assert title == "t = 0.5 s" and lines["plan:0"] > 0 and lines["plan:1"] == 0
    assert lines["pred:0->1"] > 0  # the IPG agent's prediction of yours
    # mid-episode the recording is unfinished, not a deadlock: its limit is still ahead
    assert env.unwrapped.episode().outcome().status == "unfinished"
    *_, truncated, info = env.step([0.5, 0.0])
    assert truncated and info["stop"] == "time_limit"
    o = env.unwrapped.episode().outcome()  # the limit of the episode is max_time
    assert o.status == "deadlock" and o.time_limit == 0.6 and o.end_time == 0.6
    env.render()
    title, lines = drawn[-1]
    assert title == "t = 0.6 s (end: deadlock)" and lines["plan:0"] == 0
    assert env.metadata["render_fps"] == 10  # one frame per step of 0.1 s
    slow = NavEnv(scenario_from_dict(_two_ignore_agents([3, 0, 0, 0], ts=0.2)))
    assert slow.metadata["render_fps"] == 5 and NavEnv.metadata["render_fps"] == 10


def test_recordings_say_unfinished_only_while_the_run_goes_on(tmp_path):
    """An environment's recording taken mid-run reads ``unfinished`` (and is saved and loaded
    back so), one taken at truncation a deadlock; a ``sim.run`` stopped by a shorter
    ``max_time`` is a deadlock at its end, as before. A reset seed the files' int64 column
    cannot hold is left out of the files instead of breaking them; a ``max_time`` shorter
    than one step is refused when the environment is made."""
    from ipgsim.sim.loop import SimConfig, run
    from ipgsim.storage import run_folder

    sc = scenario_from_dict(_two_ignore_agents([10.0, 0, 0, 0]))
    env = NavEnv(sc, agent=1, config=dataclasses.replace(ENV_CONFIG, max_time=0.5))
    env.reset(seed=2**64)
    env.step([0.5, 0.0])
    mid = env.episode()
    assert mid.outcome().status == "unfinished" and mid.info["in_progress"]
    run_folder.write_run(mid, tmp_path / "mid")
    assert run_folder.load_run(tmp_path / "mid").outcome().status == "unfinished"
    assert run_folder.summary(mid)["run"]["seed"] is None  # 2**64 does not fit the seed column
    for _ in range(4):
        *_, truncated, info = env.step([0.5, 0.0])
    assert truncated and env.episode().outcome().status == "deadlock"
    ep = run(sc, SimConfig(max_time=0.5))
    o = ep.outcome()
    assert (o.status, o.end_time, o.time_limit) == ("deadlock", 0.5, sc.time_limit)
    with pytest.raises(ValueError, match=r"^max_time 0.05 s is shorter than one step \(0.1 s\)$"):
        NavEnv(sc, agent=1, config=SimConfig(max_time=0.05))


def test_only_the_agents_in_a_collision_pay_its_penalty():
    """Three agents of yours: 1 and 2 drive head-on into each other at 1 m/s each while 0
    stands 5 m away. On the step their bodies overlap by more than 0.15 m (gap 1.2 m closing
    at 2 m/s: the seventh step) both pay the penalty on top of their progress (0.1 m each),
    and agent 0, which neither moved nor touched anyone, gets exactly 0."""
    case = {
        "name": "three",
        "world": {"boundary": [-20, -20, 20, 20]},
        "perception": {"enabled": False},
        "agents": [
            {"start": [0, 5, 0, 0], "goal": [10, 5, 0, 0], "planner": "ignore"},
            {"start": [-1, 0, 0, 1], "goal": [10, 0, 0, 0], "planner": "ignore"},
            {"start": [1, 0, 3.14159265, 1], "goal": [-10, 0, 3.14159265, 0], "planner": "ignore"},
        ],
    }
    env = ParallelNavEnv(scenario_from_dict(case), collision_penalty=10.0)
    env.reset(seed=0)
    steps = 0
    while steps < 20:
        _, rewards, terms, _, infos = env.step({a: [0.0, 0.0] for a in env.agents})
        steps += 1
        if any(i["collision"] for i in infos.values()):
            break
    assert steps == 7
    assert [infos[a]["collision"] for a in ("agent_0", "agent_1", "agent_2")] == [
        False,
        True,
        True,
    ]
    assert rewards["agent_0"] == 0.0
    for a in ("agent_1", "agent_2"):
        assert rewards[a] == pytest.approx(0.1 - 10.0, abs=1e-6)
    assert all(terms.values())


def test_a_case_that_starts_all_your_agents_on_their_goals_is_refused():
    """Such an episode would be over before it began: both environments refuse the case at
    reset, naming the agent. (One of several of yours on its goal is finished from the
    start, as ``test_success_waits_for_your_agent_...`` checks.)"""
    sc = scenario_from_dict(_two_ignore_agents([3, 0, 0, 0]))  # agent 0 stands on its goal
    NavEnv(sc, agent=1).reset(seed=0)
    assert ParallelNavEnv(sc, controlled=[0, 1]).reset(seed=0)[0].keys() == {"agent_1"}
    with pytest.raises(ValueError, match=r"^agent_0 starts within arrive_tol \(0.5 m\) of its"):
        NavEnv(sc, agent=0).reset(seed=0)
    with pytest.raises(ValueError, match=r"^agent_0 starts within arrive_tol .*agent_0: 0 m"):
        ParallelNavEnv(sc, controlled=[0]).reset(seed=0)
    both = scenario_from_dict(_two_ignore_agents([0, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"^each of your agents starts within arrive_tol"):
        ParallelNavEnv(both).reset(seed=0)


def test_controlled_must_be_a_list_of_agents():
    with pytest.raises(
        TypeError, match=r"^controlled must be a list of agent indices \(e.g. \[1\]\)"
    ):
        ParallelNavEnv("hetero_ignore", controlled=1)
    with pytest.raises(TypeError, match="controlled must be a list"):
        ParallelNavEnv("hetero_ignore", controlled="1")


def test_an_environment_made_in_a_fork_of_a_jax_process_is_refused(monkeypatch):
    """JAX's first computation in a child forked after it started hangs (gymnasium's
    AsyncVectorEnv forks by default on Linux): the environment says so, with the fix, instead.
    The parent is untouched."""
    import os
    import time

    import jax.numpy as jnp

    import ipgsim.env as ienv

    float(jnp.ones(1)[0])  # JAX has started in this process
    r, w = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # JAX's own warning about the fork
        pid = os.fork()
    if pid == 0:  # the child: only Python runs here, JAX never computes
        os.close(r)
        try:
            NavEnv("hetero_ignore")
            msg = "made"
        except RuntimeError as e:
            msg = str(e)
        os.write(w, msg.encode())
        os._exit(0)
    os.close(w)
    deadline = time.monotonic() + 60
    while os.waitpid(pid, os.WNOHANG) == (0, 0):
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            raise AssertionError("the forked child hung")
        time.sleep(0.05)
    with os.fdopen(r) as f:
        msg = f.read()
    assert msg == ienv.FORK_MESSAGE and "context='spawn'" in msg
    assert not ienv._FORKED_AFTER_JAX
    NavEnv("hetero_ignore")  # the parent makes environments as before
    # a fork of such a child is one too, and the child keeps its own flag after forking
    ienv._before_fork()
    assert ienv._FORKED_AFTER_JAX
    ienv._after_fork_in_parent()
    assert not ienv._FORKED_AFTER_JAX
    monkeypatch.setattr(ienv, "_FORKED_AFTER_JAX", True)  # as in a forked child
    monkeypatch.setattr(ienv, "_jax_started", lambda: False)
    ienv._before_fork()
    assert ienv._FORKED_AFTER_JAX
    ienv._after_fork_in_parent()
    assert ienv._FORKED_AFTER_JAX


def test_render_size_sets_the_frames_short_side():
    """``render_size`` (also through gymnasium.make) is the rendered frame's short side; a
    size that is no whole number of pixels from 64 to 4096 is refused."""
    env = gymnasium.make(
        "ipgsim/Nav-v0", scenario="narrow_way", render_mode="rgb_array", render_size=400
    )
    env.reset(seed=0)
    assert min(env.render().shape[:2]) == 400
    penv = ParallelNavEnv("narrow_way", render_mode="rgb_array", render_size=300)
    penv.reset(seed=0)
    assert min(penv.render().shape[:2]) == 300
    for bad in (10, 5000, 720.5, True):
        with pytest.raises(ValueError, match="render_size"):
            NavEnv("narrow_way", render_size=bad)
