"""Outcomes and metrics of closed-loop runs, from recorded states only.

Definitions follow the published records (see the README):

* **success**: all agents at their goals: the sum over agents of the position distance to the
  goal below ``success_tol`` (1.0 m) (``rule = "sum"``), or each agent within ``success_tol``
  of its goal (``rule = "each"``).
* **collision**: two bodies, or a body and an obstacle or the boundary, overlap by more than
  ``collision_tol`` (0.15 m).
* **deadlock**: neither within the time limit (10 s by default).

Checks run on every state after the first, collision before success.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ipgsim.scenarios import Scenario
from ipgsim.world import World, plain

SuccessRule = Literal["sum", "each"]


@dataclass(frozen=True)
class OutcomeRules:
    """Thresholds that turn a trajectory into an outcome (metres)."""

    success_rule: SuccessRule = "sum"
    success_tol: float = 1.0
    collision_tol: float = 0.15
    arrive_tol: float = 0.5

    def __post_init__(self) -> None:
        if self.success_rule not in ("sum", "each"):
            raise ValueError(f"success_rule must be 'sum' or 'each', not {self.success_rule!r}")
        for name in ("success_tol", "collision_tol", "arrive_tol"):
            v = plain(getattr(self, name))
            if not (is_number(v) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite distance >= 0 (m), not {v!r}")
            object.__setattr__(self, name, float(v))


def goal_distances(states: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Position distance to goal ``(..., N)`` for states ``(..., N, 4)`` and goals ``(N, 4)``."""
    return np.linalg.norm(states[..., :2] - goals[:, :2], axis=-1)


def is_success(states: np.ndarray, goals: np.ndarray, rules: OutcomeRules) -> np.ndarray:
    """Success flag for each joint state ``(..., N, 4) -> (...)``."""
    d = goal_distances(states, goals)
    if rules.success_rule == "sum":
        return d.sum(-1) < rules.success_tol
    return np.all(d < rules.success_tol, axis=-1)


def overlaps(states: np.ndarray, radii: np.ndarray, world: World) -> dict[str, np.ndarray]:
    """Overlap depths (m, positive when overlapping) of one joint state ``(N, 4)``.

    Returns ``pairs (N, N)`` (body-body), ``obstacles (N, M)``, ``boundary (N,)``.
    """
    p = states[:, :2]
    d = np.linalg.norm(p[:, None] - p[None, :], axis=-1)
    pairs = radii[:, None] + radii[None, :] - d
    np.fill_diagonal(pairs, -np.inf)
    if world.circles or world.polygons:
        obs = np.stack([radii[i] - obstacle_distances_np(world, q) for i, q in enumerate(p)])
    else:
        obs = np.zeros((len(p), 0))
    b = world.boundary
    margin = np.minimum.reduce([p[:, 0] - b[0], p[:, 1] - b[1], b[2] - p[:, 0], b[3] - p[:, 1]])
    return {"pairs": pairs, "obstacles": obs.reshape(len(p), -1), "boundary": radii - margin}


def obstacle_distances_np(world: World, q: np.ndarray) -> np.ndarray:
    """Signed distances from point ``q`` to every obstacle, in numpy (kept independent of the
    JAX signed distance functions the planners use)."""
    out = [math.dist(q, c.center) - c.radius for c in world.circles]
    out += [polygon_sdf_np(np.asarray(pg.vertices), q) for pg in world.polygons]
    return np.asarray(out, float)


def polygon_sdf_np(v: np.ndarray, q: np.ndarray) -> float:
    """Signed distance from ``q`` to the convex polygon ``v (K, 2)`` (any orientation)."""
    a, b = v, np.roll(v, -1, axis=0)
    d = b - a
    t = np.clip(np.sum((q - a) * d, axis=1) / np.sum(d * d, axis=1), 0, 1)
    seg = np.linalg.norm(q - (a + t[:, None] * d), axis=1).min()
    cross = d[:, 0] * (q[1] - a[:, 1]) - d[:, 1] * (q[0] - a[:, 0])
    inside = np.all(cross >= 0) or np.all(cross <= 0)
    return -seg if inside else seg


@dataclass(frozen=True)
class Collision:
    """The first collision: step index of the state, kind (``agents``, ``obstacle``,
    ``boundary``), the agents involved and the overlap depth (m)."""

    step: int
    kind: str
    agents: tuple[int, ...]
    depth: float


def first_collision(
    states: np.ndarray, radii: np.ndarray, world: World, tol: float
) -> Collision | None:
    """Scan ``states (K+1, N, 4)`` from index 1 for an overlap deeper than ``tol``."""
    for k in range(1, len(states)):
        c = collision_at(states[k], radii, world, tol)
        if c is not None:
            return Collision(k, *c)
    return None


