"""Many agents and batching across episodes: the neighbour limit bounds each IPG game, the
lockstep engine reproduces ``sim.run``, and a 16-agent crowd stays finite and collision-free.
"""

from __future__ import annotations

import os

import jax
import numpy as np
import pytest

from ipgsim.planning.planners import IPGPlanner, PlannerConfig, StepContext, make_planners
from ipgsim.scenarios.families import get_family
from ipgsim.scenarios.schema import load_scenario
from ipgsim.sim.lockstep import run_lockstep
from ipgsim.sim.loop import SimConfig, run
from ipgsim.sim.outcome import overlaps

# ---------------------------------------------------------------------------------------------
# (b) lockstep == loop


def test_lockstep_equals_sim_run_case_by_case():
    """Three narrow-way family cases stepped together give the episodes ``sim.run`` gives one
    at a time: equal outcomes and step counts, states within 1e-6 m (the claim of
    :mod:`ipgsim.sim.lockstep`). 2 s each keeps the test short; every step is compared. Solver
    iteration counts may differ by a few where a row ends near its tolerance (measured), so
    they are not compared (measured state differences: up to 1.7e-8 m)."""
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
        np.testing.assert_allclose(ep_b.states[..., :2], ep_l.states[..., :2], rtol=0, atol=1e-6)
        np.testing.assert_allclose(ep_b.states, ep_l.states, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ep_b.visible, ep_l.visible)


def test_row_solves_map_equals_vmap():
    """A step's stacked games solved one row after another (``row_solves="map"``, the default
    on CPU) or vectorised (``"vmap"``) give the same closed loop up to rounding: 2 s of a
    narrow-way IPG case, and the first 0.2 s of the 8-agent circle swap (8 rows of 5-agent
    games, a step with rescues), with equal step counts and iterations and states within
    1e-6 m. (Measured: 2.2e-14 m on the narrow way; 6.5e-7 m on the swap after its step of
    rescues. The swap's solves stop at the 30-iteration cap, unconverged, so differences
    grow: at its third step one order's plan of one row overlaps by more than ``plan_tol``
    and is rescued, the other's does not, and the states part by 4.7 cm.)"""
    from dataclasses import replace

    narrow = get_family("narrow_way").case(5, 1)
    for sc, t in ((narrow, 2.0), (load_scenario("circle_swap_8"), 0.2)):
        eps = {
            mode: run(sc, SimConfig(max_time=t, planner=replace(PlannerConfig(), row_solves=mode)))
            for mode in ("map", "vmap")
        }
        a, b = eps["map"], eps["vmap"]
        assert a.n_steps == b.n_steps
        np.testing.assert_array_equal(a.iterations, b.iterations)
        np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-6)


def test_row_after_row_solves_take_a_budget_per_row():
    """Solved row after row, each row can have its own iteration budget (a rescue gives its
    padding rows 0): a row with budget 0 takes only the one iteration the solver's loop
    always takes, and the others come out bit for bit as under the shared scalar budget."""
    from ipgsim.planning import planners

    sc = load_scenario("narrow_way").with_method("vanilla")  # two single-agent rows
    cfg = PlannerConfig()
    (planner,) = make_planners(sc, cfg)
    params, x0 = planner.params, sc.starts[list(planner.egos)]
    prepare, solve, _ = planners._batched(cfg.solver, cfg.warm_duals, "map")
    U0, d0, r0 = prepare(params, x0, planner.init_memory())
    shared, v_shared = solve(params, x0, U0, d0, r0, 30)
    each, v_each = solve(params, x0, U0, d0, r0, np.array([30, 0], np.int32))
    assert int(shared.iterations[0]) > 0
    assert np.asarray(each.iterations).tolist() == [int(shared.iterations[0]), 1]
    for a, b in zip(jax.tree.leaves(shared), jax.tree.leaves(each), strict=True):
        np.testing.assert_array_equal(np.asarray(a)[0], np.asarray(b)[0])
    assert float(v_each[0]) == float(v_shared[0])


