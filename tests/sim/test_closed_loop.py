"""End-to-end closed-loop behaviour: every planner on a short narrow-way run, and the paper's
qualitative findings (T-intersection back-off, open-area clearances, heterogeneous agents).

These runs compile the planners' batched solvers once per shape (tens of seconds each on two
cores), so the scenarios below share shapes where they can.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from ipgsim.analysis.metrics import min_clearance
from ipgsim.scenarios.model import PLANNER_NAMES
from ipgsim.scenarios.paper import paper_cases
from ipgsim.scenarios.schema import geometry_problems, load_scenario
from ipgsim.sim.loop import SimConfig, run
from ipgsim.sim.outcome import OutcomeRules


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
    # and, where the agent followed it (no fallback, no fault), the executed step is the
    # plan's first: the control applied is the agent's own first planned control
    own = ~(ep.fallback.astype(bool) | ep.faults)
    assert own.sum() >= K  # at least half the agent-steps follow the fresh plan
    np.testing.assert_allclose(ep.states[1:][own], ep.plans[:, :, 1][own], atol=1e-9)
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
        _check_predictions(ep, method)
    assert ep.outcome().status in ("success", "deadlock", "collision")
    assert (ep.iterations > 0).all() and np.isfinite(ep.cost).all()


def _check_predictions(ep, method: str) -> None:
    """What each recorded prediction must be, by the predicting planner's rule."""
    ts, sc = ep.scenario.ts, ep.scenario
    for k, i, j in zip(*np.nonzero(np.isfinite(ep.predictions[..., 0, 0])), strict=True):
        pred = ep.predictions[k, i, j]  # (T+1, 4): agent i's prediction of agent j
        # every prediction starts where the predicted agent is
        np.testing.assert_allclose(pred[0], ep.states[k, j], atol=1e-9)
        if method in ("vanilla", "brake"):
            # constant velocity, by hand: straight on at the current speed and heading
            t = ts * np.arange(len(pred))
            x, y, th, v = ep.states[k, j]
            expect = np.stack(
                [x + t * v * np.cos(th), y + t * v * np.sin(th), 0 * t + th, 0 * t + v], -1
            )
            np.testing.assert_allclose(pred, expect, atol=1e-9)
            continue
        if method == "centralized":
            # one joint game: i's prediction of j is j's own plan
            np.testing.assert_allclose(pred, ep.plans[k, j], atol=1e-9)
        # a path of the game: Euler unicycle steps under controls within agent j's bounds
        step = pred[:-1]
        np.testing.assert_allclose(
            pred[1:, :2],
            step[:, :2]
            + ts * step[:, 3:4] * np.stack([np.cos(step[:, 2]), np.sin(step[:, 2])], -1),
            atol=1e-9,
        )
        u = np.diff(pred[:, [3, 2]], axis=0) / ts  # (accel, yaw rate)
        a = sc.params[j]
        assert (u >= np.asarray(a.u_min) - 1e-6).all() and (u <= np.asarray(a.u_max) + 1e-6).all()


def test_same_seedless_run_is_repeatable(short_case):
    a = run(short_case)
    b = run(short_case)
    np.testing.assert_array_equal(a.states, b.states)


