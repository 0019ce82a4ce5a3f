"""The outcome rules of a closed-loop run, from its recorded states only.

Definitions follow the published records (shared/reference; the README's "Outcome rules"):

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

from ipgsim.core.world import World, is_number, obstacle_distances_np, plain
from ipgsim.scenarios.model import Scenario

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
