"""Per-agent parameters and the rules that turn them into pairwise safety distances.

Defaults are the paper's Table of notation: ``Q = [0.01, 0.01, 0, 0]``, ``R = [1, 1]``,
``D = 40``, ``B = 10``; body radius 0.4 m and velocity/input bounds as in the published cases.

The *safety parameter* ``s`` (``AgentParams.safety``; metres, diameter-like, as in the
authors' published records): the distance agent i keeps to agent j is ``s_i/2 + r_j``
(centre to centre, :meth:`AgentParams.keep_distance`). A game's per-pair distance ``d_safe``
is built from it (:func:`centralized_pairs`, :func:`imagined_pairs`). Its other names:
docs/glossary.md, "Safety parameter s".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class AgentParams:
    """One agent's physical limits and cost weights.

    Attributes:
        goal: target state ``[px, py, theta, v]`` (m, m, rad, m/s).
        radius: body radius, metres.
        safety: the safety parameter ``s`` (m; see the module docstring).
        Q: state weights ``(4,)`` of ``(x - g)^T diag(Q) (x - g)``.
        R: input weights ``(2,)`` of ``u^T diag(R) u``.
        D: safety (collision-cost) weight.
        B: back-up (reverse) weight, cost ``B |v|`` when ``v < 0``.
        v_bounds: ``(v_min, v_max)`` in m/s.
        u_min, u_max: bounds of ``[accel (m/s^2), yaw_rate (rad/s)]``.
    """

    goal: tuple[float, float, float, float]
    radius: float = 0.4
    safety: float = 1.6
    Q: tuple[float, float, float, float] = (0.01, 0.01, 0.0, 0.0)
    R: tuple[float, float] = (1.0, 1.0)
    D: float = 40.0
    B: float = 10.0
    v_bounds: tuple[float, float] = (-5.0, 5.0)
    u_min: tuple[float, float] = (-2.0, -math.pi / 2)
    u_max: tuple[float, float] = (2.0, math.pi / 2)

    def __post_init__(self) -> None:
        for name in ("goal", "Q", "R", "v_bounds", "u_min", "u_max"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        for name in ("radius", "safety", "D", "B"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def keep_distance(self, other: AgentParams) -> float:
        """Distance (m) this agent keeps between its centre and ``other``'s: ``s/2 + r_other``."""
        return self.safety / 2.0 + other.radius


# An estimator answers: what does the ego believe about agent ``other``'s parameters?
Estimator = Callable[[AgentParams, AgentParams], AgentParams]


def estimate_copy_own(ego: AgentParams, other: AgentParams) -> AgentParams:
    """The paper's rule: others share the ego's ``Q, R, D, B, s``; only goal, body size and
    limits are the other's own (the goal is assumed to be predicted)."""
    return replace(
        ego,
        goal=other.goal,
        radius=other.radius,
        v_bounds=other.v_bounds,
        u_min=other.u_min,
        u_max=other.u_max,
    )


def estimate_copy_safety(ego: AgentParams, other: AgentParams) -> AgentParams:
    """The authors' published records: only ``s`` and ``D`` are the ego's; ``Q, R, B`` are the
    other's true weights."""
    return replace(other, safety=ego.safety, D=ego.D)


ESTIMATORS: dict[str, Estimator] = {
    "copy_own": estimate_copy_own,
    "copy_safety": estimate_copy_safety,
}


@dataclass(frozen=True)
class PairRule:
    """Pairwise safety distances ``(N, N)`` (m) and collision weights ``(N, N)`` of a game."""

    d_safe: np.ndarray
    D: np.ndarray


def centralized_pairs(agents: Sequence[AgentParams]) -> PairRule:
    """Centralized game: ``d_safe = max(s_i/2 + r_j, s_j/2 + r_i)`` with true parameters;
    the weight of a pair is the larger of the two agents' ``D``."""
    n = len(agents)
    d = np.zeros((n, n))
    w = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                d[i, j] = max(
                    agents[i].keep_distance(agents[j]), agents[j].keep_distance(agents[i])
                )
                w[i, j] = max(agents[i].D, agents[j].D)
    return PairRule(d, w)


def imagined_pairs(agents: Sequence[AgentParams], ego: int) -> PairRule:
    """Agent ``ego``'s imagined game: every pair uses the ego's ``s`` and ``D``.

    A pair with the ego keeps ``s_ego/2 + r_other``; a pair of two others keeps
    ``s_ego/2 + max(r_j, r_k)`` (the ego imagines both with its own ``s``; the max keeps the
    pair symmetric, as the potential game requires).
    """
    n = len(agents)
    e = agents[ego]
    d = np.zeros((n, n))
    w = np.full((n, n), e.D)
    for i in range(n):
        for j in range(n):
            if i == j:
                w[i, j] = 0.0
            elif i == ego:
                d[i, j] = e.keep_distance(agents[j])
            elif j == ego:
                d[i, j] = e.keep_distance(agents[i])
            else:
                d[i, j] = e.safety / 2.0 + max(agents[i].radius, agents[j].radius)
    return PairRule(d, w)
