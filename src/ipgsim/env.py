"""ipgsim as a test bed: Gymnasium and PettingZoo environments around the closed loop.

Your policy drives some agents; every other agent of the scenario plans with its own method
(IPG, centralized, vanilla, brake or ignore) and sees yours through perception like anyone
else, so a learned or hand-written navigation policy meets agents that react to it.

* :class:`NavEnv` (``gymnasium.Env``): one agent, ``agent`` (default 0), is yours.
* :class:`ParallelNavEnv` (``pettingzoo.ParallelEnv``): the agents in ``controlled``
  (default all) are yours, named ``agent_<index>``.

Action of an agent: ``[accel (m/s^2), yaw_rate (rad/s)]``, shape ``(2,)``, a ``Box`` between
its ``u_min`` and ``u_max``, clipped to it (and the acceleration so that the speed stays
within ``v_bounds``). Observation (float32, ``8 + 5 (N-1)``): its own state ``[px, py,
theta, v]`` (m, m, rad, m/s), its goal, then every other agent's ``[px, py, theta, v,
seen]`` in index order (zeros and ``seen = 0`` where :mod:`ipgsim.core.perception` hides
it). Reward per step: the metres it came closer to its goal, minus ``collision_penalty`` at
a collision it is part of, plus ``arrival_bonus`` on arrival. An episode ends for everyone
as :func:`ipgsim.sim.run` ends a run, and for an agent when it arrives; it is truncated at
the time limit. Success is counted per agent (:data:`ENV_CONFIG`), not by Table I's sum
rule. ``scenario`` is a built-in name, a YAML file, a :class:`~ipgsim.scenarios.Scenario`
or a function ``rng -> Scenario`` called at each ``reset``; every case must have the same
number of agents and the same input bounds for yours. The whole contract (``info``, arrived
agents, vector environments): docs/test-bed.md, "The contract".
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ipgsim.core.world import is_number, plain
from ipgsim.planning.planners import brake_accel
from ipgsim.scenarios.model import Scenario
from ipgsim.scenarios.schema import load_scenario
from ipgsim.sim.loop import ClosedLoop, SimConfig
from ipgsim.sim.observation import observation
from ipgsim.sim.outcome import OutcomeRules, goal_distances, overlaps, steps_in
from ipgsim.storage.run_folder import MAX_SEED

ScenarioSource = Scenario | str | os.PathLike | Callable[[np.random.Generator], Scenario]


#: The environments' default closed-loop settings: success counted per agent (every agent
#: within ``success_tol`` of its goal, ``success_rule="each"``), so that a run never ends as
#: a success before your agent has arrived. (:func:`ipgsim.sim.run` and Table I use the
#: published rule instead: the sum of goal distances below 1 m, which holds with one agent
#: still up to 1 m away.)
ENV_CONFIG = SimConfig(rules=OutcomeRules(success_rule="each", success_tol=0.5))


def _jax_started() -> bool:
    import sys

    if "jax" not in sys.modules:
        return False
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()


# Whether this process is a fork of one in which JAX had started: JAX's threads do not
# survive a fork, and its first computation in such a child deadlocks (gymnasium's
# AsyncVectorEnv forks by default on Linux). Set in the parent just before a fork, restored
# there just after, so only the child keeps it.
_FORKED_AFTER_JAX = False


_BEFORE_THIS_FORK: list[bool] = []  # the parent's own flag, restored after each fork


def _before_fork() -> None:
    global _FORKED_AFTER_JAX
    _BEFORE_THIS_FORK.append(_FORKED_AFTER_JAX)
    # a fork of a fork of a JAX process is one too (its JAX is just as broken)
    _FORKED_AFTER_JAX = _FORKED_AFTER_JAX or _jax_started()


def _after_fork_in_parent() -> None:
    global _FORKED_AFTER_JAX
    _FORKED_AFTER_JAX = _BEFORE_THIS_FORK.pop() if _BEFORE_THIS_FORK else False


os.register_at_fork(before=_before_fork, after_in_parent=_after_fork_in_parent)


FORK_MESSAGE = (
    "this process was forked after JAX had started in its parent, and JAX would hang here: "
    "make vector environments in spawned processes, gymnasium.vector.AsyncVectorEnv(fns, "
    "context='spawn') or gymnasium.make_vec(..., vectorization_mode='async', "
    "vector_kwargs={'context': 'spawn'})"
)


def _resolve(source: ScenarioSource, rng: np.random.Generator | None) -> Scenario:
    if isinstance(source, Scenario):
        return source
    if isinstance(source, str | os.PathLike):
        return load_scenario(source)
    if not callable(source):
        raise TypeError(
            "scenario must be a built-in name, a scenario file, a Scenario or a function "
            f"rng -> Scenario, not {type(source).__name__}"
        )
    if rng is None:
        rng = np.random.default_rng()
    sc = source(rng)
    if not isinstance(sc, Scenario):
        raise TypeError(f"the scenario function returned {type(sc).__name__}, not a Scenario")
    return sc


def _observation_space(n: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(8 + 5 * (n - 1),), dtype=np.float32)


def _action_space(scenario: Scenario, i: int) -> spaces.Box:
    p = scenario.params[i]
    return spaces.Box(
        np.asarray(p.u_min, np.float32), np.asarray(p.u_max, np.float32), dtype=np.float32
    )


def _check_case(sc: Scenario, n: int, action_spaces: dict[int, spaces.Box], ts: float) -> None:
    """A case drawn at ``reset`` must fit the spaces and the frame rate fixed at
    construction."""
    if sc.n_agents != n:
        raise ValueError(f"every case must have {n} agents, not {sc.n_agents}")
    if not math.isclose(sc.ts, ts):
        raise ValueError(f"every case must have ts = {ts:g} s (render_fps), not {sc.ts:g} s")
    for i, box in action_spaces.items():
        p = sc.params[i]
        if not (np.allclose(box.low, p.u_min) and np.allclose(box.high, p.u_max)):
            raise ValueError(f"agent {i}'s input bounds changed between cases")


def _frame(ep, size: int) -> np.ndarray:
    """The recording's last state drawn as an animation frame is (RGB ``(H, W, 3)`` uint8,
    the short side ``size`` pixels, the view zoomed to the agents), with the latest plans;
    the title gives the outcome once the run is over (not ``info["in_progress"]``)."""
    from ipgsim import viz

    return viz.frame(ep, size=size)


#: The short side (pixels) of a rendered frame unless ``render_size`` says otherwise.
RENDER_SIZE = 720


def _render_size(size: Any) -> int:
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or not 64 <= size <= 4096:
        raise ValueError(
            f"render_size must be a whole number of pixels from 64 to 4096, not {size!r}"
        )
    return int(size)


def _settings(env, scenario, config, collision_penalty, arrival_bonus, render_mode) -> Scenario:
    """Check and store the settings both environments share; returns the first case."""
    if _FORKED_AFTER_JAX:
        raise RuntimeError(FORK_MESSAGE)
    if render_mode not in (None, *env.metadata["render_modes"]):
        raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
    env.source = scenario
    first = _resolve(scenario, np.random.default_rng(0))
    # a rendered frame is one step of the scenario: real time at 1 / ts frames a second
    env.metadata = {**type(env).metadata, "render_fps": round(1.0 / first.ts, 6)}
    if config is not None and not isinstance(config, SimConfig):
        raise TypeError(f"config must be a SimConfig, not {type(config).__name__}")
    env.config = config or ENV_CONFIG
    limit = env.config.max_time
    if limit is not None and steps_in(limit, first.ts) < 1:  # it becomes the case's limit
        raise ValueError(f"max_time {limit:g} s is shorter than one step ({first.ts:g} s)")
    env.render_mode = render_mode
    for name, v in (("collision_penalty", collision_penalty), ("arrival_bonus", arrival_bonus)):
        if not is_number(v) or not math.isfinite(float(plain(v))):
            raise ValueError(f"{name} must be a finite number, not {plain(v)!r}")
        setattr(env, name, float(plain(v)))
    return first


def _index(i: Any, n: int, what: str) -> int:
    """An agent index in ``0..n-1``; refuses floats (1.5 would silently become 1) and bools."""
    if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < n:
        raise ValueError(f"{what} must be agent indices in 0..{n - 1} (whole numbers), not {i!r}")
    return int(i)


class _Episode:
    """The closed loop of one episode plus what the rewards need."""

    def __init__(
        self,
        scenario: Scenario,
        config: SimConfig,
        mine: Sequence[int],
        collision_penalty: float,
        arrival_bonus: float,
        seed: int | None = None,
    ) -> None:
        self.seed = seed  # the reset's seed, recorded with the episode's files
        if config.max_time is not None:
            # the episode's time limit: the recorded scenario carries it, so the recording's
            # outcome at truncation is the deadlock it is, not a run cut short of its limit
            scenario = dataclasses.replace(scenario, time_limit=config.max_time)
            config = dataclasses.replace(config, max_time=None)
        self.scenario = scenario
        self.mine = list(mine)
        self.loop = ClosedLoop(scenario, config, external=mine)
        self.loop.agent_names = {i: f"agent_{i}" for i in mine}  # the environments' names
        self.rules = config.rules
        self.collision_penalty = collision_penalty
        self.arrival_bonus = arrival_bonus
        self.dist = goal_distances(self.loop.x, scenario.goals)
        self.arrived = self.dist < self.rules.arrive_tol
        if self.arrived[self.mine].all():  # the episode would be over before it began
            i = self.mine[0]
            who = self.loop.agent_names[i] if len(self.mine) == 1 else "each of your agents"
            raise ValueError(
                f"{who} starts within arrive_tol ({self.rules.arrive_tol:g} m) of its goal "
                f"({self.loop.agent_names[i]}: {self.dist[i]:.3g} m): a case must leave one "
                f"of your agents somewhere to go"
            )
        self.n_steps = steps_in(scenario.time_limit, scenario.ts)
        self.over = False  # the run ended for everyone: collision, success or solver failure
        self.reason: str | None = None

    def obs(self, i: int) -> np.ndarray:
        return observation(self.loop.x, self.scenario.goals, self.loop.vis[i], i)

    def step(self, controls: dict[int, np.ndarray]) -> tuple[dict[int, float], np.ndarray]:
        """Advance; returns each of my agents' reward and who is in a collision ``(N,)``."""
        stop = self.loop.step(controls)
        x = self.loop.x
        dist = goal_distances(x, self.scenario.goals)
        o = overlaps(x, self.loop.radii, self.scenario.world)
        tol = self.rules.collision_tol
        hit = (o["pairs"] > tol).any(1) | (o["boundary"] > tol)
        if o["obstacles"].size:
            hit = hit | (o["obstacles"] > tol).any(1)
        newly = (dist < self.rules.arrive_tol) & ~self.arrived
        self.arrived = self.arrived | newly
        rewards = {}
        for i in self.mine:
            r = float(self.dist[i] - dist[i])
            r -= self.collision_penalty * float(hit[i])
            r += self.arrival_bonus * float(newly[i])
            rewards[i] = r
        self.dist = dist
        # a collision ends the episode even where the closed loop runs on through contacts
        self.reason = stop or ("collision" if hit.any() else None)
        self.over = self.reason is not None
        return rewards, hit

    @property
    def finished(self) -> bool:
        """Nothing more will happen: the run ended, or the time limit is reached. (Your agent's
        own arrival does not end the run: the others plan on, so a frame rendered then still
        shows their latest plans and no outcome.)"""
        return self.over or self.loop.k >= self.n_steps

    def recording(self):
        """The :class:`~ipgsim.sim.Episode` so far. Its ``info`` has ``in_progress`` (the run
        has not ended: no collision, success or failure yet and its time limit ahead; its
        outcome then reads ``unfinished``) and the reset's seed, if one was given that the
        files' int64 seed column holds, so that its files record it as ``ipgsim run``'s do."""
        ep = self.loop.episode()
        ep.info["in_progress"] = not self.finished
        if self.seed is not None and 0 <= int(self.seed) <= MAX_SEED:
            ep.info["seed"] = int(self.seed)
        return ep

    def info(self, i: int, hit: np.ndarray | None) -> dict[str, Any]:
        return {
            "scenario": self.scenario.name,
            "time_s": round(self.loop.k * self.scenario.ts, 10),
            "distance_to_goal_m": float(self.dist[i]),
            "collision": bool(hit is not None and hit[i]),  # this agent is in one
            "arrived": bool(self.arrived[i]),
            # the key Stable-Baselines3 logs: this agent arrived (whatever the run's rule)
            "is_success": bool(self.arrived[i]),
            # why the run ended: collision, success, failure, time_limit (None: it runs on)
            "stop": self.reason or ("time_limit" if self.loop.k >= self.n_steps else None),
        }