def test_t_intersection_ipg_backs_off_centralized_waits():
    sc = load_scenario("t_intersection")
    ipg = run(sc.with_method("ipg"))
    cen = run(sc.with_method("centralized"))
    assert ipg.outcome().status == "success" and cen.outcome().status == "success"
    # IPG: agent 0 (from the stem) enters the junction (the square |x|, |y| < 0.6 m) first,
    # and first sees agent 1 only then: its body (r = 0.4 m) already in the junction
    # (y > -1.0 m) while agent 1's is not yet (x > 1.0 m); then it reverses for a stretch (at
    # least 0.5 s below -0.1 m/s) to let agent 1 pass.
    enter0 = int(np.argmax(ipg.states[:, 0, 1] > -1.0))
    enter1 = int(np.argmax(ipg.states[:, 1, 0] < 1.0))
    assert 0 < enter0 < enter1
    first = int(np.argmax(ipg.visible[:, 0, 1]))
    assert ipg.visible[:, 0, 1].any() and enter0 <= first < enter1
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
    # the IPG agent itself arrives: success by the published rule (a sum of distances < 1 m)
    # would also hold with the other agent at its goal and the IPG one 0.9 m short, so the
    # run goes on until each agent is within 0.5 m of its goal
    each = run(sc, SimConfig(rules=OutcomeRules(success_rule="each", success_tol=0.5)))
    assert each.outcome().status == "success" and each.outcome().arrival_times[ipg] is not None
    assert min_clearance(each.states, np.array([a.radius for a in sc.params])).min() > 0.0
    assert min_clearance(ep.states, np.array([a.radius for a in sc.params])).min() > 0.0


def test_brake_accel_by_hand():
    from ipgsim.core.agents import AgentParams
    from ipgsim.planning.planners import brake_accel

    p = AgentParams(goal=(0.0, 0.0, 0.0, 0.0), u_min=(-2.0, -1.0), u_max=(1.5, 1.0))
    assert brake_accel(1.0, p, 0.1) == -2.0  # at the deceleration limit
    assert brake_accel(0.05, p, 0.1) == pytest.approx(-0.5)  # to standstill, no overshoot
    assert brake_accel(-1.0, p, 0.1) == 1.5  # reversing: the acceleration limit brakes
    assert brake_accel(0.0, p, 0.1) == 0.0


def test_vanilla_keeps_its_previous_plan_and_brake_stops_when_the_plan_collides():
    """Published case 0: from step 17 agent 1's fresh plans collide. Vanilla then follows its
    previous plan, shifted by a step (the paper's rule), and brake decelerates at its limit."""
    sc = replace(paper_cases()[0], time_limit=2.2)
    ep = run(sc.with_method("vanilla"))
    fb = np.argwhere(ep.fallback.astype(bool))
    assert len(fb) >= 3 and all(k >= 1 for k, _ in fb)
    for k, i in fb:
        np.testing.assert_allclose(ep.plans[k, i, :-1], ep.plans[k - 1, i, 1:], atol=1e-12)
        np.testing.assert_allclose(ep.states[k + 1, i], ep.plans[k - 1, i, 2], atol=1e-12)
    ep = run(sc.with_method("brake"))
    fb = np.argwhere(ep.fallback.astype(bool))
    assert len(fb) >= 3
    ts = sc.ts
    for k, i in fb:
        a_min = sc.params[i].u_min[0]
        v = ep.states[k, i, 3]
        assert ep.controls[k, i, 0] == pytest.approx(max(a_min, -v / ts))
        assert ep.states[k + 1, i, 3] == pytest.approx(v + ts * ep.controls[k, i, 0])
        assert ep.states[k + 1, i, 3] < v  # slowing down


def test_brake_steers_as_its_plan_does_and_vanilla_has_no_fallback_at_its_first_step():
    """What the two baselines do with a colliding plan, by hand. Brake: the yaw rates are the
    plan's own, the accelerations brake at the limit (-2 m/s^2 from 0.5 m/s: -2, -2, then
    -1 to reach 0 exactly, then 0). Vanilla: with no previous plan (the first step) it keeps
    the fresh plan and does not count a fallback; with one it follows it."""
    from ipgsim.planning.planners import PLANNERS, PlannerConfig

    sc = paper_cases()[0]
    T = sc.horizon
    U = np.column_stack([np.full(T, 0.7), np.linspace(-0.5, 0.5, T)])
    x = np.array([0.0, 0.0, 0.0, 0.5])
    brake = PLANNERS["brake"](sc, [0, 1], PlannerConfig())
    got, fell = brake._choose(0, x, U, None, True, True, None)
    assert fell and got.shape == U.shape
    np.testing.assert_array_equal(got[:, 1], U[:, 1])
    assert got[:4, 0].tolist() == pytest.approx([-2.0, -2.0, -1.0, 0.0])
    assert not got[4:, 0].any()
    same, fell = brake._choose(0, x, U, None, True, False, None)  # no collision: its plan
    assert not fell and same is U
    vanilla = PLANNERS["vanilla"](sc, [0, 1], PlannerConfig())
    prev = np.zeros_like(U)
    kept, fell = vanilla._choose(0, x, U, prev, False, True, None)
    assert not fell and kept is U
    kept, fell = vanilla._choose(0, x, U, prev, True, True, None)
    assert fell and kept is prev


