"""Strict Nash checks of the solved potential game (Theorem 1), at 1e-6.

A joint solution of the potential game is an open-loop Nash equilibrium: no agent lowers its
own cost ``J_i`` by changing only its own controls, the others' trajectories held fixed. Each
check here computes agent i's best response with an independent optimiser (SciPy's SLSQP on
its ``T x 2`` controls, from the equilibrium and from a perturbed start) under agent i's own
hard constraints, with ``J_i`` written out from the paper's formulas (not the package's cost
code), and asserts a relative gain of at most ``GAIN_TOL = 1e-6`` (the converged solves' own
gains are ~1e-9; a solver stopped at a relative tolerance of 1e-3 gains ~1e-4).

Cases: 2 and 3 agents with the body-overlap constraint (``r_i + r_j <= d``) active between
agents (the default solver settings); 2 and 3 agents under the closed loop's terminal rule (the
equality ``x_i(T) = g_i``, ``terminal="constraint"``) in the centralized game and in the game
an IPG ego imagines, solved to a constraint tolerance of 1e-8 (``EQ_SOLVER``: at the default
1e-4, the equality's own slack is worth ~1e-5 of ``J_i``, which a deviation can take); and a
negative control showing the check detects a non-equilibrium. The 2- and 3-agent games with the
terminal cost are checked the same way in tests/game/test_game.py.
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

from ipgsim.core.agents import AgentParams
from ipgsim.core.world import World
from ipgsim.game.potential import GameOptions, centralized_game, imagined_game, solve_game
from ipgsim.solver.ilqr import SolverConfig

TS = 0.1
T = 40
GAIN_TOL = 1e-6
OPEN = World((-50.0, -50.0, 50.0, 50.0))
EQ_SOLVER = SolverConfig(constraint_tol=1e-8, max_outer=30, max_iter=500)


# ---------------------------------------------------------------------------------------------
# the reference: J_i and agent i's constraints, from the paper's formulas


def _constraints(x0, others, radius, others_radius, v_bounds, goal, eq_tol):
    """Agent i's hard constraints as ``g(z) >= 0``: bodies apart from stage 2 on (the first
    position its controls move), speed bounds from stage 1 on, and, with ``eq_tol``, the
    terminal goal met to within ``eq_tol (4,)`` in each component."""
    rsum = jnp.asarray(radius + np.asarray(others_radius))

    def g(z):
        X = euler_rollout(x0, z.reshape(-1, 2), TS)
        P, v = X[2:, :2], X[1:, 3]
        body = jnp.sqrt(jnp.sum((P[:, None] - others[2:, :, :2]) ** 2, axis=-1)) - rsum
        parts = [body.reshape(-1), v - v_bounds[0], v_bounds[1] - v]
        if eq_tol is not None:
            err = X[-1] - goal
            parts += [eq_tol - err, eq_tol + err]
        return jnp.concatenate(parts)

    return jax.jit(g), jax.jit(jax.jacfwd(g))


@dataclasses.dataclass
class Game:
    """A solved game and what each agent pays in it (the reference's view)."""

    agents: list[AgentParams]  # the parameters each player of the game has
    x0: np.ndarray  # (N, 4)
    X: np.ndarray  # (T+1, N, 4)
    U: np.ndarray  # (T, N, 2)
    d_safe: np.ndarray  # (N, N) m
    D: np.ndarray  # (N, N)
    terminal_weight: float  # 0 under the terminal equality
    equality: bool
    converged: bool
    iterations: int


def solve(agents, x0, opts, ego=None, world=OPEN, config=None) -> Game:
    """The centralized game (``ego=None``) or the game ``ego`` imagines, solved by ipgsim."""
    if ego is None:
        params = centralized_game(agents, world, opts)
        players = agents
        d_safe = np.array(
            [
                [max(a.safety / 2 + b.radius, b.safety / 2 + a.radius) for b in agents]
                for a in agents
            ]
        )
        D = np.array([[max(a.D, b.D) for b in agents] for a in agents])
    else:
        params = imagined_game(agents, ego, world, opts)
        e = agents[ego]  # copy_own: every player has the ego's Q, R, D, B and s
        players = [
            a if k == ego else dataclasses.replace(e, goal=a.goal, radius=a.radius)
            for k, a in enumerate(agents)
        ]
        n = len(agents)
        d_safe = np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                if ego in (i, j):
                    d_safe[i, j] = e.safety / 2 + agents[j if i == ego else i].radius
                else:
                    d_safe[i, j] = e.safety / 2 + max(agents[i].radius, agents[j].radius)
        D = np.full((n, n), e.D)
    kw = {} if config is None else {"config": config}
    sol = solve_game(params, x0, **kw)
    n = len(agents)
    return Game(
        players,
        np.asarray(x0, float),
        np.asarray(sol.X).reshape(-1, n, 4),
        np.asarray(sol.U).reshape(-1, n, 2),
        d_safe,
        D,
        0.0 if opts.terminal == "constraint" else opts.terminal_weight,
        opts.terminal == "constraint",
        bool(sol.converged),
        int(sol.iterations),
    )


def best_response(g: Game, i: int, start: np.ndarray) -> tuple[float, float, float]:
    """Agent i's best response (SLSQP over its controls, the others' trajectories fixed) under
    its own hard constraints; with the terminal equality, the deviation must meet the goal at
    least as closely as the equilibrium does, component by component. Returns ``(J_i at the
    equilibrium, best J_i found, smallest constraint value of the best)``."""
    a = g.agents[i]
    oth = [j for j in range(len(g.agents)) if j != i]
    args = (
        jnp.asarray(g.x0[i]),
        jnp.asarray(a.goal),
        jnp.asarray(a.Q),
        jnp.asarray(a.R),
        a.B,
        g.terminal_weight * jnp.asarray(a.Q),
        jnp.asarray(g.X[:, oth]),
        jnp.asarray(g.d_safe[i, oth]),
        jnp.asarray(g.D[i, oth]),
        TS,
    )
    eq_tol = None
    if g.equality:
        eq_tol = jnp.asarray(np.maximum(np.abs(g.X[-1, i] - np.asarray(a.goal)), 1e-9))
    cons, cons_jac = _constraints(
        jnp.asarray(g.x0[i]),
        jnp.asarray(g.X[:, oth]),
        a.radius,
        [g.agents[j].radius for j in oth],
        a.v_bounds,
        jnp.asarray(a.goal),
        eq_tol,
    )

    def fun(z):
        v, grad = own_cost_value_and_grad(jnp.asarray(z), *args)
        return float(v), np.asarray(grad, dtype=float)

    bounds = [(a.u_min[0], a.u_max[0]), (a.u_min[1], a.u_max[1])] * T
    lo, hi = np.array(bounds).T
    res = minimize(
        fun,
        np.clip(start, lo, hi),
        jac=True,
        method="SLSQP",
        bounds=bounds,
        constraints=[
            {
                "type": "ineq",
                "fun": lambda z: np.asarray(cons(jnp.asarray(z))),
                "jac": lambda z: np.asarray(cons_jac(jnp.asarray(z))),
            }
        ],
        options=dict(maxiter=1000, ftol=1e-14),
    )
    J0 = float(own_cost(jnp.asarray(g.U[:, i].reshape(-1)), *args))
    return J0, float(res.fun), float(np.min(cons(jnp.asarray(res.x))))


def gains(g: Game, seed: int = 0) -> list[float]:
    """Each agent's largest relative best-response gain ``(J0 - J_br) / J0`` over a start at
    the equilibrium and a perturbed one; every deviation found must be feasible."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(len(g.agents)):
        u = g.U[:, i].reshape(-1)
        best = -math.inf
        for start in (u, u + 0.2 * rng.standard_normal(u.size)):
            J0, J_br, worst = best_response(g, i, start)
            assert worst >= -1e-7, f"agent {i}: the best response found is infeasible ({worst})"
            best = max(best, (J0 - J_br) / abs(J0))
        out.append(best)
    return out


def body_gap(g: Game, i: int, j: int) -> float:
    """Smallest gap between bodies i and j from stage 2 on (m; 0 = touching)."""
    d = np.linalg.norm(g.X[2:, i, :2] - g.X[2:, j, :2], axis=1)
    return float(d.min() - g.agents[i].radius - g.agents[j].radius)


# ---------------------------------------------------------------------------------------------
# cases


def _pass_close(n: int):
    """Agents passing each other head-on (and a third crossing) with a weak collision cost
    (``D = 1``) and ``s`` = 0.9 m, so their soft safety distance barely exceeds the bodies'
    and the hard constraint ``|p_i - p_j| >= r_i + r_j`` decides how close they pass."""
    agents = [
        AgentParams(goal=(8.0, 0.1, 0.0, 0.0), Q=(0.05, 0.05, 0.0, 0.0), safety=0.9, D=1.0),
        AgentParams(
            goal=(0.0, -0.1, math.pi, 0.0),
            Q=(0.05, 0.05, 0.0, 0.02),
            R=(0.5, 2.0),
            safety=0.9,
            D=1.0,
            B=5.0,
        ),
    ]
    x0 = [[0.0, 0.0, 0.0, 1.5], [8.0, 0.0, math.pi, 1.5]]
    if n == 3:
        agents.append(
            AgentParams(
                goal=(4.0, 4.0, math.pi / 2, 0.0), Q=(0.05, 0.05, 0.0, 0.0), safety=0.9, D=1.0
            )
        )
        x0.append([4.0, -3.5, math.pi / 2, 1.6])
    return agents, np.array(x0), GameOptions(terminal="cost", terminal_weight=1.0)


def _exchange(n: int):
    """The two-agent exchange (and a third crossing) of tests/game/test_game.py's Nash tests, with
    the closed loop's terminal rule: every agent must be at its goal at ``T`` (4 s)."""
    agents = [
        AgentParams(goal=(6.0, 0.0, 0.0, 0.0), Q=(0.05, 0.05, 0.0, 0.0), D=10.0),
        AgentParams(
            goal=(0.0, 0.3, math.pi, 0.0),
            Q=(0.05, 0.05, 0.0, 0.02),
            R=(0.5, 2.0),
            safety=2.0,
            D=10.0,
            B=5.0,
        ),
    ]
    x0 = [[0.0, 0.0, 0.0, 1.0], [6.0, 0.3, math.pi, 1.0]]
    if n == 3:
        agents.append(
            AgentParams(
                goal=(3.0, 3.0, math.pi / 2, 0.0), Q=(0.05, 0.05, 0.0, 0.0), safety=1.8, D=5.0
            )
        )
        x0.append([3.3, -3.0, math.pi / 2, 1.2])
    return agents, np.array(x0), GameOptions(terminal="constraint")


CASES = {
    "body_active_2": lambda: solve(*_pass_close(2)),
    "body_active_3": lambda: solve(*_pass_close(3)),
    "terminal_eq_2": lambda: solve(*_exchange(2), config=EQ_SOLVER),
    "terminal_eq_3": lambda: solve(*_exchange(3), config=EQ_SOLVER),
    "imagined_terminal_eq_2": lambda: solve(*_exchange(2), ego=1, config=EQ_SOLVER),
    "imagined_terminal_eq_3": lambda: solve(*_exchange(3), ego=0, config=EQ_SOLVER),
}


@pytest.fixture(scope="module", params=list(CASES))
def game(request) -> Game:
    return CASES[request.param]()


def test_the_solve_converged(game):
    assert game.converged, f"stopped after {game.iterations} iterations"


def test_the_case_is_what_it_claims(game, request):
    """The body constraint is active where claimed; the terminal goal is met where required;
    and every agent interacts (its path is not the one it would take alone)."""
    n = len(game.agents)
    name = request.node.callspec.params["game"]
    if name.startswith("body_active"):
        gaps = [body_gap(game, i, j) for i in range(n) for j in range(i + 1, n)]
        assert -1e-4 <= min(gaps) < 1e-3, gaps  # touching, to the solver's constraint_tol
    if game.equality:
        err = np.abs(game.X[-1] - np.array([a.goal for a in game.agents])).max()
        assert err <= 1e-8
    for i in range(n):
        close = min(
            np.linalg.norm(game.X[:, i, :2] - game.X[:, j, :2], axis=1).min() - game.d_safe[i, j]
            for j in range(n)
            if j != i
        )
        assert close < 0, f"agent {i} never comes within its safety distance of anyone"


def test_no_agent_can_improve_alone(game):
    g = gains(game)
    assert max(g) <= GAIN_TOL, f"best-response gains {[f'{v:.1e}' for v in g]}"


@pytest.mark.parametrize("name", ["body_active_2", "terminal_eq_2"])
def test_the_check_detects_a_non_equilibrium(name):
    """Negative control: a plan solved for another game is no equilibrium of this one, and
    the same check finds a gain far above the tolerance: for the body constraint, the plan of
    bodies 0.25 m wider (each agent could pass closer); for the terminal equality, the plan
    solved without the interaction (D = 0)."""
    body = name.startswith("body")
    agents, x0, opts = (_pass_close if body else _exchange)(2)
    config = None if body else EQ_SOLVER
    if body:
        other = [dataclasses.replace(a, radius=a.radius + 0.25) for a in agents]
    else:
        other = [dataclasses.replace(a, D=0.0) for a in agents]
    wrong = solve(other, x0, opts, config=config)
    real = solve(agents, x0, opts, config=config)
    wrong.agents, wrong.d_safe, wrong.D = real.agents, real.d_safe, real.D  # the real costs
    assert max(gains(wrong)) > 1e-3
