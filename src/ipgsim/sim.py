"""The closed loop (the paper's Algorithm 1), written once for every method.

Each step: every agent observes (:mod:`ipgsim.perception`), every planner plans from the same
joint state (all egos of one method in one batched solve), controls are clipped to their
bounds, the state advances with the unicycle step, and everything is recorded in an
:class:`Episode`. The run stops at success, at a collision, or at ``max_time``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import numpy as np

from ipgsim.dynamics import unicycle_step
from ipgsim.metrics import Outcome, OutcomeRules, collision_at, is_success, outcome
from ipgsim.perception import visibility
from ipgsim.planners import Memory, PlannerConfig, StepContext, brake_accel, make_planners
from ipgsim.scenarios import Scenario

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
        return len(self.controls)

    @property
    def times(self) -> np.ndarray:
        """Time (s) of each recorded state, ``(K+1,)``."""
        return np.arange(len(self.states)) * self.scenario.ts

    def outcome(self, time_limit: float | None = None) -> Outcome:
        """Outcome under ``time_limit`` (s; default the scenario's). A run that ended in a
        solver failure within the limit reports ``solver_failure`` and the reason."""
        o = outcome(self.states, self.scenario, self.rules, time_limit)
        end = self.n_steps * self.scenario.ts
        if self.failure and o.status == "deadlock" and end <= o.time_limit + 1e-9:
            return replace(o, status="solver_failure", end_time=round(end, 10), reason=self.failure)
        return o


def run(scenario: Scenario, config: SimConfig | None = None) -> Episode:
    """Simulate ``scenario`` in closed loop and record the episode."""
    config = config or SimConfig()
    n, T, ts = scenario.n_agents, scenario.horizon, scenario.ts
    max_time = scenario.time_limit if config.max_time is None else config.max_time
    n_steps = int(round(max_time / ts))
    planners = make_planners(scenario, config.planner)
    memories: list[Memory] = [p.init_memory() for p in planners]
    radii = np.array([a.radius for a in scenario.params])
    goals = scenario.goals
    u_lo = np.array([a.u_min for a in scenario.params])
    u_hi = np.array([a.u_max for a in scenario.params])
    wa = scenario.world.arrays()

    x = scenario.starts.copy()
    states = [x]
    last_plan = np.zeros((n, T, 2))  # each agent's last good planned controls, shifted
    has_plan = np.zeros(n, bool)
    streak = np.zeros(n, int)
    failure = None
    names = STEP_STATS
    rec: dict[str, list] = {
        k: [] for k in ("controls", "plans", "predictions", "visible", "faults", *names)
    }
    t_start = time.perf_counter()
    for k in range(n_steps):
        # numpy arrays go straight into the jitted calls: that transfer is ~6 us, while
        # jnp.asarray first is an eager conversion of ~25 us each
        vis = np.asarray(visibility(x, radii, wa, scenario.perception))
        ctx = StepContext(k, x, vis)
        outs = []
        for pi, planner in enumerate(planners):
            out, memories[pi] = planner.plan(ctx, memories[pi])
            outs.append(out)
        u, plans, preds, stats, fault = gather_outputs(
            planners, outs, x, last_plan, has_plan, scenario
        )
        streak = np.where(fault, streak + 1, 0)
        last_plan = np.concatenate([last_plan[:, 1:], last_plan[:, -1:]], axis=1)
        u = np.clip(u, u_lo, u_hi)
        x = np.asarray(_step(x, u, ts))
        states.append(x)
        rec["controls"].append(u)
        rec["visible"].append(vis)
        rec["faults"].append(fault)
        if config.record_plans:
            rec["plans"].append(plans)
            rec["predictions"].append(preds)
        for name, row in zip(names, stats, strict=True):
            rec[name].append(row)
        if (streak >= config.max_consecutive_faults).any():
            i = int(np.argmax(streak))
            failure = (
                f"agent {i} ({scenario.planners[i]}): non-finite plan for "
                f"{int(streak[i])} consecutive steps"
            )
            log.warning("%s: %s", scenario.name, failure)
            break
        if config.stop_on_collision and collision_at(
            x, radii, scenario.world, config.rules.collision_tol
        ):
            log.info("%s: collision at step %d", scenario.name, k + 1)
            break
        if is_success(x[None], goals, config.rules)[0]:
            log.info("%s: success at %.1f s", scenario.name, (k + 1) * ts)
            break
    wall = time.perf_counter() - t_start

    return build_episode(scenario, states, rec, config, failure, wall)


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


STEP_STATS = ("iterations", "converged", "violation", "cost", "fallback", "solve_ms")


def gather_outputs(planners, outs, x, last_plan, has_plan, scenario: Scenario):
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
