"""Sampled scenario families: the random cases behind datasets (``ipgsim generate``).

A *family* turns ``(seed, k)`` into case ``k`` of a data set: case ``k`` draws from its own
child of ``numpy.random.SeedSequence(seed)`` (``SeedSequence(seed).spawn(count)[k]``, built
directly as ``SeedSequence(seed, spawn_key=(k,))``), so a case never depends on how many
cases are drawn or on how the work is split between processes or machines.

Families (:data:`FAMILIES`): ``narrow_way`` (the published sampler, 2 agents; case ``k`` of
seed ``S`` is case ``k`` of :func:`ipgsim.scenarios.random_narrow_way`), ``circle_swap``
(:func:`circle_swap`), ``corridor`` (:func:`corridor`), and any built-in scenario name
(jittered copies: start positions by up to ``jitter`` m, headings by up to ``jitter`` rad;
``jitter = 0`` gives exact copies). Family names win over built-in names. Each family's
ranges, and which built-ins are its un-jittered members: docs/datasets.md, "Families and
methods".
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, World
from ipgsim.scenarios.model import AgentSpec, Scenario, ScenarioError
from ipgsim.scenarios.paper import NarrowWaySampler
from ipgsim.scenarios.schema import (
    builtin_names,
    geometry_problems,
    load_scenario,
    scenario_from_text,
)

# ---------------------------------------------------------------------------------------------
# Seeds


def case_seed_sequence(seed: int, k: int) -> np.random.SeedSequence:
    """``SeedSequence(seed).spawn(count)[k]`` for any ``count > k``, without spawning."""
    return np.random.SeedSequence(seed, spawn_key=(k,))


def case_seed(seed: int, k: int) -> int:
    """A 63-bit integer identifying case ``k``'s random stream (drawn from its child
    sequence); recorded in datasets as ``case_seed``."""
    return int(case_seed_sequence(seed, k).generate_state(1, np.uint64)[0] >> np.uint64(1))


# ---------------------------------------------------------------------------------------------
# Many-agent scenarios


def circle_radius(n: int) -> float:
    """Radius (m) of the start circle of ``n`` agents: ``3 + n/8``."""
    return 3.0 + n / 8.0


MAX_AGENTS = 256  # a family's largest crowd (its placement checks grow with N^2)


def _check_agents(family: str, n: object, even: bool = False) -> None:
    """Refuse an agent count ``n`` that is not a whole number in 2..MAX_AGENTS (even)."""
    whole = not isinstance(n, bool) and isinstance(n, int | np.integer)
    if not whole or not 2 <= n <= MAX_AGENTS or (even and n % 2):
        kind = "an even number" if even else "a whole number"
        raise ScenarioError(f"{family} needs {kind} of agents in 2..{MAX_AGENTS}, not {n!r}")


def circle_swap(
    n: int,
    rng: np.random.Generator | None = None,
    name: str | None = None,
    safety: float = 1.2,
    time_limit: float | None = None,
) -> Scenario:
    """``n`` agents on a circle of radius :func:`circle_radius` (m) swapping to their
    antipodes (un-jittered when ``rng`` is None, with ``safety`` for everyone; jittered and
    with drawn safety parameters otherwise).
    """
    _check_agents("circle_swap", n)
    R = circle_radius(n)
    half = R + 2.5
    world = World((-half, -half, half, half))
    gap = 2 * math.pi / n
    agents = []
    for i in range(n):
        a, r, dth, s = i * gap, R, 0.0, safety
        if rng is not None:
            a += float(rng.uniform(-0.25, 0.25)) * gap
            r += float(rng.uniform(-0.2, 0.2))
            dth = float(rng.uniform(-0.2, 0.2))
            s = round(float(rng.uniform(1.0, 1.4)), 1)
        x, y = round(r * math.cos(a), 4), round(r * math.sin(a), 4)
        heading = _wrap(a + math.pi)  # the goal keeps the start's heading, unwrapped
        th = round(heading + dth, 6)
        goal = (-x, -y, round(heading, 6), 0.0)
        agents.append(AgentSpec(AgentParams(goal=goal, safety=s), (x, y, th, 0.0), "ipg"))
    return Scenario(
        name=name or f"circle_swap_{n}",
        world=world,
        agents=tuple(agents),
        time_limit=time_limit if time_limit is not None else round(10.0 + 3.0 * R, 1),
        description=f"{n} agents on a circle of radius {R:g} m swap to their antipodes in the open",
    )


CORRIDOR_LANES = (-1.2, 0.0, 1.2)
CORRIDOR_HALF_WIDTH = 2.5
CORRIDOR_PILLARS = (Circle((-1.5, 0.9), 0.35), Circle((1.5, -0.9), 0.35))


def corridor(
    n: int,
    rng: np.random.Generator | None = None,
    name: str | None = None,
    safety: float = 1.1,
    time_limit: float | None = None,
) -> Scenario:
    """Two groups of ``n/2`` agents pass each other through a corridor with two pillars
    (un-jittered when ``rng`` is None)."""
    _check_agents("corridor", n, even=True)
    g = n // 2
    cols = math.ceil(g / len(CORRIDOR_LANES))
    L = 6.0 + 1.1 * (cols - 1)  # half length
    world = World((-L, -CORRIDOR_HALF_WIDTH, L, CORRIDOR_HALF_WIDTH), CORRIDOR_PILLARS)
    agents = []
    for side in (-1.0, 1.0):  # -1: starts on the left, heading right
        shift = 0.0 if side < 0 else 0.3
        for j in range(g):
            lane, col = CORRIDOR_LANES[j % 3] + shift, j // 3
            x0 = side * (L - 1.0 - 1.1 * col)
            xg = -side * (L - 1.0 - 1.1 * (cols - 1 - col))
            th = 0.0 if side < 0 else math.pi
            dx = dy = dth = 0.0
            s = safety
            if rng is not None:
                dx, dy = (float(v) for v in rng.uniform(-0.15, 0.15, 2))
                dth = float(rng.uniform(-0.15, 0.15))
                s = round(float(rng.uniform(0.9, 1.3)), 1)
            start = (round(x0 + dx, 4), round(lane + dy, 4), round(th + dth, 6), 0.0)
            goal = (round(xg, 4), round(lane, 4), round(th, 6), 0.0)
            agents.append(AgentSpec(AgentParams(goal=goal, safety=s), start, "ipg"))
    return Scenario(
        name=name or f"corridor_{n}",
        world=world,
        agents=tuple(agents),
        time_limit=time_limit if time_limit is not None else round(4.0 * L, 1),
        description=f"two groups of {g} agents pass each other through a corridor with two pillars",
    )


def _wrap(a: float) -> float:
    """``a`` in ``[-pi, pi)``; a start's heading and its goal's are kept within pi of each
    other, as written (the planners take the goal heading within pi of the agent's anyway:
    :func:`ipgsim.game.goal_headings_near`)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------------