def test_row_solves_default_auto_maps_two_or_more_rows_on_cpu_and_is_checked():
    """The default is ``"auto"``: row after row on CPU from 2 games per episode step (the
    narrow way's two, the crowds), vectorised for a single game (the same work either way)
    and always on an accelerator; the explicit modes are taken as given."""
    import jax

    from ipgsim.planning.planners import AUTO_MAP_MIN_ROWS, row_mode

    assert PlannerConfig().row_solves == "auto"
    assert AUTO_MAP_MIN_ROWS == 2
    cpu = jax.default_backend() == "cpu"
    auto = PlannerConfig()
    for rows, expect in ((1, "vmap"), (2, "map"), (3, "map"), (16, "map")):
        assert row_mode(auto, rows) == (expect if cpu else "vmap")
    for mode in ("map", "vmap"):
        assert row_mode(PlannerConfig(row_solves=mode), 2) == mode
        assert row_mode(PlannerConfig(row_solves=mode), 16) == mode
    with pytest.raises(ValueError, match="row_solves"):
        row_mode(PlannerConfig(row_solves="loop"), 2)  # type: ignore[arg-type]


def test_auto_solves_rows_one_after_another_and_a_single_game_vectorised(monkeypatch):
    """What ``"auto"`` resolves to is what the planners compile: an open-area step (3 IPG
    games) and a narrow-way step (2) ask for the row-after-row solver, the centralized
    planner's one joint game for the vectorised one, on CPU (a step's rescues reuse the
    step's solver)."""
    import jax

    from ipgsim.planning import planners

    if jax.default_backend() != "cpu":
        pytest.skip("auto is vmap on an accelerator")
    asked = []
    real = planners._batched

    def spy(cfg, warm_duals, rows="vmap"):
        asked.append(rows)
        return real(cfg, warm_duals, rows)

    monkeypatch.setattr(planners, "_batched", spy)
    config = SimConfig(max_time=0.2, record_plans=False, planner=PlannerConfig(row_solves="auto"))
    for name, method, expect in (
        ("open_area", None, "map"),
        ("narrow_way", None, "map"),
        ("narrow_way", "centralized", "vmap"),
    ):
        asked.clear()
        sc = load_scenario(name)
        run(sc if method is None else sc.with_method(method), config)
        assert asked and set(asked) == {expect}, (name, asked)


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
    slots = planner.game_slots(StepContext(0, sc.starts, vis))
    assert slots.shape == (8, 5)
    p = sc.starts[:, :2]
    for ego, row in enumerate(slots):
        assert row[0] == ego and len(set(row)) == 5
        d = np.linalg.norm(p - p[ego], axis=1)
        d[ego] = np.inf
        # the four chosen are the four nearest (ties broken by index order are allowed)
        assert d[row[1:]].max() <= np.sort(d)[3] + 1e-12

    # the same bound in a closed-loop run, with max_obstacle_agents=0: exactly 4 agents
    # predicted per ego and step
    ignore = SimConfig(max_time=0.4, planner=PlannerConfig(max_obstacle_agents=0))
    ep = run(sc, ignore)
    assert ep.n_steps == 4
    predicted = np.isfinite(ep.predictions[..., 0]).all(axis=-1)  # (K, N, N)
    seen = ep.visible & ~np.eye(8, dtype=bool)
    assert (seen.sum(-1) > cfg.max_neighbors).all()  # the limit binds
    assert (predicted.sum(-1) == cfg.max_neighbors).all()
    assert not (predicted & ~seen).any()
    assert not predicted[:, np.arange(8), np.arange(8)].any()


# ---------------------------------------------------------------------------------------------
# (a) sixteen agents


LATERAL_MIN = 0.3  # m, the least total sideways motion of a row's four agents (see below)


def test_sixteen_agent_counterflow_finishes_without_collision():
    """The built-in ``counterflow_16``: 16 IPG agents (default settings, 5-agent games) in
    four rows 2 m apart; in each row two walk east and two west, so every agent passes two
    oncoming agents while the rows beside it do the same. The whole run: every agent reaches
    its goal (measured: 6.9 s of the 15 s limit, ~0.7 s of wall time per step on 2 cores),
    every state and control stays finite, no two bodies ever touch (measured: >= 0.11 m
    apart), no ego's game holds more than ``max_neighbors`` others, and the agents do
    interact: oncoming agents step aside to pass (straight lines would overlap)."""
    sc = load_scenario("counterflow_16")
    assert sc.n_agents == 16 and set(sc.planners) == {"ipg"}
    ep = run(sc)
    assert ep.failure is None
    assert np.isfinite(ep.states).all() and np.isfinite(ep.controls).all()
    assert ep.outcome().status == "success"
    radii = np.array([a.radius for a in sc.params])
    for x in ep.states:
        o = overlaps(x, radii, sc.world)
        assert o["pairs"].max() <= 0.0  # not even a touch
        assert o["boundary"].max() <= 0.0
    predicted = np.isfinite(ep.predictions[..., 0]).all(axis=-1)
    assert (predicted.sum(-1) <= PlannerConfig().max_neighbors).all()
    # on straight lines the oncoming agents of a row (0.5 m apart laterally, bodies of 0.4 m
    # radius) would overlap: to pass, each row's agents must leave their lines by >= 0.3 m
    lateral = np.abs(ep.states[:, :, 1] - sc.starts[None, :, 1]).max(axis=0)  # (16,)
    for row in range(4):
        dodge = lateral[4 * row : 4 * row + 4]
        assert dodge.sum() > LATERAL_MIN, (row, dodge)


