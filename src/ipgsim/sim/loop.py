"""The closed loop (the paper's Algorithm 1), written once for every method.

Each step: every agent observes (:mod:`ipgsim.core.perception`), every planner plans from the same
joint state (all egos of one method in one batched solve), controls are clipped to their
bounds, the state advances with the unicycle step, and everything is recorded in an
:class:`Episode`. The run stops at success, at a collision, or at ``max_time``.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import numpy as np

from ipgsim.core.dynamics import unicycle_step
from ipgsim.core.perception import visibility
from ipgsim.core.world import plain
from ipgsim.planning.planners import Memory, PlannerConfig, StepContext, brake_accel, make_planners
from ipgsim.scenarios.model import Scenario
from ipgsim.scenarios.schema import check_scenario
from ipgsim.sim.outcome import (
    Outcome,
    OutcomeRules,
    check_time_limit,
    collision_at,
    is_success,
    outcome,
    steps_in,
)

log = logging.getLogger(__name__)
_step = jax.jit(unicycle_step)


@dataclass(frozen=True)
class SimConfig:
    """Closed-loop settings.

    Attributes:
        planner: settings shared by the planners.
        rules: success / collision thresholds.
        max_time: run at most this long (s); default the scenario's time limit. A longer run
            lets :meth:`Episode.outcome` answer for several time limits.
        stop_on_collision: end the run at the first collision.
        record_plans: keep every step's plans and predictions (the largest arrays).
        max_consecutive_faults: a run whose planner gives a non-finite control or plan for
            this many consecutive steps of one agent ends with outcome ``solver_failure``.
    """

    planner: PlannerConfig = field(default_factory=PlannerConfig)
    rules: OutcomeRules = field(default_factory=OutcomeRules)
    max_time: float | None = None
    stop_on_collision: bool = True
    record_plans: bool = True
    max_consecutive_faults: int = 10

    def __post_init__(self) -> None:
        # wrong types fail here, in one line, not steps later inside the loop
        for name, cls, hint in (
            ("planner", PlannerConfig, "; the method is the scenario's (Scenario.with_method)"),
            ("rules", OutcomeRules, ""),
        ):
            v = getattr(self, name)
            if not isinstance(v, cls):
                a = "an" if cls.__name__[0] in "AEIOU" else "a"
                raise TypeError(f"{name} must be {a} {cls.__name__}, not {type(v).__name__}{hint}")
        for name in ("stop_on_collision", "record_plans"):
            v = plain(getattr(self, name))
            if not (isinstance(v, bool | np.bool_) or (isinstance(v, int) and v in (0, 1))):
                raise TypeError(f"{name} must be True or False, not {v!r}")
            object.__setattr__(self, name, bool(v))
        if self.max_time is not None:
            t = plain(self.max_time)  # NumPy numbers are fine
            if isinstance(t, bool) or not isinstance(t, int | float):
                raise TypeError(f"max_time must be a number of seconds, not {self.max_time!r}")
            object.__setattr__(self, "max_time", check_time_limit(t, "max_time"))
        n = plain(self.max_consecutive_faults)
        if isinstance(n, bool | np.bool_) or not isinstance(n, int) or n < 1:
            raise ValueError(
                f"max_consecutive_faults must be a whole number >= 1, not "
                f"{self.max_consecutive_faults!r}"
            )
        object.__setattr__(self, "max_consecutive_faults", n)


@dataclass
class Episode:
    """Everything a closed-loop run recorded. ``K`` steps, ``N`` agents, horizon ``T``.

    Attributes:
        scenario: what was run.
        states: ``(K+1, N, 4)``; controls: ``(K, N, 2)`` (after clipping).
        plans: ``(K, N, T+1, 4)`` each agent's own plan at each step.
        predictions: ``(K, N, N, T+1, 4)``: ``[k, i, j]`` is agent i's prediction of agent j
            (NaN where it made none).
        visible: ``(K, N, N)`` who saw whom.
        iterations, converged, violation, cost, fallback, solve_ms: ``(K, N)`` planner stats.
        faults: ``(K, N)`` the planner's output was non-finite and was replaced by the
            agent's previous plan (shifted) or, lacking one, by braking.
        failure: why the run ended as ``solver_failure`` (None otherwise).
        wall_s: wall time of the run, seconds.
    """

    scenario: Scenario
    states: np.ndarray
    controls: np.ndarray
    plans: np.ndarray | None
    predictions: np.ndarray | None
    visible: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    violation: np.ndarray
    cost: np.ndarray
    fallback: np.ndarray
    solve_ms: np.ndarray
    rules: OutcomeRules
    faults: np.ndarray | None = None
    failure: str | None = None
    wall_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Steps taken ``K`` (each ``scenario.ts`` seconds)."""
        return len(self.controls)

    def planner_of(self, i: int) -> str:
        """What drove agent ``i``: its scenario planner, or ``"external"`` where a policy
        outside ipgsim did (:class:`ClosedLoop` with ``external``; ``info["external"]``)."""
        return "external" if i in self.info.get("external", ()) else self.scenario.planners[i]

    @property
    def times(self) -> np.ndarray:
        """Time (s) of each recorded state, ``(K+1,)``."""
        return np.arange(len(self.states)) * self.scenario.ts

    def outcome(self, time_limit: float | None = None) -> Outcome:
        """Outcome under ``time_limit`` (s; default the scenario's). A run that ended in a
        solver failure within the limit reports ``solver_failure`` and the reason. A limit
        longer than the recording is refused (``ValueError``) unless the run ended before it
        (success, collision, failure): what came after is unknown. With the default limit, a
        recording marked ``info["in_progress"]`` (an environment's episode taken before its
        run ended, see :mod:`ipgsim.env`) reports ``unfinished``, not a deadlock: its time
        limit has not been reached; any other recording reads as it stands (a run that
        :func:`run` stopped at a shorter ``SimConfig.max_time`` is a deadlock at its end)."""
        o = outcome(self.states, self.scenario, self.rules, time_limit)
        end = self.n_steps * self.scenario.ts
        if self.failure and o.status == "deadlock" and end <= o.time_limit + 1e-9:
            return replace(o, status="solver_failure", end_time=round(end, 10), reason=self.failure)
        short = o.status == "deadlock" and steps_in(o.time_limit, self.scenario.ts) > self.n_steps
        if short and time_limit is None and self.info.get("in_progress"):
            return replace(o, status="unfinished")
        if short and time_limit is not None:
            raise ValueError(
                f"the run was recorded for {end:g} s, not to the time limit {o.time_limit:g} s; "
                "run it with SimConfig(max_time=...) at least that long"
            )
        return o


