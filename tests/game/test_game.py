"""The joint potential game (paper Sec. III-B, IV-A, Theorem 1).

* arrays and cost assembly against the pairwise rules and the potential written out by hand,
  including ``agent_costs`` (J_i) with switched-off and external agents;
* the Nash property of the joint solution, checked with an independent optimiser (scipy
  L-BFGS-B) on each agent's own cost ``J_i``, implemented here from the paper's formulas, to
  a relative best-response gain of 1e-6, plus a negative control that the check detects a
  non-equilibrium (active body constraints and the terminal equality: tests/game/test_nash.py);
* constraints of the solved open-loop plans of all 20 published narrow-way cases (centralized
  game and both imagined games), checked with numpy geometry written here;
* the terminal goal equality, symmetry under swapping agents, permutations, switched-off
  agents, warm starts and ``jax.vmap`` of the solver.

Compiled solver shapes used here (each compiles once): 2 agents / open world, 3 agents / open
world, 2 agents / two circles (the narrow way), the 2-agent warm start (duals given) and the
vmapped 2-agent solver. All horizons are T = 40, as in the published cases.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from game_reference import euler_rollout, own_cost, own_cost_value_and_grad
from scipy.optimize import minimize

from ipgsim.core.agents import AgentParams, centralized_pairs, imagined_pairs
from ipgsim.core.world import Circle, World
from ipgsim.game.potential import (
    GAME,
    GameOptions,
    agent_costs,
    build_game,
    centralized_game,
    game_solver,
    goal_headings_near,
    imagined_game,
    solve_game,
    stage_cost,
    terminal_cost,
)
from ipgsim.solver.ilqr import SolverConfig, objective

TS = 0.1
HORIZON = 40

# jitted once per shape: the value checks below call these many times
stage_cost_j = jax.jit(stage_cost)
agent_costs_j = jax.jit(agent_costs)
objective_j = jax.jit(lambda p, X, U: objective(GAME, p, X, U))

# ---------------------------------------------------------------------------------------------
# independent reference implementation of the paper's costs


def ref_d_safe_centralized(agents):
    """``max(s_i/2 + r_j, s_j/2 + r_i)`` and weight ``max(D_i, D_j)`` for every pair."""
    n = len(agents)
    d, w = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                a, b = agents[i], agents[j]
                d[i, j] = max(a.safety / 2 + b.radius, b.safety / 2 + a.radius)
                w[i, j] = max(a.D, b.D)
    return d, w


def ref_rollout(x0: np.ndarray, U: np.ndarray, ts: float = TS) -> np.ndarray:
    """Euler unicycle, numpy: ``x0 (N, 4)``, ``U (T, N, 2)`` -> ``(T+1, N, 4)``."""
    X = [np.asarray(x0, float)]
    for u in U:
        px, py, th, v = X[-1].T
        X.append(
            np.stack(
                [
                    px + ts * v * np.cos(th),
                    py + ts * v * np.sin(th),
                    th + ts * u[:, 1],
                    v + ts * u[:, 0],
                ],
                axis=1,
            )
        )
    return np.stack(X)


def ref_potential(agents, x, u, d_safe, D):
    """Potential stage cost ``p(x, u)``: sum of tracking and reverse terms of every agent plus
    the collision term of every pair ``i < j``."""
    n = len(agents)
    xs, us = np.asarray(x).reshape(n, 4), np.asarray(u).reshape(n, 2)
    total = 0.0
    for i, a in enumerate(agents):
        e = xs[i] - np.asarray(a.goal)
        total += np.sum(np.asarray(a.Q) * e * e) + np.sum(np.asarray(a.R) * us[i] ** 2)
        total += a.B * max(-xs[i, 3], 0.0)
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(xs[i, :2] - xs[j, :2])
            total += D[i, j] * min(d - d_safe[i, j], 0.0) ** 2
    return total


def ref_agent_costs(agents, X, U, d_safe, D, terminal_weight):
    """``J_i`` of every agent along ``X (T+1, N, 4)``, ``U (T, N, 2)``: own tracking, reverse
    and terminal costs plus the collision term of every pair agent i is in."""
    n = len(agents)
    J = np.zeros(n)
    for i, a in enumerate(agents):
        g, Q, R = np.asarray(a.goal), np.asarray(a.Q), np.asarray(a.R)
        e = X[:-1, i] - g
        J[i] = (
            np.sum(Q * e * e)
            + np.sum(R * U[:, i] ** 2)
            + a.B * np.sum(np.maximum(-X[:-1, i, 3], 0))
        )
        eT = X[-1, i] - g
        J[i] += terminal_weight * np.sum(Q * eT * eT)
        for j in range(n):
            if j != i:
                d = np.linalg.norm(X[:-1, i, :2] - X[:-1, j, :2], axis=1)
                J[i] += D[i, j] * np.sum(np.minimum(d - d_safe[i, j], 0.0) ** 2)
    return J


def _own_cost_args(agents, i, x0, X, d_safe, D, terminal_weight) -> tuple:
    """The arguments of :func:`own_cost` after the controls, for agent ``i`` against the
    others' states ``X[:, others]``."""
    oth = [j for j in range(len(agents)) if j != i]
    a = agents[i]
    return (
        jnp.asarray(x0[i]),
        jnp.asarray(a.goal),
        jnp.asarray(a.Q),
        jnp.asarray(a.R),
        a.B,
        terminal_weight * jnp.asarray(a.Q),
        jnp.asarray(X[:, oth]),
        jnp.asarray(d_safe[i, oth]),
        jnp.asarray(D[i, oth]),
        TS,
    )


