"""Cost terms and constraint functions (paper Sec. IV-A) against hand-computed numbers, and
autodiff derivatives of the terms and of the game's stage cost against central finite
differences (float64, at points away from the kinks of ``max(0, .)``)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipgsim.core import costs
from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, Polygon, World
from ipgsim.game.potential import GameOptions, centralized_game, stage_cost, terminal_cost

# ---------------------------------------------------------------------------------------------
# finite differences


def fd_grad(f, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of a function of a vector: gradient ``(n,)`` of a scalar function,
    Jacobian ``(M, n)`` of a vector one."""
    z = np.asarray(z, float)
    n = z.size
    E = np.eye(n) * h
    pts = np.concatenate([z + E, z - E])
    vals = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(pts)))
    return np.moveaxis((vals[:n] - vals[n:]) / (2 * h), 0, -1)


def fd_hess(f, z: np.ndarray, h: float = 2e-4) -> np.ndarray:
    """Second-order central differences from function values only:
    ``H_ij ~ [f(+i+j) - f(+i-j) - f(-i+j) + f(-i-j)] / (4 h^2)``; ``(..., n, n)``."""
    z = np.asarray(z, float)
    n = z.size
    E = np.eye(n) * h
    pp = z + E[:, None] + E[None, :]
    pm = z + E[:, None] - E[None, :]
    mp = z - E[:, None] + E[None, :]
    mm = z - E[:, None] - E[None, :]
    pts = np.stack([pp, pm, mp, mm]).reshape(-1, n)
    vals = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(pts)))
    vals = vals.reshape(4, n, n, *vals.shape[1:])
    H = (vals[0] - vals[1] - vals[2] + vals[3]) / (4 * h * h)
    return np.moveaxis(H, (0, 1), (-2, -1))


def check_derivatives(f, z, grad_tol=1e-7, hess_tol=1e-5, hessian=True):
    """Autodiff gradient (or Jacobian) and Hessian of ``f`` at ``z`` against finite differences.
    Returns the autodiff gradient and Hessian."""
    z = jnp.asarray(z, dtype=float)
    g = np.asarray(jax.jit(jax.jacrev(f))(z))
    np.testing.assert_allclose(g, fd_grad(f, z), rtol=1e-6, atol=grad_tol)
    H = None
    if hessian:
        H = np.asarray(jax.jit(jax.hessian(f))(z))
        np.testing.assert_allclose(H, np.swapaxes(H, -1, -2), atol=1e-12)
        np.testing.assert_allclose(H, fd_hess(f, z), rtol=1e-5, atol=hess_tol)
    return g, H


# ---------------------------------------------------------------------------------------------
# cost terms, hand numbers


def test_tracking_hand_numbers():
    x = jnp.array([1.0, 2.0, 0.5, 1.0])
    goal = jnp.array([3.0, -1.0, 0.0, 0.0])
    Q = jnp.array([0.01, 0.02, 0.5, 1.0])
    R = jnp.array([1.0, 2.0])
    u = jnp.array([0.3, -0.4])
    # e = [-2, 3, 0.5, 1]: 0.01*4 + 0.02*9 + 0.5*0.25 + 1*1 = 1.345; 1*0.09 + 2*0.16 = 0.41
    assert float(costs.tracking(x, u, goal, Q, R)) == pytest.approx(1.755, abs=1e-14)


def test_tracking_paper_defaults():
    """Default weights Q = [0.01, 0.01, 0, 0], R = [1, 1]: heading and speed errors are free."""
    a = AgentParams(goal=(0.0, 0.0, 0.0, 0.0))
    x = jnp.array([3.0, 4.0, 2.0, 1.5])
    u = jnp.array([1.0, -1.0])
    got = costs.tracking(x, u, jnp.asarray(a.goal), jnp.asarray(a.Q), jnp.asarray(a.R))
    assert float(got) == pytest.approx(0.01 * 25 + 2.0, abs=1e-14)


