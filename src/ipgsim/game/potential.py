"""The potential game of Theorem 1 as one joint optimal control problem.

For agents with stage costs ``L_i = p + c_i`` (``c_i`` independent of agent i), the open-loop
Nash equilibria are found by minimising the potential

    p(x, u) = sum_i [C_tr,i(x_i, u_i) + C_b,i(x_i)] + sum_{i<j} C_a,ij(x_i, x_j)

plus the terminal potential ``sum_i C_tr,i^T(x_i(T))``, under the joint dynamics and the
constraints (bodies apart, obstacles, boundary, velocity and input bounds, and optionally the
terminal goal equality ``x_i(T) = g_i``).

:func:`build_game` assembles the arrays of one game from agents and a pairwise rule:
``centralized`` (true parameters, ``d_safe = max(s_i/2 + r_j, s_j/2 + r_i)``) or the game
*imagined* by one agent (:func:`imagined_game`). A game may also contain *external* agents:
moving obstacles with a fixed predicted trajectory, used by the single-agent baselines.

Agents can be switched off (``active = 0``) without changing array shapes: an inactive agent
keeps only its input cost, has no constraints and no interaction, so it is decoupled from the
rest and the optimum for the active agents is that of the game without it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ipgsim.core import costs
from ipgsim.core.agents import (
    ESTIMATORS,
    AgentParams,
    Estimator,
    PairRule,
    centralized_pairs,
    estimate_copy_own,
    imagined_pairs,
)
from ipgsim.core.dynamics import joint_step
from ipgsim.core.world import World, WorldArrays, obstacle_sdf_grad, safe_norm
from ipgsim.solver.ilqr import Problem, SolverConfig, make_solver

TerminalMode = Literal["cost", "constraint"]
INACTIVE = -1.0  # value given to switched-off inequality constraints (comfortably satisfied)


class GameParams(NamedTuple):
    """Arrays of one joint game of ``N`` agents (and ``P`` external predicted agents).

    Per agent: ``goal (N, 4)``, ``Q (N, 4)``, ``R (N, 2)``, ``B (N,)``, ``Qf (N, 4)`` terminal
    weights, ``eq_on (N,)`` 1 where the terminal goal equality applies, ``radius (N,)`` (m),
    ``v_min, v_max (N,)`` (m/s), ``u_min, u_max (N, 2)``, ``active (N,)`` 1 or 0.
    Per pair ``i < j`` (in ``numpy.triu_indices(N, 1)`` order): ``d_safe (N(N-1)/2,)`` (m),
    ``D (N(N-1)/2,)``.
    External agents: ``ext_traj (T+1, P, 4)`` predicted states, ``ext_radius (P,)``,
    ``ext_d_safe (N, P)``, ``ext_D (N, P)``, ``ext_on (N, P)``.
    ``ts``: sampling time (s). ``world``: obstacles and boundary.
    """

    goal: jax.Array
    Q: jax.Array
    R: jax.Array
    B: jax.Array
    Qf: jax.Array
    eq_on: jax.Array
    radius: jax.Array
    v_min: jax.Array
    v_max: jax.Array
    u_min: jax.Array
    u_max: jax.Array
    active: jax.Array
    d_safe: jax.Array
    D: jax.Array
    ext_traj: jax.Array
    ext_radius: jax.Array
    ext_d_safe: jax.Array
    ext_D: jax.Array
    ext_on: jax.Array
    ts: jax.Array
    world: WorldArrays


def n_agents(p: GameParams) -> int:
    return p.goal.shape[0]


def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _dyn(x: jax.Array, u: jax.Array, p: GameParams) -> jax.Array:
    return joint_step(x, u, p.ts)


def _stage_terms(x: jax.Array, u: jax.Array, k: jax.Array, p: GameParams):
    """The stage cost split by who pays it: ``own (N,)`` (tracking + reverse, or only the
    input cost of an inactive agent), ``pair (N(N-1)/2,)`` collision costs of active pairs,
    ``ext (N,)`` collision costs with external agents."""
    n = n_agents(p)
    xs, us = x.reshape(n, 4), u.reshape(n, 2)
    track = jax.vmap(costs.tracking)(xs, us, p.goal, p.Q, p.R)
    idle = jnp.sum(p.R * us * us, axis=1)  # inactive agents keep only their input cost
    rev = jax.vmap(costs.reverse)(xs[:, 3], p.B)
    own = jnp.where(p.active > 0, track + rev, idle)
    i, j = _pairs(n)
    pos = xs[:, :2]
    on = p.active[i] * p.active[j]
    pair = on * jax.vmap(costs.collision)(pos[i], pos[j], p.d_safe, p.D)
    ext = jnp.zeros(n, x.dtype)
    if p.ext_traj.shape[1]:
        e = p.ext_traj[k][:, :2]  # (P, 2)
        c = jax.vmap(lambda pi, ds, dw: jax.vmap(costs.collision, (None, 0, 0, 0))(pi, e, ds, dw))(
            pos, p.ext_d_safe, p.ext_D
        )
        ext = jnp.sum(p.ext_on * p.active[:, None] * c, axis=1)
    return own, pair, ext


def stage_cost(x: jax.Array, u: jax.Array, k: jax.Array, p: GameParams) -> jax.Array:
    """Potential stage cost ``p(x_k, u_k)``; ``x (4N,)``, ``u (2N,)``."""
    own, pair, ext = _stage_terms(x, u, k, p)
    return jnp.sum(own) + jnp.sum(pair) + jnp.sum(ext)


def terminal_cost(x: jax.Array, p: GameParams) -> jax.Array:
    """Terminal potential ``sum_i (x_i(T) - g_i)^T Qf_i (x_i(T) - g_i)`` of active agents."""
    xs = x.reshape(-1, 4)
    return jnp.sum(p.active * jax.vmap(costs.goal_terminal)(xs, p.goal, p.Qf))


def _state_constraints(xs: jax.Array, k: jax.Array, p: GameParams) -> jax.Array:
    """State constraints at stage ``k``.

    Velocity constraints start at stage 1 and position constraints at stage 2: with Euler
    unicycle dynamics, ``v_1`` is the first velocity and ``p_2`` the first position that the
    controls can change. Constraints fixed by the initial state would only drive their
    multipliers up without effect.
    """
    n = xs.shape[0]
    pos = xs[:, :2]
    act = p.active[:, None] > 0
    pos_on = k >= 2
    vel_on = k >= 1
    vb = jax.vmap(costs.velocity_bounds)(xs[:, 3], p.v_min, p.v_max)
    bd = jax.vmap(costs.boundary_clearance, (0, 0, None))(pos, p.radius, p.world.boundary)
    parts = [jnp.where(act & vel_on, vb, INACTIVE), jnp.where(act & pos_on, bd, INACTIVE)]
    ob = jax.vmap(costs.obstacle_clearance, (0, 0, None))(pos, p.radius, p.world)
    if ob.shape[1]:
        parts.append(jnp.where(act & pos_on, ob, INACTIVE))
    i, j = _pairs(n)
    if len(i):
        ov = jax.vmap(costs.body_overlap)(pos[i], pos[j], p.radius[i], p.radius[j])
        on = ((p.active[i] * p.active[j]) > 0) & pos_on
        parts.append(jnp.where(on, ov, INACTIVE)[:, None])
    if p.ext_traj.shape[1]:
        ext = p.ext_traj[k]
        ov = jax.vmap(
            lambda pi, ri: jax.vmap(costs.body_overlap, (None, 0, None, 0))(
                pi, ext[:, :2], ri, p.ext_radius
            )
        )(pos, p.radius)
        parts.append(jnp.where(((p.ext_on * p.active[:, None]) > 0) & pos_on, ov, INACTIVE))
    return jnp.concatenate([q.reshape(-1) for q in parts])


def stage_ineq(x: jax.Array, u: jax.Array, k: jax.Array, p: GameParams) -> jax.Array:
    """Stage constraints ``c <= 0`` on the states, where controllable. (Input bounds are a box
    the solver keeps exactly: :func:`control_bounds`.)"""
    return _state_constraints(x.reshape(n_agents(p), 4), k, p)


def control_bounds(p: GameParams) -> tuple[jax.Array, jax.Array]:
    """Input bounds ``(u_lo (2N,), u_hi (2N,))``: ``[accel, yaw_rate]`` of each agent."""
    return p.u_min.reshape(-1), p.u_max.reshape(-1)


def terminal_ineq(x: jax.Array, p: GameParams) -> jax.Array:
    """State constraints at the end of the horizon."""
    return _state_constraints(x.reshape(-1, 4), jnp.asarray(p.ext_traj.shape[0] - 1), p)


def terminal_eq(x: jax.Array, p: GameParams) -> jax.Array:
    """Terminal goal equality ``x_i(T) - g_i = 0`` where ``eq_on`` (otherwise 0)."""
    xs = x.reshape(-1, 4)
    on = (p.eq_on * p.active)[:, None]
    return (on * jax.vmap(costs.goal_equality)(xs, p.goal)).reshape(-1)


def goal_headings_near(params: GameParams, x0) -> GameParams:
    """The games ``params`` (rows ``(E, S, 4)`` of goals) with each goal heading moved by
    whole turns into ``(theta - pi, theta + pi]`` around its agent's heading ``theta`` in the
    joint states ``x0 (E, 4 S)``.

    A heading is an angle, but the costs and the terminal equality compare ``theta`` with
    ``theta_g`` as plain numbers (the paper's quadratic, smooth within a solve). Without this,
    an agent heading at 3.0 rad towards a goal given at -3.1 rad (0.18 rad apart) would turn
    6.1 rad, a full pirouette, to match it. A goal heading exactly opposite the agent's is
    taken at ``theta + pi`` (counter-clockwise of it) however it is written, so that a goal
    written a turn away never gives another run. Chosen afresh at each planning step; where
    no goal moves, ``params`` is returned as it is (the same arrays, so the same bits).
    """
    goal = np.asarray(params.goal)
    theta = np.asarray(x0).reshape(goal.shape)[..., 2]
    turns = np.floor((theta - goal[..., 2] + np.pi) / (2.0 * np.pi))
    if not turns.any():
        return params
    goal = goal.copy()
    goal[..., 2] += 2.0 * np.pi * turns
    return params._replace(goal=goal)


def _pair_incidence(n: int) -> np.ndarray:
    """``E (N(N-1)/2, N)``: +1 at pair p's first agent, -1 at its second."""
    i, j = _pairs(n)
    E = np.zeros((len(i), n))
    E[np.arange(len(i)), i] = 1.0
    E[np.arange(len(i)), j] = -1.0
    return E


def _state_constraint_jacobian(xs: jax.Array, k: jax.Array, p: GameParams) -> jax.Array:
    """Jacobian of :func:`_state_constraints` with respect to the joint state, transposed:
    ``(4N, nc)`` in the same constraint order. Gated-off entries (held at ``INACTIVE``) have
    zero rows, as their ``where`` gives them."""
    n = xs.shape[0]
    pos = xs[:, :2]
    act = p.active > 0
    dt = xs.dtype
    vel_g = (act & (k >= 1)).astype(dt)
    pos_g = (act & (k >= 2)).astype(dt)
    eye = np.eye(n)
    # velocity bounds [v_min - v, v - v_max]: d/dv = -1, +1
    c_vb = np.zeros((n, 4, n, 2))
    c_vb[:, 3, :, 0], c_vb[:, 3, :, 1] = -eye, eye
    # boundary: radius - [px - x0, py - y0, x1 - px, y1 - py]
    c_bd = np.zeros((n, 4, n, 4))
    c_bd[:, 0, :, 0], c_bd[:, 1, :, 1], c_bd[:, 0, :, 2], c_bd[:, 1, :, 3] = -eye, -eye, eye, eye
    parts = [
        (jnp.asarray(c_vb) * vel_g[None, None, :, None]).reshape(4 * n, 2 * n),
        (jnp.asarray(c_bd) * pos_g[None, None, :, None]).reshape(4 * n, 4 * n),
    ]

    def own_block(grad: jax.Array, gate: jax.Array) -> jax.Array:
        """``grad (N, K, 2)`` of constraints of agent b on its own position -> ``(4N, N K)``."""
        K = grad.shape[1]
        g = jnp.pad(-grad * gate[..., None], ((0, 0), (0, 0), (0, 2)))  # c = r - (...)
        return (eye[:, None, :, None] * jnp.transpose(g, (2, 0, 1))[None]).reshape(4 * n, n * K)

    n_ob = p.world.circles.shape[0] + p.world.edges_a.shape[0]
    if n_ob:
        g = jax.vmap(obstacle_sdf_grad, (None, 0))(p.world, pos)  # (N, M, 2)
        parts.append(own_block(g, jnp.broadcast_to(pos_g[:, None], g.shape[:2])))
    i, j = _pairs(n)
    if len(i):
        delta = pos[i] - pos[j]
        nrm = delta / safe_norm(delta)[:, None]  # d(r_i + r_j - d) / dp_i = -nrm
        on = (((p.active[i] * p.active[j]) > 0) & (k >= 2)).astype(dt)
        E = jnp.asarray(_pair_incidence(n))
        jp = -E[:, :, None] * (nrm * on[:, None])[:, None, :]  # (pairs, N, 2)
        jp = jnp.pad(jp, ((0, 0), (0, 0), (0, 2)))
        parts.append(jnp.transpose(jp, (1, 2, 0)).reshape(4 * n, len(i)))
    if p.ext_traj.shape[1]:
        ext = p.ext_traj[k][:, :2]
        delta = pos[:, None, :] - ext[None, :, :]  # (N, P, 2)
        g = delta / safe_norm(delta)[..., None]  # d(d) / dp; c = r_i + r_q - d
        gate = (((p.ext_on * p.active[:, None]) > 0) & (k >= 2)).astype(dt)
        parts.append(own_block(g, gate))
    return jnp.concatenate(parts, axis=1)


def stage_derivatives(x: jax.Array, u: jax.Array, k: jax.Array, p: GameParams):
    """Closed-form derivatives of one stage, what :mod:`ipgsim.solver.ilqr` would get by autodiff
    (including JAX's convention at kinks; tests compare the two): gradient ``(nz,)`` and
    Hessian ``(nz, nz)`` of :func:`stage_cost` in ``z = (x, u)``, the constraints ``(nc,)``
    and their transposed Jacobian for the state, ``(4N, nc)`` (they do not depend on ``u``),
    and the transposed dynamics Jacobian ``(nz, 4N)``. ``nz = 6N``.

    Autodiff builds these from ``nz`` forward passes through the whole stage; written out,
    they are a few small arrays, computed faster (measured in docs/performance.md,
    "Solver").
    """
    n = n_agents(p)
    xs, us = x.reshape(n, 4), u.reshape(n, 2)
    dt = x.dtype
    act = (p.active > 0).astype(dt)
    pos = xs[:, :2]
    # own terms: tracking and reverse driving (inactive agents: input cost only)
    e = xs - p.goal
    rev = jax.vmap(costs.reverse_slope)(xs[:, 3], p.B)
    gx = act[:, None] * (2.0 * p.Q * e + jnp.pad(rev[:, None], ((0, 0), (3, 0))))
    hx = act[:, None] * 2.0 * p.Q
    gu = 2.0 * p.R * us
    hu = 2.0 * p.R
    g_pos = jnp.zeros((n, 2), dt)
    H_pos = jnp.zeros((n, 2, n, 2), dt)
    i, j = _pairs(n)
    if len(i):
        on = p.active[i] * p.active[j]
        gp, hp = jax.vmap(costs.collision_derivatives)(pos[i], pos[j], p.d_safe, p.D)
        gp, hp = on[:, None] * gp, on[:, None, None] * hp
        E = jnp.asarray(_pair_incidence(n))
        g_pos = g_pos + jnp.einsum("pa,px->ax", E, gp)
        H_pos = H_pos + jnp.einsum("pa,pb,pxy->axby", E, E, hp)
    if p.ext_traj.shape[1]:
        ext = p.ext_traj[k][:, :2]
        ge, he = jax.vmap(
            lambda pi, ds, dw: jax.vmap(costs.collision_derivatives, (None, 0, 0, 0))(
                pi, ext, ds, dw
            )
        )(pos, p.ext_d_safe, p.ext_D)  # (N, P, 2), (N, P, 2, 2)
        w = p.ext_on * p.active[:, None]
        g_pos = g_pos + jnp.sum(w[..., None] * ge, axis=1)
        he = jnp.sum(w[..., None, None] * he, axis=1)  # (N, 2, 2)
        H_pos = H_pos + np.eye(n)[:, None, :, None] * jnp.transpose(he, (1, 0, 2))[None]
    gx = gx + jnp.pad(g_pos, ((0, 0), (0, 2)))
    g = jnp.concatenate([gx.reshape(-1), gu.reshape(-1)])
    Hxx = jnp.pad(H_pos, ((0, 0), (0, 2), (0, 0), (0, 2))).reshape(4 * n, 4 * n)
    Hxx = Hxx + jnp.diag(hx.reshape(-1))
    H = jnp.block(
        [
            [Hxx, jnp.zeros((4 * n, 2 * n), dt)],
            [jnp.zeros((2 * n, 4 * n), dt), jnp.diag(hu.reshape(-1))],
        ]
    )
    c = _state_constraints(xs, k, p)
    # the constraints depend on the state only: their Jacobian is given for x alone
    return g, H, c, _state_constraint_jacobian(xs, k, p), _dynamics_jacobian_t(xs, p.ts)


def _dynamics_jacobian_t(xs: jax.Array, ts: jax.Array) -> jax.Array:
    """``[A B]^T (6N, 4N)`` of :func:`ipgsim.core.dynamics.joint_step` at states ``xs (N, 4)``."""
    n = xs.shape[0]
    th, v = xs[:, 2], xs[:, 3]
    one, zero = jnp.ones_like(th), jnp.zeros_like(th)
    tv = ts * v
    # A^T per agent: row = input component (px, py, theta, v), column = output component
    At = jnp.stack(
        [
            jnp.stack([one, zero, zero, zero], -1),
            jnp.stack([zero, one, zero, zero], -1),
            jnp.stack([-tv * jnp.sin(th), tv * jnp.cos(th), one, zero], -1),
            jnp.stack([ts * jnp.cos(th), ts * jnp.sin(th), zero, one], -1),
        ],
        1,
    )  # (N, 4, 4)
    Bt = np.zeros((2, 4))
    Bt[0, 3], Bt[1, 2] = 1.0, 1.0
    eye = np.eye(n)[:, None, :, None]
    Fx = (eye * jnp.transpose(At, (1, 0, 2))[None]).reshape(4 * n, 4 * n)
    Fu = (eye * (ts * jnp.asarray(Bt))[None, :, None, :]).reshape(2 * n, 4 * n)
    return jnp.concatenate([Fx, Fu])


def terminal_derivatives(x: jax.Array, p: GameParams):
    """Closed-form terminal derivatives: gradient ``(4N,)`` and Hessian ``(4N, 4N)`` of
    :func:`terminal_cost`, the terminal inequalities ``(nct,)`` with their transposed
    Jacobian ``(4N, nct)``, and the terminal equality ``(4N,)`` with its ``(4N, 4N)``."""
    xs = x.reshape(-1, 4)
    k = jnp.asarray(p.ext_traj.shape[0] - 1)
    w = p.active[:, None] * p.Qf
    on = jnp.repeat(p.eq_on * p.active, 4)
    return (
        (2.0 * w * (xs - p.goal)).reshape(-1),
        jnp.diag(2.0 * w.reshape(-1)),
        _state_constraints(xs, k, p),
        _state_constraint_jacobian(xs, k, p),
        terminal_eq(x, p),
        jnp.diag(on),
    )


GAME = Problem(
    dynamics=_dyn,
    stage_cost=stage_cost,
    terminal_cost=terminal_cost,
    stage_ineq=stage_ineq,
    terminal_ineq=terminal_ineq,
    terminal_eq=terminal_eq,
    control_bounds=control_bounds,
    stage_derivatives=stage_derivatives,
    terminal_derivatives=terminal_derivatives,
)


@dataclass(frozen=True)
class GameOptions:
    """How the game's terminal condition is posed.

    Attributes:
        terminal: ``"cost"`` adds ``terminal_weight * Q`` at ``x(T)`` (the paper's formulation);
            ``"constraint"`` imposes ``x(T) = goal`` (the published records' formulation).
        terminal_weight: multiplier of ``Q`` in the terminal cost.
        horizon: planning horizon ``T`` in steps.
        ts: sampling time in seconds.
    """

    terminal: TerminalMode = "cost"
    terminal_weight: float = 1.0
    horizon: int = 40
    ts: float = 0.1


@functools.cache
def game_solver(config: SolverConfig = SolverConfig()):
    """The jitted solver of :data:`GAME` for one configuration (compiled per array shape)."""
    return make_solver(GAME, config)


def build_game(
    agents: Sequence[AgentParams],
    world: World,
    rule: PairRule,
    options: GameOptions = GameOptions(),
    active: Sequence[float] | None = None,
    ext_traj: np.ndarray | None = None,
    ext_radius: Sequence[float] = (),
    ext_d_safe: np.ndarray | None = None,
    ext_D: np.ndarray | None = None,
    ext_on: np.ndarray | None = None,
    world_arrays: WorldArrays | None = None,
) -> GameParams:
    """Arrays of the joint game of ``agents`` (in this order) under the pairwise ``rule``."""
    n = len(agents)
    f = lambda vals: jnp.asarray(np.asarray(vals, dtype=float))  # noqa: E731
    Q = np.array([a.Q for a in agents], float)
    cost_mode = options.terminal == "cost"
    i, j = _pairs(n)
    T = options.horizon
    if ext_traj is None:
        ext_traj = np.zeros((T + 1, 0, 4))
    P = ext_traj.shape[1]
    zero_np = np.zeros((n, P))
    return GameParams(
        goal=f([a.goal for a in agents]),
        Q=f(Q),
        R=f([a.R for a in agents]),
        B=f([a.B for a in agents]),
        Qf=f(Q * options.terminal_weight if cost_mode else np.zeros_like(Q)),
        eq_on=f(np.zeros(n) if cost_mode else np.ones(n)),
        radius=f([a.radius for a in agents]),
        v_min=f([a.v_bounds[0] for a in agents]),
        v_max=f([a.v_bounds[1] for a in agents]),
        u_min=f([a.u_min for a in agents]),
        u_max=f([a.u_max for a in agents]),
        active=f(np.ones(n) if active is None else active),
        d_safe=f(rule.d_safe[i, j]),
        D=f(rule.D[i, j]),
        ext_traj=f(ext_traj),
        ext_radius=f(np.asarray(ext_radius, float).reshape(P)),
        ext_d_safe=f(zero_np if ext_d_safe is None else ext_d_safe),
        ext_D=f(zero_np if ext_D is None else ext_D),
        ext_on=f(zero_np if ext_on is None else ext_on),
        ts=jnp.asarray(options.ts, dtype=float),
        world=world.arrays() if world_arrays is None else world_arrays,
    )


def centralized_game(
    agents: Sequence[AgentParams],
    world: World,
    options: GameOptions = GameOptions(),
    world_arrays: WorldArrays | None = None,
) -> GameParams:
    """The centralized potential game with every agent's true parameters (``world_arrays``:
    ``world.arrays()`` computed once, if the caller has it)."""
    return build_game(agents, world, centralized_pairs(agents), options, world_arrays=world_arrays)


def imagined_game(
    agents: Sequence[AgentParams],
    ego: int,
    world: World,
    options: GameOptions = GameOptions(),
    estimator: Estimator | str = estimate_copy_own,
    active: Sequence[float] | None = None,
    world_arrays: WorldArrays | None = None,
) -> GameParams:
    """The game agent ``ego`` imagines: others' parameters replaced by the ego's estimates
    (by default copies of its own ``Q, R, D, B, s``) and every pair using the ego's ``s, D``
    (``world_arrays``: ``world.arrays()`` computed once, if the caller has it)."""
    est = ESTIMATORS[estimator] if isinstance(estimator, str) else estimator
    e = agents[ego]
    believed = [a if k == ego else est(e, a) for k, a in enumerate(agents)]
    return build_game(
        believed,
        world,
        imagined_pairs(believed, ego),
        options,
        active=active,
        world_arrays=world_arrays,
    )


def solve_game(
    params: GameParams,
    x0: np.ndarray | jax.Array,
    U0=None,
    config: SolverConfig = SolverConfig(),
    duals0=None,
    reg0=None,
):
    """Solve a game from joint state ``x0 (N, 4)``; returns :class:`ipgsim.solver.ilqr.Solution`
    whose ``X (T+1, 4N)`` and ``U (T, 2N)`` are flattened joint arrays."""
    x0 = jnp.asarray(x0, dtype=float).reshape(-1)
    n = x0.shape[0] // 4
    T = params.ext_traj.shape[0] - 1
    if U0 is None:
        U0 = jnp.zeros((T, 2 * n))
    return game_solver(config)(params, x0, U0, duals0, reg0)


def agent_costs(params: GameParams, X: jax.Array, U: jax.Array) -> jax.Array:
    """Each agent's own cost ``J_i`` (Theorem 1's ``L_i``, ``S_i``) along a joint trajectory
    ``X (T+1, 4N)``, ``U (T, 2N)``: its own terms plus the collision costs of every active pair
    it is in and of its external agents. Returns ``(N,)``.

    ``J_i`` differs from the potential (:func:`stage_cost` + :func:`terminal_cost`) only by
    terms that agent i's controls cannot change, which is what makes the game a potential game.
    """
    n = n_agents(params)
    ks = jnp.arange(U.shape[0])
    own, pair, ext = jax.vmap(_stage_terms, (0, 0, 0, None))(X[:-1], U, ks, params)
    i, j = _pairs(n)
    pair = pair.sum(0)
    inter = jnp.zeros(n, X.dtype).at[i].add(pair).at[j].add(pair)
    term = params.active * jax.vmap(costs.goal_terminal)(
        X[-1].reshape(n, 4), params.goal, params.Qf
    )
    return own.sum(0) + ext.sum(0) + inter + term