@pytest.mark.skipif(
    not os.environ.get("IPGSIM_SLOW_TESTS"), reason="minutes of wall time; IPGSIM_SLOW_TESTS=1"
)
def test_sixteen_agent_circle_swap_full_run():
    """The dense circle swap: 16 IPG agents rush (up to 3.6 m/s) to the antipodes through the
    centre. With every seen agent beyond an ego's 4 nearest as a moving obstacle
    (``max_obstacle_agents=None``) every agent arrives without a collision (measured
    2026-12-18 with the games solved one after the other, the default: success at 10.1 s,
    closest bodies 0.06 m into each other, under the 0.15 m rule; 2 min 18 s of wall time on
    2 cores; vectorised, 10.7 s and ~5-6 minutes). With the default (``0``) it collides at
    2.6 s (with the 0.15 m plan tolerance used before, at 2.4 s: two agents first entered
    each other's game 2 m apart, 0.3 s before contact)."""
    sc = load_scenario("circle_swap_16")
    ep = run(sc, SimConfig(record_plans=False, planner=PlannerConfig(max_obstacle_agents=None)))
    assert np.isfinite(ep.states).all()
    out = ep.outcome()
    assert out.status == "success", out
    radii = np.array([a.radius for a in sc.params])
    worst = max(overlaps(x, radii, sc.world)["pairs"].max() for x in ep.states)
    assert worst <= 0.15


# ---------------------------------------------------------------------------------------------
# (d) agents beyond the neighbour limit


def _three_lanes():
    """Ego 0 drives east on y = 0; agent 1 drives beside it 1.2 m to the north (its nearest
    agent); agent 2, 4.5 m ahead and 0.3 m to the south, drives west."""
    from ipgsim.scenarios.schema import scenario_from_dict

    return scenario_from_dict(
        {
            "name": "three_lanes",
            "world": {"boundary": [-6.0, -4.0, 6.0, 4.0]},
            "agent_defaults": {"radius": 0.4, "planner": "ipg"},
            "agents": [
                {"start": [-3.0, 0.0, 0.0, 1.0], "goal": [3.0, 0.0, 0.0, 1.0], "safety": 1.0},
                {"start": [-3.0, 1.2, 0.0, 1.0], "goal": [3.0, 1.2, 0.0, 1.0], "safety": 1.0},
                {"start": [1.5, -0.3, 3.141593, 1.0], "goal": [-3.0, -0.3, 3.141593, 1.0]},
            ],
        }
    )