def external_control(value: Any, who: str = "the agent") -> np.ndarray:
    """An outside control ``[accel m/s^2, yaw_rate rad/s]`` as a ``(2,)`` float array, or a
    ValueError naming ``who`` when it is not two finite numbers."""
    try:
        u = np.asarray(value)
    except (TypeError, ValueError):  # ragged
        u = None
    if u is None or u.shape != (2,):
        shape = "" if u is None else f", not an array of shape {u.shape}"
        raise ValueError(f"the control of {who} must be 2 numbers [accel, yaw_rate]{shape}")
    if u.dtype.kind == "O":  # numbers of mixed types; None would become NaN below
        with contextlib.suppress(TypeError, ValueError):
            u = u.astype(float)
    mixed = isinstance(value, list | tuple) and any(isinstance(x, bool | np.bool_) for x in value)
    if u.dtype.kind not in "iuf" or mixed:  # strings and booleans are not accelerations
        raise ValueError(f"the control of {who} must be 2 numbers, not {u.tolist()!r}")
    u = u.astype(float)
    if not np.isfinite(u).all():
        raise ValueError(f"the control of {who} must be finite numbers, not {u}")
    return u


@dataclass
class EpisodeState:
    """One episode's closed loop between two steps, and its records: what every engine (one
    episode, :class:`ClosedLoop`; many in lockstep, :mod:`ipgsim.sim.lockstep`) keeps per
    episode, and the rules of a step it applies the same way. An engine plans, calls
    :meth:`controls`, clips the controls to the input bounds, advances the dynamics, and
    calls :meth:`advance`.

    Attributes:
        x: the current joint state ``(N, 4)``; ``k``: steps taken; ``n_steps``: the steps of
            its time limit (``SimConfig.max_time``, default the scenario's).
        last_plan: each agent's last finite planned controls ``(N, T, 2)``, shifted a step
            each step; ``has_plan (N,)``: whether it has one. ``streak (N,)``: consecutive
            steps with a non-finite plan.
        states: the joint states so far (``k + 1``); ``rec``: one entry per step of each
            per-step record (``controls``, ``plans``, ``predictions``, ``visible``, ``faults``
            and :data:`STEP_STATS`).
        failure: why the run ended as a solver failure; ``stop``: why it ended
            (``"failure"``, ``"collision"``, ``"success"``) or None.
    """

    scenario: Scenario
    config: SimConfig
    x: np.ndarray
    n_steps: int
    last_plan: np.ndarray
    has_plan: np.ndarray
    streak: np.ndarray
    k: int = 0
    states: list = field(default_factory=list)
    rec: dict[str, list] = field(default_factory=dict)
    failure: str | None = None
    stop: str | None = None

    @classmethod
    def start(cls, scenario: Scenario, config: SimConfig) -> EpisodeState:
        """The state before the first step: at the scenario's starts, nothing recorded."""
        n, T = scenario.n_agents, scenario.horizon
        limit = scenario.time_limit if config.max_time is None else config.max_time
        x = scenario.starts.copy()
        return cls(
            scenario,
            config,
            x,
            steps_in(limit, scenario.ts),
            np.zeros((n, T, 2)),
            np.zeros(n, bool),
            np.zeros(n, int),
            states=[x],
            rec={
                k: []
                for k in ("controls", "plans", "predictions", "visible", "faults", *STEP_STATS)
            },
        )

    def controls(
        self,
        planners: Sequence[Any],
        outs: Sequence[Sequence[Any]],
        visible: np.ndarray,
        given: Mapping[int, np.ndarray] | None = None,
    ) -> np.ndarray:
        """This step's controls ``(N, 2)``, before clipping, from every planner's outputs
        (``outs[p]``, one per ego; faults replaced as :func:`gather_outputs` says) and the
        controls ``given`` for agents driven from outside (``(2,)`` each; the acceleration
        limited so that the speed stays within ``v_bounds``). Records the step's plans,
        predictions, statistics, faults and who saw whom (``visible (N, N)``)."""
        sc, ts = self.scenario, self.scenario.ts
        u, plans, preds, stats, fault = gather_outputs(
            planners, outs, self.x, self.last_plan, self.has_plan, sc
        )
        for i, ui in (given or {}).items():
            u[i] = ui
            v_lo, v_hi = sc.params[i].v_bounds
            v = self.x[i, 3]
            # an external agent has no speed constraint of its own: its acceleration may not
            # take it past v_bounds (nor push it further out, should it start there)
            u[i, 0] = np.clip(ui[0], min((v_lo - v) / ts, 0.0), max((v_hi - v) / ts, 0.0))
        self.streak = np.where(fault, self.streak + 1, 0)
        self.last_plan = np.concatenate([self.last_plan[:, 1:], self.last_plan[:, -1:]], axis=1)
        rec = self.rec
        rec["visible"].append(visible)
        rec["faults"].append(fault)
        if self.config.record_plans:
            rec["plans"].append(plans)
            rec["predictions"].append(preds)
        for name, row in zip(STEP_STATS, stats, strict=True):
            rec[name].append(row)
        return u

    def advance(self, u: np.ndarray, x: np.ndarray, radii: np.ndarray) -> str | None:
        """Take the step: the applied (clipped) controls ``u (N, 2)`` led to the state
        ``x (N, 4)``. Then the stopping rules, in this order: a planner's non-finite plan for
        ``max_consecutive_faults`` steps of one agent (``"failure"``), a collision (with
        ``stop_on_collision``; bodies of ``radii (N,)`` m), success. Returns :attr:`stop`."""
        sc, config = self.scenario, self.config
        self.x, self.k = x, self.k + 1
        self.states.append(x)
        self.rec["controls"].append(u)
        if (self.streak >= config.max_consecutive_faults).any():
            i = int(np.argmax(self.streak))
            self.failure = (
                f"agent {i} ({sc.planners[i]}): non-finite plan for "
                f"{int(self.streak[i])} consecutive steps"
            )
            log.warning("%s: %s", sc.name, self.failure)
            self.stop = "failure"
        elif config.stop_on_collision and collision_at(
            x, radii, sc.world, config.rules.collision_tol
        ):
            log.info("%s: collision at step %d", sc.name, self.k)
            self.stop = "collision"
        elif is_success(x[None], sc.goals, config.rules)[0]:
            log.info("%s: success at %.1f s", sc.name, self.k * sc.ts)
            self.stop = "success"
        return self.stop

    def episode(self, wall: float = 0.0) -> Episode:
        """The :class:`Episode` recorded so far."""
        return build_episode(self.scenario, self.states, self.rec, self.config, self.failure, wall)


