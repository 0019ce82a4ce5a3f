"""Scenarios as data: a world, agents with start states, goals, parameters and planners, and
the simulation settings. Loaded from YAML files (the built-ins ship as such files under
``ipgsim/data/scenarios``), from the 20 published narrow-way cases, or sampled at random.

A YAML scenario looks like::

    name: narrow_way
    ts: 0.1            # sampling time, s
    horizon: 40        # planning horizon, steps
    time_limit: 10.0   # s; reaching it counts as a deadlock
    world:
      boundary: [-2, -3, 10, 3]            # xmin, ymin, xmax, ymax (m)
      circles: [{center: [4, 2.5], radius: 2}]
      rectangles: [[-1, -1, 0, 0]]         # xmin, ymin, xmax, ymax (m)
      polygons: [{vertices: [[0, 0], [1, 0], [0, 1]]}]   # convex
    perception: {enabled: true, sensing_range: 1.5, front_range: .inf, occlusion: true}
    agent_defaults: {radius: 0.4, D: 40}   # any AgentParams field
    agents:
      - {start: [8.78, -1.04, 2.31, 0], goal: [-0.7, -0.67, 1.64, 0], safety: 1.8, planner: ipg}

Validation happens in the pydantic models below; every loader goes through them, so a bad
file gives the same messages wherever it is read.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ipgsim.agents import AgentParams
from ipgsim.perception import PerceptionConfig
from ipgsim.world import Circle, Polygon, World, is_convex_simple

PLANNER_NAMES = ("ipg", "centralized", "vanilla", "brake", "ignore")
DATA = resources.files("ipgsim") / "data"

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vec2 = tuple[Finite, Finite]
Vec4 = tuple[Finite, Finite, Finite, Finite]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message lists every problem, one per line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CircleModel(_Strict):
    center: Vec2
    radius: Positive


class PolygonModel(_Strict):
    vertices: list[Vec2] = Field(min_length=3)

    @field_validator("vertices")
    @classmethod
    def _convex(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if not is_convex_simple(np.asarray(v, float)):
            raise ValueError("polygon must be convex and simple (no self-intersection)")
        return v


class WorldModel(_Strict):
    boundary: Vec4
    circles: list[CircleModel] = []
    rectangles: list[Vec4] = []
    polygons: list[PolygonModel] = []

    @field_validator("boundary")
    @classmethod
    def _ordered(cls, b: tuple[float, ...]) -> tuple[float, ...]:
        if not (b[0] < b[2] and b[1] < b[3]):
            raise ValueError(
                "boundary must be [xmin, ymin, xmax, ymax] with xmin < xmax, ymin < ymax"
            )
        return b

    @field_validator("rectangles")
    @classmethod
    def _rects(cls, rs: list[tuple[float, ...]]) -> list[tuple[float, ...]]:
        for r in rs:
            if not (r[0] < r[2] and r[1] < r[3]):
                raise ValueError("rectangle must be [xmin, ymin, xmax, ymax] with min < max")
        return rs


class PerceptionModel(_Strict):
    enabled: bool = True
    sensing_range: NonNeg = 1.5
    front_range: Annotated[float, Field(gt=0)] = math.inf
    occlusion: bool = True

    @field_validator("front_range")
    @classmethod
    def _no_nan(cls, v: float) -> float:
        if math.isnan(v):
            raise ValueError("front_range must be a number or .inf, not NaN")
        return v


class AgentDefaults(_Strict):
    radius: Positive | None = None
    safety: NonNeg | None = None
    Q: tuple[NonNeg, NonNeg, NonNeg, NonNeg] | None = None
    R: tuple[Positive, Positive] | None = None
    D: NonNeg | None = None
    B: NonNeg | None = None
    v_bounds: Vec2 | None = None
    u_min: Vec2 | None = None
    u_max: Vec2 | None = None
    planner: str | None = None


class AgentModel(AgentDefaults):
    start: Vec4
    goal: Vec4

    @field_validator("planner")
    @classmethod
    def _planner(cls, p: str | None) -> str | None:
        if p is not None and p not in PLANNER_NAMES:
            raise ValueError(f"unknown planner {p!r}; valid: {', '.join(PLANNER_NAMES)}")
        return p


class ScenarioModel(_Strict):
    name: str = "scenario"
    description: str = ""
    ts: Positive = 0.1
    horizon: Annotated[int, Field(ge=1, le=1000)] = 40
    time_limit: Positive = 10.0
    world: WorldModel
    perception: PerceptionModel = PerceptionModel()
    agent_defaults: AgentDefaults = AgentDefaults()
    agents: list[AgentModel] = Field(min_length=1)

    @model_validator(mode="after")
    def _geometry(self) -> ScenarioModel:
        scen = _to_scenario(self)
        problems = geometry_problems(scen)
        if problems:
            raise ValueError("; ".join(problems))
        return self


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a scenario: its parameters, start state ``[px, py, theta, v]`` and the
    planner that drives it."""

    params: AgentParams
    start: tuple[float, float, float, float]
    planner: str = "ipg"


