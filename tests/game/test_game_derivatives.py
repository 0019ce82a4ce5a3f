"""Closed-form derivatives of the game (``game.stage_derivatives``, ``terminal_derivatives``)
against JAX autodiff of the same cost and constraint functions, and the solver with them
against the solver by autodiff.

The autodiff reference is built here the way :mod:`ipgsim.solver.ilqr` builds it when a problem
gives
no closed form: gradient of the stage cost, then forward-mode Jacobians of (gradient,
constraints, dynamics). Games cover circles and polygons, inactive agents, external agents,
stages before and after the constraints switch on, bodies inside the collision cost's range,
and the kinks (``v = 0``, a point in a polygon vertex's region, inside a polygon).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipgsim.core.agents import AgentParams, centralized_pairs
from ipgsim.core.world import Circle, Polygon, World
from ipgsim.game.potential import (
    GAME,
    GameOptions,
    build_game,
    centralized_game,
    stage_derivatives,
    terminal_derivatives,
)
from ipgsim.solver import ilqr

AUTODIFF = dataclasses.replace(GAME, stage_derivatives=None, terminal_derivatives=None)
T = 6


def _autodiff_stage(x, u, k, p):
    n = x.shape[0]
    z = jnp.concatenate([x, u])

    def f(z):
        g = jax.grad(lambda z: GAME.stage_cost(z[:n], z[n:], k, p))(z)
        return g, GAME.stage_ineq(z[:n], z[n:], k, p), GAME.dynamics(z[:n], z[n:], p)

    (g, c, _), (H, Jt, Ft) = ilqr._jacobians_t(f, z)
    return g, H, c, Jt, Ft


def _autodiff_terminal(x, p):
    def f(x):
        return (
            jax.grad(GAME.terminal_cost)(x, p),
            GAME.terminal_ineq(x, p),
            GAME.terminal_eq(x, p),
        )

    (g, c, h), (H, Jc, Jh) = ilqr._jacobians_t(f, x)
    return g, H, c, Jc, h, Jh


def _world() -> World:
    return World(
        (-3.0, -3.0, 6.0, 4.0),
        circles=(Circle((1.0, 2.0), 0.6),),
        polygons=(Polygon.rectangle(2.0, -1.0, 3.0, 0.5), Polygon(((4, 1), (5, 1), (4.5, 2)))),
    )


def _agents(n: int) -> list[AgentParams]:
    rng = np.random.default_rng(n)
    return [
        AgentParams(
            goal=tuple(rng.uniform(-2, 4, 4)),
            radius=0.3 + 0.1 * i,
            safety=1.2 + 0.2 * i,
            Q=(0.5, 0.3, 0.2, 0.1),
            B=5.0 + i,
            D=20.0 + 5 * i,
        )
        for i in range(n)
    ]


def _games():
    world = _world()
    out = {}
    for term in ("cost", "constraint"):
        out[f"3 agents, {term}"] = centralized_game(
            _agents(3), world, GameOptions(terminal=term, horizon=T)
        )
    agents = _agents(3)
    out["one inactive"] = build_game(
        agents, world, centralized_pairs(agents), GameOptions(horizon=T), active=[1, 0, 1]
    )
    ext = np.zeros((T + 1, 2, 4))
    ext[:, 0, :2] = [0.3, 0.1]
    ext[:, 1, :2] = np.linspace([1.0, -1.0], [2.0, 0.0], T + 1)
    out["external agents"] = build_game(
        agents[:2],
        world,
        centralized_pairs(agents[:2]),
        GameOptions(horizon=T),
        ext_traj=ext,
        ext_radius=[0.3, 0.5],
        ext_d_safe=np.array([[1.0, 1.5], [1.2, 0.9]]),
        ext_D=np.array([[30.0, 10.0], [20.0, 40.0]]),
        ext_on=np.array([[1.0, 1.0], [0.0, 1.0]]),
    )
    out["open world, 1 agent"] = centralized_game(
        _agents(1), World((-5.0, -5.0, 5.0, 5.0)), GameOptions(horizon=T)
    )
    return out


def _states(n: int) -> list[np.ndarray]:
    """Joint states ``(4N,)``: random, plus the kinks: ``v = 0`` for every agent, agents close
    together, agent 0 in the region of a polygon vertex, inside a polygon, on a segment end."""
    rng = np.random.default_rng(7)
    out = []
    for _ in range(3):
        xs = np.column_stack(
            [
                rng.uniform(-2, 5, n),
                rng.uniform(-2, 3, n),
                rng.uniform(-3, 3, n),
                rng.normal(0, 1, n),
            ]
        )
        out.append(xs)
    base = out[0].copy()
    kinks = [
        lambda xs: xs.__setitem__((slice(None), 3), 0.0),
        lambda xs: xs.__setitem__((slice(None), slice(0, 2)), 0.3 * rng.normal(size=(n, 2))),
        lambda xs: xs.__setitem__((0, slice(0, 2)), [3.4, 0.9]),  # beyond the corner (3, 0.5)
        lambda xs: xs.__setitem__((0, slice(0, 2)), [2.5, 0.0]),  # inside the rectangle
        lambda xs: xs.__setitem__((0, slice(0, 2)), [2.0, 0.5]),  # on a vertex
    ]
    for kink in kinks:
        xs = base.copy()
        kink(xs)
        out.append(xs)
    return [xs.reshape(-1) for xs in out]


CASES = list(_games().items())


@pytest.mark.parametrize("name,p", CASES, ids=[c[0] for c in CASES])
def test_stage_derivatives_equal_autodiff(name, p):
    n = p.goal.shape[0]
    rng = np.random.default_rng(1)
    closed = jax.jit(stage_derivatives)
    auto = jax.jit(_autodiff_stage)
    for x in _states(n):
        u = rng.normal(0, 1, 2 * n)
        for k in (0, 1, 2, T - 1):
            got = closed(jnp.asarray(x), jnp.asarray(u), jnp.asarray(k), p)
            want = auto(jnp.asarray(x), jnp.asarray(u), jnp.asarray(k), p)
            n_x = 4 * n  # the closed form gives the constraint Jacobian for the state only
            assert not np.asarray(want[3])[n_x:].any()
            want = (*want[:3], want[3][:n_x], want[4])
            for label, a, b in zip(("g", "H", "c", "Jc", "F"), got, want, strict=True):
                np.testing.assert_allclose(
                    np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-10, err_msg=f"{label} k={k}"
                )


@pytest.mark.parametrize("name,p", CASES, ids=[c[0] for c in CASES])
def test_terminal_derivatives_equal_autodiff(name, p):
    n = p.goal.shape[0]
    for x in _states(n):
        got = jax.jit(terminal_derivatives)(jnp.asarray(x), p)
        want = jax.jit(_autodiff_terminal)(jnp.asarray(x), p)
        for label, a, b in zip(("g", "H", "c", "Jc", "h", "Jh"), got, want, strict=True):
            np.testing.assert_allclose(
                np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-10, err_msg=label
            )


def test_solver_with_closed_forms_follows_the_autodiff_solver():
    """Same iterates to rounding: 15 iterations of a 3-agent game among obstacles."""
    p = _games()["3 agents, constraint"]
    x0 = jnp.asarray([[-2.0, -2.0, 0.5, 0.5], [4.5, 3.0, -2.5, 0.0], [0.0, -2.5, 1.2, 0.3]])
    cfg = ilqr.SolverConfig(max_iter=15, rel_tol=0.0, abs_tol=0.0)
    U0 = jnp.zeros((T, 6))
    a = ilqr.make_solver(GAME, cfg)(p, x0.reshape(-1), U0)
    b = ilqr.make_solver(AUTODIFF, cfg)(p, x0.reshape(-1), U0)
    assert int(a.iterations) == int(b.iterations) == 15
    np.testing.assert_allclose(np.asarray(a.X), np.asarray(b.X), atol=1e-8)
    np.testing.assert_allclose(np.asarray(a.U), np.asarray(b.U), atol=1e-8)
