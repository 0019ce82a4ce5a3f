"""Metrics of recorded runs, beyond their outcome (:mod:`ipgsim.sim.outcome`): clearances, path
lengths, jerk, time in another's personal space, and Wilson intervals for rates.
"""

from __future__ import annotations

import math

import numpy as np

from ipgsim.core.world import obstacle_distances_np
from ipgsim.scenarios.model import Scenario


def min_clearance(states: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Smallest body-to-body gap (m, negative when overlapping) each agent had with anyone,
    over ``states (K+1, N, 4)``; ``inf`` for a single agent. Returns ``(N,)``."""
    p = states[..., :2]
    d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1) - radii[:, None] - radii[None, :]
    n = states.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d.min(axis=(0, 2))


def path_length(states: np.ndarray) -> np.ndarray:
    """Distance travelled by each agent (m), ``(N,)``."""
    return np.linalg.norm(np.diff(states[..., :2], axis=0), axis=-1).sum(0)


# Hall's "intimate" distance: closer than this between two bodies' edges counts as an
# intrusion into personal space (the social-navigation metric; m).
PERSONAL_SPACE = 0.45


def path_jerk(states: np.ndarray, ts: float) -> np.ndarray:
    """Mean jerk of each agent's path (m/s^3): the norm of the third time derivative of its
    position, by third differences over ``states (K+1, N, 4)`` at ``ts`` seconds (exact for
    a cubic path), averaged over the run; 0 for a run shorter than 3 steps. Returns ``(N,)``.

    It counts turning too (the sideways part), so it exceeds the rate of change of the
    ``accel`` control (the narrow-way demo: 2.7 against 0.6 m/s^3), and, averaged over every
    step, it falls the longer an agent stands still (after it arrived)."""
    p = np.asarray(states)[..., :2]
    if len(p) < 4:
        return np.zeros(p.shape[1])
    j = np.diff(p, n=3, axis=0) / ts**3
    return np.linalg.norm(j, axis=-1).mean(0)


def personal_space_time(
    states: np.ndarray, radii: np.ndarray, ts: float, distance: float = PERSONAL_SPACE
) -> np.ndarray:
    """Time (s) each agent had another agent's body closer than ``distance`` (m, between the
    bodies' edges; default :data:`PERSONAL_SPACE`) over ``states (K+1, N, 4)``, counting the
    states after the first, one step of ``ts`` each. Returns ``(N,)``."""
    p = np.asarray(states)[1:, :, :2]
    n = p.shape[1]
    gap = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1) - radii[:, None] - radii[None, :]
    gap[:, np.arange(n), np.arange(n)] = np.inf
    return np.round((gap < distance).any(axis=2).sum(0) * ts, 10)  # 6 steps: 0.6, not ...01


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (95% by default) for ``k`` successes out of ``n``."""
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, not k = {k}, n = {n}")
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # at k = 0 (k = n) the bound is exactly 0 (1); rounding would leave ~1e-17 from it
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return (low, high)


def min_obstacle_clearance(states: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Smallest gap (m) of each agent's body to any obstacle or the boundary over a run of
    joint ``states (K+1, N, 4)`` in ``scenario``'s world. Returns ``(N,)``."""
    radii = np.array([a.radius for a in scenario.params])
    p = np.asarray(states)[..., :2]
    b = scenario.world.boundary
    margin = np.minimum.reduce(
        [p[..., 0] - b[0], p[..., 1] - b[1], b[2] - p[..., 0], b[3] - p[..., 1]]
    ).min(0)
    out = margin - radii
    if scenario.world.circles or scenario.world.polygons:
        for i in range(p.shape[1]):
            d = min(obstacle_distances_np(scenario.world, q).min() for q in p[:, i])
            out[i] = min(out[i], d - radii[i])
    return out
