"""Your own policy as a row of Table I (:func:`ipgsim.analysis.experiments.evaluate_policy`),
checked
against the simulator's own runs: a policy that replays an IPG agent's recorded controls must
give that IPG run back."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ipgsim.analysis import experiments
from ipgsim.scenarios.paper import paper_cases
from ipgsim.sim.loop import SimConfig, run


class Replay:
    """Plays back recorded controls, one per call, and keeps what it was shown."""

    def __init__(self, controls: np.ndarray) -> None:
        self.controls, self.seen, self.resets = controls, [], []

    def reset(self, scenario) -> None:
        self.resets.append(scenario.name)
        self.seen = []

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(obs)
        return self.controls[len(self.seen) - 1]


def test_a_policy_replaying_an_ipg_agent_gives_its_run_back():
    """The other IPG agent plans from what it sees, whoever drives agent 0: with agent 0's
    recorded IPG controls played back, the run is the IPG run (states to 1e-9 m, the same
    outcome and times), and the policy was shown NavEnv's observation of each state."""
    sc = paper_cases()[0]
    config = SimConfig(max_time=10.0)
    ipg = run(sc.with_method("ipg"), config)
    policy = Replay(ipg.controls[:, 0])
    result, ep = experiments.run_policy_case(
        sc, policy, agent=0, config=config, brake_on_arrival=False
    )
    assert policy.resets == [sc.name]
    assert ep.n_steps == ipg.n_steps
    assert np.max(np.abs(ep.states - ipg.states)) < 1e-9
    assert ep.planner_of(0) == "external" and ep.planner_of(1) == "ipg"
    want = experiments.summarize_episode(ipg, "policy", (10.0,))
    assert result.status(10.0) == want.status(10.0) == "success"
    assert result.completion_time == pytest.approx(want.completion_time)
    assert result.arrival_times == pytest.approx(want.arrival_times)
    seen = np.array(policy.seen)
    assert seen.dtype == np.float32 and seen.shape == (ipg.n_steps, 8 + 5)
    assert np.allclose(seen[:, :4], ipg.states[:-1, 0], atol=1e-5)  # its own state
    assert np.allclose(seen[:, 4:8], sc.goals[0], atol=1e-5)  # its goal


def test_an_arrived_policy_agent_brakes_and_is_no_longer_asked():
    sc = paper_cases()[0]
    ipg = run(sc.with_method("ipg"), SimConfig(max_time=10.0))
    policy = Replay(ipg.controls[:, 0])
    _, ep = experiments.run_policy_case(sc, policy, config=SimConfig(max_time=10.0))
    arrived = ipg.outcome().arrival_times[0]
    k = round(arrived / sc.ts)
    assert len(policy.seen) == k  # asked up to its arrival, not after
    assert np.all(np.diff(np.abs(ep.states[k:, 0, 3])) <= 1e-12)  # slowing down to a stop


def test_evaluate_policy_makes_a_table_i_row_beside_the_baselines():
    """A steer-to-goal policy on two published cases: a row per method, counts that add up
    to the trials, centralized's run equal to sim.run's, progress after every run."""
    cases = paper_cases()[:2]

    def to_goal(obs: np.ndarray) -> list[float]:
        x, y, th, v, gx, gy = (float(a) for a in obs[:6])
        d = math.hypot(gx - x, gy - y)
        turn = math.atan2(gy - y, gx - x) - th
        turn = math.atan2(math.sin(turn), math.cos(turn))
        return [np.clip(min(1.0, d) - v, -2, 2), np.clip(2.0 * turn, -1.5, 1.5)]

    ticks = []
    out = experiments.evaluate_policy(
        to_goal, cases, agent=1, baselines=("ipg",), progress=lambda d, t: ticks.append((d, t))
    )
    assert ticks == [(k, 6) for k in range(1, 7)]
    assert list(out["methods"]) == ["policy", "centralized", "ipg"]
    for row in out["methods"].values():
        assert row["trials"] == 2
        assert row["success"] + row["deadlock"] + row["collision"] + row["solver_failure"] == 2
    by = {(c["case"], c["method"]): c for c in out["runs"]}
    assert len(by) == 6
    c0 = run(cases[0].with_method("centralized"), SimConfig(max_time=10.0)).outcome()
    assert by[(cases[0].name, "centralized")]["completion_time"] == pytest.approx(
        c0.completion_time
    )
    assert out["cases"] == "custom" and out["trials"] == 2 and out["time_limit"] == 10.0
    assert out["policy"] == {"label": "policy", "agent": 1, "others": "ipg"}
    # saved, it is a bench result: ipgsim report takes it
    from ipgsim import report

    report.check_payload(json.loads(json.dumps(out)))
    # settings are checked before any run
    for kw, says in (
        ({"baselines": ("fast",)}, "unknown method 'fast'"),
        ({"others": "fast"}, "unknown method 'fast'"),
        ({"agent": 2}, "agent 2 is not an agent of case"),
    ):
        with pytest.raises(ValueError, match=says):
            experiments.evaluate_policy(lambda o: pytest.fail("a run started"), cases, **kw)
    with pytest.raises(ValueError, match="label 'ipg' is the name of a method"):
        experiments.evaluate_policy(to_goal, cases, baselines=("ipg",), label="ipg")
    with pytest.raises(ValueError, match=r"config.max_time \(6 s\) is shorter than time_limit"):
        experiments.evaluate_policy(to_goal, cases, time_limit=8, config=SimConfig(max_time=6))
    with pytest.raises(ValueError, match="cases must hold at least one scenario"):
        experiments.evaluate_policy(to_goal, [])


def test_every_run_is_recorded_to_the_time_limit_it_is_counted_at():
    """A config without max_time: the policy's and the baselines' runs all go on to
    ``time_limit`` (here longer than the case's own 10 s), so the table can be made."""
    from ipgsim.sim.outcome import OutcomeRules

    out = experiments.evaluate_policy(
        lambda obs: [0.0, 0.0],  # stands still: the IPG agent cannot pass it in time
        paper_cases()[:1],
        time_limit=12.0,
        config=SimConfig(rules=OutcomeRules()),
    )
    runs = {c["method"]: c for c in out["runs"]}
    assert runs["policy"]["recorded_s"] == pytest.approx(12.0)
    assert out["methods"]["policy"]["deadlock"] == 1
    assert out["methods"]["centralized"]["success"] == 1