def collision_at(
    state: np.ndarray, radii: np.ndarray, world: World, tol: float
) -> tuple[str, tuple[int, ...], float] | None:
    """``(kind, agents, depth)`` of the deepest overlap beyond ``tol`` in one state, else None."""
    o = overlaps(state, radii, world)
    best = None
    i, j = np.unravel_index(np.argmax(o["pairs"]), o["pairs"].shape)
    if o["pairs"][i, j] > tol:
        best = ("agents", (int(min(i, j)), int(max(i, j))), float(o["pairs"][i, j]))
    if o["obstacles"].size and o["obstacles"].max() > tol:
        i = int(np.unravel_index(np.argmax(o["obstacles"]), o["obstacles"].shape)[0])
        d = float(o["obstacles"].max())
        if best is None or d > best[2]:
            best = ("obstacle", (i,), d)
    if o["boundary"].max() > tol:
        i = int(np.argmax(o["boundary"]))
        d = float(o["boundary"][i])
        if best is None or d > best[2]:
            best = ("boundary", (i,), d)
    return best


@dataclass(frozen=True)
class Outcome:
    """Outcome of a run under one time limit.

    Attributes:
        status: ``success``, ``collision``, ``deadlock`` or ``solver_failure``; an
            environment's recording taken while its run goes on (``info["in_progress"]``)
            reports ``unfinished`` (see :meth:`~ipgsim.sim.Episode.outcome`).
        completion_time: s, when success was reached (None otherwise).
        end_time: s, when the run ended (success, collision, or the time limit).
        arrival_times: per agent, s, first time within ``arrive_tol`` of its goal (None: never).
        collision: the first collision, if any.
        time_limit: s.
        reason: why a ``solver_failure`` run ended.
    """

    status: str
    completion_time: float | None
    end_time: float
    arrival_times: tuple[float | None, ...]
    collision: Collision | None
    time_limit: float
    reason: str | None = None


def steps_in(seconds: float, ts: float) -> int:
    """The whole steps of ``ts`` seconds that fit in ``seconds``: a run limited to 0.55 s at
    0.1 s takes 5 steps, never one past the limit. (The tolerance absorbs rounding in
    ``seconds / ts``, e.g. ``0.3 / 0.1 = 2.9999999999999996``.)"""
    return int(math.floor(seconds / ts + 1e-9))


def is_number(v: object) -> bool:
    """A real number (NumPy's too), not a boolean and not text that looks like one."""
    v = plain(v)
    return not isinstance(v, bool | np.bool_) and isinstance(v, int | float)


def check_time_limit(time_limit: float, what: str = "time_limit") -> float:
    """``time_limit`` as a float, refused unless a finite number of seconds > 0."""
    if not is_number(time_limit) or not (math.isfinite(t := float(plain(time_limit))) and t > 0):
        raise ValueError(f"{what} must be a positive number of seconds, not {plain(time_limit)!r}")
    return t


def outcome(
    states: np.ndarray, scenario: Scenario, rules: OutcomeRules, time_limit: float | None = None
) -> Outcome:
    """Outcome of the recorded states ``(K+1, N, 4)`` under ``time_limit`` (s; default the
    scenario's). States recorded beyond the limit are ignored, so one long run answers for
    every shorter limit; a success or collision after the last whole step within the limit
    does not count."""
    ts = scenario.ts
    limit = check_time_limit(scenario.time_limit if time_limit is None else time_limit)
    last = min(len(states) - 1, steps_in(limit, ts))
    states = states[: last + 1]
    radii = np.array([a.radius for a in scenario.params])
    goals = scenario.goals
    col = first_collision(states, radii, scenario.world, rules.collision_tol)
    succ = np.nonzero(is_success(states[1:], goals, rules))[0]
    k_succ = int(succ[0]) + 1 if len(succ) else None
    d = goal_distances(states, goals)
    arrivals = []
    end = k_succ if k_succ is not None else last
    if col is not None and (k_succ is None or col.step <= k_succ):
        end = col.step
    for i in range(len(goals)):
        hit = np.nonzero(d[1 : end + 1, i] < rules.arrive_tol)[0]
        arrivals.append(round((int(hit[0]) + 1) * ts, 10) if len(hit) else None)
    if col is not None and (k_succ is None or col.step <= k_succ):
        return Outcome("collision", None, round(col.step * ts, 10), tuple(arrivals), col, limit)
    if k_succ is not None:
        t = round(k_succ * ts, 10)
        return Outcome("success", t, t, tuple(arrivals), None, limit)
    return Outcome("deadlock", None, round(last * ts, 10), tuple(arrivals), None, limit)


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


def obstacle_clearance(states: np.ndarray, scenario: Scenario) -> np.ndarray:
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