def test_ipg_warm_starts_from_its_previous_solution(short_case, monkeypatch):
    """Each step's solve starts from the solution of the step before (the memory it is given
    holds it), shifted by one step: controls, and the multipliers of every stage."""
    from ipgsim.planning import planners
    from ipgsim.sim.loop import ClosedLoop

    calls = []
    real = planners.solve_rows

    def spy(params, x0, memory, config, *a, **k):
        out = real(params, x0, memory, config, *a, **k)
        calls.append((params, x0, memory, config, out[0]))
        return out

    monkeypatch.setattr(planners, "solve_rows", spy)
    loop = ClosedLoop(short_case.with_method("ipg"))
    for _ in range(3):
        loop.step()
    assert len(calls) == 3 and not np.asarray(calls[0][2].started).any()
    for before, (params, x0, memory, config, _) in zip(calls, calls[1:], strict=False):
        sol = before[4]
        assert np.asarray(memory.started).all() and np.asarray(memory.dual_ok).all()
        np.testing.assert_array_equal(np.asarray(memory.U), np.asarray(sol.U))
        prepare = planners._batched(config.solver, config.warm_duals, "vmap")[0]
        U0, duals0, _ = prepare(params, x0, memory)
        U, lam = np.asarray(sol.U), np.asarray(sol.duals.lam)
        np.testing.assert_array_equal(np.asarray(U0)[:, :-1], U[:, 1:])
        np.testing.assert_array_equal(np.asarray(U0)[:, -1], U[:, -1])
        np.testing.assert_array_equal(np.asarray(duals0.lam)[:, :-1], lam[:, 1:])
        np.testing.assert_array_equal(np.asarray(duals0.lam_eq), np.asarray(sol.duals.lam_eq))


def test_without_warm_duals_each_step_starts_from_fresh_multipliers(short_case, monkeypatch):
    """``warm_duals=False``: the controls are still warm-started (shifted), but every step's
    multipliers and penalties are the fresh ones of the shifted plan, also where the previous
    step's solve had updated its own (which a warm start would carry over); the closed loop
    runs on, finite."""
    import jax

    from ipgsim.planning import planners
    from ipgsim.planning.planners import PlannerConfig
    from ipgsim.sim.loop import ClosedLoop

    calls = []
    real = planners.solve_rows

    def spy(params, x0, memory, config, *a, **k):
        calls.append((params, x0, memory, config))
        return real(params, x0, memory, config, *a, **k)

    def same(a, b):
        return all(
            np.array_equal(np.asarray(x), np.asarray(y))
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
        )

    monkeypatch.setattr(planners, "solve_rows", spy)
    cfg = SimConfig(planner=PlannerConfig(warm_duals=False))
    loop = ClosedLoop(short_case.with_method("ipg"), cfg)
    for _ in range(6):
        loop.step()
    assert np.isfinite(loop.x).all() and len(calls) == 6
    carried = 0
    for params, x0, memory, config in calls[1:]:
        assert not config.warm_duals and np.asarray(memory.started).all()
        prepare = planners._batched(config.solver, False, "vmap")[0]
        U0, duals0, _ = prepare(params, x0, memory)
        np.testing.assert_array_equal(np.asarray(U0)[:, :-1], np.asarray(memory.U)[:, 1:])
        warm = planners._batched(config.solver, True, "vmap")
        assert same(duals0, warm[2](params, x0, U0)[1])  # fresh for the shifted plan
        carried += not same(duals0, warm[0](params, x0, memory)[1])
    assert carried >= 1  # a warm start would have carried updated multipliers somewhere