def best_response(agents, i, x0, X, U, d_safe, D, terminal_weight, start):
    """Minimise agent i's ``J_i`` over its ``T x 2`` controls (input box as bounds), the others'
    trajectories fixed. Returns ``(J_i at the joint solution, best J_i found, controls)``."""
    a = agents[i]
    args = _own_cost_args(agents, i, x0, X, d_safe, D, terminal_weight)

    def fun(z):
        v, g = own_cost_value_and_grad(jnp.asarray(z), *args)
        return float(v), np.asarray(g, dtype=float)

    T = U.shape[0]
    bounds = [(a.u_min[0], a.u_max[0]), (a.u_min[1], a.u_max[1])] * T
    lo, hi = np.array(bounds).T
    res = minimize(
        fun,
        np.clip(start, lo, hi),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options=dict(maxiter=3000, maxfun=6000, ftol=1e-15, gtol=1e-10),
    )
    J0 = float(own_cost(jnp.asarray(U[:, i].reshape(-1)), *args))
    return J0, float(res.fun), res.x.reshape(T, 2)


def split(sol, n):
    X = np.asarray(sol.X).reshape(-1, n, 4)
    U = np.asarray(sol.U).reshape(-1, n, 2)
    return X, U


def min_pair_distance(X, i, j, start=0):
    return float(np.linalg.norm(X[start:, i, :2] - X[start:, j, :2], axis=1).min())


# ---------------------------------------------------------------------------------------------
# arrays of a game


def _three_agents():
    return [
        AgentParams(goal=(5.0, 0.0, 0.0, 0.0), safety=1.6, radius=0.4, D=40.0),
        AgentParams(
            goal=(0.0, 3.0, 1.0, 0.0), safety=2.0, radius=0.5, D=10.0, Q=(0.1, 0.1, 0.2, 0.3)
        ),
        AgentParams(
            goal=(-2.0, -1.0, 0.0, 0.0),
            safety=1.0,
            radius=0.3,
            D=20.0,
            R=(0.5, 2.0),
            B=4.0,
            v_bounds=(-1.0, 3.0),
            u_min=(-1.5, -1.0),
            u_max=(1.0, 1.2),
        ),
    ]


def test_centralized_pair_rule_by_hand(open_world):
    p = centralized_game(_three_agents(), open_world)
    # (0,1): max(0.8 + 0.5, 1.0 + 0.4); (0,2): max(0.8 + 0.3, 0.5 + 0.4);
    # (1,2): max(1.0 + 0.3, 0.5 + 0.5)
    np.testing.assert_allclose(p.d_safe, [1.4, 1.1, 1.3])
    np.testing.assert_allclose(p.D, [40.0, 40.0, 20.0])
    rule = centralized_pairs(_three_agents())
    np.testing.assert_allclose(rule.d_safe, rule.d_safe.T)
    np.testing.assert_allclose(np.diag(rule.d_safe), 0.0)


def test_imagined_game_by_hand(open_world):
    agents = _three_agents()
    p = imagined_game(agents, 1, open_world)
    # ego 1 (s = 2.0, D = 10): (0,1): 1.0 + r_0; (0,2): 1.0 + max(r_0, r_2); (1,2): 1.0 + r_2
    np.testing.assert_allclose(p.d_safe, [1.4, 1.4, 1.3])
    np.testing.assert_allclose(p.D, [10.0, 10.0, 10.0])
    # the others are believed to share the ego's Q, R, B; goals, radii and limits are their own
    for k in range(3):
        np.testing.assert_allclose(p.Q[k], agents[1].Q)
        np.testing.assert_allclose(p.R[k], agents[1].R)
        assert float(p.B[k]) == agents[1].B
        np.testing.assert_allclose(p.goal[k], agents[k].goal)
        assert float(p.radius[k]) == agents[k].radius
        assert (float(p.v_min[k]), float(p.v_max[k])) == agents[k].v_bounds
        np.testing.assert_allclose(p.u_min[k], agents[k].u_min)
        np.testing.assert_allclose(p.u_max[k], agents[k].u_max)
    assert agents[2].v_bounds != agents[1].v_bounds  # the check above can tell them apart
    rule = imagined_pairs(agents, 0)
    np.testing.assert_allclose(rule.d_safe[0, 1], 0.8 + 0.5)
    np.testing.assert_allclose(rule.d_safe[1, 2], 0.8 + 0.5)
    np.testing.assert_allclose(rule.D[0, 1], 40.0)


def test_imagined_game_copy_safety_estimator(open_world):
    agents = _three_agents()
    p = imagined_game(agents, 0, open_world, estimator="copy_safety")
    # only s and D are the ego's; Q, R, B are the others' true weights
    for k in range(3):
        np.testing.assert_allclose(p.Q[k], agents[k].Q)
        np.testing.assert_allclose(p.R[k], agents[k].R)
        assert float(p.B[k]) == agents[k].B
    # ego 0: s = 1.6, D = 40; (0,1): 0.8 + 0.5; (0,2): 0.8 + 0.3; (1,2): 0.8 + max(0.5, 0.3)
    np.testing.assert_allclose(p.d_safe, [1.3, 1.1, 1.3])
    np.testing.assert_allclose(p.D, [40.0, 40.0, 40.0])


