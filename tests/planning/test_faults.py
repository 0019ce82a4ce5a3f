"""Fault injection: planners that return NaN must never corrupt the simulated state."""

from dataclasses import replace

import numpy as np
import pytest

from ipgsim.planning import planners
from ipgsim.scenarios.paper import paper_cases
from ipgsim.sim.loop import SimConfig, run


@pytest.fixture(scope="module")
def case():
    return replace(paper_cases()[1], time_limit=2.0).with_method("ipg")


def _inject(monkeypatch, bad_steps, agent=0):
    original = planners.IPGPlanner.plan

    def faulty(self, ctx, memory):
        outs, mem = original(self, ctx, memory)
        if ctx.step in bad_steps:
            i = self.egos.index(agent)
            o = outs[i]
            outs[i] = o._replace(u=np.array([np.nan, np.inf]), controls=o.controls * np.nan)
        return outs, mem

    monkeypatch.setattr(planners.IPGPlanner, "plan", faulty)


def test_nan_steps_are_replaced_and_counted(monkeypatch, case):
    clean = run(case)
    _inject(monkeypatch, bad_steps={3, 4, 9})
    ep = run(case)
    assert np.isfinite(ep.states).all() and np.isfinite(ep.controls).all()
    assert ep.faults[:, 0].nonzero()[0].tolist() == [3, 4, 9]
    assert not ep.faults[:, 1].any()
    # faulty steps 3 and 4 replay the plan agent 0 made at step 2, so its states follow it
    np.testing.assert_allclose(ep.states[3:6, 0], ep.plans[2, 0, 1:4], atol=1e-12)
    assert np.isnan(ep.plans[3, 0]).all()  # the faulty plan is not recorded as a plan
    assert ep.failure is None and ep.outcome().status != "solver_failure"
    # before the first fault the runs are identical
    np.testing.assert_array_equal(ep.states[:4], clean.states[:4])


def test_persistent_faults_end_in_solver_failure(monkeypatch, case):
    _inject(monkeypatch, bad_steps=set(range(5, 100)))
    ep = run(case, SimConfig(max_consecutive_faults=4))
    o = ep.outcome()
    assert o.status == "solver_failure" and "agent 0" in o.reason
    assert ep.n_steps == 5 + 4 and np.isfinite(ep.states).all()


def test_a_fault_before_any_plan_brakes_at_the_limit(monkeypatch, case):
    """At step 0 there is no previous plan to replay: the agent brakes at its deceleration
    limit towards standstill (its speed drops by ts * |u_min| per step, never below 0) and
    holds its heading."""
    _inject(monkeypatch, bad_steps={0, 1})
    a0 = case.agents[0]
    moving = replace(a0, start=(*a0.start[:3], 1.0))  # 1 m/s at the start
    ep = run(replace(case, agents=(moving, *case.agents[1:]), time_limit=0.5))
    a, th = case.params[0], a0.start[2]
    assert ep.faults[:2, 0].all() and not ep.faults[2:, 0].any()
    for k, v_next in ((0, 0.8), (1, 0.6)):  # 1.0 - 0.1 * 2 m/s^2, twice
        x, xn = ep.states[k, 0], ep.states[k + 1, 0]
        assert ep.controls[k, 0].tolist() == [a.u_min[0], 0.0]
        assert xn[3] == pytest.approx(v_next, abs=1e-12) and xn[2] == th
        np.testing.assert_allclose(xn[:2], x[:2] + 0.1 * x[3] * np.array([np.cos(th), np.sin(th)]))


def test_a_clean_step_resets_the_fault_count(monkeypatch, case):
    """``max_consecutive_faults`` counts faults in a row: runs of 3 broken by a clean step
    never reach 4, while the same faults without the break end the run at the fourth."""
    _inject(monkeypatch, bad_steps={2, 3, 4, 6, 7, 8, 10, 11, 12})
    ep = run(case, SimConfig(max_consecutive_faults=4))
    assert ep.failure is None and ep.outcome().status != "solver_failure"
    assert ep.faults[:, 0].sum() == 9
    monkeypatch.undo()  # else the second injection wraps the first
    _inject(monkeypatch, bad_steps={2, 3, 4, 5, 6})
    ep = run(case, SimConfig(max_consecutive_faults=4))
    assert ep.outcome().status == "solver_failure" and ep.n_steps == 2 + 4