# Families


@dataclass(frozen=True)
class Family:
    """A sampled scenario family: ``sample(rng, name, **options) -> Scenario``.

    ``version`` goes up whenever the same seed starts giving other cases, so that a dataset
    begun with the old cases is not resumed with new ones (it is in a dataset's definition).
    """

    name: str
    description: str
    sample: Callable[..., Scenario]
    options: tuple[str, ...] = ()
    version: int = 1

    def case(self, seed: int, k: int, **options: Any) -> Scenario:
        """Case ``k`` of the data set with seed ``seed``."""
        rng = np.random.default_rng(case_seed_sequence(seed, k))
        return self.sample(rng, f"{self.name}_s{seed}_{k:04d}", **options)


def _narrow_way(rng, name, **_):
    return NarrowWaySampler().sample(rng, name=name)


def _agents(agents: object, default: int) -> object:
    """The agent count asked for (NumPy's integers as Python's); anything else is passed on
    as it is, for the family to refuse (3.5 is not 3 agents)."""
    if agents is None:
        return default
    return int(agents) if isinstance(agents, np.integer) else agents


def _circle(rng, name, agents: int | None = None, **_):
    n = _agents(agents, 8)
    return _redraw(lambda: circle_swap(n, rng, name), name)


def _corridor(rng, name, agents: int | None = None, **_):
    n = _agents(agents, 6)
    return _redraw(lambda: corridor(n, rng, name), name)


