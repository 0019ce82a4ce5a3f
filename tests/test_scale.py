"""Many agents and batching across episodes: the neighbour limit bounds each IPG game, the
lockstep engine reproduces ``sim.run``, and a 16-agent crowd stays finite and collision-free.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from ipgsim.batched import run_lockstep
from ipgsim.families import get_family
from ipgsim.metrics import overlaps
from ipgsim.planners import IPGPlanner, PlannerConfig, StepContext, make_planners
from ipgsim.scenarios import load_scenario
from ipgsim.sim import SimConfig, run

# ---------------------------------------------------------------------------------------------
# (b) lockstep == loop


def test_lockstep_equals_sim_run_case_by_case():
    """Three narrow-way family cases stepped together give the episodes ``sim.run`` gives one
    at a time: equal outcomes and step counts, states within 1e-8 m (the claim of
    :mod:`ipgsim.batched`). 2 s each keeps the test short; every step is compared. Solver
    iteration counts may differ by a few where a row ends near its tolerance (measured), so
    they are not compared; the states they produce still agree within 1e-8 m."""
    fam = get_family("narrow_way")
    cases = [fam.case(5, k) for k in range(3)]
    config = SimConfig(max_time=2.0)
    batched = run_lockstep(cases, config)
    assert len(batched) == 3
    for sc, ep_b in zip(cases, batched, strict=True):
        ep_l = run(sc, config)
        assert ep_b.scenario == sc
        assert ep_b.n_steps == ep_l.n_steps
        assert ep_b.outcome(2.0).status == ep_l.outcome(2.0).status
        assert ep_b.failure == ep_l.failure
        assert np.isfinite(ep_b.states).all()
        np.testing.assert_allclose(ep_b.states[..., :2], ep_l.states[..., :2], rtol=0, atol=1e-8)
        np.testing.assert_allclose(ep_b.states, ep_l.states, rtol=0, atol=1e-8)
        np.testing.assert_array_equal(ep_b.visible, ep_l.visible)


# ---------------------------------------------------------------------------------------------
# (c) neighbour limit


def test_ipg_game_size_is_bounded_by_max_neighbors():
    """In the 8-agent circle swap every IPG ego sees all 7 others, but its game holds itself
    and only its ``max_neighbors`` (default 4) nearest: 5 slots per solve row, whatever N."""
    sc = load_scenario("circle_swap_8")
    cfg = PlannerConfig()
    assert cfg.max_neighbors == 4
    (planner,) = make_planners(sc, cfg)
    assert isinstance(planner, IPGPlanner)
    assert planner.n_slots == cfg.max_neighbors + 1
    assert planner.init_memory().U.shape == (8, sc.horizon, 2 * planner.n_slots)
    vis = np.ones((8, 8), bool)
    slots = planner._slots(StepContext(0, sc.starts, vis))
    assert slots.shape == (8, 5)
    p = sc.starts[:, :2]
    for ego, row in enumerate(slots):
        assert row[0] == ego and len(set(row)) == 5
        d = np.linalg.norm(p - p[ego], axis=1)
        d[ego] = np.inf
        # the four chosen are the four nearest (ties broken by index order are allowed)
        assert d[row[1:]].max() <= np.sort(d)[3] + 1e-12

    # the same bound in a closed-loop run: at most 4 agents predicted per ego and step
    ep = run(sc, SimConfig(max_time=0.4))
    assert ep.n_steps == 4
    predicted = np.isfinite(ep.predictions[..., 0]).all(axis=-1)  # (K, N, N)
    seen = ep.visible & ~np.eye(8, dtype=bool)
    assert (seen.sum(-1) > cfg.max_neighbors).all()  # the limit binds
    assert (predicted.sum(-1) == cfg.max_neighbors).all()
    assert not (predicted & ~seen).any()
    assert not predicted[:, np.arange(8), np.arange(8)].any()


# ---------------------------------------------------------------------------------------------
# (a) sixteen agents

SIXTEEN_TIME = 1.0  # s simulated; ~40 s of wall time on 2 shared cores (1-9 s per step)


def test_sixteen_agent_circle_swap_first_second_is_finite_and_collision_free():
    """The built-in ``circle_swap_16`` (16 IPG agents, default settings, 5-agent games) over
    its first ``SIXTEEN_TIME`` = 1.0 s only (10 steps): the full 25 s run takes far longer than
    a test may (measured on 2 shared cores: ~1 s per step, up to ~9 s for steps with rescue
    solves). Over that second every state is finite, no two bodies touch (a stricter check
    than ``collision_tol``), every ego predicts exactly ``max_neighbors`` others and every
    agent has moved towards its goal.

    Measured beyond it (see the skipped test below): with the default settings the run
    *collides* at t = 2.2 s (step 22: two ring neighbours, which are in each other's games,
    overlap by 0.17 m > ``collision_tol`` = 0.15 m; first contact at 1.8 s): all agents head
    for the centre at 2-4 m/s. ``terminal="cost"`` (weight 100) collides at 2.3 s too. So the
    issue's "16 agents without collision" is not met by this scenario and planner yet."""
    sc = load_scenario("circle_swap_16")
    assert sc.n_agents == 16 and set(sc.planners) == {"ipg"}
    ep = run(sc, SimConfig(max_time=SIXTEEN_TIME))
    assert ep.n_steps == round(SIXTEEN_TIME / sc.ts)  # no early stop: no collision, no failure
    assert ep.failure is None
    assert np.isfinite(ep.states).all() and np.isfinite(ep.controls).all()
    radii = np.array([a.radius for a in sc.params])
    tol = ep.rules.collision_tol
    for x in ep.states:
        o = overlaps(x, radii, sc.world)
        assert o["pairs"].max() <= min(tol, 0.0)  # not even a touch (measured: >= 0.8 m gaps)
        assert o["boundary"].max() <= min(tol, 0.0)
    assert ep.outcome(SIXTEEN_TIME).status == "deadlock"  # still on the way, no collision
    predicted = np.isfinite(ep.predictions[..., 0]).all(axis=-1)
    assert (predicted.sum(-1) == PlannerConfig().max_neighbors).all()
    d0 = np.linalg.norm(ep.states[0, :, :2] - sc.goals[:, :2], axis=1)
    d1 = np.linalg.norm(ep.states[-1, :, :2] - sc.goals[:, :2], axis=1)
    assert (d1 < d0 - 0.05).all()


@pytest.mark.skipif(
    not os.environ.get("IPGSIM_SLOW_TESTS"), reason="minutes of wall time; IPGSIM_SLOW_TESTS=1"
)
@pytest.mark.xfail(strict=True, reason="measured: collides at 2.2 s with the default settings")
def test_sixteen_agent_circle_swap_full_run():
    """The full 25 s run: success without collision is the issue's goal; it is not met yet."""
    sc = load_scenario("circle_swap_16")
    ep = run(sc, SimConfig(record_plans=False))
    assert np.isfinite(ep.states).all()
    assert ep.outcome().status == "success"
