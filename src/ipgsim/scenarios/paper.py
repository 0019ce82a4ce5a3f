"""The paper's narrow way: its world, the 20 published cases behind Table I (packaged from
shared/reference) and the random sampler of new cases in the same layout.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, World
from ipgsim.scenarios.model import AgentSpec, Scenario
from ipgsim.scenarios.schema import DATA

NARROW_WAY_BOUNDARY = (-2.0, -3.0, 10.0, 3.0)


NARROW_WAY_CIRCLES = (Circle((4.0, 2.5), 2.0), Circle((4.0, -2.5), 2.0))


GAP_X = 4.0


def narrow_way_world() -> World:
    """The paper's narrow way: two circles of radius 2 m at (4, +-2.5) leave a 1 m gap."""
    return World(NARROW_WAY_BOUNDARY, NARROW_WAY_CIRCLES)


def _case_to_scenario(c: dict, planner: str = "ipg") -> Scenario:
    world = World(
        tuple(c["boundary"]),
        tuple(Circle(tuple(o["center"]), o["radius"]) for o in c["circle_obstacles"]),
    )
    agents = []
    for a in c["agents"]:
        params = AgentParams(
            goal=a["target_state"],
            radius=a["radius"],
            safety=a["safety_distance"],
            Q=a["Q"],
            R=a["R"],
            D=a["D"],
            B=a["B"],
            v_bounds=a["v_bounds"],
            u_min=a["u_min"],
            u_max=a["u_max"],
        )
        agents.append(AgentSpec(params, tuple(a["initial_state"]), planner))
    return Scenario(
        name=c["name"],
        world=world,
        agents=tuple(agents),
        ts=c["sampling_time"],
        horizon=c["horizon"],
        description="published narrow-way case",
    )


def paper_cases() -> list[Scenario]:
    """The 20 published narrow-way cases behind the paper's Table I, in published order."""
    cases = json.loads((DATA / "narrow_way_paper_cases.json").read_text())
    return [_case_to_scenario(c) for c in cases]


@dataclass(frozen=True)
class NarrowWaySampler:
    """The random sampler for narrow-way cases (the published cases' layout; the ranges
    chosen: docs/model.md, "Random narrow-way cases").

    Each agent's start and goal lie on opposite sides of the gap (``x < 4`` vs ``x > 4``), the
    side of each agent's start drawn on its own: the two agents meet head-on or travel the
    same way, as in the published cases (7 of the 20 start on one side); start and goal
    headings are within +-90 degrees of the start-to-goal bearing; the safety parameter ``s``
    is drawn uniformly from ``safety_range`` and rounded to 0.1 m as in the published cases
    (so the two end values, 0.8 and 2.3, come half as often as each value between); placements
    whose bodies overlap an obstacle or leave the boundary, and starts (goals) closer than
    ``min_separation`` (default 0.8 m: two bodies of 0.4 m touching) to another agent's start
    (goal), are
    rejected and redrawn. (The published cases come within 0.005 m of an obstacle and their
    starts within 0.95 m of each other.)
    """

    safety_range: tuple[float, float] = (0.8, 2.3)
    x_left: tuple[float, float] = (-1.4, 3.9)
    x_right: tuple[float, float] = (4.1, 9.4)
    y_range: tuple[float, float] = (-2.4, 2.4)
    min_separation: float = 0.8
    radius: float = 0.4

    def __post_init__(self) -> None:
        for name in ("safety_range", "x_left", "x_right", "y_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(
                    f"{name} must be finite (low, high) with low <= high, not {(lo, hi)}"
                )
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius must be a finite number > 0 (m), not {self.radius}")
        if not (math.isfinite(self.min_separation) and self.min_separation >= 0):
            raise ValueError(
                f"min_separation must be a finite distance >= 0 (m), not {self.min_separation}"
            )
        if self.safety_range[0] < 0:
            raise ValueError(f"safety_range must be >= 0 (m), not {self.safety_range}")

    def sample(self, rng: np.random.Generator, name: str | None = None) -> Scenario:
        """A random case (see the class docstring) drawn from ``rng``, named ``name``
        (default ``narrow_way_<12 hex digits>``, a hash of the case's starts, goals and
        safety parameters: the same case always gets the same name, and two cases the same
        one by chance about once in 10^14 pairs)."""
        world = narrow_way_world()
        agents: list[AgentSpec] = []
        for _ in range(2):
            start_left = bool(rng.integers(2))
            start = self._point(rng, world, start_left, [a.start[:2] for a in agents])
            goal = self._point(rng, world, not start_left, [a.params.goal[:2] for a in agents])
            bearing = math.atan2(goal[1] - start[1], goal[0] - start[0])
            th0 = bearing + rng.uniform(-math.pi / 2, math.pi / 2)
            thg = bearing + rng.uniform(-math.pi / 2, math.pi / 2)
            s = round(float(rng.uniform(*self.safety_range)), 1)
            params = AgentParams(goal=(goal[0], goal[1], thg, 0.0), radius=self.radius, safety=s)
            agents.append(AgentSpec(params, (start[0], start[1], th0, 0.0), "ipg"))
        if name is None:  # e.g. an environment's new case at every reset: told apart by name
            drawn = repr([(a.start, a.params.goal, a.params.safety) for a in agents])
            name = "narrow_way_" + hashlib.sha256(drawn.encode()).hexdigest()[:12]
        return Scenario(
            name=name,
            world=world,
            agents=tuple(agents),
            description="random narrow-way case (published sampler)",
        )

    def _point(self, rng, world: World, left: bool, others: Sequence) -> tuple[float, float]:
        xr = self.x_left if left else self.x_right
        for _ in range(10_000):
            p = (round(float(rng.uniform(*xr)), 2), round(float(rng.uniform(*self.y_range)), 2))
            if world.boundary_clearance(p) < self.radius or world.sdf(p) < self.radius:
                continue
            if any(math.dist(p, q) < self.min_separation for q in others):
                continue
            return p
        raise RuntimeError("could not place an agent")


def random_narrow_way(count: int, seed: int) -> list[Scenario]:
    """``count`` random narrow-way cases; case ``k`` uses its own child of
    ``SeedSequence(seed)``, so a case does not depend on how many are drawn."""
    if count < 0 or seed < 0:
        raise ValueError(f"count and seed must be whole numbers >= 0, not {count}, {seed}")
    children = np.random.SeedSequence(seed).spawn(count)
    sampler = NarrowWaySampler()
    return [
        sampler.sample(np.random.default_rng(c), name=f"narrow_way_s{seed}_{k:04d}")
        for k, c in enumerate(children)
    ]