def test_imagined_equals_centralized_for_identical_agents(open_world):
    agents = [AgentParams(goal=(float(k), 1.0, 0.0, 0.0), safety=1.8) for k in range(3)]
    c = centralized_game(agents, open_world)
    for ego in range(3):
        im = imagined_game(agents, ego, open_world)
        for name in ("goal", "Q", "R", "B", "Qf", "radius", "d_safe", "D", "u_min", "u_max"):
            np.testing.assert_allclose(getattr(im, name), getattr(c, name), err_msg=name)


def test_terminal_options(open_world):
    agents = _three_agents()
    pc = centralized_game(agents, open_world, GameOptions(terminal="cost", terminal_weight=7.0))
    np.testing.assert_allclose(pc.Qf, 7.0 * np.array([a.Q for a in agents]))
    np.testing.assert_allclose(pc.eq_on, 0.0)
    pe = centralized_game(agents, open_world, GameOptions(terminal="constraint"))
    np.testing.assert_allclose(pe.Qf, 0.0)
    np.testing.assert_allclose(pe.eq_on, 1.0)
    assert pe.ext_traj.shape == (HORIZON + 1, 0, 4)


def test_stage_and_terminal_cost_equal_the_potential(open_world):
    agents = _three_agents()
    p = centralized_game(agents, open_world, GameOptions(terminal="cost", terminal_weight=2.0))
    d_safe, D = ref_d_safe_centralized(agents)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.uniform(-1.0, 1.0, size=12)
        u = rng.uniform(-2.0, 2.0, size=6)
        got = float(stage_cost_j(jnp.asarray(x), jnp.asarray(u), jnp.asarray(0), p))
        assert got == pytest.approx(ref_potential(agents, x, u, d_safe, D), rel=1e-10)
        xs = x.reshape(3, 4)
        want_T = sum(
            2.0 * np.sum(np.asarray(a.Q) * (xs[i] - a.goal) ** 2) for i, a in enumerate(agents)
        )
        assert float(terminal_cost(jnp.asarray(x), p)) == pytest.approx(want_T, rel=1e-12)


def test_inactive_agent_keeps_only_its_input_cost(open_world):
    agents = _three_agents()
    d, w = ref_d_safe_centralized(agents)
    rule = centralized_pairs(agents)
    p = build_game(agents, open_world, rule, active=[1.0, 0.0, 1.0])
    x = np.array([0.0, 0.0, 0.1, -0.5, 0.3, 0.2, 0.0, -1.0, 0.5, -0.4, 0.2, 0.3])
    u = np.array([0.5, 0.1, -0.3, 0.2, 1.0, -1.0])
    live = [agents[0], agents[2]]
    want = ref_potential(
        live,
        x.reshape(3, 4)[[0, 2]],
        u.reshape(3, 2)[[0, 2]],
        d[np.ix_([0, 2], [0, 2])],
        w[np.ix_([0, 2], [0, 2])],
    )
    want += np.sum(np.asarray(agents[1].R) * u[2:4] ** 2)
    assert float(stage_cost_j(jnp.asarray(x), jnp.asarray(u), jnp.asarray(0), p)) == pytest.approx(
        want
    )


def test_external_agent_collision_cost(open_world):
    agents = _three_agents()[:2]
    T = 5
    ext = np.zeros((T + 1, 1, 4))
    ext[:, 0, 0] = np.arange(T + 1) * 0.5  # moves along the x axis
    p = build_game(
        agents,
        open_world,
        centralized_pairs(agents),
        GameOptions(horizon=T),
        ext_traj=ext,
        ext_radius=[0.4],
        ext_d_safe=np.array([[1.5], [2.0]]),
        ext_D=np.array([[10.0], [3.0]]),
        ext_on=np.array([[1.0], [1.0]]),
    )
    x = np.array([1.0, 0.6, 0.0, 1.0, 1.5, -1.0, 0.0, 0.0])
    u = np.zeros(4)
    d_safe, D = ref_d_safe_centralized(agents)
    base = ref_potential(agents, x, u, d_safe, D)
    for k in range(T):
        e = ext[k, 0, :2]
        d0 = np.linalg.norm(x[:2] - e)
        d1 = np.linalg.norm(x[4:6] - e)
        want = base + 10.0 * min(d0 - 1.5, 0) ** 2 + 3.0 * min(d1 - 2.0, 0) ** 2
        got = float(stage_cost_j(jnp.asarray(x), jnp.asarray(u), jnp.asarray(k), p))
        assert got == pytest.approx(want, rel=1e-10), k


