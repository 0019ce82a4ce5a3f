"""Unicycle dynamics, discretised with a forward-Euler step.

State of one agent ``x = [px, py, theta, v]`` (metres, metres, radians, metres/second);
control ``u = [accel, yaw_rate]`` (metres/second^2, radians/second); sampling time ``Ts``
in seconds. Joint states of ``N`` agents are arrays of shape ``(N, 4)`` (or flattened ``(4N,)``
inside the solver), joint controls ``(N, 2)`` / ``(2N,)``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

STATE_DIM = 4
CONTROL_DIM = 2


def unicycle_step(x: jax.Array, u: jax.Array, ts: float) -> jax.Array:
    """One Euler step of the unicycle for any number of agents.

    Args:
        x: states ``(..., 4)``.
        u: controls ``(..., 2)``.
        ts: sampling time in seconds.

    Returns:
        next states ``(..., 4)``.
    """
    px, py, th, v = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    a, w = u[..., 0], u[..., 1]
    return jnp.stack(
        [px + ts * v * jnp.cos(th), py + ts * v * jnp.sin(th), th + ts * w, v + ts * a], axis=-1
    )


def joint_step(x: jax.Array, u: jax.Array, ts: float) -> jax.Array:
    """Euler step of ``N`` agents given flattened joint vectors ``x (4N,)``, ``u (2N,)``."""
    n = x.shape[-1] // STATE_DIM
    nxt = unicycle_step(x.reshape(n, STATE_DIM), u.reshape(n, CONTROL_DIM), ts)
    return nxt.reshape(-1)


@jax.jit
def rollout(x0: jax.Array, us: jax.Array, ts: float) -> jax.Array:
    """Open-loop trajectory of agents from ``x0 (..., 4)`` under controls ``us (T, ..., 2)``.

    Returns the states ``(T+1, ..., 4)``, the first being ``x0``.
    """

    def f(x, u):
        xn = unicycle_step(x, u, ts)
        return xn, xn

    _, xs = jax.lax.scan(f, x0, us)
    return jnp.concatenate([x0[None], xs], axis=0)


@functools.partial(jax.jit, static_argnums=1)
def constant_velocity(x0: jax.Array, horizon: int, ts: float) -> jax.Array:
    """Constant-velocity prediction (zero acceleration and yaw rate) of states ``x0 (..., 4)``.

    Returns ``(horizon+1, ..., 4)``.
    """
    us = jnp.zeros((horizon, *x0.shape[:-1], CONTROL_DIM), dtype=x0.dtype)
    return rollout(x0, us, ts)
