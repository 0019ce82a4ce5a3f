"""End-to-end closed-loop behaviour: every planner on a short narrow-way run, and the paper's
qualitative findings (T-intersection back-off, open-area clearances, heterogeneous agents).

These runs compile the planners' batched solvers once per shape (tens of seconds each on two
cores), so the scenarios below share shapes where they can.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from ipgsim.metrics import min_clearance
from ipgsim.scenarios import PLANNER_NAMES, load_scenario, paper_cases
from ipgsim.sim import SimConfig, run


@pytest.fixture(scope="module")
def short_case():
    # A published case, shortened to 1.5 s: every planner must produce finite, bounded
    # controls and plans, and record everything with the documented shapes.
    return replace(paper_cases()[1], time_limit=1.5)


@pytest.mark.parametrize("method", PLANNER_NAMES)
def test_every_planner_runs(short_case, method):
    ep = run(short_case.with_method(method))
    K, N, T = ep.n_steps, 2, short_case.horizon
    assert K == 15
    assert ep.states.shape == (K + 1, N, 4) and np.isfinite(ep.states).all()
    assert ep.controls.shape == (K, N, 2)
    lo = np.array([a.u_min for a in short_case.params])
    hi = np.array([a.u_max for a in short_case.params])
    assert (ep.controls >= lo - 1e-12).all() and (ep.controls <= hi + 1e-12).all()
    assert ep.plans.shape == (K, N, T + 1, 4) and np.isfinite(ep.plans).all()
    # each plan starts at the state the agent planned from
    np.testing.assert_allclose(ep.plans[:, :, 0], ep.states[:-1], atol=1e-9)
    assert ep.predictions.shape == (K, N, N, T + 1, 4)
    assert ep.visible.shape == (K, N, N) and ep.visible[:, [0, 1], [0, 1]].all()
    # nobody predicts itself; 'ignore' predicts nobody; the others predict whom they see
    assert np.isnan(ep.predictions[:, [0, 1], [0, 1]]).all()
    seen = ep.visible[:, 0, 1]
    pred01 = np.isfinite(ep.predictions[:, 0, 1]).all(axis=(-1, -2))
    if method == "ignore":
        assert not pred01.any()
    else:
        assert (pred01 == seen).all()
    assert ep.outcome().status in ("success", "deadlock", "collision")
    assert (ep.iterations > 0).all() and np.isfinite(ep.cost).all()


def test_same_seedless_run_is_repeatable(short_case):
    a = run(short_case)
    b = run(short_case)
    np.testing.assert_array_equal(a.states, b.states)


def test_t_intersection_ipg_backs_off_centralized_waits():
    sc = load_scenario("t_intersection")
    ipg = run(sc.with_method("ipg"))
    cen = run(sc.with_method("centralized"))
    assert ipg.outcome().status == "success" and cen.outcome().status == "success"
    # IPG: agent 0 (from the stem) first sees agent 1 only at the junction (y > -1.2 m),
    # then reverses for a stretch (at least 0.5 s below -0.1 m/s) to let it pass.
    first = int(np.argmax(ipg.visible[:, 0, 1]))
    assert ipg.visible[:, 0, 1].any() and ipg.states[first, 0, 1] > -1.2
    v = ipg.states[first:, 0, 3]
    assert v.min() < -0.3
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, v < -0.1, 0])))[::2]
    assert runs.max() >= 5
    # Centralized: agent 0 never reverses, and waits in the stem (y < -0.6, the junction's
    # edge) until agent 1 has passed the stem (x < 0).
    assert cen.states[:, 0, 3].min() > -0.05
    passed = int(np.argmax(cen.states[:, 1, 0] < 0.0))
    assert (cen.states[: passed + 1, 0, 1] < -0.6).all()


def test_open_area_largest_safety_keeps_largest_clearance():
    sc = load_scenario("open_area")
    ep = run(sc)
    assert ep.outcome().status == "success"
    clearance = min_clearance(ep.states, np.array([a.radius for a in sc.params]))
    big = int(np.argmax([a.safety for a in sc.params]))
    assert clearance[big] == clearance.max() and clearance[big] > clearance.min() + 0.1


@pytest.mark.parametrize("name", ["hetero_vanilla", "hetero_ignore"])
def test_ipg_reaches_goal_against_non_cooperative_agents(name):
    sc = load_scenario(name)
    ep = run(sc, SimConfig())
    o = ep.outcome()
    ipg = sc.planners.index("ipg")
    assert o.status == "success"
    assert (
        o.arrival_times[ipg] is not None
        or math.dist(ep.states[-1, ipg, :2], sc.agents[ipg].params.goal[:2]) < 1.0
    )
    assert min_clearance(ep.states, np.array([a.radius for a in sc.params])).min() > 0.0