def test_agent_costs_match_own_implementation(open_world):
    agents = _three_agents()
    opts = GameOptions(terminal="cost", terminal_weight=3.0, horizon=12)
    p = centralized_game(agents, open_world, opts)
    d_safe, D = ref_d_safe_centralized(agents)
    rng = np.random.default_rng(1)
    x0 = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.2, math.pi, 1.0], [0.5, -1.0, 1.5, -0.5]])
    U = rng.uniform(-1.0, 1.0, size=(12, 3, 2))
    X = ref_rollout(x0, U)
    got = np.asarray(agent_costs(p, jnp.asarray(X.reshape(13, -1)), jnp.asarray(U.reshape(12, -1))))
    want = ref_agent_costs(agents, X, U, d_safe, D, 3.0)
    assert np.min(np.linalg.norm(X[:, 0, :2] - X[:, 1, :2], axis=1)) < d_safe[0, 1]  # interacting
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_own_cost_differs_from_potential_by_a_term_free_of_own_controls(open_world):
    """Theorem 1's structure: changing only agent i's controls changes ``J_i`` exactly as much
    as it changes the potential (the game's objective)."""
    agents = _three_agents()
    opts = GameOptions(terminal="cost", terminal_weight=3.0, horizon=12)
    p = centralized_game(agents, open_world, opts)
    rng = np.random.default_rng(2)
    x0 = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.2, math.pi, 1.0], [0.5, -1.0, 1.5, -0.5]])
    U = rng.uniform(-1.0, 1.0, size=(12, 3, 2))

    def both(U):
        X = ref_rollout(x0, U)
        Xf, Uf = jnp.asarray(X.reshape(13, -1)), jnp.asarray(U.reshape(12, -1))
        return np.asarray(agent_costs_j(p, Xf, Uf)), float(objective_j(p, Xf, Uf))

    J, phi = both(U)
    for i in range(3):
        U2 = U.copy()
        U2[:, i] += rng.normal(scale=0.5, size=(12, 2))
        J2, phi2 = both(U2)
        assert J2[i] - J[i] == pytest.approx(phi2 - phi, rel=1e-9, abs=1e-9)


def _own_control_changes(p, x0, U, agents_to_move, seed=3):
    """``(dJ_i, dPhi)`` for a random change of agent i's controls only, for each i given."""
    rng = np.random.default_rng(seed)
    T = U.shape[0]

    def both(U):
        X = ref_rollout(x0, U)
        Xf, Uf = jnp.asarray(X.reshape(T + 1, -1)), jnp.asarray(U.reshape(T, -1))
        return np.asarray(agent_costs_j(p, Xf, Uf)), float(objective_j(p, Xf, Uf))

    J, phi = both(U)
    out = []
    for i in agents_to_move:
        U2 = U.copy()
        U2[:, i] += rng.normal(scale=0.5, size=(T, 2))
        J2, phi2 = both(U2)
        out.append((J2[i] - J[i], phi2 - phi))
    return out


def test_agent_costs_with_a_switched_off_agent(open_world):
    """A switched-off agent "has no interaction" (ipgsim.game docstring), so the J_i of the
    active agents are those of the game without it, and they still follow the potential."""
    agents = _three_agents()
    opts = GameOptions(terminal="cost", terminal_weight=3.0, horizon=12)
    p = build_game(agents, open_world, centralized_pairs(agents), opts, active=[1.0, 0.0, 1.0])
    x0 = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.2, math.pi, 1.0], [0.5, -1.0, 1.5, -0.5]])
    U = np.random.default_rng(1).uniform(-1.0, 1.0, size=(12, 3, 2))
    X = ref_rollout(x0, U)
    d_safe, D = ref_d_safe_centralized(agents)
    assert min_pair_distance(X, 0, 1) < d_safe[0, 1] - 0.5  # the ghost is close to agent 0
    live = [0, 2]
    want = ref_agent_costs(
        [agents[k] for k in live],
        X[:, live],
        U[:, live],
        d_safe[np.ix_(live, live)],
        D[np.ix_(live, live)],
        3.0,
    )
    got = np.asarray(
        agent_costs_j(p, jnp.asarray(X.reshape(13, -1)), jnp.asarray(U.reshape(12, -1)))
    )
    np.testing.assert_allclose(got[live], want, rtol=1e-10)
    for i, dj_dphi in zip(live, _own_control_changes(p, x0, U, live), strict=True):
        assert dj_dphi[0] == pytest.approx(dj_dphi[1], rel=1e-9, abs=1e-9), f"agent {i}"


def test_agent_costs_with_an_external_agent(open_world):
    """An external (predicted) agent's collision cost is part of the potential of the agents
    near it (ipgsim.game.stage_cost); changing agent i's controls alone must change J_i as it
    changes the potential (Theorem 1's L_i = p + c_i)."""
    agents = _three_agents()[:2]
    T = 12
    ext = np.zeros((T + 1, 1, 4))
    ext[:, 0, 0] = 0.3 + 0.1 * np.arange(T + 1)
    ext[:, 0, 1] = 0.2
    p = build_game(
        agents,
        open_world,
        centralized_pairs(agents),
        GameOptions(terminal="cost", terminal_weight=3.0, horizon=T),
        ext_traj=ext,
        ext_radius=[0.4],
        ext_d_safe=np.array([[1.5], [1.5]]),
        ext_D=np.array([[10.0], [10.0]]),
        ext_on=np.ones((2, 1)),
    )
    x0 = np.array([[0.0, 0.0, 0.0, 1.0], [3.0, 0.4, math.pi, 1.0]])
    U = np.random.default_rng(4).uniform(-1.0, 1.0, size=(T, 2, 2))
    X = ref_rollout(x0, U)
    assert np.linalg.norm(X[:-1, 0, :2] - ext[:-1, 0, :2], axis=1).min() < 1.0  # inside 1.5
    for i, (dj, dphi) in enumerate(_own_control_changes(p, x0, U, [0, 1])):
        assert dj == pytest.approx(dphi, rel=1e-9, abs=1e-9), f"agent {i}"


# ---------------------------------------------------------------------------------------------
# Nash property (Theorem 1) with an independent optimiser


