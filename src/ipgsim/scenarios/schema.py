"""Scenarios as data: a world, agents with start states, goals, parameters and planners, and
the simulation settings. Loaded from YAML files (the built-ins ship as such files under
``ipgsim/data/scenarios``), from the 20 published narrow-way cases, or sampled at random.

The file format, key by key, with an example: docs/scenario-format.md, "The keys".

Validation happens in the pydantic models below (:class:`ScenarioModel`; its JSON Schema is
:func:`json_schema`, ``ipgsim schema``) and in the placement checks of
:func:`scenario_problems`; every loader goes through them, so a bad file gives the same
messages wherever it is read. A :class:`ScenarioError` lists *every* problem, each a
:class:`ScenarioProblem` ``path: message`` where ``path`` names the field (``agents.1.start``).
Placement problems (bodies outside the boundary, inside an obstacle, overlapping each other)
are reported together with field problems: they are checked for every part of the file that
is valid on its own.
"""

from __future__ import annotations

import difflib
import math
import typing
from collections.abc import Sequence
from dataclasses import asdict, fields
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from ipgsim.core.agents import AgentParams
from ipgsim.core.perception import PerceptionConfig
from ipgsim.core.world import Circle, Polygon, World, is_convex_simple, polygon_sdf_np
from ipgsim.scenarios.model import (
    PLANNER_NAMES,
    AgentSpec,
    Scenario,
    ScenarioError,
    ScenarioProblem,
    did_you_mean,
)

DATA = resources.files("ipgsim") / "data"


# Numbers are strict: a number or an integer, never a string or a boolean; NaN and infinities
# are refused wherever they are not explicitly allowed (``front_range`` may be ``.inf``).
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]


Positive = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]


NonNeg = Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]


Planner = Literal[PLANNER_NAMES]  # type: ignore[valid-type]


# The vectors of the format: their components, for the messages and the schema.
VECTORS = {
    "start": "px, py, theta, v",
    "goal": "px, py, theta, v",
    "boundary": "xmin, ymin, xmax, ymax",
    "rectangles": "xmin, ymin, xmax, ymax",
    "center": "x, y",
    "vertices": "x, y",
    "v_bounds": "v_min, v_max",
    "u_min": "accel, yaw_rate",
    "u_max": "accel, yaw_rate",
    "Q": "q_px, q_py, q_theta, q_v",
    "R": "r_accel, r_yaw_rate",
}


def _vec(item: Any, n: int) -> Any:
    return Annotated[list[item], Field(min_length=n, max_length=n)]


Vec2 = _vec(Finite, 2)


Vec4 = _vec(Finite, 4)


def _box(what: str):
    def check(b: list[float]) -> list[float]:
        if not (b[0] < b[2] and b[1] < b[3]):
            raise ValueError(
                f"{what}: expected [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax, "
                f"got {_fmt(b)}"
            )
        return b

    return AfterValidator(check)


Boundary = Annotated[Vec4, _box("inverted bounds")]