def test_vanilla_resolve_executes_a_solve_from_zero():
    """``fallback="resolve"`` (the published code): where vanilla's plan collides it follows
    a solve from zero controls instead of its previous plan. Without rescues, that is the plan
    a vanilla agent with no memory makes at the same joint state, so a fresh closed loop
    started there gives it back."""
    from ipgsim.planning.planners import PlannerConfig
    from ipgsim.sim.loop import ClosedLoop

    sc = replace(paper_cases()[0], time_limit=2.2).with_method("vanilla")
    cfg = SimConfig(planner=PlannerConfig(fallback="resolve", rescue_iter=0))
    ep = run(sc, cfg)
    fb = [(int(k), int(i)) for k, i in np.argwhere(ep.fallback.astype(bool)) if k >= 1]
    assert fb
    for k, i in fb:
        np.testing.assert_allclose(ep.states[k + 1, i], ep.plans[k, i, 1], atol=1e-12)
        # not the previous plan shifted (the paper's rule)
        assert np.abs(ep.plans[k, i, :-1] - ep.plans[k - 1, i, 1:]).max() > 1e-3

    def started_at(k):  # the case from the joint state of step k (None: not a valid start)
        starts = [tuple(float(v) for v in ep.states[k, j]) for j in range(sc.n_agents)]
        agents = tuple(replace(a, start=s) for a, s in zip(sc.agents, starts, strict=True))
        there = replace(sc, agents=agents)
        return None if geometry_problems(there) else there

    # (a body within the collision tolerance of a post is not a valid start)
    k, i, there = next((k, i, t) for k, i in fb if (t := started_at(k)) is not None)
    fresh = ClosedLoop(there, cfg)
    fresh.step()
    np.testing.assert_allclose(fresh.episode().plans[0, i], ep.plans[k, i], atol=1e-9)


def test_a_rescue_solves_only_the_row_whose_plan_collides():
    """Three games in one batch, solved with a budget of 2 iterations from zero controls:
    only the middle one (a head-on meeting at 1.5 m/s) ends with colliding plans. The rescue
    gives that row more iterations until its plan is clear; the other rows are untouched
    (bit for bit), and the rescued plan is still the rollout of its controls."""
    import jax

    from ipgsim.core.agents import AgentParams
    from ipgsim.core.world import World
    from ipgsim.game.potential import GameOptions, imagined_game
    from ipgsim.planning.planners import (
        CLOSED_LOOP_SOLVER,
        PlannerConfig,
        _init_memory,
        _stack,
        solve_rows,
    )

    w = World((-10, -10, 10, 10))
    opts = GameOptions(terminal="constraint", horizon=40, ts=0.1)

    def game(goal_b):
        a = AgentParams(goal=(6.0, 0.0, 0.0, 0.0), safety=1.2)
        return imagined_game([a, AgentParams(goal=goal_b, safety=1.2)], 0, w, opts)

    rows = [  # (the other's goal, joint start): parallel lanes, head-on, parallel lanes
        ((6.0, 5.0, 0.0, 0.0), [0, 0, 0, 1.0, 0, 5, 0, 1.0]),
        ((0.0, 0.05, math.pi, 0.0), [0, 0, 0, 1.5, 3.0, 0.05, math.pi, 1.5]),
        ((6.0, -5.0, 0.0, 0.0), [0, 0, 0, 1.0, 0, -5, 0, 1.0]),
    ]
    params = _stack([game(g) for g, _ in rows])
    x0 = jax.numpy.asarray([s for _, s in rows], dtype=float)
    out = {}
    for rescue_iter in (100, 0):
        cfg = PlannerConfig(solver=replace(CLOSED_LOOP_SOLVER, max_iter=2), rescue_iter=rescue_iter)
        mem = _init_memory(params, 3, 2, 40, cfg.solver)
        out[rescue_iter] = solve_rows(params, x0, mem, cfg)
    (sol, viol, rescued), (sol0, viol0, _) = out[100], out[0]
    assert viol0[1] > 0.5 and viol0[0] == viol0[2] == 0.0  # without: the middle plans collide
    assert rescued.tolist() == [False, True, False]
    assert viol[1] <= cfg.plan_tol and int(sol.iterations[1]) > 2
    for r in (0, 2):
        np.testing.assert_array_equal(np.asarray(sol.U[r]), np.asarray(sol0.U[r]))
    # the rescued row's states are the unicycle rollout of its controls (Euler, by hand)
    X, U = np.asarray(sol.X[1]).reshape(41, 2, 4), np.asarray(sol.U[1]).reshape(40, 2, 2)
    x = X[0].copy()
    for k in range(40):
        px, py, th, v = x.T
        x = np.stack(
            [
                px + 0.1 * v * np.cos(th),
                py + 0.1 * v * np.sin(th),
                th + 0.1 * U[k, :, 1],
                v + 0.1 * U[k, :, 0],
            ],
            1,
        )
        np.testing.assert_allclose(X[k + 1], x, atol=1e-9)
    gap = np.linalg.norm(X[:, 0, :2] - X[:, 1, :2], axis=1).min() - 0.8
    assert gap >= -cfg.plan_tol  # bodies (0.4 m each) apart up to the plan tolerance