class ClosedLoop:
    """One closed-loop run, a step at a time: what :func:`run` does, and what the
    environments of :mod:`ipgsim.env` drive.

    Agents listed in ``external`` get no planner: their controls ``(2,)`` come with each
    :meth:`step` (``[accel m/s^2, yaw_rate rad/s]``, clipped to their bounds like every
    other agent's, and the acceleration also so that the speed stays within ``v_bounds``,
    which the planners' constraints keep for their own agents and assume of everyone). The
    others plan as in :func:`run`, and see the external agents through perception like
    anyone else.

    Attributes:
        x: the current joint state ``(N, 4)``; ``k``: steps taken; ``vis``: who sees whom
            in the current state ``(N, N)`` (what the planners will see at the next step).
        stop: why the run ended (``"collision"``, ``"success"``, ``"failure"``) or None;
            a run that has ended takes no more steps.
        n_steps: the steps of its time limit (``SimConfig.max_time``, default the
            scenario's); a run that has taken them takes no more either.
        finished: it ended, or reached its time limit. :meth:`episode` taken before marks
            its recording ``info["in_progress"]`` (its outcome reads ``unfinished``).
    """

    def __init__(
        self, scenario: Scenario, config: SimConfig | None = None, external: Sequence[int] = ()
    ) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(
                f"a closed loop runs a Scenario, not {type(scenario).__name__}: "
                "ipgsim.scenarios.load_scenario(name or file) makes one"
            )
        if config is not None and not isinstance(config, SimConfig):
            raise TypeError(f"config must be a SimConfig, not {type(config).__name__}")
        check_scenario(scenario)
        self.scenario = scenario
        self.config = config = config or SimConfig()
        n = scenario.n_agents
        if isinstance(external, int | str | np.integer):
            raise TypeError(f"external must be a list of agent indices, not {external!r}")
        ext = list(external)
        if any(isinstance(i, bool) or not float(i).is_integer() or not 0 <= i < n for i in ext):
            raise ValueError(f"external agents must be indices in 0..{n - 1}, not {ext}")
        self.external = tuple(sorted({int(i) for i in ext}))
        self.planners = make_planners(scenario, config.planner, exclude=self.external)
        self.memories: list[Memory] = [p.init_memory() for p in self.planners]
        self.radii = np.array([a.radius for a in scenario.params])
        self.u_lo = np.array([a.u_min for a in scenario.params])
        self.u_hi = np.array([a.u_max for a in scenario.params])
        self.wa = scenario.world.arrays()
        self.state = EpisodeState.start(scenario, config)
        self.vis = self._visibility(self.state.x)
        self.agent_names: dict[int, str] = {}  # for messages; default "agent i"
        self.n_steps = self.state.n_steps

    @property
    def x(self) -> np.ndarray:
        """The current joint state ``(N, 4)``."""
        return self.state.x

    @property
    def k(self) -> int:
        """Steps taken."""
        return self.state.k

    @property
    def stop(self) -> str | None:
        """Why the run ended (``"collision"``, ``"success"``, ``"failure"``), or None."""
        return self.state.stop

    @property
    def failure(self) -> str | None:
        """Why the run ended as a solver failure, or None."""
        return self.state.failure

    def step(self, external_u: Mapping[int, Sequence[float]] | None = None) -> str | None:
        """Advance one step of ``scenario.ts`` seconds; returns :attr:`stop`."""
        ts = self.scenario.ts
        if self.stop is not None:
            raise RuntimeError(f"the run has ended ({self.stop}) and takes no more steps")
        if self.k >= self.n_steps:
            raise RuntimeError(
                f"the run has reached its time limit ({self.n_steps * self.scenario.ts:g} s) "
                "and takes no more steps; SimConfig(max_time=...) runs it longer"
            )
        given = self._external_controls(external_u or {})  # checked before anything moves
        x, vis = self.x, self.vis
        ctx = StepContext(self.k, x, vis)
        outs = []
        for pi, planner in enumerate(self.planners):
            out, self.memories[pi] = planner.plan(ctx, self.memories[pi])
            outs.append(out)
        u = self.state.controls(self.planners, outs, vis, given)
        u = np.clip(u, self.u_lo, self.u_hi)
        x = np.asarray(_step(x, u, ts))
        self.vis = self._visibility(x)
        return self.state.advance(u, x, self.radii)

    def _visibility(self, x: np.ndarray) -> np.ndarray:
        # numpy arrays go straight into the jitted calls: that transfer is ~6 us, while
        # jnp.asarray first is an eager conversion of ~25 us each
        return np.asarray(visibility(x, self.radii, self.wa, self.scenario.perception))

    def _name(self, i: int) -> str:
        """How messages name agent ``i`` (``agent_names``: the caller's names, e.g. an
        environment's ``agent_0``)."""
        return self.agent_names.get(i, f"agent {i}")

    def _external_controls(self, given: Mapping[int, Sequence[float]]) -> dict[int, np.ndarray]:
        """The controls of the external agents as ``(2,)`` arrays, or a ValueError."""
        extra = sorted(set(given) - set(self.external))
        if extra:
            raise ValueError(f"agent(s) {extra} are not controlled from outside")
        missing = [i for i in self.external if i not in given]
        if missing:
            raise ValueError(f"no control given for external agent(s) {missing}")
        return {i: external_control(given[i], self._name(i)) for i in self.external}

    @property
    def finished(self) -> bool:
        return self.stop is not None or self.k >= self.n_steps

    def episode(self, wall: float = 0.0) -> Episode:
        """The :class:`Episode` recorded so far (marked ``info["in_progress"]`` while the run
        goes on)."""
        ep = self.state.episode(wall)
        if self.external:
            ep.info["external"] = list(self.external)
        if not self.finished:
            ep.info["in_progress"] = True
        return ep


