"""The paper's per-agent cost ``J_i`` and the Euler unicycle, written here from the paper's
formulas (not the package's cost code), for the Nash checks of tests/game/test_game.py and
tests/game/test_nash.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def euler_rollout(x0, U, ts):
    def f(x, u):
        px, py, th, v = x[0], x[1], x[2], x[3]
        xn = jnp.stack(
            [px + ts * v * jnp.cos(th), py + ts * v * jnp.sin(th), th + ts * u[1], v + ts * u[0]]
        )
        return xn, xn

    _, xs = jax.lax.scan(f, x0, U)
    return jnp.concatenate([x0[None], xs])


@jax.jit
def own_cost(u_flat, x0, goal, Q, R, B, Qf, others, d_safe, D, ts):
    """``J_i`` of one agent as a function of its own controls ``u_flat (2T,)``, the others'
    states ``others (T+1, N-1, 4)`` fixed: the paper's tracking, reverse, terminal and collision
    terms (collisions at stages ``0..T-1``, like the stage costs)."""
    T = others.shape[0] - 1
    U = u_flat.reshape(T, 2)
    X = euler_rollout(x0, U, ts)
    e = X[:-1] - goal
    J = jnp.sum(Q * e * e) + jnp.sum(R * U * U) + B * jnp.sum(jnp.maximum(-X[:-1, 3], 0.0))
    eT = X[-1] - goal
    J = J + jnp.sum(Qf * eT * eT)
    d = jnp.sqrt(jnp.sum((X[:-1, None, :2] - others[:-1, :, :2]) ** 2, axis=-1))  # (T, N-1)
    return J + jnp.sum(D * jnp.minimum(d - d_safe, 0.0) ** 2)


own_cost_value_and_grad = jax.jit(jax.value_and_grad(own_cost))