Rectangle = Annotated[Vec4, _box("inverted bounds")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CircleModel(_Strict):
    """A circular obstacle."""

    center: Vec2 = Field(description="centre [x, y] (m)")
    radius: Positive = Field(description="radius (m), > 0")


class PolygonModel(_Strict):
    """A convex polygon obstacle (vertices in either orientation)."""

    vertices: list[Vec2] = Field(
        min_length=3, description="vertices [[x, y], ...] (m) of a convex, simple polygon"
    )

    @field_validator("vertices")
    @classmethod
    def _convex(cls, v: list[list[float]]) -> list[list[float]]:
        if not is_convex_simple(np.asarray(v, float)):
            raise ValueError(
                "polygon must be convex and simple (no self-intersection, no repeated or "
                "collinear vertices)"
            )
        return v


class WorldModel(_Strict):
    """The rectangular boundary and the static obstacles."""

    boundary: Boundary = Field(description="[xmin, ymin, xmax, ymax] (m)")
    circles: list[CircleModel] = []
    rectangles: list[Rectangle] = Field(
        default=[], description="axis-aligned rectangles [xmin, ymin, xmax, ymax] (m)"
    )
    polygons: list[PolygonModel] = []


class PerceptionModel(_Strict):
    """Who sees whom (see :mod:`ipgsim.core.perception`)."""

    enabled: bool = Field(default=True, strict=True)
    sensing_range: NonNeg = Field(default=1.5, description="m; agents behind are seen this close")
    front_range: Annotated[float, Field(strict=True, gt=0)] = Field(
        default=math.inf,
        description="m, > 0; agents ahead are seen this close (.inf: unlimited, the default)",
    )
    occlusion: bool = Field(default=True, strict=True)

    @field_validator("front_range")
    @classmethod
    def _no_nan(cls, v: float) -> float:
        if math.isnan(v):
            raise ValueError("front_range must be a number or .inf, not NaN")
        return v


class AgentDefaults(_Strict):
    """Agent parameters shared by every agent (each agent may override them)."""

    radius: Positive | None = Field(default=None, description="body radius (m), > 0")
    safety: NonNeg | None = Field(default=None, description="safety parameter s (m), >= 0")
    Q: _vec(NonNeg, 4) | None = Field(default=None, description="state weights, >= 0")
    R: _vec(Positive, 2) | None = Field(default=None, description="input weights, > 0")
    D: NonNeg | None = Field(default=None, description="safety (collision-cost) weight")
    B: NonNeg | None = Field(default=None, description="reverse weight")
    v_bounds: Vec2 | None = Field(default=None, description="[v_min, v_max] (m/s)")
    u_min: Vec2 | None = Field(default=None, description="lower input bounds [accel, yaw_rate]")
    u_max: Vec2 | None = Field(default=None, description="upper input bounds [accel, yaw_rate]")
    planner: Planner | None = Field(default=None, description="the method that drives the agent")

    @field_validator("planner", mode="before")
    @classmethod
    def _planner_case(cls, v: Any) -> Any:
        """A planner name in any case (``IPG``) as the planner's own."""
        if isinstance(v, str) and v.lower() in PLANNER_NAMES:
            return v.lower()
        return v

    @field_validator("v_bounds")
    @classmethod
    def _v_order(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and v[0] > v[1]:
            raise ValueError(f"v_min {v[0]:g} > v_max {v[1]:g}")
        return v


class AgentModel(AgentDefaults):
    """One agent: start state, goal state and any parameter that differs from the defaults."""

    start: Vec4 = Field(description="start state [px (m), py (m), theta (rad), v (m/s)]")
    goal: Vec4 = Field(description="goal state [px (m), py (m), theta (rad), v (m/s)]")


class ScenarioModel(_Strict):
    """An ipgsim scenario file (YAML or JSON)."""

    model_config = ConfigDict(title="ipgsim scenario")

    name: str = Field(
        default="scenario",
        strict=True,
        min_length=1,
        max_length=200,
        pattern=r"^[^/\\\x00-\x1f]+$",
        description="used in file names: no '/', '\\' or control characters",
    )
    description: str = Field(default="", strict=True)
    ts: Positive = Field(default=0.1, description="sampling time (s), > 0")
    horizon: Annotated[int, Field(strict=True, ge=1, le=1000)] = Field(
        default=40, description="planning horizon (steps), 1..1000"
    )
    time_limit: Positive = Field(
        default=10.0, description="s, >= ts; reaching it without success is a deadlock"
    )
    world: WorldModel
    perception: PerceptionModel = PerceptionModel()
    agent_defaults: AgentDefaults = AgentDefaults()
    agents: list[AgentModel] = Field(min_length=1, description="at least one agent")

    @model_validator(mode="after")
    def _placement(self, info: ValidationInfo) -> ScenarioModel:
        if not (info.context or {}).get("fields_only"):
            problems = _model_problems(self)
            if problems:
                raise ValueError("; ".join(map(str, problems)))
        return self


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the scenario file format.

    It describes keys, types, shapes and bounds; what it cannot say (no NaN or infinities,
    ordered bounds, convex polygons, bodies inside the boundary and clear of obstacles and of
    each other at the start) is checked by :func:`scenario_problems`."""
    s = _finite_only(ScenarioModel.model_json_schema())
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **s}


def _finite_only(node: Any) -> Any:
    """``node`` without the entries whose value is an infinite or NaN number, or a list
    holding one (the unlimited ``front_range`` default, also inside ``perception``'s
    default): JSON has no spelling for them, and a schema written with ``Infinity`` fails in
    JSON parsers that are not Python's. The whole entry goes, so a list never comes out
    shorter: a missing default reads as "see the description"."""

    def bad(v: Any) -> bool:
        if isinstance(v, float):
            return not math.isfinite(v)
        return isinstance(v, list) and any(bad(x) for x in v)

    if isinstance(node, dict):
        return {k: _finite_only(v) for k, v in node.items() if not bad(v)}
    if isinstance(node, list):
        return [_finite_only(v) for v in node]
    return node


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, float):
        return (
            ".nan"
            if math.isnan(v)
            else (f"{'-' if v < 0 else ''}.inf" if math.isinf(v) else f"{v:g}")
        )
    return str(v)


def _agent_spec(defaults: dict[str, Any], a: AgentModel) -> AgentSpec:
    fields = dict(defaults)
    fields.update(a.model_dump(exclude_none=True))
    start = tuple(fields.pop("start"))
    planner = fields.pop("planner", "ipg")
    return AgentSpec(AgentParams(**fields), start, planner)


def _obstacles(w: WorldModel) -> list[tuple[str, Circle | Polygon]]:
    """The world's obstacles with their field paths, in the order :class:`World` holds them
    (circles; rectangles, then polygons)."""
    return (
        [(f"world.circles.{k}", Circle(tuple(c.center), c.radius)) for k, c in enumerate(w.circles)]
        + [(f"world.rectangles.{k}", Polygon.rectangle(*r)) for k, r in enumerate(w.rectangles)]
        + [
            (f"world.polygons.{k}", Polygon(tuple(map(tuple, p.vertices))))
            for k, p in enumerate(w.polygons)
        ]
    )


def _to_scenario(m: ScenarioModel) -> Scenario:
    obstacles = [o for _, o in _obstacles(m.world)]
    world = World(
        boundary=tuple(m.world.boundary),
        circles=tuple(o for o in obstacles if isinstance(o, Circle)),
        polygons=tuple(o for o in obstacles if isinstance(o, Polygon)),
    )
    defaults = m.agent_defaults.model_dump(exclude_none=True)
    p = m.perception
    return Scenario(
        name=m.name,
        description=m.description,
        world=world,
        agents=tuple(_agent_spec(defaults, a) for a in m.agents),
        ts=m.ts,
        horizon=m.horizon,
        time_limit=m.time_limit,
        perception=PerceptionConfig(p.enabled, p.sensing_range, p.front_range, p.occlusion),
    )


def _clearance(obstacle: Circle | Polygon, q: tuple[float, float]) -> float:
    if isinstance(obstacle, Circle):
        return math.dist(q, obstacle.center) - obstacle.radius

    return polygon_sdf_np(np.asarray(obstacle.vertices, float), np.asarray(q, float))


def _placement_problems(
    boundary: Sequence[float] | None,
    obstacles: Sequence[tuple[str, Circle | Polygon]],
    agents: Sequence[tuple[int, AgentSpec, str]],
    partial: Sequence[tuple[int, AgentSpec, str | None, tuple[str, ...]]] = (),
) -> list[ScenarioProblem]:
    """Bounds that contradict each other once defaults are merged, start and goal speeds
    outside ``v_bounds``, bodies outside ``boundary`` or overlapping an obstacle, start bodies
    overlapping each other. ``agents`` are ``(index, spec, where u_min/u_max came from)``;
    ``partial`` agents (some of their fields invalid, see :func:`_partial_agent`) also say
    which checks of their ``start``/``goal`` can be made (``"start:speed"``,
    ``"goal:body"``, ...): only those are, and one whose start body cannot be placed is
    left out of the start-overlap check."""
    out: list[ScenarioProblem] = []
    u_reported = set()
    whole = ("start:speed", "start:body", "goal:speed", "goal:body")
    every = [(i, a, u, whole) for i, a, u in agents] + list(partial)
    for i, a, u_path, placed in sorted(every, key=lambda t: t[0]):
        p = a.params
        bad = [k for k in range(2) if p.u_min[k] > p.u_max[k]]
        if bad and u_path is not None and u_path not in u_reported:
            u_reported.add(u_path)
            names = ("accel", "yaw_rate")
            out.append(
                ScenarioProblem(
                    u_path,
                    "lower input bound exceeds the upper one: "
                    + ", ".join(f"{names[k]} {p.u_min[k]:g} > {p.u_max[k]:g}" for k in bad),
                )
            )
        for what, state in (("start", a.start), ("goal", p.goal)):
            path, q, r = f"agents.{i}.{what}", (state[0], state[1]), p.radius
            body = f"body (radius {r:g} m) at ({q[0]:g}, {q[1]:g})"
            speed_ok = p.v_bounds[0] <= state[3] <= p.v_bounds[1]
            if f"{what}:speed" in placed and not speed_ok:
                out.append(
                    ScenarioProblem(path, f"speed {state[3]:g} outside v_bounds {_fmt(p.v_bounds)}")
                )
            if f"{what}:body" not in placed:
                continue
            if boundary is not None:
                b = boundary
                margin = min(q[0] - b[0], q[1] - b[1], b[2] - q[0], b[3] - q[1])
                if margin < r:
                    out.append(
                        ScenarioProblem(path, f"{body} is not inside the boundary {_fmt(list(b))}")
                    )
            for opath, o in obstacles:
                if _clearance(o, q) < r:
                    out.append(ScenarioProblem(path, f"{body} overlaps an obstacle ({opath})"))
    # an agent with a malformed field (a planner name, Q) still has a body at its start,
    # where its start and radius are valid
    bodies = sorted(
        [(i, a) for i, a, _ in agents]
        + [(i, a) for i, a, _, placed in partial if "start:body" in placed],
        key=lambda t: t[0],
    )
    for x in range(len(bodies)):
        for y in range(x + 1, len(bodies)):
            (i, a), (j, b) = bodies[x], bodies[y]
            d = math.dist(a.start[:2], b.start[:2])
            need = a.params.radius + b.params.radius
            if d < need:
                out.append(
                    ScenarioProblem(
                        f"agents.{j}.start",
                        f"body overlaps agents.{i}'s at the start ({d:.3g} m apart, "
                        f"radii add up to {need:g} m)",
                    )
                )
    return out


def _u_path(i: int, a: AgentModel) -> str:
    own = a.u_min is not None or a.u_max is not None
    return f"agents.{i}.u_min/u_max" if own else "agent_defaults.u_min/u_max"


def _time_problems(ts: float | None, time_limit: float | None) -> list[ScenarioProblem]:
    if ts is not None and time_limit is not None and time_limit < ts:
        return [
            ScenarioProblem(
                "time_limit", f"{time_limit:g} s is shorter than one step (ts = {ts:g} s)"
            )
        ]
    return []


def _model_problems(m: ScenarioModel) -> list[ScenarioProblem]:
    defaults = m.agent_defaults.model_dump(exclude_none=True)
    agents = [(i, _agent_spec(defaults, a), _u_path(i, a)) for i, a in enumerate(m.agents)]
    return _time_problems(m.ts, m.time_limit) + _placement_problems(
        m.world.boundary, _obstacles(m.world), agents
    )


def check_scenario(sc: Scenario, source: str | None = None) -> None:
    """Refuse a scenario built in code (``dataclasses.replace``, a sampler) that a scenario
    file could not hold: the checks and messages of :func:`scenario_from_dict`, applied to
    its file form (NaN or negative parameters, ``ts <= 0``, no agents, an unknown planner, a
    start inside an obstacle, ...). Raises :class:`ScenarioError` listing every problem."""
    problems = _validate(scenario_to_dict(sc))[1]
    if problems:
        raise _invalid(source or f"scenario {sc.name!r}", problems)


def geometry_problems(s: Scenario) -> list[str]:
    """Placement and parameter problems of a built scenario: starts/goals outside the boundary
    or inside an obstacle, overlapping start bodies, inverted input bounds, speeds outside the
    velocity bounds. Empty when the scenario is usable."""
    w = s.world
    obstacles = [(f"world.circles.{k}", c) for k, c in enumerate(w.circles)] + [
        (f"world.polygons.{k}", p) for k, p in enumerate(w.polygons)
    ]
    agents = [(i, a, f"agents.{i}.u_min/u_max") for i, a in enumerate(s.agents)]
    problems = _time_problems(s.ts, s.time_limit)
    for i, a in enumerate(s.agents):
        if a.params.v_bounds[0] > a.params.v_bounds[1]:
            problems.append(ScenarioProblem(f"agents.{i}.v_bounds", "v_min > v_max"))
    return [str(p) for p in problems + _placement_problems(w.boundary, obstacles, agents)]


def _ok(adapter: TypeAdapter, value: Any) -> Any:
    try:
        return adapter.validate_python(value)
    except ValidationError:
        return None


_BOUNDARY = TypeAdapter(Boundary)


_RECTANGLE = TypeAdapter(Rectangle)


_POSITIVE = TypeAdapter(Positive)


def _partial_problems(data: dict[str, Any]) -> list[ScenarioProblem]:
    """Placement problems of the parts of invalid scenario data that are valid on their own:
    the boundary and each obstacle, the defaults key by key, each agent."""
    w = data.get("world")
    boundary, obstacles = None, []
    if isinstance(w, dict):
        boundary = _ok(_BOUNDARY, w.get("boundary"))
        for key, check in (
            ("circles", lambda c: CircleModel.model_validate(c)),
            ("rectangles", lambda r: _RECTANGLE.validate_python(r)),
            ("polygons", lambda p: PolygonModel.model_validate(p)),
        ):
            items = w.get(key)
            for k, item in enumerate(items if isinstance(items, list) else []):
                try:
                    v = check(item)
                except ValidationError:
                    continue
                path = f"world.{key}.{k}"
                if key == "circles":
                    obstacles.append((path, Circle(tuple(v.center), v.radius)))
                elif key == "rectangles":
                    obstacles.append((path, Polygon.rectangle(*v)))
                else:
                    obstacles.append((path, Polygon(tuple(map(tuple, v.vertices)))))
    raw_defaults = data.get("agent_defaults", {})
    defaults: dict[str, Any] = {}
    bad_defaults: set[str] = set()  # malformed: an agent that does not set them has them bad
    if isinstance(raw_defaults, dict):
        for k, v in raw_defaults.items():
            try:
                defaults.update(AgentDefaults.model_validate({k: v}).model_dump(exclude_none=True))
            except ValidationError:
                bad_defaults.add(k)
    agents, partial = [], []
    raw_agents = data.get("agents")
    for i, a in enumerate(raw_agents if isinstance(raw_agents, list) else []):
        try:
            m = AgentModel.model_validate(a)
        except ValidationError:
            m = None
        inherited = bad_defaults - set(a) if isinstance(a, dict) else set()
        if m is None or inherited:
            pa = _partial_agent(i, a, defaults, inherited) if isinstance(a, dict) else None
            if pa is not None:
                partial.append(pa)
            continue
        agents.append((i, _agent_spec(defaults, m), _u_path(i, m)))
    ts = _ok(_POSITIVE, data.get("ts", 0.1))
    time_limit = _ok(_POSITIVE, data.get("time_limit", 10.0))
    return _time_problems(ts, time_limit) + _placement_problems(
        boundary, obstacles, agents, partial
    )


_VEC4 = TypeAdapter(Vec4)


def _partial_agent(
    i: int, a: dict[str, Any], defaults: dict[str, Any], inherited: set[str] = frozenset()
) -> tuple[int, AgentSpec, str | None, tuple[str, ...]] | None:
    """An agent whose fields are not all valid, from those that are (key by key, the rest
    from the defaults), so that its remaining problems (inverted input bounds, a start
    outside ``v_bounds`` or inside an obstacle) are reported together with the field
    problems. A ``start`` or ``goal`` that is itself invalid is not checked, nor its speed
    without valid ``v_bounds`` or its body without a valid ``radius``. ``inherited``:
    the fields it takes from ``agent_defaults`` where they are malformed (invalid too)."""
    fields, invalid = dict(defaults), set(inherited)
    for k, v in a.items():
        if k in ("start", "goal"):
            continue
        try:
            fields.update(AgentDefaults.model_validate({k: v}).model_dump(exclude_none=True))
        except ValidationError:
            invalid.add(k)
    states = {k: _ok(_VEC4, a.get(k)) for k in ("start", "goal")}
    # checks that use an invalid field are left out rather than made with a default
    # the speed check needs v_bounds, placing the body needs its radius
    valid = tuple(k for k, v in states.items() if v)
    placed = tuple(f"{k}:speed" for k in valid if "v_bounds" not in invalid) + tuple(
        f"{k}:body" for k in valid if "radius" not in invalid
    )
    fields.pop("planner", None)
    try:
        params = AgentParams(goal=tuple(states["goal"] or (0.0,) * 4), **fields)
    except (TypeError, ValueError):
        return None
    own = "u_min" in a or "u_max" in a  # as _u_path says where the bounds came from
    u_path = f"agents.{i}.u_min/u_max" if own else "agent_defaults.u_min/u_max"
    if invalid & {"u_min", "u_max"}:
        u_path = None
    return i, AgentSpec(params, tuple(states["start"] or (0.0,) * 4), "ipg"), u_path, placed


def _type_name(x: Any) -> str:
    if x is None:
        return "null"
    for t, name in (
        (bool, "boolean"),
        (int, "integer"),
        (float, "number"),
        (str, "text"),
        (dict, "mapping"),
        (list, "list"),
        (tuple, "list"),
    ):
        if isinstance(x, t):
            return name
    return type(x).__name__


def _exponent_hint(x: Any) -> str:
    """Why a number written with an exponent came as text: YAML 1.1 (PyYAML) takes ``1e9``
    for text and wants a dot and a sign, ``1.0e+9``."""
    if not isinstance(x, str) or "e" not in x.lower():
        return ""
    try:
        v = float(x)
    except ValueError:
        return ""
    if not math.isfinite(v):
        return ""
    mant, _, exp = x.lower().partition("e")
    sign = "" if exp[:1] in "+-" and exp else "+"
    mant = mant if "." in mant else f"{mant}.0"
    return f" (YAML reads {x} as text; write {mant}e{sign}{exp})"


def _got(x: Any) -> str:
    if x is None or isinstance(x, dict | list | tuple):
        return f"a {_type_name(x)}" if x is not None else "null (nothing)"
    # as written: 40.0 is not the whole number 40 that "{:g}" would show
    exact = isinstance(x, str) or (isinstance(x, float) and math.isfinite(x))
    text = repr(x) if exact else _fmt(x)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{_type_name(x)} {text}"


def _inner_model(tp: Any) -> type[BaseModel] | None:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return tp
    for arg in typing.get_args(tp):
        m = _inner_model(arg)
        if m is not None:
            return m
    return None


def _model_at(loc: Sequence[str | int]) -> type[BaseModel] | None:
    m: type[BaseModel] | None = ScenarioModel
    for part in loc:
        if isinstance(part, int):
            continue
        f = m.model_fields.get(part) if m else None
        if f is None:
            return None
        m = _inner_model(f.annotation)
    return m


def _message(err: dict[str, Any]) -> str:
    """A short, specific message for one pydantic error."""
    loc, kind, x = err["loc"], err["type"], err.get("input")
    ctx = err.get("ctx") or {}
    names = [p for p in loc if isinstance(p, str)]
    name = names[-1] if names else ""
    item = bool(loc) and isinstance(loc[-1], int)
    vector = VECTORS.get(name) if (item or name not in ("rectangles", "vertices")) else None
    if kind == "extra_forbidden":
        model = _model_at(loc[:-1])
        valid = list(model.model_fields) if model else []
        close = difflib.get_close_matches(str(loc[-1]), valid, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return f"unknown key{hint}; valid keys: {', '.join(valid)}" if valid else "unknown key"
    if kind == "missing":
        return "required, but missing"
    if kind == "literal_error" and name == "planner":
        hint = did_you_mean(x, PLANNER_NAMES) if isinstance(x, str) else ""
        return f"unknown planner {x!r}; valid: {', '.join(PLANNER_NAMES)}{hint}"
    if kind in ("too_short", "too_long"):
        n = ctx.get("min_length", ctx.get("max_length"))
        got = ctx.get("actual_length")
        if vector:
            return f"expected {n} numbers [{vector}], got {got}"
        if name == "agents":
            return "at least one agent is required, got none"
        if name == "vertices":
            return f"a polygon needs at least {n} vertices, got {got}"
    if kind == "list_type":
        if vector:
            n = vector.count(",") + 1
            return f"expected a list of {n} numbers [{vector}], got {_got(x)}"
        return f"expected a list, got {_got(x)}"
    if kind == "finite_number":
        return f"must be a finite number, not {_fmt(x)} (NaN and infinities are not allowed)"
    if isinstance(x, float) and math.isnan(x) and kind == "greater_than":
        return "must be a number or .inf, not .nan"
    if kind == "float_type":
        return f"expected a number, got {_got(x)}{_exponent_hint(x)}"
    if kind in ("int_type", "int_from_float", "int_parsing"):
        return f"expected a whole number, got {_got(x)}"
    if kind == "bool_type":
        return f"expected true or false, got {_got(x)}"
    if kind == "string_type":
        return f"expected text, got {_got(x)}"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        return f"expected a mapping (key: value, ...), got {_got(x)}"
    if kind == "greater_than":
        return f"must be > {_fmt(ctx['gt'])}, got {_fmt(x)}"
    if kind == "greater_than_equal":
        return f"must be >= {_fmt(ctx['ge'])}, got {_fmt(x)}"
    if kind == "less_than_equal":
        return f"must be <= {_fmt(ctx['le'])}, got {_fmt(x)}"
    if kind == "string_too_short":
        return "must not be empty"
    if kind == "string_too_long":
        return f"must be at most {ctx['max_length']} characters, got {len(x)}"
    if kind == "invalid_key":
        return f"a key must be text, got {_got(x)} (quote it to mean the text)"
    if kind == "string_pattern_mismatch" and name == "name":
        return f"{x!r} cannot be used in file names (no '/', '\\' or control characters)"
    return str(err["msg"]).removeprefix("Value error, ")


def _yaml_text(x: Any) -> str:
    """``x`` as YAML writes it (``true``, ``null``, ``3``)."""
    return yaml.safe_dump(x).removesuffix("\n").removesuffix("\n...").strip()


def _problems_of(e: ValidationError) -> list[ScenarioProblem]:
    out = []
    for err in e.errors(include_url=False):
        loc = [str(p) for p in err["loc"]]
        if err["type"] == "invalid_key" and loc:  # the key as written, not as pydantic shows it
            loc[-1] = _yaml_text(err.get("input"))
        out.append(ScenarioProblem(".".join(loc), _message(err)))
    return out


def _native(x: Any) -> Any:
    """``x`` with NumPy scalars and arrays as the Python numbers, booleans and lists they hold
    (a sampler's draws, ``np.int64(40)``, ``np.bool_(True)``), so that the strict checks take
    them as a file's values; anything else is left as it is, to be checked."""
    if isinstance(x, dict):
        return {k: _native(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_native(v) for v in x]
    if isinstance(x, np.ndarray | np.generic) and x.dtype.kind in "biuf":
        return x.tolist()
    return x


def _validate(data: Any) -> tuple[ScenarioModel | None, list[ScenarioProblem]]:
    data = _native(data)
    if not isinstance(data, dict):
        return None, [
            ScenarioProblem("", f"a scenario must be a mapping (key: value, ...), got {_got(data)}")
        ]
    try:
        m = ScenarioModel.model_validate(data, context={"fields_only": True})
    except ValidationError as e:
        return None, _problems_of(e) + _partial_problems(data)
    return m, _model_problems(m)


def scenario_problems(data: Any) -> list[ScenarioProblem]:
    """Every problem of scenario data (e.g. parsed YAML), field problems first, then placement
    problems; empty when the data is a valid scenario."""
    return _validate(data)[1]


def _invalid(source: str, problems: Sequence[ScenarioProblem]) -> ScenarioError:
    n = len(problems)
    return ScenarioError(
        f"{source}: invalid scenario, {n} problem{'s' if n != 1 else ''}", problems, source
    )


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """Validate a scenario given as plain data (e.g. parsed YAML); a :class:`ScenarioError`
    lists every problem."""
    m, problems = _validate(data)
    if problems or m is None:
        raise _invalid(source, problems)
    return _to_scenario(m)


def builtin_names() -> list[str]:
    """Names of the scenarios that ship with ipgsim."""
    return sorted(
        p.name.removesuffix(".yaml")
        for p in (DATA / "scenarios").iterdir()
        if p.name.endswith(".yaml")
    )


def builtin_path(name: str) -> Path:
    """The YAML file of the built-in scenario ``name`` (inside the installed package)."""
    return Path(str(DATA / "scenarios" / f"{name}.yaml"))


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (plain YAML keeps the
    last one silently). Merge keys (``<<: *anchor``) work as in YAML: a key written out
    overrides the merged one."""


_MERGE_TAG = "tag:yaml.org,2002:merge"


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        if key_node.tag == _MERGE_TAG:  # flattened by the base constructor below
            continue
        key = loader.construct_object(key_node, deep=deep)
        try:
            dup = key in seen
        except TypeError:  # unhashable key: let the base constructor complain
            break
        if dup:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"found duplicate key {key!r}",
                key_node.start_mark,
            )
        seen[key] = True
    return yaml.SafeLoader.construct_mapping(loader, node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_scenario_data(path: str | Path) -> Any:
    """The parsed YAML (or JSON) of a scenario file; a :class:`ScenarioError` when the file is
    missing, unreadable or not valid YAML."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{path}: is a folder, not a scenario file", source=str(path))
    if path.exists() and not path.is_file():  # a FIFO or a device would block or never end
        raise ScenarioError(f"{path}: not a regular file", source=str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file", source=str(path)) from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a text (UTF-8) file", source=str(path)) from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read ({e.strerror})", source=str(path)) from None
    return parse_scenario_text(text, str(path))


def parse_scenario_text(text: str, source: str = "scenario") -> Any:
    """The parsed YAML (or JSON) of a scenario file's contents ``text``; a
    :class:`ScenarioError` naming ``source`` when it is not valid YAML."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = e.problem or e.context or "syntax error"
        raise ScenarioError(f"{source}: not valid YAML: {what}{where}", source=source) from None
    except yaml.YAMLError as e:
        first = str(e).splitlines()[0] if str(e) else e.__class__.__name__
        raise ScenarioError(f"{source}: not valid YAML: {first}", source=source) from None
    except RecursionError:  # PyYAML parses nested collections recursively
        raise ScenarioError(
            f"{source}: not a scenario: its lists or mappings are nested too deeply",
            source=source,
        ) from None


def scenario_from_text(text: str, source: str = "scenario") -> Scenario:
    """The scenario in a scenario file's contents ``text``, checked as a file is."""
    return scenario_from_dict(parse_scenario_text(text, source), source)


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """The file of a built-in scenario name, or the path itself; a :class:`ScenarioError`
    when it is neither."""
    if not str(name_or_path).strip():  # Path("") would be the current folder
        raise ScenarioError(
            "a built-in scenario name or a scenario file is needed, not an empty value",
            source=repr(str(name_or_path)),
        )
    path = Path(name_or_path)
    if not path.exists() and str(name_or_path) in builtin_names():
        return builtin_path(str(name_or_path))
    if not path.exists() and str(name_or_path).lower() in builtin_names():  # NARROW_WAY
        return builtin_path(str(name_or_path).lower())
    if not path.exists():
        raise ScenarioError(
            f"{name_or_path}: no such file or built-in scenario "
            f"(built-ins: {', '.join(builtin_names())})"
            + did_you_mean(str(name_or_path), builtin_names()),
            source=str(name_or_path),
        )
    return path


def validate_file(name_or_path: str | Path) -> tuple[Scenario | None, list[ScenarioProblem]]:
    """``(scenario, [])`` for a valid scenario file or built-in name, ``(None, problems)`` for
    an invalid one; a :class:`ScenarioError` when it cannot be read at all."""
    path = resolve_scenario_path(name_or_path)
    m, problems = _validate(read_scenario_data(path))
    return (_to_scenario(m) if m is not None and not problems else None), problems


def scenario_notes(scenario: Scenario, arrive_tol: float = 0.5) -> list[ScenarioProblem]:
    """What is valid but likely not meant (``ipgsim validate`` and ``ipgsim run`` print these
    as notes): two agents whose bodies would overlap at their goals (both cannot arrive:
    the run ends in a collision or a deadlock), and an agent that starts within
    ``arrive_tol`` (m) of its goal (it counts as arrived before it moves). Not problems:
    a sampler may draw such cases, and a scenario of them still runs."""
    out: list[ScenarioProblem] = []
    agents = scenario.agents
    for i, a in enumerate(agents):
        d = math.dist(a.start[:2], a.params.goal[:2])
        if d < arrive_tol:
            out.append(
                ScenarioProblem(
                    f"agents.{i}.goal",
                    f"{d:.3g} m from its start, within {arrive_tol:g} m: it has arrived "
                    "before it moves",
                )
            )
    for i in range(len(agents)):
        for j in range(i + 1, len(agents)):
            gi, gj = agents[i].params.goal, agents[j].params.goal
            d = math.dist(gi[:2], gj[:2])
            need = agents[i].params.radius + agents[j].params.radius
            if d < need:
                out.append(
                    ScenarioProblem(
                        f"agents.{j}.goal",
                        f"body at its goal overlaps agents.{i}'s at theirs ({d:.3g} m apart, "
                        f"radii add up to {need:g} m): both cannot arrive",
                    )
                )
    return out


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a YAML file by path; a :class:`ScenarioError` lists
    every problem of an invalid one."""
    path = resolve_scenario_path(name_or_path)
    return scenario_from_dict(read_scenario_data(path), str(path))


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The scenario as scenario-file data (every agent parameter spelled out, every polygon as
    vertices), readable by :func:`ipgsim.scenarios.scenario_from_dict`."""
    w = sc.world
    return {
        "name": sc.name,
        "description": sc.description,
        "ts": sc.ts,
        "horizon": sc.horizon,
        "time_limit": sc.time_limit,
        "world": {
            "boundary": list(w.boundary),
            "circles": [{"center": list(c.center), "radius": c.radius} for c in w.circles],
            "polygons": [{"vertices": [list(v) for v in p.vertices]} for p in w.polygons],
        },
        "perception": asdict(sc.perception),
        "agents": [
            {
                "start": list(a.start),
                **{
                    k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(a.params).items()
                },
                "planner": a.planner,
            }
            for a in sc.agents
        ],
    }


def scenario_from_data(d: dict[str, Any]) -> Scenario:
    """Inverse of :func:`scenario_to_dict`, without re-validation (a recorded run is read back
    as it was, even if today's validation rules would reject it)."""
    w = d["world"]
    world = World(
        boundary=tuple(float(v) for v in w["boundary"]),
        circles=tuple(Circle(tuple(c["center"]), float(c["radius"])) for c in w["circles"]),
        polygons=tuple(Polygon(tuple(map(tuple, p["vertices"]))) for p in w["polygons"]),
    )
    names = {f.name for f in fields(AgentParams)}
    agents = tuple(
        AgentSpec(
            AgentParams(**{k: v for k, v in a.items() if k in names}),
            tuple(float(v) for v in a["start"]),
            a["planner"],
        )
        for a in d["agents"]
    )
    return Scenario(
        name=d["name"],
        world=world,
        agents=agents,
        ts=float(d["ts"]),
        horizon=int(d["horizon"]),
        time_limit=float(d["time_limit"]),
        perception=PerceptionConfig(**d["perception"]),
        description=d.get("description", ""),
    )