@pytest.mark.parametrize(
    ("p_j", "d_safe", "want"),
    [
        ((0.6, 0.8), 1.5, 40 * 0.5**2),  # d = 1 < 1.5
        ((0.6, 0.8), 0.9, 0.0),  # d = 1 > 0.9
        ((3.0, 4.0), 5.0, 0.0),  # d = d_safe
        ((0.0, 0.0), 1.2, 40 * 1.2**2),  # same point: d = 0
    ],
)
def test_collision_hand_numbers(p_j, d_safe, want):
    p_i = jnp.zeros(2)
    got = float(costs.collision(p_i, jnp.asarray(p_j), d_safe, 40.0))
    assert got == pytest.approx(want, abs=1e-4 if p_j == (0.0, 0.0) else 1e-10)


def test_collision_is_symmetric():
    rng = np.random.default_rng(0)
    for _ in range(10):
        a, b = rng.normal(size=(2, 2))
        assert float(costs.collision(a, b, 2.0, 7.0)) == float(costs.collision(b, a, 2.0, 7.0))


@pytest.mark.parametrize(("v", "want"), [(-0.5, 5.0), (-2.0, 20.0), (0.0, 0.0), (0.3, 0.0)])
def test_reverse_hand_numbers(v, want):
    assert float(costs.reverse(jnp.asarray(v), 10.0)) == pytest.approx(want, abs=1e-14)


def test_goal_terminal_hand_numbers():
    x = jnp.array([2.0, 1.0, 0.2, 0.5])
    goal = jnp.array([1.0, 1.0, 0.0, 0.0])
    Qf = jnp.array([1.0, 2.0, 3.0, 4.0])
    # 1*1 + 2*0 + 3*0.04 + 4*0.25
    assert float(costs.goal_terminal(x, goal, Qf)) == pytest.approx(2.12, abs=1e-14)


# ---------------------------------------------------------------------------------------------
# constraints, hand numbers (convention c <= 0)


def test_body_overlap_hand_numbers():
    r = (0.4, 0.5)
    apart = costs.body_overlap(jnp.zeros(2), jnp.array([3.0, 4.0]), *r)
    assert float(apart) == pytest.approx(0.9 - 5.0, abs=1e-12)
    overlap = costs.body_overlap(jnp.zeros(2), jnp.array([0.5, 0.0]), *r)
    assert float(overlap) == pytest.approx(0.4, abs=1e-12)
    touching = costs.body_overlap(jnp.zeros(2), jnp.array([0.0, 0.9]), *r)
    assert float(touching) == pytest.approx(0.0, abs=1e-12)


def test_obstacle_clearance_hand_numbers():
    w = World(
        (-10, -10, 10, 10),
        circles=(Circle((4.0, 2.5), 2.0), Circle((4.0, -2.5), 2.0)),
        polygons=(Polygon.rectangle(6.0, -0.25, 7.0, 0.25),),
    ).arrays()
    # the gap centre of the narrow way: 0.5 from each circle, 2 from the rectangle
    got = costs.obstacle_clearance(jnp.array([4.0, 0.0]), 0.4, w)
    np.testing.assert_allclose(got, [-0.1, -0.1, -1.6], atol=1e-12)
    # inside the rectangle, 0.15 from its top side
    got = costs.obstacle_clearance(jnp.array([6.5, 0.1]), 0.4, w)
    d_up = math.hypot(2.5, 2.4) - 2.0
    d_lo = math.hypot(2.5, 2.6) - 2.0
    np.testing.assert_allclose(got, [0.4 - d_up, 0.4 - d_lo, 0.55], atol=1e-12)


def test_boundary_clearance_hand_numbers():
    b = jnp.array([-2.0, -3.0, 10.0, 3.0])
    got = costs.boundary_clearance(jnp.array([9.8, 0.0]), 0.4, b)
    # margins to [xmin, ymin, xmax, ymax] are [11.8, 3, 0.2, 3]
    np.testing.assert_allclose(got, [-11.4, -2.6, 0.2, -2.6], atol=1e-12)


@pytest.mark.parametrize(("v", "want"), [(6.0, [-11.0, 1.0]), (-5.5, [0.5, -10.5]), (0, [-5, -5])])
def test_velocity_bounds_hand_numbers(v, want):
    np.testing.assert_allclose(costs.velocity_bounds(jnp.asarray(v, float), -5.0, 5.0), want)