def test_agents_beyond_the_neighbour_limit_are_moving_obstacles_of_the_ego():
    """With ``max_neighbors=1`` ego 0's game holds itself and agent 1 (the nearest); agent 2
    comes head-on. With ``max_obstacle_agents=4`` the ego's prediction of agent 2 is its
    constant-velocity rollout, the game gives only slot 0 (the ego) the constraint to keep
    clear of it, with the ego's own safety distance, and the ego's plan keeps the bodies apart
    along that prediction (measured: 0.04 m clear). With ``0`` (the default) the plan drives
    straight through it (measured: the bodies overlap by 0.48 m on the horizon)."""
    from dataclasses import replace

    from ipgsim.core.dynamics import constant_velocity
    from ipgsim.planning.planners import gather_slots

    sc = _three_lanes()
    T = sc.horizon
    cv = np.asarray(constant_velocity(sc.starts, T, sc.ts))  # (T+1, 3, 4)
    overlap = {}
    for mode in ("predict", "ignore"):
        m = 4 if mode == "predict" else 0
        cfg = replace(PlannerConfig(), max_neighbors=1, max_obstacle_agents=m)
        (planner,) = make_planners(sc, cfg)
        ctx = StepContext(0, sc.starts, np.ones((3, 3), bool))
        slots = planner.game_slots(ctx)
        assert slots[0].tolist() == [0, 1]
        ext = planner.externals(ctx, slots)
        p = gather_slots(planner.full, planner.pair_d, planner.pair_w, slots, *ext)
        if mode == "predict":
            assert ext.idx[0].tolist() == [2] and ext.seen[0].tolist() == [1.0]
            np.testing.assert_allclose(ext.traj[0, :, 0], cv[:, 2], atol=1e-12)
            # slot 0 (ego 0) keeps s_0/2 + r_2 = 0.5 + 0.4 from agent 2; slot 1 nothing
            np.testing.assert_allclose(np.asarray(p.ext_d_safe[0]), [[0.9], [0.0]])
            np.testing.assert_allclose(np.asarray(p.ext_on[0]), [[1.0], [0.0]])
        else:
            assert ext.idx.shape == (3, 0)
        ep = run(sc, SimConfig(max_time=0.1, planner=cfg))
        plan = ep.plans[0, 0]  # ego 0's plan at step 0, (T+1, 4)
        gap = np.linalg.norm(plan[2:, :2] - cv[2:, 2, :2], axis=1) - 0.8
        overlap[mode] = -gap.min()
        pred = ep.predictions[0, 0, 2]
        if mode == "predict":
            np.testing.assert_allclose(pred, cv[:, 2], atol=1e-12)
        else:
            assert np.isnan(pred).all()
    assert overlap["predict"] <= 0.02, overlap
    assert overlap["ignore"] > 0.3, overlap


def test_obstacle_agents_are_the_nearest_seen_outside_the_game_and_reset_multipliers():
    """In the 8-agent circle swap each ego's game holds its 4 nearest; with
    ``max_obstacle_agents=1`` its one obstacle agent is the nearest of the 3 others it sees
    (an unseen one only when it sees none of them). A row whose obstacle agent changes gets
    fresh multipliers (they belong to the old constraint), the other rows keep theirs."""
    from dataclasses import replace

    from ipgsim.planning.planners import follow_slots

    sc = load_scenario("circle_swap_8")
    (planner,) = make_planners(sc, replace(PlannerConfig(), max_obstacle_agents=1))
    assert planner.n_external == 1
    vis = np.ones((8, 8), bool)
    vis[0, 4] = False  # ego 0 does not see agent 4 (its antipode)
    states = sc.starts.copy()
    states[4, :2] = states[0, :2] * 0.2  # ... which is now the nearest agent outside its game
    ctx = StepContext(3, states, vis)
    slots = planner.game_slots(ctx)
    ext = planner.externals(ctx, slots)
    p = states[:, :2]
    for r, ego in enumerate(planner.egos):
        outside = [j for j in range(8) if j not in slots[r]]
        seen = [j for j in outside if vis[ego, j]]
        d = {j: np.linalg.norm(p[j] - p[ego]) for j in outside}
        assert ext.idx[r, 0] == min(seen, key=d.get), (r, ext.idx[r])
        assert ext.seen[r, 0] == 1.0
    assert 4 not in slots[0] and ext.idx[0, 0] != 4  # unseen, though nearest
    memory = planner.init_memory()._replace(dual_ok=np.ones(8, bool))
    memory = memory._replace(slots=np.concatenate([slots, ext.idx], axis=1))
    moved = ext.idx.copy()
    moved[2, 0] = [j for j in range(8) if j not in slots[2] and j != ext.idx[2, 0]][0]
    kept = follow_slots(memory, slots, moved)
    assert np.asarray(kept.dual_ok).tolist() == [r != 2 for r in range(8)]
    assert follow_slots(memory, slots, ext.idx) is memory