def run(scenario: Scenario, config: SimConfig | None = None) -> Episode:
    """Simulate ``scenario`` in closed loop and record the episode."""
    loop = ClosedLoop(scenario, config)
    t_start = time.perf_counter()
    for _ in range(loop.n_steps):
        if loop.step() is not None:
            break
    return loop.episode(time.perf_counter() - t_start)


def build_episode(
    scenario: Scenario,
    states: list | np.ndarray,
    rec: dict[str, list],
    config: SimConfig,
    failure: str | None,
    wall: float,
) -> Episode:
    """An :class:`Episode` from the closed loop's records: ``states`` ``K+1`` joint states,
    ``rec[name]`` one entry per step for every per-step array (empty lists give ``(0, ...)``)."""
    n, T = scenario.n_agents, scenario.horizon

    def arr(name, dtype=float, shape=(n,)):
        v = rec[name]
        return np.asarray(v, dtype) if v else np.zeros((0, *shape), dtype)

    return Episode(
        scenario=scenario,
        states=np.asarray(states),
        controls=arr("controls", shape=(n, 2)),
        plans=arr("plans", shape=(n, T + 1, 4)) if config.record_plans else None,
        predictions=arr("predictions", shape=(n, n, T + 1, 4)) if config.record_plans else None,
        visible=arr("visible", bool, (n, n)),
        iterations=arr("iterations", np.int32),
        converged=arr("converged", bool),
        violation=arr("violation"),
        cost=arr("cost"),
        fallback=arr("fallback", bool),
        solve_ms=arr("solve_ms"),
        rules=config.rules,
        faults=arr("faults", bool),
        failure=failure,
        wall_s=wall,
    )