def test_goal_equality_hand_numbers():
    x = jnp.array([1.0, 2.0, 3.0, 0.5])
    g = jnp.array([1.5, 2.0, 2.0, 0.0])
    np.testing.assert_allclose(costs.goal_equality(x, g), [-0.5, 0.0, 1.0, 0.5])


# ---------------------------------------------------------------------------------------------
# derivatives of single terms


def test_collision_derivatives_vs_fd_and_hand():
    D, ds = 40.0, 1.4
    z = np.array([0.1, -0.2, 0.8, 0.5])  # d = sqrt(0.49 + 0.49) ~ 0.99 < 1.4

    def f(z):
        return costs.collision(z[:2], z[2:], ds, D)

    g, _ = check_derivatives(f, z)
    diff = z[:2] - z[2:]
    d = np.linalg.norm(diff)
    gi = 2 * D * (d - ds) * diff / d  # d/dp_i of D (d - ds)^2
    np.testing.assert_allclose(g, np.concatenate([gi, -gi]), atol=1e-10)


def test_collision_gradient_zero_outside_and_finite_at_coincidence():
    g_out = jax.grad(lambda p: costs.collision(p, jnp.array([2.0, 0.0]), 1.0, 40.0))(jnp.zeros(2))
    np.testing.assert_array_equal(np.asarray(g_out), [0.0, 0.0])
    g0 = jax.grad(lambda p: costs.collision(p, jnp.zeros(2), 1.0, 40.0))(jnp.zeros(2))
    assert np.all(np.isfinite(np.asarray(g0)))


def test_tracking_derivatives():
    goal = jnp.array([3.0, -1.0, 0.5, 0.2])
    Q = jnp.array([0.01, 0.02, 0.5, 1.0])
    R = jnp.array([1.0, 2.0])
    z = np.array([1.0, 2.0, 0.5, 1.0, 0.3, -0.4])

    def f(z):
        return costs.tracking(z[:4], z[4:], goal, Q, R)

    g, _ = check_derivatives(f, z)
    np.testing.assert_allclose(g, np.concatenate([2 * Q * (z[:4] - goal), 2 * R * z[4:]]))
    H = np.asarray(jax.hessian(f)(jnp.asarray(z)))
    np.testing.assert_allclose(H, np.diag(np.concatenate([2 * Q, 2 * R])), atol=1e-14)


def test_reverse_derivative():
    for v, want in [(-0.7, -10.0), (0.7, 0.0)]:
        g, _ = check_derivatives(lambda z: costs.reverse(z[0], 10.0), np.array([v]))
        np.testing.assert_allclose(g, [want])


@pytest.mark.parametrize(
    "p",
    [
        (5.0, 2.0),  # outside both circles, nearest the upper one
        (7.6, 0.6),  # vertex region of the rectangle's corner (7, 0.25)
        (6.4, 0.1),  # inside the rectangle
    ],
)
def test_obstacle_clearance_derivatives_vs_fd(p):
    w = World(
        (-10, -10, 10, 10),
        circles=(Circle((4.0, 2.5), 2.0), Circle((4.0, -2.5), 2.0)),
        polygons=(Polygon.rectangle(6.0, -0.25, 7.0, 0.25), Polygon(((8, 3), (9, 3), (8.5, 4)))),
    ).arrays()
    J, _ = check_derivatives(lambda z: costs.obstacle_clearance(z, 0.4, w), np.asarray(p))
    assert J.shape == (4, 2)
    np.testing.assert_allclose(np.linalg.norm(J, axis=1), 1.0, atol=1e-9)  # |grad sdf| = 1


def test_boundary_and_velocity_constraint_jacobians():
    b = jnp.array([-2.0, -3.0, 10.0, 3.0])
    J = np.asarray(jax.jacfwd(lambda p: costs.boundary_clearance(p, 0.4, b))(jnp.zeros(2)))
    np.testing.assert_allclose(J, [[-1, 0], [0, -1], [1, 0], [0, 1]])
    Jv = np.asarray(jax.jacfwd(lambda v: costs.velocity_bounds(v, -1.0, 2.0))(jnp.asarray(0.5)))
    np.testing.assert_allclose(Jv, [-1, 1])
    Jo = np.asarray(
        jax.jacfwd(lambda p: costs.body_overlap(p, jnp.array([3.0, 4.0]), 0.4, 0.4))(jnp.zeros(2))
    )
    np.testing.assert_allclose(Jo, [0.6, 0.8], atol=1e-12)  # -(p_i - p_j) / d


