"""A scenario: a world, its agents (parameters, start, planner) and the simulation settings, as
frozen dataclasses; the planner names; the error a scenario that cannot be used raises.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ipgsim.core.agents import AgentParams
from ipgsim.core.perception import PerceptionConfig
from ipgsim.core.world import World, plain, plain_floats

PLANNER_NAMES = ("ipg", "centralized", "vanilla", "brake", "ignore")


# the method that keeps each agent's planner as its scenario names it (a heterogeneous mix)
AS_SCENARIO = "scenario"


def split_methods(text: str) -> list[str]:
    """``--methods`` as given on the command line (``"ipg, vanilla"``): the names, stripped;
    a ``ValueError`` for an empty list or an empty item (``"ipg,,vanilla"``, ``"ipg,"``),
    which is a typo rather than a wish."""
    parts = [m.strip() for m in text.split(",")]
    if not any(parts):
        raise ValueError("--methods names no method")
    if not all(parts):
        raise ValueError(f"--methods has an empty item: {text!r}")
    return parts


def did_you_mean(name: str, valid: Sequence[str]) -> str:
    """``"; did you mean 'ipg'?"`` for the name of ``valid`` closest to ``name`` (compared
    without case, by :func:`difflib.get_close_matches`), or ``""`` where none is close."""
    lowered = {v.lower(): v for v in valid}
    close = difflib.get_close_matches(str(name).lower(), list(lowered), n=1)
    return f"; did you mean {lowered[close[0]]!r}?" if close else ""


def method_name(
    name: str, valid: Sequence[str] = (*PLANNER_NAMES, AS_SCENARIO), kind: str = "method"
) -> str:
    """The name of ``valid`` that ``name`` spells, case aside (``"IPG"`` is ``"ipg"``); a
    ``ValueError`` ``unknown method 'x'; valid: ...`` (with the closest name, if one is close)
    for any other."""
    if name in valid:
        return name
    for v in valid:
        if isinstance(name, str) and name.lower() == v.lower():
            return v
    raise ValueError(
        f"unknown {kind} {name!r}; valid: {', '.join(valid)}" + did_you_mean(name, valid)
    )


def check_methods(
    names: Sequence[str],
    valid: Sequence[str] = (*PLANNER_NAMES, AS_SCENARIO),
    option: str = "--methods",
) -> list[str]:
    """The methods ``names`` as :func:`method_name` spells them; a ``ValueError`` for an
    unknown one or for one listed twice (``--methods lists a method twice``)."""
    out = [method_name(m, valid) for m in names]
    if len(set(out)) != len(out):
        raise ValueError(f"{option} lists a method twice")
    return out


class ScenarioProblem(NamedTuple):
    """One problem of a scenario: the field path (``agents.1.start``; empty for the file as a
    whole) and what is wrong with it."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


class ScenarioError(ValueError):
    """A scenario that cannot be used. ``str()`` is a summary line followed by every problem,
    one per line (indented); ``summary``, ``problems`` and ``source`` hold the parts."""

    def __init__(
        self, summary: str, problems: Sequence[ScenarioProblem] = (), source: str | None = None
    ) -> None:
        self.summary = summary
        self.problems = tuple(problems)
        self.source = source
        super().__init__(summary + "".join(f"\n  {p}" for p in self.problems))

    def one_line(self) -> str:
        """The error in one line: its first problem, how many more, and the command that
        lists them all (``ipgsim validate``, one per line)."""
        if not self.problems:
            return self.summary
        line = f"{self.source}: " if self.source else ""
        line += str(self.problems[0])
        more = len(self.problems) - 1
        if more:
            hint = f"; 'ipgsim validate {self.source}' lists them all" if self.source else ""
            line += f" (and {more} more problem{'s' if more > 1 else ''}{hint})"
        return line


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a scenario: its parameters, start state ``[px, py, theta, v]`` and the
    planner that drives it."""

    params: AgentParams
    start: tuple[float, float, float, float]
    planner: str = "ipg"

    def __post_init__(self) -> None:
        if not isinstance(self.params, AgentParams):
            raise TypeError(
                "params must be an AgentParams (goal, radius, ...), not "
                f"{type(self.params).__name__}"
            )
        object.__setattr__(self, "start", plain_floats(self.start))
        if isinstance(self.planner, np.str_):
            object.__setattr__(self, "planner", str(self.planner))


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

    def __post_init__(self) -> None:
        # NumPy numbers (a sampler's draws) become Python ones: the scenario then compares,
        # hashes and writes to YAML like one built from literals
        for name in ("ts", "time_limit"):
            object.__setattr__(self, name, plain_floats(getattr(self, name)))
        object.__setattr__(self, "horizon", plain(self.horizon))
        if isinstance(self.agents, list):
            object.__setattr__(self, "agents", tuple(self.agents))
        # the wrong kind of part fails here, named, not deep inside a check or a solve
        for name, cls in (("world", World), ("perception", PerceptionConfig)):
            v = getattr(self, name)
            if not isinstance(v, cls):
                raise TypeError(f"{name} must be a {cls.__name__}, not {type(v).__name__}")
        if not isinstance(self.agents, tuple) or not all(
            isinstance(a, AgentSpec) for a in self.agents
        ):
            raise TypeError("agents must be a tuple (or list) of AgentSpec")

    @property
    def n_agents(self) -> int:
        """Number of agents ``N``."""
        return len(self.agents)

    @property
    def params(self) -> tuple[AgentParams, ...]:
        """Each agent's parameters, in agent order."""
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
        """Each agent's planner name (``ipg``, ``vanilla``, ...), in agent order."""
        return tuple(a.planner for a in self.agents)

    def with_method(self, method: str) -> Scenario:
        """The same scenario with every agent driven by ``method``."""
        try:
            method = method_name(method, PLANNER_NAMES)
        except ValueError as e:
            raise ScenarioError(str(e)) from None
        return replace(self, agents=tuple(replace(a, planner=method) for a in self.agents))