def _nash2():
    agents = [
        AgentParams(goal=(8.0, 0.0, 0.0, 0.0), Q=(0.05, 0.05, 0.0, 0.0), D=10.0),
        AgentParams(
            goal=(0.0, 0.3, math.pi, 0.0),
            Q=(0.05, 0.05, 0.0, 0.02),
            R=(0.5, 2.0),
            safety=2.0,
            D=10.0,
            B=5.0,
        ),
    ]
    x0 = np.array([[0.0, 0.0, 0.0, 1.5], [8.0, 0.3, math.pi, 1.5]])
    return agents, x0, GameOptions(terminal="cost", terminal_weight=1.0)


def _nash3():
    agents, x0, _ = _nash2()
    agents = agents + [
        AgentParams(goal=(4.0, 4.0, math.pi / 2, 0.0), Q=(0.05, 0.05, 0.0, 0.0), safety=1.8, D=5.0)
    ]
    x0 = np.vstack([x0, [4.3, -3.5, math.pi / 2, 1.6]])
    return agents, x0, GameOptions(terminal="cost", terminal_weight=5.0)


def _solve_and_best_respond(open_world, agents, x0, opts):
    n = len(agents)
    sol = solve_game(centralized_game(agents, open_world, opts), x0)
    X, U = split(sol, n)
    d_safe, D = ref_d_safe_centralized(agents)
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        J0, J_br, _ = best_response(
            agents, i, x0, X, U, d_safe, D, opts.terminal_weight, U[:, i].reshape(-1)
        )
        start = U[:, i].reshape(-1) + 0.3 * rng.standard_normal(U[:, i].size)
        _, J_pert, U_pert = best_response(
            agents, i, x0, X, U, d_safe, D, opts.terminal_weight, start
        )
        out.append(dict(J0=J0, J_br=J_br, J_pert=J_pert, U_pert=U_pert))
    return dict(sol=sol, X=X, U=U, d_safe=d_safe, D=D, agents=agents, x0=x0, opts=opts, br=out)


@pytest.fixture(scope="module")
def nash2(open_world):
    return _solve_and_best_respond(open_world, *_nash2())


@pytest.fixture(scope="module")
def nash3(open_world):
    return _solve_and_best_respond(open_world, *_nash3())


@pytest.fixture(params=["nash2", "nash3"])
def nash(request):
    return request.getfixturevalue(request.param)


def test_nash_scenario_interacts_without_hard_constraints(nash):
    X, U, agents = nash["X"], nash["U"], nash["agents"]
    n = len(agents)
    assert bool(nash["sol"].converged)
    for i in range(n):
        a = agents[i]
        assert np.all(np.abs(X[:, i, :2]) < 40.0)  # boundary at +-50 is far
        assert np.all(X[1:, i, 3] > a.v_bounds[0] + 1.0) and np.all(
            X[1:, i, 3] < a.v_bounds[1] - 1.0
        )
        assert np.all(U[:, i] >= np.asarray(a.u_min) - 1e-9) and np.all(
            U[:, i] <= np.asarray(a.u_max) + 1e-9
        )
        partners = 0
        for j in range(n):
            if j != i:
                dmin = min_pair_distance(X, i, j)
                assert dmin > a.radius + agents[j].radius + 0.2  # bodies well apart
                partners += dmin < nash["d_safe"][i, j] - 0.05  # inside d_safe, not grazing
        assert partners >= 1, f"agent {i} does not interact"


def test_agent_costs_at_the_joint_solution(nash, open_world):
    p = centralized_game(nash["agents"], open_world, nash["opts"])
    got = np.asarray(agent_costs(p, nash["sol"].X, nash["sol"].U))
    want = np.array([b["J0"] for b in nash["br"]])
    np.testing.assert_allclose(got, want, rtol=1e-10)
    want_np = ref_agent_costs(
        nash["agents"],
        ref_rollout(nash["x0"], nash["U"]),
        nash["U"],
        nash["d_safe"],
        nash["D"],
        nash["opts"].terminal_weight,
    )
    np.testing.assert_allclose(got, want_np, rtol=1e-9)


def test_no_agent_can_improve_alone(nash):
    for i, b in enumerate(nash["br"]):
        rel = (b["J0"] - b["J_br"]) / abs(b["J0"])
        assert rel < 1e-6, f"agent {i}: best response improves J_i by {rel:.2e}"


def test_best_response_from_perturbed_start_finds_nothing_better(nash):
    X, agents = nash["X"], nash["agents"]
    for i, b in enumerate(nash["br"]):
        rel = (b["J0"] - b["J_pert"]) / abs(b["J0"])
        assert rel < 1e-6, f"agent {i}: perturbed best response improves J_i by {rel:.2e}"
        # and the deviation it found keeps the bodies apart: no hidden constraint violation
        Xi = ref_rollout(nash["x0"][i : i + 1], b["U_pert"][:, None])[:, 0]
        for j in range(len(agents)):
            if j != i:
                d = np.linalg.norm(Xi[:, :2] - X[:, j, :2], axis=1).min()
                assert d > agents[i].radius + agents[j].radius


def test_best_response_detects_a_non_equilibrium(open_world):
    """Negative control: the plan solved without the interaction (D = 0) is not a Nash
    equilibrium of the interacting game, and the same best-response check says so."""
    agents, x0, opts = _nash2()
    blind = [dataclasses.replace(a, D=0.0) for a in agents]
    X, U = split(solve_game(centralized_game(blind, open_world, opts), x0), 2)
    d_safe, D = ref_d_safe_centralized(agents)
    gains = []
    for i in range(2):
        J0, J_br, _ = best_response(
            agents, i, x0, X, U, d_safe, D, opts.terminal_weight, U[:, i].reshape(-1)
        )
        gains.append((J0 - J_br) / J0)
    assert max(gains) > 1e-2