@pytest.mark.parametrize(
    ("method", "speeds", "want_stalled", "want_nudged"),
    [
        # centralized: one joint row, stalled when any agent is; the detours move the agent
        # that stands still, not always agent 0
        ("centralized", (1.0, 0.0), [True], [1]),
        ("centralized", (0.0, 0.0), [True], [0]),
        ("centralized", (1.0, 1.0), [False], [0]),
        # ipg: a row per ego (agent r's imagined game), each nudging its own ego
        ("ipg", (1.0, 0.0), [False, True], [0, 1]),
    ],
)
def test_a_stall_rescue_starts_the_agent_that_stands_still(
    monkeypatch, method, speeds, want_stalled, want_nudged
):
    """Published case 0 at step 5, both agents far from their goals: an agent slower than
    ``stall_speed`` is stalled. The solve gets which rows are stalled and, per row, the slot
    whose agent the detours start creeping forward (checked by hand: the slot's agent, in
    that row's slot order, is the stalled one)."""
    from ipgsim.planning import planners
    from ipgsim.planning.planners import PLANNERS, PlannerConfig, StepContext

    sc = paper_cases()[0].with_method(method)
    pl = PLANNERS[method](sc, [0, 1], PlannerConfig())
    states = sc.starts.copy()
    states[:, 3] = speeds
    seen = {}

    class Stop(Exception):
        pass

    def spy(params, x0, memory, config, stalled=None, ego_slot=None, episode_rows=None):
        seen.update(stalled=np.asarray(stalled).tolist(), slot=np.asarray(ego_slot).tolist())
        raise Stop

    monkeypatch.setattr(planners, "solve_rows", spy)
    with pytest.raises(Stop):
        pl.plan(StepContext(5, states, np.ones((2, 2), bool)), pl.init_memory())
    assert seen["stalled"] == want_stalled
    slots = pl.game_slots(StepContext(5, states, np.ones((2, 2), bool)))
    nudged = [int(slots[r][s]) for r, s in enumerate(seen["slot"])]
    assert nudged == want_nudged
    # and the detour guess moves that slot only: 0.5 m/s^2 and 0.6 rad/s for 1 s
    U = planners._detour(np.zeros((len(seen["slot"]), 40, 4)), np.array(seen["slot"]), 1.0, 0.1)
    for r, s in enumerate(seen["slot"]):
        np.testing.assert_array_equal(U[r, :10, 2 * s : 2 * s + 2], [[0.5, 0.6]] * 10)
        assert not U[r, :, 2 * (1 - s) : 2 * (1 - s) + 2].any() and not U[r, 10:].any()