def test_lockstep_with_obstacle_agents_equals_sim_run():
    """The lockstep engine gathers each episode's obstacle agents as ``sim.run`` does: two
    jittered 7-agent circle swaps (5-agent games, 2 obstacle agents per ego), 0.2 s, equal
    outcomes, step counts and visibility, states and predictions within 1e-8 m. (Only two
    steps: crowd solves stop unconverged at the iteration cap, and rounding differences
    between batch shapes grow fast there, with or without obstacle agents; measured on
    these cases: < 1e-9 m over 3 steps, up to 1.6e-2 m at step 4 without them.)"""
    from ipgsim.scenarios.families import circle_swap

    cases = [circle_swap(7, np.random.default_rng(k), name=f"cs7_{k}") for k in (3, 4)]
    config = SimConfig(max_time=0.2, planner=PlannerConfig(max_obstacle_agents=2))
    (planner,) = make_planners(cases[0], config.planner)
    assert planner.n_external == 2
    for sc, ep_b in zip(cases, run_lockstep(cases, config), strict=True):
        ep_l = run(sc, config)
        assert ep_b.n_steps == ep_l.n_steps == 2
        assert ep_b.outcome(0.2).status == ep_l.outcome(0.2).status
        np.testing.assert_array_equal(ep_b.visible, ep_l.visible)
        np.testing.assert_allclose(ep_b.states, ep_l.states, rtol=0, atol=1e-8)
        pb, pl = ep_b.predictions, ep_l.predictions
        np.testing.assert_array_equal(np.isnan(pb), np.isnan(pl))
        np.testing.assert_allclose(np.nan_to_num(pb), np.nan_to_num(pl), rtol=0, atol=1e-8)
        # every ego predicts its 4 players and its 2 obstacle agents (it sees everyone here)
        assert (np.isfinite(pl[..., 0, 0]).sum(-1) == 6).all()


def test_each_egos_bounded_game_holds_what_it_imagines_by_hand():
    """Eight agents of different sizes and safety parameters; each IPG ego's game holds
    itself and its 4 nearest (by hand), and every slot and pair of it carries what the paper
    says the ego imagines: everyone with the ego's Q, R, B, D; the other's own goal and body;
    pairs with the ego keep s_ego/2 + r_other, pairs of two others s_ego/2 + max(r_j, r_k)."""
    from dataclasses import replace

    from ipgsim.planning.planners import gather_slots
    from ipgsim.scenarios.families import circle_swap

    base = circle_swap(8, np.random.default_rng(1))
    agents = tuple(
        replace(a, params=replace(a.params, radius=0.3 + 0.02 * i, Q=(1.0 + i, 1.0, 0.1, 0.1)))
        for i, a in enumerate(base.agents)
    )
    sc = replace(base, agents=agents)
    params = sc.params
    assert len({p.safety for p in params}) > 1 and len({p.radius for p in params}) == 8
    (planner,) = make_planners(sc, PlannerConfig())  # max_neighbors 4: games of 5
    ctx = StepContext(0, sc.starts, np.ones((8, 8), bool))
    slots = planner.game_slots(ctx)
    p = gather_slots(
        planner.full, planner.pair_d, planner.pair_w, slots, *planner.externals(ctx, slots)
    )
    a, b = np.triu_indices(5, 1)
    for r, ego in enumerate(planner.egos):
        d = np.linalg.norm(sc.starts[:, :2] - sc.starts[ego, :2], axis=1)
        near = sorted(range(8), key=lambda j: (d[j], j))[:5]
        assert slots[r].tolist() == near and near[0] == ego
        e = params[ego]
        np.testing.assert_allclose(np.asarray(p.Q[r]), [e.Q] * 5)
        np.testing.assert_allclose(np.asarray(p.R[r]), [e.R] * 5)
        np.testing.assert_allclose(np.asarray(p.B[r]), [e.B] * 5)
        np.testing.assert_allclose(np.asarray(p.goal[r]), [params[j].goal for j in near])
        np.testing.assert_allclose(np.asarray(p.radius[r]), [params[j].radius for j in near])
        want = [
            e.safety / 2
            + (
                params[near[k]].radius
                if i == 0
                else max(params[near[i]].radius, params[near[k]].radius)
            )
            for i, k in zip(a, b, strict=True)
        ]
        np.testing.assert_allclose(np.asarray(p.d_safe[r]), want, atol=1e-12)
        np.testing.assert_allclose(np.asarray(p.D[r]), [e.D] * len(a))


