"""The paper's cost terms and constraints, each a small pure function of one agent or one pair.

Costs (Section IV-A of the paper):

* :func:`tracking` ``(x - g)^T Q (x - g) + u^T R u``
* :func:`collision` ``D (d - d_safe)^2`` when the centre distance ``d < d_safe``
* :func:`reverse` ``B |v|`` when ``v < 0``
* :func:`goal_terminal` ``(x_T - g)^T Q_f (x_T - g)`` at the end of the horizon

Constraints use the convention ``c <= 0`` (equality ``h = 0``):

* :func:`body_overlap` bodies do not overlap: ``r_i + r_j - d <= 0``
* :func:`obstacle_clearance` body clear of every obstacle: ``r - sdf(p) <= 0``
* :func:`boundary_clearance` body inside the boundary
* :func:`velocity_bounds`; input bounds are a box the solver keeps exactly
  (:func:`ipgsim.game.control_bounds`)
* :func:`goal_equality` ``x_T - g = 0`` (the published records' terminal constraint)

Units: metres, radians, seconds; ``x = [px, py, theta, v]``, ``u = [accel, yaw_rate]``.
The heading error is the plain difference ``theta - theta_g`` as in the paper (no wrapping
inside a solve); each planning step the planners move ``theta_g`` by whole turns to within pi
of the agent's heading (:func:`ipgsim.game.goal_headings_near`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ipgsim.core.world import WorldArrays, boundary_margin, obstacle_sdf, safe_norm


def tracking(x: jax.Array, u: jax.Array, goal: jax.Array, Q: jax.Array, R: jax.Array) -> jax.Array:
    """Stage tracking cost of one agent.

    Shapes: ``x (4,)``, ``u (2,)``, ``goal (4,)``, ``Q (4,)``, ``R (2,)``.
    """
    e = x - goal
    return jnp.sum(Q * e * e) + jnp.sum(R * u * u)


def collision(p_i: jax.Array, p_j: jax.Array, d_safe: jax.Array, D: jax.Array) -> jax.Array:
    """Pairwise collision cost between positions ``p_i, p_j (2,)``: ``D (d - d_safe)^2`` if
    ``d < d_safe`` else 0. Symmetric in ``i, j`` as the potential game requires."""
    d = safe_norm(p_i - p_j)
    gap = jnp.minimum(d - d_safe, 0.0)
    return D * gap * gap


def collision_derivatives(
    p_i: jax.Array, p_j: jax.Array, d_safe: jax.Array, D: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Gradient ``(2,)`` and Hessian ``(2, 2)`` of :func:`collision` with respect to ``p_i``
    (those for ``p_j`` are their negatives and the same Hessian; the cross block is minus it).

    With ``n = (p_i - p_j) / d``: ``2 D g' gap n`` and ``2 D (g'^2 n n^T + g' gap (I - n n^T) /
    d)``, where ``g'`` is the derivative of ``min(d - d_safe, 0)`` (1 inside, 0 outside and,
    as JAX differentiates ``minimum``, 1/2 at the tie).
    """
    delta = p_i - p_j
    d = safe_norm(delta)
    a = d - d_safe
    gap = jnp.minimum(a, 0.0)
    gp = jnp.where(a < 0, 1.0, jnp.where(a == 0, 0.5, 0.0))
    n = delta / d
    nn = n[:, None] * n[None, :]
    grad = 2.0 * D * gp * gap * n
    hess = 2.0 * D * (gp * gp * nn + gp * gap * (jnp.eye(2) - nn) / d)
    return grad, hess


def reverse(v: jax.Array, B: jax.Array) -> jax.Array:
    """Reverse-driving cost ``B |v|`` for ``v < 0`` (m/s), else 0."""
    return B * jnp.maximum(-v, 0.0)


def reverse_slope(v: jax.Array, B: jax.Array) -> jax.Array:
    """``d reverse / dv``: ``-B`` for ``v < 0``, 0 for ``v > 0`` and, as JAX differentiates
    ``maximum``, ``-B / 2`` at ``v = 0``. (Its second derivative is 0.)"""
    return B * jnp.where(-v > 0, -1.0, jnp.where(-v == 0, -0.5, 0.0))


def goal_terminal(x: jax.Array, goal: jax.Array, Qf: jax.Array) -> jax.Array:
    """Terminal goal cost ``(x_T - g)^T diag(Qf) (x_T - g)``."""
    e = x - goal
    return jnp.sum(Qf * e * e)


def body_overlap(p_i: jax.Array, p_j: jax.Array, r_i: jax.Array, r_j: jax.Array) -> jax.Array:
    """``r_i + r_j - d <= 0``: the two body circles do not overlap."""
    return r_i + r_j - safe_norm(p_i - p_j)


def obstacle_clearance(p: jax.Array, radius: jax.Array, world: WorldArrays) -> jax.Array:
    """``radius - sdf_m(p) <= 0`` for every obstacle ``m``; returns ``(M,)``."""
    return radius - obstacle_sdf(world, p)


def boundary_clearance(p: jax.Array, radius: jax.Array, boundary: jax.Array) -> jax.Array:
    """``radius - margin <= 0`` for the four sides of the boundary; returns ``(4,)``."""
    return radius - boundary_margin(boundary, p)


def velocity_bounds(v: jax.Array, v_min: jax.Array, v_max: jax.Array) -> jax.Array:
    """``[v_min - v, v - v_max] <= 0``."""
    return jnp.stack([v_min - v, v - v_max])


def goal_equality(x: jax.Array, goal: jax.Array) -> jax.Array:
    """``x_T - g = 0`` (all four state components)."""
    return x - goal