# ---------------------------------------------------------------------------------------------
# constraints of solved plans (narrow way), with numpy geometry


def plan_violations(case, agents, X, U):
    """Largest violation of each constraint family of a plan ``X (T+1, N, 4)``, ``U (T, N, 2)``:
    positions from stage 2 on, velocities from stage 1 on, inputs at every stage."""
    n = len(agents)
    r = np.array([a.radius for a in agents])
    P = X[2:, :, :2]
    out = {}
    out["bodies"] = max(
        (r[i] + r[j] - np.linalg.norm(P[:, i] - P[:, j], axis=1)).max()
        for i in range(n)
        for j in range(i + 1, n)
    )
    circ = [
        (o["radius"] + r[i] - np.linalg.norm(P[:, i] - np.asarray(o["center"]), axis=1)).max()
        for o in case["circle_obstacles"]
        for i in range(n)
    ]
    out["circles"] = max(circ)
    xmin, ymin, xmax, ymax = case["boundary"]
    out["boundary"] = max(
        (r - (P[..., 0] - xmin)).max(),
        (r - (P[..., 1] - ymin)).max(),
        (r - (xmax - P[..., 0])).max(),
        (r - (ymax - P[..., 1])).max(),
    )
    vmin = np.array([a.v_bounds[0] for a in agents])
    vmax = np.array([a.v_bounds[1] for a in agents])
    out["velocity"] = max((vmin - X[1:, :, 3]).max(), (X[1:, :, 3] - vmax).max())
    umin = np.array([a.u_min for a in agents])
    umax = np.array([a.u_max for a in agents])
    out["inputs"] = max((umin - U).max(), (U - umax).max())
    return out


@pytest.mark.parametrize("game", ["centralized", "imagined-0", "imagined-1"])
@pytest.mark.parametrize("case_index", range(20))
def test_narrow_way_plan_satisfies_constraints(narrow_cases, build_case, case_index, game):
    case = narrow_cases[case_index]
    world, agents, x0 = build_case(case)
    assert len(agents) == 2 and case["horizon"] == HORIZON and case["sampling_time"] == TS
    opts = GameOptions(terminal="cost", horizon=case["horizon"], ts=case["sampling_time"])
    if game == "centralized":
        params = centralized_game(agents, world, opts)
    else:
        params = imagined_game(agents, int(game[-1]), world, opts)
    sol = solve_game(params, x0)
    X, U = split(sol, 2)
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(U))
    np.testing.assert_allclose(X, ref_rollout(x0, U), atol=1e-9)  # X is U's rollout
    v = plan_violations(case, agents, X, U)
    bad = {k: val for k, val in v.items() if val > 1e-3}
    assert not bad, f"{case['name']} {game}: violations {bad} (converged={bool(sol.converged)})"
    # the solver's own measure is the same set of constraints (inputs are kept exactly)
    mine = max(0.0, v["bodies"], v["circles"], v["boundary"], v["velocity"])
    assert float(sol.max_violation) == pytest.approx(mine, abs=1e-9)
    assert v["inputs"] <= 1e-12


def test_terminal_goal_constraint_reached(open_world):
    agents = [
        AgentParams(goal=(1.0, 0.5, 0.3, 0.0)),
        AgentParams(goal=(4.0, 5.2, math.pi, 0.0), Q=(0.05, 0.05, 0.0, 0.0)),
    ]
    x0 = np.array([[0.0, 0.0, 0.0, 0.0], [5.0, 5.0, math.pi, 0.0]])
    sol = solve_game(centralized_game(agents, open_world, GameOptions(terminal="constraint")), x0)
    X, _ = split(sol, 2)
    for i, a in enumerate(agents):
        err = np.linalg.norm(X[-1, i] - np.asarray(a.goal))
        assert err < 1e-3, f"agent {i}: |x_T - goal| = {err:.2e}"
    # the plain terminal cost, for contrast, stops short of the goal with these small weights
    X_c, _ = split(
        solve_game(centralized_game(agents, open_world, GameOptions(terminal="cost")), x0), 2
    )
    assert np.linalg.norm(X_c[-1, 0] - np.asarray(agents[0].goal)) > 1e-2


# ---------------------------------------------------------------------------------------------
# symmetry, switched-off agents, vmap


def test_swapping_mirror_symmetric_agents_swaps_solutions(open_world):
    a = AgentParams(goal=(8.0, 0.5, 0.0, 0.0), Q=(0.05, 0.05, 0.0, 0.0), D=10.0)
    b = dataclasses.replace(a, goal=(8.0, -0.5, 0.0, 0.0))
    xa, xb = [0.0, 0.45, 0.1, 1.0], [0.0, -0.45, -0.1, 1.0]  # mirror images in y = 0
    X1, U1 = split(solve_game(centralized_game([a, b], open_world), np.array([xa, xb])), 2)
    X2, U2 = split(solve_game(centralized_game([b, a], open_world), np.array([xb, xa])), 2)
    assert min_pair_distance(X1, 0, 1) < a.safety / 2 + a.radius  # they interact
    np.testing.assert_allclose(X2[:, ::-1], X1, atol=1e-6)
    np.testing.assert_allclose(U2[:, ::-1], U1, atol=1e-6)
    # and the plan itself is mirror-symmetric: (px, py, th, v) -> (px, -py, -th, v)
    np.testing.assert_allclose(X1[:, 1], X1[:, 0] * [1, -1, -1, 1], atol=1e-6)
    np.testing.assert_allclose(U1[:, 1], U1[:, 0] * [1, -1], atol=1e-6)