def test_the_stall_rule_spares_the_first_step_and_agents_near_their_goals():
    """Both agents of published case 0 stand still (v = 0). At step 0 nobody is stalled (every
    run starts at rest); later an agent is stalled only while farther than ``stall_distance``
    (1 m) from its goal: agent 0 moved to 0.9 m from its goal is not, at 1.1 m it is."""
    from ipgsim.planning.planners import PLANNERS, PlannerConfig, StepContext

    sc = paper_cases()[0].with_method("ipg")
    pl = PLANNERS["ipg"](sc, [0, 1], PlannerConfig())
    vis = np.ones((2, 2), bool)
    states = sc.starts.copy()
    states[:, 3] = 0.0
    assert pl.slow_agents(StepContext(0, states, vis)).tolist() == [False, False]
    assert pl.slow_agents(StepContext(1, states, vis)).tolist() == [True, True]
    goal = np.asarray(sc.goals[0, :2])
    for gap, want in ((0.9, False), (1.1, True)):
        near = states.copy()
        near[0, :2] = goal + [gap, 0.0]
        assert pl.slow_agents(StepContext(3, near, vis)).tolist() == [want, True]
    slow = states.copy()
    slow[1, 3] = 0.06  # above the 0.05 m/s stall speed
    assert pl.slow_agents(StepContext(3, slow, vis)).tolist() == [True, False]


@pytest.mark.parametrize("which", ["narrow_way", 0, 2, 3])
def test_ipg_passes_the_narrow_way(which):
    """The paper's headline on the built-in narrow way and three published cases: case 0
    (where cheaper solver settings collided), case 2 (the "after you" case, a knife edge of
    the solver's settings) and case 3 (where the authors' own code deadlocks today): every
    IPG run ends in success, with the bodies never overlapping by more than the 0.15 m
    collision tolerance, within the published 10 s."""
    sc = load_scenario("narrow_way") if which == "narrow_way" else paper_cases()[which]
    ep = run(replace(sc, time_limit=10.0).with_method("ipg"))
    o = ep.outcome()
    assert o.status == "success", (sc.name, o.status)
    assert o.completion_time is not None and o.completion_time < 10.0
    radii = np.array([a.radius for a in sc.params])
    assert min_clearance(ep.states, radii).min() >= -0.15
    # the posts and the walls, by hand: centre-to-centre distance minus both radii
    p = ep.states[..., :2]
    for c in sc.world.circles:
        gap = np.linalg.norm(p - np.asarray(c.center), axis=-1) - c.radius - radii
        assert gap.min() >= -0.15
    x0, y0, x1, y1 = sc.world.boundary
    margin = np.minimum.reduce([p[..., 0] - x0, x1 - p[..., 0], p[..., 1] - y0, y1 - p[..., 1]])
    assert (margin - radii).min() >= -0.15


@pytest.mark.parametrize("method", ["ipg", "centralized", "vanilla"])
def test_a_goal_heading_a_whole_turn_away_drives_the_same(short_case, method):
    """A heading is an angle: the same goal written a turn away (theta_g - 2 pi for one agent,
    + 2 pi for the other) gives the same run, where comparing the numbers would make each
    agent turn a full circle to match them."""
    turned = replace(
        short_case,
        agents=tuple(
            replace(
                s,
                params=replace(
                    s.params, goal=(*s.params.goal[:2], s.params.goal[2] + d, s.params.goal[3])
                ),
            )
            for s, d in zip(short_case.agents, (-2 * math.pi, 2 * math.pi), strict=True)
        ),
    )
    base = run(short_case.with_method(method))
    other = run(turned.with_method(method))
    # (comparing the numbers, the states parted by 0.56 m (ipg) and 0.98 m (vanilla) here)
    np.testing.assert_allclose(other.states, base.states, atol=1e-6)