@dataclass(frozen=True)
class Scenario:
    """A world, its agents and the simulation settings (``ts`` s, ``horizon`` steps,
    ``time_limit`` s)."""

    name: str
    world: World
    agents: tuple[AgentSpec, ...]
    ts: float = 0.1
    horizon: int = 40
    time_limit: float = 10.0
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    description: str = ""

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def params(self) -> tuple[AgentParams, ...]:
        return tuple(a.params for a in self.agents)

    @property
    def starts(self) -> np.ndarray:
        """Start states ``(N, 4)``."""
        return np.array([a.start for a in self.agents], float)

    @property
    def goals(self) -> np.ndarray:
        """Goal states ``(N, 4)``."""
        return np.array([a.params.goal for a in self.agents], float)

    @property
    def planners(self) -> tuple[str, ...]:
        return tuple(a.planner for a in self.agents)

    def with_method(self, method: str) -> Scenario:
        """The same scenario with every agent driven by ``method``."""
        if method not in PLANNER_NAMES:
            raise ScenarioError(f"unknown method {method!r}; valid: {', '.join(PLANNER_NAMES)}")
        return replace(self, agents=tuple(replace(a, planner=method) for a in self.agents))


def _to_scenario(m: ScenarioModel) -> Scenario:
    w = m.world
    world = World(
        boundary=tuple(w.boundary),
        circles=tuple(Circle(tuple(c.center), c.radius) for c in w.circles),
        polygons=tuple(Polygon.rectangle(*r) for r in w.rectangles)
        + tuple(Polygon(tuple(map(tuple, p.vertices))) for p in w.polygons),
    )
    d = {k: v for k, v in m.agent_defaults.model_dump().items() if v is not None}
    agents = []
    for a in m.agents:
        fields = dict(d)
        fields.update({k: v for k, v in a.model_dump().items() if v is not None})
        start = tuple(fields.pop("start"))
        planner = fields.pop("planner", "ipg")
        agents.append(AgentSpec(AgentParams(**fields), start, planner))
    p = m.perception
    return Scenario(
        name=m.name,
        description=m.description,
        world=world,
        agents=tuple(agents),
        ts=m.ts,
        horizon=m.horizon,
        time_limit=m.time_limit,
        perception=PerceptionConfig(p.enabled, p.sensing_range, p.front_range, p.occlusion),
    )


def geometry_problems(s: Scenario) -> list[str]:
    """Placement and parameter problems: starts/goals outside the boundary or inside an
    obstacle, overlapping start bodies, inverted bounds. Empty when the scenario is usable."""
    out = []
    for i, a in enumerate(s.agents):
        p = a.params
        if p.v_bounds[0] > p.v_bounds[1]:
            out.append(f"agents.{i}.v_bounds: v_min > v_max")
        if any(lo > hi for lo, hi in zip(p.u_min, p.u_max, strict=True)):
            out.append(f"agents.{i}.u_min/u_max: a lower bound exceeds its upper bound")
        for what, pos in (("start", a.start[:2]), ("goal", p.goal[:2])):
            if s.world.boundary_clearance(pos) < p.radius:
                out.append(f"agents.{i}.{what}: body (radius {p.radius} m) not inside the boundary")
            if (s.world.circles or s.world.polygons) and s.world.sdf(pos) < p.radius:
                out.append(f"agents.{i}.{what}: body overlaps an obstacle")
    for i in range(s.n_agents):
        for j in range(i + 1, s.n_agents):
            a, b = s.agents[i], s.agents[j]
            d = math.dist(a.start[:2], b.start[:2])
            if d < a.params.radius + b.params.radius:
                out.append(f"agents.{i}/agents.{j}: start bodies overlap ({d:.2f} m apart)")
    return out