def test_warm_start_from_a_solution_stays_there(open_world, nash2):
    """Re-solving from a solution with its multipliers and regulariser (the receding-horizon
    warm start) takes few iterations and does not move the plan."""
    sol = nash2["sol"]
    p = centralized_game(nash2["agents"], open_world, nash2["opts"])
    again = solve_game(p, nash2["x0"], U0=sol.U, duals0=sol.duals, reg0=sol.reg)
    assert int(again.iterations) <= 3
    assert bool(again.converged)
    assert float(again.cost) <= float(sol.cost) + 1e-9
    assert float(again.cost) == pytest.approx(float(sol.cost), rel=1e-5)
    np.testing.assert_allclose(np.asarray(again.X), np.asarray(sol.X), atol=1e-3)


def test_permuting_heterogeneous_agents_permutes_solution(open_world, nash3):
    perm = [2, 0, 1]
    agents = [nash3["agents"][k] for k in perm]
    x0 = nash3["x0"][perm]
    X, U = split(solve_game(centralized_game(agents, open_world, nash3["opts"]), x0), 3)
    np.testing.assert_allclose(X, nash3["X"][:, perm], atol=1e-6)
    np.testing.assert_allclose(U, nash3["U"][:, perm], atol=1e-6)


def test_switched_off_agent_does_not_change_the_others(open_world, nash2):
    agents, x0, opts = _nash2()
    # a third agent parked right on the others' paths, switched off
    ghost = AgentParams(goal=(4.0, 0.1, 0.0, 0.0))
    allx0 = np.vstack([x0, [4.0, 0.1, 0.0, 0.0]])
    full = agents + [ghost]
    p = build_game(full, open_world, centralized_pairs(full), opts, active=[1.0, 1.0, 0.0])
    X, U = split(solve_game(p, allx0), 3)
    np.testing.assert_allclose(X[:, :2], nash2["X"], atol=1e-6)
    np.testing.assert_allclose(U[:, :2], nash2["U"], atol=1e-6)
    np.testing.assert_allclose(U[:, 2], 0.0, atol=1e-9)


def test_vmap_matches_one_by_one(open_world):
    rng = np.random.default_rng(5)
    params, x0s = [], []
    for b in range(3):
        agents = [
            AgentParams(
                goal=(8.0 + rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0, 0.0),
                D=10.0,
                Q=(0.05, 0.05, 0.0, 0.0),
            ),
            AgentParams(
                goal=(rng.uniform(-1, 1), 0.3 + rng.uniform(-1, 1), math.pi, 0.0),
                safety=2.0,
                D=10.0,
                Q=(0.05, 0.05, 0.0, 0.0),
            ),
        ]
        params.append(centralized_game(agents, open_world, GameOptions(terminal="cost")))
        x0s.append(np.array([[0.0, 0.0, 0.0, 1.5], [8.0, 0.3 + 0.2 * b, math.pi, 1.5]]).reshape(-1))
    batch = jax.tree.map(lambda *a: jnp.stack(a), *params)
    X0 = jnp.asarray(np.stack(x0s))
    U0 = jnp.zeros((3, HORIZON, 4))
    sols = jax.vmap(game_solver(SolverConfig()))(batch, X0, U0)
    for b in range(3):
        one = solve_game(params[b], x0s[b])
        np.testing.assert_allclose(np.asarray(sols.X[b]), np.asarray(one.X), atol=1e-6)
        np.testing.assert_allclose(np.asarray(sols.U[b]), np.asarray(one.U), atol=1e-6)
        assert float(sols.cost[b]) == pytest.approx(float(one.cost), rel=1e-9)
        assert bool(sols.converged[b]) == bool(one.converged)
        assert int(sols.iterations[b]) == int(one.iterations)


def _constrained_best_response(agents, i, x0, X, U, opts, centre, radius, start):
    """Agent i's best response (SLSQP over its ``T x 2`` controls, the other's trajectory
    fixed) under its own hard constraints: the post ``(centre, radius)`` and the other body
    from stage 2 on, speed bounds from stage 1 on, the input box. Returns ``(J_i at the joint
    solution, best J_i, smallest constraint value of the best)``."""
    a = agents[i]
    oth = [j for j in range(len(agents)) if j != i]
    d_safe, D = ref_d_safe_centralized(agents)
    args = _own_cost_args(agents, i, x0, X, d_safe, D, opts.terminal_weight)
    T = U.shape[0]
    c, others = jnp.asarray(centre), jnp.asarray(X[:, oth])
    rsum = jnp.asarray([a.radius + agents[j].radius for j in oth])

    def cons(z):
        Xi = euler_rollout(jnp.asarray(x0[i]), z.reshape(T, 2), TS)
        P, v = Xi[2:, :2], Xi[1:, 3]
        post = jnp.sqrt(jnp.sum((P - c) ** 2, axis=1)) - radius - a.radius
        body = jnp.sqrt(jnp.sum((P[:, None] - others[2:, :, :2]) ** 2, axis=-1)) - rsum
        return jnp.concatenate([post, body.reshape(-1), v - a.v_bounds[0], a.v_bounds[1] - v])

    g, gj = jax.jit(cons), jax.jit(jax.jacfwd(cons))

    def fun(z):
        val, grad = own_cost_value_and_grad(jnp.asarray(z), *args)
        return float(val), np.asarray(grad, dtype=float)

    res = minimize(
        fun,
        start,
        jac=True,
        method="SLSQP",
        bounds=[(a.u_min[0], a.u_max[0]), (a.u_min[1], a.u_max[1])] * T,
        constraints=[
            {
                "type": "ineq",
                "fun": lambda z: np.asarray(g(jnp.asarray(z))),
                "jac": lambda z: np.asarray(gj(jnp.asarray(z))),
            }
        ],
        options=dict(maxiter=500, ftol=1e-12),
    )
    assert res.success, res.message
    J0 = float(own_cost(jnp.asarray(U[:, i].reshape(-1)), *args))
    return J0, float(res.fun), float(np.min(g(jnp.asarray(res.x))))


