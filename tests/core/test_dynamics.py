"""Unicycle Euler dynamics (paper Sec. III-C) against hand-computed numbers and closed forms."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from ipgsim.core.dynamics import (
    CONTROL_DIM,
    STATE_DIM,
    constant_velocity,
    joint_step,
    rollout,
    unicycle_step,
)

TS = 0.1


def test_dimensions():
    assert STATE_DIM == 4
    assert CONTROL_DIM == 2


def test_step_hand_numbers():
    # x = [px, py, theta, v], u = [accel, yaw rate]
    x = jnp.array([1.0, 2.0, math.pi / 3, 2.0])
    u = jnp.array([0.5, -0.2])
    got = np.asarray(unicycle_step(x, u, TS))
    # px + Ts v cos(60 deg) = 1 + 0.1 * 2 * 0.5; py + Ts v sin(60 deg) = 2 + 0.2 * sqrt(3)/2
    want = [1.1, 2.0 + 0.1 * math.sqrt(3.0), math.pi / 3 - 0.02, 2.05]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


@pytest.mark.parametrize(
    ("theta", "dp"),
    [
        (0.0, (0.15, 0.0)),
        (math.pi / 2, (0.0, 0.15)),
        (math.pi, (-0.15, 0.0)),
        (-math.pi / 2, (0.0, -0.15)),
        (math.pi / 4, (0.15 / math.sqrt(2), 0.15 / math.sqrt(2))),
    ],
)
def test_step_moves_along_heading(theta, dp):
    x = jnp.array([3.0, -1.0, theta, 1.5])
    got = np.asarray(unicycle_step(x, jnp.zeros(2), TS))
    np.testing.assert_allclose(got, [3.0 + dp[0], -1.0 + dp[1], theta, 1.5], atol=1e-14)


def test_step_reverse_velocity_moves_backwards():
    x = jnp.array([0.0, 0.0, 0.0, -2.0])
    got = np.asarray(unicycle_step(x, jnp.array([-1.0, 0.3]), TS))
    np.testing.assert_allclose(got, [-0.2, 0.0, 0.03, -2.1], atol=1e-14)


def test_position_update_uses_current_heading_and_speed():
    """Euler: p_{k+1} depends on theta_k, v_k, not on the new theta or v."""
    x = jnp.array([0.0, 0.0, 0.0, 1.0])
    got = np.asarray(unicycle_step(x, jnp.array([2.0, 1.5]), TS))
    np.testing.assert_allclose(got, [0.1, 0.0, 0.15, 1.2], atol=1e-14)


def test_step_batched_agents_match_single():
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(5, 4))
    us = rng.normal(size=(5, 2))
    got = np.asarray(unicycle_step(jnp.asarray(xs), jnp.asarray(us), TS))
    assert got.shape == (5, 4)
    for i in range(5):
        np.testing.assert_allclose(got[i], unicycle_step(xs[i], us[i], TS), atol=1e-15)


def test_joint_step_flattened_layout():
    """Joint vectors are [x_1, x_2, ...] (4 per agent) and [u_1, u_2, ...] (2 per agent)."""
    x = jnp.array([0.0, 0.0, 0.0, 1.0, 5.0, 5.0, math.pi, 2.0])
    u = jnp.array([1.0, 0.0, 0.0, -1.0])
    got = np.asarray(joint_step(x, u, TS))
    want = [0.1, 0.0, 0.0, 1.1, 4.8, 5.0, math.pi - 0.1, 2.0]
    np.testing.assert_allclose(got, want, atol=1e-14)


def test_rollout_constant_acceleration_closed_form():
    T, a, v0, px0 = 25, 0.8, 0.5, -1.0
    x0 = jnp.array([px0, 2.0, 0.0, v0])
    us = jnp.tile(jnp.array([a, 0.0]), (T, 1))
    X = np.asarray(rollout(x0, us, TS))
    assert X.shape == (T + 1, 4)
    k = np.arange(T + 1)
    # v_k = v0 + a Ts k;  px_k = px0 + Ts * sum_{j<k} v_j = px0 + Ts (k v0 + a Ts k (k-1) / 2)
    np.testing.assert_allclose(X[:, 3], v0 + a * TS * k, atol=1e-12)
    np.testing.assert_allclose(X[:, 0], px0 + TS * (k * v0 + a * TS * k * (k - 1) / 2), atol=1e-12)
    np.testing.assert_allclose(X[:, 1], 2.0, atol=1e-14)
    np.testing.assert_allclose(X[:, 2], 0.0, atol=1e-14)


def test_rollout_constant_turn_closed_form():
    """Constant speed and yaw rate: the heading is linear in k and the position is a
    geometric (trigonometric) sum, here in closed form."""
    T, v, w, th0 = 30, 1.3, 0.7, 0.4
    x0 = jnp.array([0.5, -0.5, th0, v])
    us = jnp.tile(jnp.array([0.0, w]), (T, 1))
    X = np.asarray(rollout(x0, us, TS))
    k = np.arange(T + 1)
    d = TS * w
    # sum_{j<k} cos(th0 + j d) = sin(k d / 2) / sin(d / 2) * cos(th0 + (k - 1) d / 2)
    s = np.sin(k * d / 2) / np.sin(d / 2)
    np.testing.assert_allclose(X[:, 2], th0 + d * k, atol=1e-12)
    np.testing.assert_allclose(X[:, 3], v, atol=1e-14)
    np.testing.assert_allclose(
        X[:, 0], 0.5 + TS * v * s * np.cos(th0 + (k - 1) * d / 2), atol=1e-12
    )
    np.testing.assert_allclose(
        X[:, 1], -0.5 + TS * v * s * np.sin(th0 + (k - 1) * d / 2), atol=1e-12
    )


def test_rollout_matches_hand_loop_with_random_controls():
    rng = np.random.default_rng(1)
    T = 20
    x0 = np.array([0.3, 0.1, -0.4, 0.9])
    us = rng.uniform(-2, 2, size=(T, 2))
    X = np.asarray(rollout(jnp.asarray(x0), jnp.asarray(us), TS))
    x = x0.copy()
    np.testing.assert_array_equal(X[0], x0)
    for k in range(T):
        px, py, th, v = x
        a, w = us[k]
        x = np.array([px + TS * v * np.cos(th), py + TS * v * np.sin(th), th + TS * w, v + TS * a])
        np.testing.assert_allclose(X[k + 1], x, atol=1e-12)


def test_rollout_several_agents():
    rng = np.random.default_rng(2)
    T, N = 12, 3
    x0 = rng.normal(size=(N, 4))
    us = rng.normal(size=(T, N, 2))
    X = np.asarray(rollout(jnp.asarray(x0), jnp.asarray(us), TS))
    assert X.shape == (T + 1, N, 4)
    for i in range(N):
        np.testing.assert_allclose(X[:, i], rollout(x0[i], us[:, i], TS), atol=1e-14)


def test_constant_velocity_prediction():
    H = 15
    x0 = jnp.array([[0.0, 1.0, math.pi / 6, 2.0], [4.0, 0.0, math.pi, 0.5]])
    X = np.asarray(constant_velocity(x0, H, TS))
    assert X.shape == (H + 1, 2, 4)
    k = np.arange(H + 1)
    for i in range(2):
        px, py, th, v = np.asarray(x0[i])
        np.testing.assert_allclose(X[:, i, 0], px + k * TS * v * np.cos(th), atol=1e-12)
        np.testing.assert_allclose(X[:, i, 1], py + k * TS * v * np.sin(th), atol=1e-12)
        np.testing.assert_allclose(X[:, i, 2], th, atol=1e-14)
        np.testing.assert_allclose(X[:, i, 3], v, atol=1e-14)