def test_goal_terminal_derivatives():
    goal = jnp.array([1.0, 1.0, 0.0, 0.0])
    Qf = jnp.array([1.0, 2.0, 3.0, 4.0])
    z = np.array([2.0, 1.0, 0.2, 0.5])
    g, _ = check_derivatives(lambda x: costs.goal_terminal(x, goal, Qf), z)
    np.testing.assert_allclose(g, 2 * np.asarray(Qf) * (z - np.asarray(goal)), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# derivatives of the game's stage cost (the potential) and terminal cost


@pytest.fixture(scope="module")
def three_agent_game(open_world):
    agents = [
        AgentParams(goal=(5.0, 0.0, 0.0, 0.0), Q=(0.1, 0.2, 0.3, 0.4), R=(1.0, 2.0), B=10.0),
        AgentParams(goal=(0.0, 3.0, 1.0, 0.0), Q=(0.05, 0.05, 0.1, 0.2), safety=2.0, D=20.0),
        AgentParams(goal=(-2.0, -1.0, 0.0, 0.0), R=(0.5, 0.3), B=4.0, radius=0.3, D=30.0),
    ]
    return centralized_game(agents, open_world, GameOptions(terminal="cost", terminal_weight=3.0))


def _game_point():
    # pairwise distances ~0.95, 1.02, 0.92: all inside d_safe (1.1 .. 1.4), away from it;
    # agent 1 reverses (v < 0, away from 0), the others drive forward
    x = np.array([0.0, 0.0, 0.3, 1.2, 0.9, 0.3, -2.0, -0.7, 0.2, 1.0, 1.0, 0.5])
    u = np.array([0.4, -0.3, -1.0, 0.2, 0.7, 1.1])
    return x, u


def test_stage_cost_derivatives_vs_fd(three_agent_game):
    p = three_agent_game
    x, u = _game_point()
    d = np.asarray(p.d_safe)
    pos = x.reshape(3, 4)[:, :2]
    dist = [np.linalg.norm(pos[i] - pos[j]) for i, j in [(0, 1), (0, 2), (1, 2)]]
    assert np.all(np.asarray(dist) < d - 0.1)  # every pair inside its d_safe, off the kink

    def f(z):
        return stage_cost(z[:12], z[12:], jnp.asarray(3), p)

    g, _ = check_derivatives(f, np.concatenate([x, u]), grad_tol=1e-6, hess_tol=1e-4)
    assert np.all(np.abs(g[[0, 1, 4, 5, 8, 9]]) > 1e-3)  # the positions all pull


def test_stage_cost_derivatives_outside_interaction(three_agent_game):
    """Agents far apart: only tracking and reverse terms; the Hessian is diag(2Q, 2R)."""
    p = three_agent_game
    x = np.array([0.0, 0.0, 0.3, 1.2, 5.0, 5.0, -2.0, -0.7, -5.0, 5.0, 0.2, 1.0])
    u = np.array([0.4, -0.3, -1.0, 0.2, 0.7, 1.1])

    def f(z):
        return stage_cost(z[:12], z[12:], jnp.asarray(0), p)

    _, H = check_derivatives(f, np.concatenate([x, u]), grad_tol=1e-6, hess_tol=1e-4)
    Q, R = np.asarray(p.Q), np.asarray(p.R)
    want = np.diag(np.concatenate([2 * Q.reshape(-1), 2 * R.reshape(-1)]))
    np.testing.assert_allclose(H, want, atol=1e-12)


def test_terminal_cost_derivatives_vs_fd(three_agent_game):
    p = three_agent_game
    x, _ = _game_point()
    g, _ = check_derivatives(lambda z: terminal_cost(z, p), x)
    want = 2 * np.asarray(p.Qf) * (x.reshape(3, 4) - np.asarray(p.goal))
    np.testing.assert_allclose(g, want.reshape(-1), atol=1e-12)
    np.testing.assert_allclose(np.asarray(p.Qf), 3.0 * np.asarray(p.Q))