def test_no_agent_can_improve_alone_where_an_obstacle_constraint_is_active():
    """The two-agent exchange of the Nash tests with a post (r = 0.6 m at (4, -0.75)) that
    agent 0's path must hug: its obstacle constraint is active at the joint solution. Neither
    agent finds a feasible unilateral deviation that lowers its own cost, from the solution or
    from a perturbed start (SLSQP under its own hard constraints); ignoring the post, agent 0
    could gain 3.5 % (the negative control: the constraint is what holds it there)."""
    agents, x0, opts = _nash2()
    centre, radius = (4.0, -0.75), 0.6
    world = World((-50.0, -50.0, 50.0, 50.0), circles=(Circle(centre, radius),))
    sol = solve_game(centralized_game(agents, world, opts), x0)
    assert bool(sol.converged)
    X, U = split(sol, 2)
    gap0 = np.linalg.norm(X[2:, 0, :2] - np.asarray(centre), axis=1) - radius - agents[0].radius
    assert -1e-4 <= gap0.min() < 1e-3  # active (to the solver's constraint_tol)
    rng = np.random.default_rng(0)
    for i in range(2):
        for start in (
            U[:, i].reshape(-1),
            U[:, i].reshape(-1) + 0.3 * rng.standard_normal(2 * len(U)),
        ):
            J0, J_br, worst = _constrained_best_response(
                agents, i, x0, X, U, opts, centre, radius, start
            )
            assert worst >= -1e-8  # the deviation found is feasible
            assert (J0 - J_br) / J0 < 1e-6, f"agent {i} improves alone by {(J0 - J_br) / J0:.2e}"
    d_safe, D = ref_d_safe_centralized(agents)
    J0, J_free, _ = best_response(
        agents, 0, x0, X, U, d_safe, D, opts.terminal_weight, U[:, 0].reshape(-1)
    )
    assert (J0 - J_free) / J0 > 1e-2


def test_goal_headings_move_by_whole_turns_to_within_pi_of_the_heading(open_world):
    """By hand: a goal heading is an angle, so each planning step takes the equivalent nearest
    the agent's heading; positions, speeds and the rest of the game stay as they are."""
    a = [AgentParams(goal=(1.0, 0.0, -3.1, 0.0)), AgentParams(goal=(0.0, 1.0, 0.2, 0.5))]
    p = build_game(a, open_world, centralized_pairs(a))
    p = p._replace(goal=jnp.stack([p.goal, p.goal]))  # two rows (E, S, 4)
    # row 0: agent 0 heads at 3.0 rad (0.18 rad from -3.1 round the turn), agent 1 at 0.5;
    # row 1: agent 0 wound on to 3.0 + 4 pi, agent 1 at 0.2 - 3.5 (more than pi below 0.2)
    x0 = np.array([[0, 0, 3.0, 0, 0, 0, 0.5, 0], [0, 0, 3.0 + 4 * math.pi, 0, 0, 0, 0.2 - 3.5, 0]])
    q = goal_headings_near(p, x0)
    want = np.array([[-3.1 + 2 * math.pi, 0.2], [-3.1 + 6 * math.pi, 0.2 - 2 * math.pi]])
    np.testing.assert_allclose(np.asarray(q.goal)[..., 2], want, atol=1e-12)
    np.testing.assert_array_equal(
        np.asarray(q.goal)[..., [0, 1, 3]], np.asarray(p.goal)[..., [0, 1, 3]]
    )
    assert (np.abs(x0.reshape(2, 2, 4)[..., 2] - np.asarray(q.goal)[..., 2]) <= math.pi).all()
    # within pi already: the very same parameters come back, so runs keep their bits
    near = np.array([[0, 0, -3.0, 0, 0, 0, 0.2 + 3.1, 0]] * 2)
    assert goal_headings_near(p, near) is p
    # exactly opposite: taken counter-clockwise of the heading, however the goal is written
    for written in (-math.pi / 2, 3 * math.pi / 2, -5 * math.pi / 2):
        b = [AgentParams(goal=(1.0, 0.0, written, 0.0))]
        q = goal_headings_near(
            build_game(b, open_world, centralized_pairs(b)), [0, 0, math.pi / 2, 0]
        )
        assert np.asarray(q.goal)[0, 2] == pytest.approx(3 * math.pi / 2, abs=1e-12)