def _redraw(draw: Callable[[], Scenario], name: str, hint: str = "", tries: int = 100) -> Scenario:
    """The first of ``tries`` draws that passes the placement checks; the refusal names the
    case and the last draw's first problem."""
    for _ in range(tries):
        sc = draw()
        problems = geometry_problems(sc)
        if not problems:
            return sc
    raise ScenarioError(f"{name}: no valid case in {tries} draws (the last: {problems[0]}){hint}")


def _jittered(base: str | Scenario) -> Callable[..., Scenario]:
    def sample(rng, name, jitter: float | None = None, **_):
        sc = base if isinstance(base, Scenario) else load_scenario(base)
        j = 0.15 if jitter is None else float(jitter)
        if not (math.isfinite(j) and j >= 0):
            raise ScenarioError(f"--jitter must be a finite number >= 0 (m and rad), not {jitter}")
        if j == 0:
            return replace(sc, name=name)

        def draw():
            agents = []
            for a in sc.agents:
                dx, dy, dth = (float(v) for v in rng.uniform(-j, j, 3))
                x, y, th, v = a.start
                agents.append(replace(a, start=(x + dx, y + dy, th + dth, v)))
            return replace(sc, name=name, agents=tuple(agents))

        label = sc.name if isinstance(base, Scenario) else base
        return _redraw(draw, name, f"; --jitter {j:g} may be too large for {label}")

    return sample


FAMILIES: dict[str, Family] = {
    # version 2: each start's side drawn on its own, touching placements allowed (when it
    # changed: docs/datasets.md, "Families and methods")
    "narrow_way": Family(
        "narrow_way", "the published narrow-way sampler (2 agents)", _narrow_way, version=2
    ),
    "circle_swap": Family(
        "circle_swap",
        "N agents on a circle swap to their antipodes (--agents, default 8)",
        _circle,
        ("agents",),
    ),
    "corridor": Family(
        "corridor",
        "two groups pass through a corridor with pillars (--agents, default 6)",
        _corridor,
        ("agents",),
    ),
}


@functools.lru_cache(maxsize=16)  # a dataset draws every case from the same text
def file_family(text: str, source: str = "scenario file") -> Family:
    """Jittered copies (``--jitter``, as for a built-in) of the scenario in ``text``, a
    scenario file's contents; named by the scenario's ``name``. A dataset keeps the text in
    its definition, so its cases are the same on any machine, whether or not the file is
    there. Raises :class:`ScenarioError` for text that is not a valid scenario."""
    sc = scenario_from_text(text, source)
    return Family(sc.name, f"jittered copies of {source}", _jittered(sc), ("jitter",))


def family_names() -> list[str]:
    """Every name ``get_family`` accepts: the sampled families, then the built-ins."""
    return list(FAMILIES) + [n for n in builtin_names() if n not in FAMILIES]


def get_family(name: str) -> Family:
    """The family ``name``: a sampled family, or jittered copies of a built-in scenario."""
    if name in FAMILIES:
        return FAMILIES[name]
    if name in builtin_names():
        return Family(name, f"jittered copies of the built-in {name}", _jittered(name), ("jitter",))
    raise ScenarioError(f"unknown scenario family {name!r}; valid: {', '.join(family_names())}")