RECORDS = ("controls", "plans", "predictions", "visible", "faults")
STEP_STATS = ("iterations", "converged", "violation", "cost", "fallback", "solve_ms")


def gather_outputs(
    planners: Sequence[Any],
    outs: Sequence[Sequence[Any]],
    x: np.ndarray,
    last_plan: np.ndarray,
    has_plan: np.ndarray,
    scenario: Scenario,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One step's plans of every planner (``outs[p]``: planner p's outputs, one per ego):
    the controls to apply ``(N, 2)``, plans ``(N, T+1, 4)`` and predictions ``(N, N, T+1, 4)``
    to record, solver statistics ``(len(STEP_STATS), N)`` and faults ``(N,)``.

    A non-finite output never reaches the simulated state: the agent applies its previous
    plan (``last_plan (N, T, 2)``, already shifted) or, with none (``has_plan (N,)``), brakes
    at its limit. ``last_plan`` and ``has_plan`` are updated in place with the finite plans.
    """
    n, T, ts = scenario.n_agents, scenario.horizon, scenario.ts
    u = np.zeros((n, 2))
    plans = np.full((n, T + 1, 4), np.nan)
    preds = np.full((n, n, T + 1, 4), np.nan)
    stats = np.zeros((len(STEP_STATS), n))
    fault = np.zeros(n, bool)
    for planner, po in zip(planners, outs, strict=True):
        for ego, o in zip(planner.egos, po, strict=True):
            stats[:, ego] = (o.iterations, o.converged, o.violation, o.cost, o.fallback, o.solve_ms)
            finite = (
                np.isfinite(o.u).all()
                and np.isfinite(o.plan).all()
                and np.isfinite(o.controls).all()
            )
            if finite:
                u[ego] = o.u
                plans[ego] = o.plan
                preds[ego] = o.predictions.transpose(1, 0, 2)
                last_plan[ego], has_plan[ego] = o.controls, True
            else:
                fault[ego] = True
                u[ego] = (
                    last_plan[ego, 0]
                    if has_plan[ego]
                    else (brake_accel(x[ego, 3], scenario.params[ego], ts), 0.0)
                )
    return u, plans, preds, stats, fault
