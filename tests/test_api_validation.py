"""The library refuses bad arguments with a clear ValueError naming them (scenarios built in
code, settings, time limits), and counts time limits in whole steps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ipgsim import viz
from ipgsim.analysis import experiments
from ipgsim.analysis.metrics import wilson_interval
from ipgsim.planning.planners import PlannerConfig
from ipgsim.scenarios.families import circle_swap, corridor
from ipgsim.scenarios.model import ScenarioError
from ipgsim.scenarios.paper import NarrowWaySampler, random_narrow_way
from ipgsim.scenarios.schema import check_scenario, load_scenario, scenario_from_dict
from ipgsim.sim import outcome
from ipgsim.sim.loop import SimConfig, run
from ipgsim.sim.outcome import OutcomeRules, steps_in
from ipgsim.storage.dataset import DatasetError, DatasetSpec

R = dataclasses.replace


@pytest.fixture(scope="module")
def one_agent():
    """One agent with nobody to meet: it arrives (sum of goal distances < 1 m) at 3.7 s."""
    sc = scenario_from_dict(
        {
            "name": "one",
            "world": {"boundary": [-5, -5, 5, 5]},
            "agents": [{"start": [-2, 0, 0, 0], "goal": [2, 0, 0, 0], "planner": "ignore"}],
        }
    )
    return sc, run(sc)


def test_steps_in_counts_whole_steps():
    assert [steps_in(t, 0.1) for t in (0.3, 0.55, 0.6, 10.0, 12.5, 0.09)] == [3, 5, 6, 100, 125, 0]


def test_a_time_limit_between_steps_ends_at_the_step_before(one_agent):
    sc, ep = one_agent
    o = ep.outcome()
    assert (o.status, o.completion_time) == ("success", 3.7)
    # 3.66 s holds 36 whole steps: the arrival at step 37 comes after the limit
    assert ep.outcome(3.66).status == "deadlock" and ep.outcome(3.7).status == "success"
    r = experiments.summarize_episode(ep, "ignore", [3.66, 3.7])
    assert r.status_by_limit == {"3.66": "deadlock", "3.7": "success"}
    assert [r.status(t) for t in (3.66, 3.7)] == ["deadlock", "success"]
    assert run(R(sc, time_limit=0.55)).n_steps == 5  # never a step past the limit


def test_outcome_limits_are_checked(one_agent):
    sc, ep = one_agent
    for bad in (-1.0, 0.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="time_limit must be a positive number of seconds"):
            ep.outcome(bad)
    short = run(R(sc, time_limit=0.5))
    with pytest.raises(ValueError, match="recorded for 0.5 s, not to the time limit 100 s"):
        short.outcome(100.0)
    assert ep.outcome(100.0).status == "success"  # it ended before: the later limit is known


def test_scenarios_built_in_code_are_checked_like_files():
    sc = R(load_scenario("narrow_way"), time_limit=0.3)
    a0 = sc.agents[0]

    def agent0(**kw):
        return R(sc, agents=(R(a0, **kw), *sc.agents[1:]))

    for bad, message in (
        (R(sc, time_limit=-1.0), "time_limit: must be > 0, got -1"),
        (R(sc, ts=0.0), "ts: must be > 0, got 0"),
        (R(sc, horizon=0), "horizon: must be >= 1, got 0"),
        (R(sc, agents=()), "agents: at least one agent is required"),
        (agent0(params=R(a0.params, radius=math.nan)), "agents.0.radius: must be a finite"),
        (agent0(params=R(a0.params, u_min=(3.0, -1.0), u_max=(2.0, 1.0))), "lower input bound"),
        (agent0(planner="magic"), "agents.0.planner: unknown planner 'magic'"),
        (agent0(start=(4.0, 2.5, 0.0, 0.0)), "agents.0.start: body (radius 0.4 m) at (4, 2.5)"),
        (agent0(start=(math.nan, 0.0, 0.0, 0.0)), "agents.0.start.0: must be a finite number"),
    ):
        with pytest.raises(ScenarioError, match="scenario 'narrow_way': invalid scenario") as e:
            run(bad)
        assert message in str(e.value), (message, str(e.value))
    check_scenario(sc)  # a good one passes


def test_settings_are_checked():
    for kw, message in (
        ({"terminal": "Cost"}, "terminal must be one of constraint, cost, not 'Cost'"),
        ({"fallback": "bogus"}, "fallback must be one of previous, resolve"),
        ({"estimator": "bogus"}, "estimator must be one of"),
        ({"row_solves": "loop"}, "row_solves must be one of auto, vmap, map"),
        ({"max_neighbors": -1}, "max_neighbors must be a whole number >= 1 or None"),
        ({"max_obstacle_agents": 1.5}, "max_obstacle_agents must be a whole number >= 0"),
        ({"plan_tol": math.nan}, "plan_tol must be a finite number > 0"),
        ({"terminal_weight": 0.0}, "terminal_weight must be a finite number > 0"),
        ({"rescue_iter": -5}, "rescue_iter must be a whole number >= 0"),
    ):
        with pytest.raises(ValueError, match=message):
            PlannerConfig(**kw)
    with pytest.raises(ValueError, match="max_consecutive_faults must be a whole number >= 1"):
        SimConfig(max_consecutive_faults=0)
    with pytest.raises(ValueError, match="max_time must be a positive number of seconds"):
        SimConfig(max_time=-1.0)
    with pytest.raises(ValueError, match="success_rule must be 'sum' or 'each'"):
        OutcomeRules(success_rule="bogus")
    # wrong types are refused when the settings are made, not steps later in the loop
    for kw, message in (
        ({"planner": "ipg"}, "planner must be a PlannerConfig, not str; the method is the"),
        ({"rules": {"success_rule": "each"}}, "rules must be an OutcomeRules, not dict"),
        ({"max_time": "1"}, "max_time must be a number of seconds, not '1'"),
        ({"record_plans": "no"}, "record_plans must be True or False, not 'no'"),
    ):
        with pytest.raises(TypeError, match=message):
            SimConfig(**kw)
    assert type(SimConfig(max_time=np.float64(2)).max_time) is float
    # NumPy numbers, 0-d arrays and 0 / 1 are fine, and stored as Python ones
    for v in (np.int64(2), np.float32(2.0), np.array(2.0)):
        assert SimConfig(max_time=v).max_time == 2.0
    assert SimConfig(record_plans=0).record_plans is False
    assert SimConfig(stop_on_collision=np.bool_(True)).stop_on_collision is True
    with pytest.raises(ValueError, match="collision_tol must be a finite distance"):
        OutcomeRules(collision_tol=math.nan)


def test_a_solver_failure_counts_as_one_in_every_view():
    r = experiments.CaseResult(
        case="c",
        method="ipg",
        status_by_limit={"0.5": "solver_failure"},
        completion_time=None,
        collision_time=None,
        arrival_times=(None,),
        min_clearance=math.inf,
        path_length=(0.0,),
        recorded_s=0.1,
        wall_s=0.0,
        solver_iterations_mean=0.0,
        fallback_steps=0,
    )
    assert r.status(0.5) == "solver_failure" and r.status(0.05) == "deadlock"
    row = experiments.table([r], 0.5)["ipg"]
    assert (row["solver_failure"], row["deadlock"], row["success"]) == (1, 0, 0)
    back = experiments.CaseResult.from_dict(r.to_dict())
    assert back.status(0.5) == "solver_failure"


def test_figures_refuse_bad_arguments(one_agent, tmp_path):
    _, ep = one_agent
    with pytest.raises(ValueError, match="times must name at least one time"):
        viz.snapshot(ep, times=[])
    for fps in (-5, 0, math.nan):
        with pytest.raises(ValueError, match="fps must be a finite number > 0"):
            viz.animate(ep, tmp_path / "a.gif", fps=fps)
    assert list(tmp_path.iterdir()) == []


def test_samplers_and_helpers_refuse_bad_arguments():
    for kw, message in (
        ({"radius": -1.0}, "radius must be a finite number > 0"),
        ({"radius": math.nan}, "radius must be a finite number > 0"),
        ({"safety_range": (2.3, 0.8)}, "safety_range must be finite"),
        ({"safety_range": (math.nan, 1.0)}, "safety_range must be finite"),
    ):
        with pytest.raises(ValueError, match=message):
            NarrowWaySampler(**kw)
    with pytest.raises(ValueError, match="count and seed must be whole numbers >= 0"):
        random_narrow_way(-1, 0)
    for n in (0, -2, 2.5, 257, 100_000):  # a crowd beyond 256 is refused at once, not drawn
        with pytest.raises(
            ScenarioError, match=r"circle_swap needs a whole number of agents in 2\.\.256"
        ):
            circle_swap(n)
    for n in (3, 0, 258):
        with pytest.raises(
            ScenarioError, match=r"corridor needs an even number of agents in 2\.\.256"
        ):
            corridor(n)
    for k, n in ((5, 3), (-1, 3)):
        with pytest.raises(ValueError, match="need 0 <= k <= n"):
            wilson_interval(k, n)
    assert outcome.check_time_limit(2) == 2.0


def test_dataset_specs_are_checked():
    assert DatasetSpec("narrow_way", 1, methods="ipg, vanilla").methods == ("ipg", "vanilla")
    for kw, message in (
        ({"seed": 1.5}, "--seed must be a whole number, not 1.5"),
        ({"count": 2.5}, "--count must be a whole number, not 2.5"),
        ({"sim": SimConfig(max_time=0.2)}, "sim.max_time is not used by datasets"),
    ):
        with pytest.raises(DatasetError, match=message):
            DatasetSpec("narrow_way", **{"count": 1, **kw}).validate()
    assert np.int64(3) == DatasetSpec("narrow_way", np.int64(3)).count  # numpy ints are fine
    DatasetSpec("narrow_way", np.int64(3)).validate()


def test_the_closed_loop_refuses_what_is_not_a_scenario_or_its_settings():
    from ipgsim.scenarios.schema import load_scenario
    from ipgsim.sim.loop import ClosedLoop, run

    with pytest.raises(TypeError, match="a closed loop runs a Scenario, not str: .*load_scenario"):
        run("narrow_way")
    sc = load_scenario("narrow_way")
    with pytest.raises(TypeError, match="config must be a SimConfig, not dict"):
        run(sc, {"max_time": 0.2})
    for external in (0, "0"):
        with pytest.raises(TypeError, match="external must be a list of agent indices"):
            ClosedLoop(sc, external=external)


def test_a_closed_loop_knows_its_time_limit():
    """Stepped by hand, a closed loop stops at its time limit (``max_time``, else the
    scenario's) like :func:`run`: 0.2 s is 2 steps, a third is refused; an episode taken
    before reads ``unfinished``, at the limit the deadlock it is."""
    from ipgsim.scenarios.schema import load_scenario
    from ipgsim.sim.loop import ClosedLoop

    loop = ClosedLoop(load_scenario("narrow_way"), SimConfig(max_time=0.2))
    assert loop.n_steps == 2 and not loop.finished
    assert loop.episode().outcome().status == "unfinished"
    loop.step()
    assert loop.episode().info["in_progress"] and not loop.finished
    loop.step()
    assert loop.finished and "in_progress" not in loop.episode().info
    assert loop.episode().outcome().status == "deadlock"
    with pytest.raises(RuntimeError, match=r"reached its time limit \(0.2 s\)"):
        loop.step()


def test_the_wrong_kind_of_part_is_refused_where_it_is_given():
    """A dict or tuple where a dataclass belongs fails when the object is made, naming the
    field, not later inside a check or a solve."""
    from ipgsim.env import NavEnv
    from ipgsim.scenarios.model import AgentSpec
    from ipgsim.scenarios.schema import load_scenario

    sc = load_scenario("narrow_way")
    for make, message in (
        (lambda: dataclasses.replace(sc, perception={"enabled": False}), "perception must be a"),
        (lambda: dataclasses.replace(sc, world=[0, 0, 1, 1]), "world must be a World, not list"),
        (lambda: dataclasses.replace(sc, agents=[1, 2]), "agents must be a tuple .* of AgentSpec"),
        (lambda: AgentSpec(params=(3, 0, 0, 0), start=(0, 0, 0, 0)), "params must be an Agent"),
        (lambda: NavEnv(123), "scenario must be a built-in name, a scenario file, a Scenario"),
        (lambda: NavEnv("narrow_way", config={}), "config must be a SimConfig, not dict"),
    ):
        with pytest.raises(TypeError, match=message):
            make()


def test_numpy_numbers_and_booleans_are_a_files_values():
    """A sampler's draws (NumPy integers, booleans, arrays) are taken as the plain values a
    file would hold, in a dict and in a scenario built in code; booleans stay no number."""
    data = {
        "horizon": np.int64(40),
        "perception": {"enabled": np.bool_(True), "occlusion": np.False_},
        "world": {"boundary": np.array([-5, -5, 5, 5])},
        "agents": [
            {"start": [-3, 0, 0, 0], "goal": (3, 0, 0, 0)},
            {"start": [3, 1, 3.14, np.float32(0)], "goal": [-3, 1, 3.14, 0]},
        ],
    }
    sc = scenario_from_dict(data)
    assert sc.horizon == 40 and sc.perception.occlusion is False
    check_scenario(R(sc, perception=R(sc.perception, enabled=np.bool_(False))))
    with pytest.raises(ScenarioError, match="horizon: expected a whole number, got boolean"):
        scenario_from_dict({**data, "horizon": np.bool_(True)})
    with pytest.raises(ScenarioError, match="horizon: expected a whole number, got number 40.5"):
        scenario_from_dict({**data, "horizon": np.float64(40.5)})


def test_a_family_refuses_a_count_it_would_round():
    """3.5 agents is no 3-agent case: the family refuses it (and text), NumPy's 5 is 5."""
    from ipgsim.scenarios.families import get_family
    from ipgsim.storage.dataset import spec_from_options

    with pytest.raises(DatasetError, match="whole number of agents in 2..256, not 3.5"):
        spec_from_options("circle_swap", 2, 0, "ipg", 4, agents=3.5).validate()
    with pytest.raises(DatasetError, match="even number of agents in 2..256, not 6.9"):
        spec_from_options("corridor", 2, 0, "ipg", 4, agents=6.9).validate()
    with pytest.raises(DatasetError, match="not 'x'"):
        DatasetSpec("circle_swap", 3, options=(("agents", "x"),)).validate()
    with pytest.raises(ScenarioError, match="not '5'"):
        get_family("circle_swap").case(0, 0, agents="5")
    assert get_family("circle_swap").case(0, 0, agents=np.int64(5)).n_agents == 5


def test_text_where_a_number_belongs_is_named():
    """Text for a number fails with the setting's name, not a bare float() or '<' error."""
    from ipgsim.env import NavEnv

    with pytest.raises(ValueError, match="collision_tol must be a finite distance"):
        OutcomeRules(collision_tol="0.1")
    with pytest.raises(ValueError, match="arrive_tol must be a finite distance"):
        OutcomeRules(arrive_tol=True)
    assert OutcomeRules(collision_tol=np.float32(0.25)).collision_tol == 0.25
    with pytest.raises(DatasetError, match="--time-limit must be a positive number"):
        DatasetSpec("narrow_way", 3, time_limit="2").validate()
    with pytest.raises(ValueError, match="max_consecutive_faults must be a whole number >= 1"):
        SimConfig(max_consecutive_faults="3")
    assert SimConfig(max_consecutive_faults=np.int64(3)).max_consecutive_faults == 3
    with pytest.raises(ValueError, match="collision_penalty must be a finite number, not 'x'"):
        NavEnv("hetero_vanilla", collision_penalty="x")
    with pytest.raises(ValueError, match="time_limit must be a positive number of seconds"):
        outcome.check_time_limit("10")


def test_evaluate_policy_names_its_bad_arguments():
    def still(obs):
        return [0.0, 0.0]

    with pytest.raises(TypeError, match="cases must be Scenario objects.*not str 'narrow_way'"):
        experiments.evaluate_policy(still, ["narrow_way"])
    case = load_scenario("hetero_vanilla")
    for bad in (0, math.nan, "5"):
        with pytest.raises(ValueError, match="^time_limit must be a positive number"):
            experiments.evaluate_policy(still, [case], time_limit=bad)