class NavEnv(gymnasium.Env):
    """One agent of a scenario driven by your policy; see the module docstring.

    Args:
        scenario: a built-in name, a YAML file, a Scenario, or ``rng -> Scenario``.
        agent: the index of your agent.
        config: closed-loop settings of the other agents (planner settings, outcome rules).
        collision_penalty: subtracted from the reward at a collision.
        arrival_bonus: added to the reward at arrival.
        render_mode: ``None`` or ``"rgb_array"``: the paper-style figure of the current step,
            with the latest plan of every planning agent and its predictions of the others
            (yours included; your agent plans nothing, so it has none).
        render_size: the short side of a rendered frame in pixels (64 to 4096), the view
            zoomed to where the agents go.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: ScenarioSource = "narrow_way",
        agent: int = 0,
        config: SimConfig | None = None,
        collision_penalty: float = 10.0,
        arrival_bonus: float = 10.0,
        render_mode: str | None = None,
        render_size: int = RENDER_SIZE,
    ) -> None:
        first = _settings(self, scenario, config, collision_penalty, arrival_bonus, render_mode)
        self.render_size = _render_size(render_size)
        self.agent = _index(agent, first.n_agents, "agent")
        self.n_agents = first.n_agents
        self.observation_space = _observation_space(first.n_agents)
        self.action_space = _action_space(first, agent)
        self._scenario = first
        self._ep: _Episode | None = None
        self._done = False

    @property
    def scenario(self) -> Scenario:
        """The case being run: the world (obstacles, boundary) and every agent's parameters
        and goal, which the observation leaves out; after a reset as it is run (its time
        limit ``config.max_time`` where that is set), before the first reset the first case
        as given, from which the spaces were made."""
        return self._scenario if self._ep is None else self._ep.scenario

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        sc = _resolve(self.source, self.np_random) if callable(self.source) else self._scenario
        _check_case(sc, self.n_agents, {self.agent: self.action_space}, self._scenario.ts)
        self._scenario = sc
        self._done = False
        self._ep = _Episode(
            sc, self.config, [self.agent], self.collision_penalty, self.arrival_bonus, seed
        )
        return self._ep.obs(self.agent), self._info()

    def step(self, action: Sequence[float]) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ep is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over; call reset()")
        ep, i = self._ep, self.agent
        rewards, hit = ep.step({i: action})
        terminated = bool(ep.over or ep.arrived[i])
        truncated = (not terminated) and ep.loop.k >= ep.n_steps
        self._done = terminated or truncated
        return ep.obs(i), rewards[i], terminated, bool(truncated), self._info(hit)

    def _info(self, hit: np.ndarray | None = None) -> dict[str, Any]:
        return self._ep.info(self.agent, hit)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._ep is None:
            return None
        return _frame(self._ep.recording(), self.render_size)

    def episode(self):
        """The :class:`~ipgsim.sim.Episode` recorded so far (plans, predictions, outcome),
        for the figures, animations and trajectory files of :mod:`ipgsim.viz` and
        :mod:`ipgsim.storage.run_folder`."""
        if self._ep is None:
            raise RuntimeError("call reset() first")
        return self._ep.recording()


class ParallelNavEnv(ParallelEnv):
    """Several agents of a scenario driven by your policies; see the module docstring.

    Args:
        scenario: a built-in name, a YAML file, a Scenario, or ``rng -> Scenario``.
        controlled: indices of your agents (default: all); the others plan with their method.
        config: as in :class:`NavEnv`.
        collision_penalty: as in :class:`NavEnv`.
        arrival_bonus: as in :class:`NavEnv`.
        render_mode: as in :class:`NavEnv`.
        render_size: as in :class:`NavEnv`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "name": "ipgsim_nav_v0"}

    def __init__(
        self,
        scenario: ScenarioSource = "narrow_way",
        controlled: Sequence[int] | None = None,
        config: SimConfig | None = None,
        collision_penalty: float = 10.0,
        arrival_bonus: float = 10.0,
        render_mode: str | None = None,
        render_size: int = RENDER_SIZE,
    ) -> None:
        first = _settings(self, scenario, config, collision_penalty, arrival_bonus, render_mode)
        self.render_size = _render_size(render_size)
        n = first.n_agents
        if controlled is None:
            mine = list(range(n))
        elif isinstance(controlled, str | bytes) or not isinstance(controlled, Iterable):
            raise TypeError(
                f"controlled must be a list of agent indices (e.g. [{n - 1}]), not {controlled!r}"
            )
        else:
            mine = sorted({_index(i, n, "controlled") for i in controlled})
        if not mine:
            raise ValueError("controlled must name at least one agent")
        self.n_agents = n
        self._index = {f"agent_{i}": i for i in mine}
        self.possible_agents = list(self._index)
        self.agents: list[str] = []
        self._first = first
        self._ep: _Episode | None = None
        self._rng = np.random.default_rng()
        # one object per agent, as PettingZoo expects of repeated calls
        self._obs_spaces = {a: _observation_space(n) for a in self.possible_agents}
        self._act_spaces = {a: _action_space(first, i) for a, i in self._index.items()}

    def _known(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(
                f"no agent named {agent!r}; yours are {', '.join(self.possible_agents)}"
            )
        return agent

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[self._known(agent)]

    @property
    def scenario(self) -> Scenario:
        """The case being run (see :attr:`NavEnv.scenario`)."""
        return self._first if self._ep is None else self._ep.scenario

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        sc = _resolve(self.source, self._rng) if callable(self.source) else self._first
        spaces_ = {i: self._act_spaces[a] for a, i in self._index.items()}
        _check_case(sc, self.n_agents, spaces_, self._first.ts)
        self._ep = _Episode(
            sc,
            self.config,
            list(self._index.values()),
            self.collision_penalty,
            self.arrival_bonus,
            seed,
        )
        # an agent of yours that starts on its goal has arrived: it is finished from the start
        self.agents = [a for a in self.possible_agents if not self._ep.arrived[self._index[a]]]
        obs = {a: self._ep.obs(self._index[a]) for a in self.agents}
        return obs, {a: self._info(a) for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if self._ep is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:  # the episode is over: nothing moves any more
            return {}, {}, {}, {}, {}
        ep = self._ep
        unknown = sorted(str(a) for a in actions if a not in self._index)
        if unknown:
            raise ValueError(
                f"no agent named {', '.join(unknown)}; yours are {', '.join(self.possible_agents)}"
            )
        controls = {}
        for name, i in self._index.items():
            if name in self.agents:
                if name not in actions:
                    raise ValueError(f"no action for {name}")
                controls[i] = actions[name]
            else:  # arrived: brake to a stop where it is
                p = ep.scenario.params[i]
                controls[i] = np.array([brake_accel(ep.loop.x[i, 3], p, ep.scenario.ts), 0.0])
        rewards, hit = ep.step(controls)
        over = ep.loop.k >= ep.n_steps
        live = self.agents
        obs = {a: ep.obs(self._index[a]) for a in live}
        rew = {a: rewards[self._index[a]] for a in live}
        term = {a: bool(ep.over or ep.arrived[self._index[a]]) for a in live}
        trunc = {a: bool(over and not term[a]) for a in live}
        infos = {a: self._info(a, hit) for a in live}
        self.agents = [a for a in live if not (term[a] or trunc[a])]
        return obs, rew, term, trunc, infos

    def _info(self, agent: str, hit: np.ndarray | None = None) -> dict[str, Any]:
        return self._ep.info(self._index[agent], hit)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._ep is None:
            return None
        return _frame(self._ep.recording(), self.render_size)

    def episode(self):
        """The :class:`~ipgsim.sim.Episode` recorded so far."""
        if self._ep is None:
            raise RuntimeError("call reset() first")
        return self._ep.recording()

    def close(self) -> None:
        self._ep = None
        self.agents = []


def _register() -> None:
    """``gymnasium.make("ipgsim/Nav-v0", scenario=..., agent=...)``."""
    if "ipgsim/Nav-v0" not in gymnasium.registry:
        gymnasium.register(id="ipgsim/Nav-v0", entry_point="ipgsim.env:NavEnv")


_register()