def _format_errors(e: ValidationError) -> str:
    lines = []
    for err in e.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "<root>"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        lines.append(f"{loc}: {msg}")
    return "\n".join(lines)


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """Validate a scenario given as plain data (e.g. parsed YAML)."""
    try:
        return _to_scenario(ScenarioModel.model_validate(data))
    except ValidationError as e:
        raise ScenarioError(f"{source}: invalid scenario\n{_format_errors(e)}") from None


def builtin_names() -> list[str]:
    """Names of the scenarios that ship with ipgsim."""
    return sorted(
        p.name.removesuffix(".yaml")
        for p in (DATA / "scenarios").iterdir()
        if p.name.endswith(".yaml")
    )


def builtin_path(name: str) -> Path:
    return Path(str(DATA / "scenarios" / f"{name}.yaml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a YAML file by path."""
    text_path = Path(name_or_path)
    if not text_path.exists() and str(name_or_path) in builtin_names():
        text_path = builtin_path(str(name_or_path))
    if not text_path.exists():
        raise ScenarioError(
            f"{name_or_path}: no such file or built-in scenario "
            f"(built-ins: {', '.join(builtin_names())})"
        )
    try:
        data = yaml.safe_load(text_path.read_text())
    except yaml.YAMLError as e:
        raise ScenarioError(
            f"{text_path}: not valid YAML ({e.__class__.__name__}: {str(e).splitlines()[0]})"
        ) from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{text_path}: a scenario file must be a YAML mapping")
    return scenario_from_dict(data, str(text_path))


# ---------------------------------------------------------------------------------------------
# The published narrow-way cases and the random sampler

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
    """The published random sampler for narrow-way cases.

    Each agent's start and goal lie on opposite sides of the gap (``x < 4`` vs ``x > 4``) and
    the agents start on opposite sides; start and goal headings are within +-90 degrees of the
    start-to-goal bearing; the safety parameter ``s`` is drawn from ``safety_range`` (rounded
    to 0.1 m as in the published cases); placements whose bodies overlap an obstacle, leave
    the boundary, or come closer than ``min_separation`` to another agent's start (or goal)
    are rejected and redrawn.
    """

    safety_range: tuple[float, float] = (0.8, 2.3)
    x_left: tuple[float, float] = (-1.4, 3.9)
    x_right: tuple[float, float] = (4.1, 9.4)
    y_range: tuple[float, float] = (-2.4, 2.4)
    min_separation: float = 1.0
    radius: float = 0.4

    def sample(self, rng: np.random.Generator, name: str = "narrow_way_random") -> Scenario:
        world = narrow_way_world()
        agents: list[AgentSpec] = []
        left_first = bool(rng.integers(2))
        for k in range(2):
            start_left = left_first if k == 0 else not left_first
            start = self._point(rng, world, start_left, [a.start[:2] for a in agents])
            goal = self._point(rng, world, not start_left, [a.params.goal[:2] for a in agents])
            bearing = math.atan2(goal[1] - start[1], goal[0] - start[0])
            th0 = bearing + rng.uniform(-math.pi / 2, math.pi / 2)
            thg = bearing + rng.uniform(-math.pi / 2, math.pi / 2)
            s = round(float(rng.uniform(*self.safety_range)), 1)
            params = AgentParams(goal=(goal[0], goal[1], thg, 0.0), radius=self.radius, safety=s)
            agents.append(AgentSpec(params, (start[0], start[1], th0, 0.0), "ipg"))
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
            if world.boundary_clearance(p) < self.radius or world.sdf(p) < self.radius + 0.05:
                continue
            if any(math.dist(p, q) < self.min_separation for q in others):
                continue
            return p
        raise RuntimeError("could not place an agent")


def random_narrow_way(count: int, seed: int) -> list[Scenario]:
    """``count`` random narrow-way cases; case ``k`` uses its own child of
    ``SeedSequence(seed)``, so a case does not depend on how many are drawn."""
    children = np.random.SeedSequence(seed).spawn(count)
    sampler = NarrowWaySampler()
    return [
        sampler.sample(np.random.default_rng(c), name=f"narrow_way_s{seed}_{k:04d}")
        for k, c in enumerate(children)
    ]