def test_the_estimator_and_the_terminal_mode_reach_the_planners_games():
    """Through the planner, not the game alone: with ``estimator="copy_safety"`` each ego's
    game gives the others their own true Q, R, B and the ego's s and D only; with
    ``terminal="cost"`` every slot gets ``terminal_weight * Q`` as terminal weight and no
    goal equality, where the default (``"constraint"``) has the equality and no cost."""
    from dataclasses import replace

    from ipgsim.planning.planners import gather_slots
    from ipgsim.scenarios.families import circle_swap

    base = circle_swap(4, np.random.default_rng(2))
    agents = tuple(
        replace(
            a,
            params=replace(
                a.params, Q=(1.0 + i, 2.0, 0.1, 0.0), R=(3.0 + i, 1.0), B=5.0 + i, D=20.0 + 10 * i
            ),
        )
        for i, a in enumerate(base.agents)
    )
    sc = replace(base, agents=agents)
    params = sc.params
    ctx = StepContext(0, sc.starts, np.ones((4, 4), bool))
    a, b = np.triu_indices(4, 1)

    def games(cfg):
        (planner,) = make_planners(sc, cfg)
        slots = planner.game_slots(ctx)
        p = gather_slots(
            planner.full, planner.pair_d, planner.pair_w, slots, *planner.externals(ctx, slots)
        )
        return planner, slots, p

    planner, slots, p = games(
        PlannerConfig(estimator="copy_safety", terminal="cost", terminal_weight=3.0)
    )
    for r, ego in enumerate(planner.egos):
        e, near = params[ego], slots[r].tolist()
        np.testing.assert_allclose(np.asarray(p.Q[r]), [params[j].Q for j in near])
        np.testing.assert_allclose(np.asarray(p.R[r]), [params[j].R for j in near])
        np.testing.assert_allclose(np.asarray(p.B[r]), [params[j].B for j in near])
        np.testing.assert_allclose(np.asarray(p.D[r]), [e.D] * len(a))
        want = [
            e.safety / 2 + max(params[near[i]].radius, params[near[k]].radius)
            if i
            else e.safety / 2 + params[near[k]].radius
            for i, k in zip(a, b, strict=True)
        ]
        np.testing.assert_allclose(np.asarray(p.d_safe[r]), want, atol=1e-12)
        np.testing.assert_allclose(np.asarray(p.Qf[r]), 3.0 * np.asarray(p.Q[r]))
        assert not np.asarray(p.eq_on[r]).any()
    planner, slots, p = games(PlannerConfig())
    for r, ego in enumerate(planner.egos):
        np.testing.assert_allclose(np.asarray(p.Q[r]), [params[ego].Q] * 4)  # copy_own
        assert np.asarray(p.eq_on[r]).all() and not np.asarray(p.Qf[r]).any()


def test_warm_starts_follow_their_agents_to_new_slots():
    """Row 0's game drops agent 1 and takes agent 3: agent 2's controls move from slot 2 to
    slot 1, the newcomer starts from zeros, and the row's multipliers are dropped (they
    belong to the old constraints); row 1 keeps its layout, controls and multipliers."""
    import jax.numpy as jnp

    from ipgsim.planning.planners import Memory, follow_slots

    T, S = 3, 3
    U = np.zeros((2, T, 2 * S))
    for r in range(2):
        for s_ in range(S):
            U[r, :, 2 * s_ : 2 * s_ + 2] = 10 * r + s_ + 1  # tag: row, slot
    mem = Memory(
        U=jnp.asarray(U),
        duals=None,
        reg=None,
        prev_U=None,
        has_prev=None,
        started=None,
        dual_ok=jnp.asarray([True, True]),
        slots=np.array([[0, 1, 2], [1, 0, 2]]),
    )
    new = follow_slots(mem, np.array([[0, 2, 3], [1, 0, 2]]))
    Un = np.asarray(new.U).reshape(2, T, S, 2)
    np.testing.assert_array_equal(Un[0, :, 0], 1.0)  # agent 0 stays in slot 0
    np.testing.assert_array_equal(Un[0, :, 1], 3.0)  # agent 2 came from slot 2
    np.testing.assert_array_equal(Un[0, :, 2], 0.0)  # agent 3 is new
    np.testing.assert_array_equal(Un[1], U[1].reshape(T, S, 2))
    assert np.asarray(new.dual_ok).tolist() == [False, True]
    assert new.slots.tolist() == [[0, 2, 3], [1, 0, 2]]
    assert follow_slots(new, new.slots) is new  # the same layout: nothing to do


def test_engine_auto_picks_lockstep_only_on_an_accelerator_for_big_enough_shards():
    """``--engine auto`` (README: lockstep loses on CPU at every batch size measured)."""
    from ipgsim.sim.lockstep import AUTO_MIN_EPISODES, choose_engine
    from ipgsim.storage.dataset import spec_from_options

    assert AUTO_MIN_EPISODES == 4
    assert [choose_engine(b, "cpu") for b in (1, 4, 64)] == ["loop"] * 3
    assert [choose_engine(b, "gpu") for b in (1, 3, 4, 64)] == [
        "loop",
        "loop",
        "lockstep",
        "lockstep",
    ]
    assert choose_engine(64) == "loop"  # the tests run on CPU
    assert spec_from_options("narrow_way", 8, 0, "ipg", batch=8).engine == "loop"
