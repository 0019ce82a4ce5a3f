"""Batching across episodes: a closed loop that steps ``B`` episodes in lockstep.

:func:`run_lockstep` runs episodes of one shape (same number of agents, horizon, planners per
agent, obstacle counts and perception settings; e.g. the cases of one sampled family) step by
step together. At each step the game rows (IPG: one per ego; centralized: one per episode) of
*all* episodes are stacked into one batched solve (:func:`ipgsim.planning.planners.solve_rows`, the
same compiled pieces :class:`ipgsim.planning.planners.GamePlanner` uses, ``vmap`` or ``map`` as
``PlannerConfig.row_solves`` resolves), so ``B`` episodes
cost one call of ``B`` times the rows instead of ``B`` calls. The single-agent baselines
(``vanilla``, ``brake``, ``ignore``) step in lockstep too but plan episode by episode.

The closed loop is :func:`ipgsim.sim.run`'s, step for step: same perception, planning, fault
handling, clipping, dynamics and stopping rules, and each episode's rows are computed by the
same row-wise functions, so every episode comes out as it does from ``sim.run`` up to
floating-point rounding: XLA compiles a different kernel for each batch size, and the states
differ in the last bits, which the closed loop can amplify a little (measured: up to 1.7e-8 m
within 2 s of IPG narrow way; the test suite checks 1e-6 m and equal outcomes). Crowds
amplify faster, since their solves stop unconverged at the iteration cap: two jittered
7-agent circle swaps agreed to 1e-9 m over 3 steps and differed by up to 1.6e-2 m at the
4th. So a dataset records its engine, and equal seeds give identical shards for equal
engines.

An episode that has ended stays in the batch as a copy of a running one (its rows are not
used), so the batch shape, and with it the compiled solver, never changes.

When does it pay? ``vmap`` runs an adaptive ``while_loop`` until its slowest row is done, and
a rescue (up to four extra solves of 100 iterations for colliding or stalled plans) of one
row is paid by every row of the batch. In the closed loop the 30-iteration budget is nearly
always used in full (the terminal goal constraint is infeasible until the goal is in reach),
so rows do finish together; but on CPU the rows are compute-bound: a batched solve costs as
much per row as separate solves, and the shared rescues make lockstep *slower* than the
loop (``batch_vs_loop`` of ``benchmarks/scale.py``). Batching is for accelerators, where the
rows run in parallel (``benchmarks/gpu.py``). Rule used by ``ipgsim generate --engine auto``:
:func:`choose_engine`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ipgsim.core.dynamics import unicycle_step
from ipgsim.core.perception import visibility
from ipgsim.planning.planners import (
    Externals,
    GamePlanner,
    Memory,
    PlanOutput,
    StepContext,
    follow_slots,
    gather_slots,
    make_planners,
    solve_rows,
)
from ipgsim.scenarios.model import Scenario
from ipgsim.scenarios.schema import check_scenario
from ipgsim.sim.loop import STEP_STATS, Episode, SimConfig, build_episode, gather_outputs
from ipgsim.sim.outcome import collision_at, is_success, steps_in

# ``--engine auto``: lockstep only on an accelerator, for shards of at least this many
# episodes. On CPU a batched solve costs as much per row as separate solves (the rows are
# compute-bound; measured in ``benchmarks/scale.py``) and a rescue of one row is paid by
# every row, so the plain loop wins there.
AUTO_MIN_EPISODES = 4


def choose_engine(batch: int, backend: str | None = None) -> str:
    """``lockstep`` when JAX runs on an accelerator (``backend``: default JAX's) and a shard
    holds at least :data:`AUTO_MIN_EPISODES` episodes, else ``loop``."""
    if backend is None:
        backend = jax.default_backend()
    return "lockstep" if backend != "cpu" and batch >= AUTO_MIN_EPISODES else "loop"


def _take(tree, idx: np.ndarray):
    return jax.tree.map(lambda a: a[idx] if a is not None else None, tree)


def _concat(trees):
    return jax.tree.map(lambda *xs: jnp.concatenate(xs), *trees)


def _shape_key(sc: Scenario) -> tuple:
    w = sc.world.arrays()
    return (
        sc.n_agents,
        sc.horizon,
        sc.ts,
        sc.planners,
        sc.perception,
        tuple(np.shape(a) for a in jax.tree.leaves(w)),
    )


class _GameGroup:
    """The planners of one game method, one per episode, as one stacked batch of rows."""

    def __init__(self, planners: Sequence[GamePlanner]):
        self.planners = list(planners)
        p0 = self.planners[0]
        self.r = p0.n_solves
        self.config = p0.config
        self.full = _concat([p.full for p in self.planners])
        self.pair_d = jnp.concatenate([p.pair_d for p in self.planners])
        self.pair_w = jnp.concatenate([p.pair_w for p in self.planners])
        mems = [p.init_memory() for p in self.planners]
        self.memory = _concat([m._replace(slots=None) for m in mems])._replace(
            slots=np.concatenate([m.slots for m in mems])
        )

    def plan(self, ctxs: list[StepContext | None], live: list[int]) -> dict[int, list[PlanOutput]]:
        """Plan every live episode ``e`` (``ctxs[e]``); rows of ended episodes are copies."""
        B, r = len(self.planners), self.r
        p0 = self.planners[0]
        S = p0.n_slots
        T = p0.scenario.horizon
        slots = np.zeros((B * r, S), int)
        active = np.zeros((B * r, S))
        x0 = np.zeros((B * r, 4 * S))
        stalled = np.zeros(B * r, bool)
        ego_slot = np.zeros(B * r, int)
        src = np.arange(B * r)
        P = p0.n_external
        ext = Externals(
            np.zeros((B * r, P), int), np.zeros((B * r, T + 1, P, 4)), np.zeros((B * r, P))
        )
        for e in range(B):
            rows = slice(e * r, (e + 1) * r)
            if ctxs[e] is None:
                k = live[0]
                src[rows] = np.arange(k * r, (k + 1) * r)
                continue
            p, ctx = self.planners[e], ctxs[e]
            sl = p.game_slots(ctx)
            slots[rows] = sl
            active[rows] = p.active_in_game(ctx, sl)
            for part, val in zip(ext, p.externals(ctx, sl), strict=True):
                part[rows] = val
            x0[rows] = ctx.states[sl].reshape(r, 4 * S)
            slow = p.slow_agents(ctx)
            stalled[rows] = p.rows_stalled(slow)
            ego_slot[rows] = p.detour_slots(sl, slow)
        full, pair_d, pair_w, memory = self.full, self.pair_d, self.pair_w, self.memory
        if len(live) < B:  # ended episodes: copies of a running one's rows
            slots, active, x0, stalled, ego_slot = (
                a[src] for a in (slots, active, x0, stalled, ego_slot)
            )
            ext = Externals(*(a[src] for a in ext))
            full, pair_d, pair_w = _take(full, src), pair_d[src], pair_w[src]
            memory = _take(memory._replace(slots=None), src)._replace(slots=memory.slots[src])
        memory = follow_slots(memory, slots, ext.idx)
        params = gather_slots(full, pair_d, pair_w, slots, *ext)
        params = params._replace(active=jnp.asarray(active, float))
        t0 = time.perf_counter()
        sol, viol, _ = solve_rows(
            params, jnp.asarray(x0), memory, self.config, stalled, ego_slot, episode_rows=r
        )
        X = np.asarray(sol.X).reshape(B * r, T + 1, S, 4)
        U = np.asarray(sol.U).reshape(B * r, T, S, 2)
        ms = (time.perf_counter() - t0) * 1e3
        its, conv, cost = (np.asarray(a) for a in (sol.iterations, sol.converged, sol.cost))
        self.memory = memory._replace(
            U=sol.U,
            duals=sol.duals,
            reg=sol.reg,
            started=jnp.ones_like(memory.started),
            dual_ok=jnp.ones_like(memory.started),
        )
        stats = (its, conv, viol, cost)
        return {
            e: self.planners[e].outputs(X, U, slots, active, stats, ms, first_row=e * r, ext=ext)
            for e in live
        }


class _SingleGroup:
    """Planners that plan episode by episode (the single-agent baselines)."""

    def __init__(self, planners):
        self.planners = list(planners)
        self.memories: list[Memory] = [p.init_memory() for p in self.planners]

    def plan(self, ctxs, live):
        out = {}
        for e in live:
            out[e], self.memories[e] = self.planners[e].plan(ctxs[e], self.memories[e])
        return out


@dataclass
class _Run:
    """One episode's closed-loop state and records (as in :func:`ipgsim.sim.run`)."""

    scenario: Scenario
    x: np.ndarray
    last_plan: np.ndarray
    has_plan: np.ndarray
    streak: np.ndarray
    states: list = field(default_factory=list)
    rec: dict = field(default_factory=dict)
    failure: str | None = None
    done: bool = False
    wall: float = 0.0


_NAMES = STEP_STATS


def run_lockstep(scenarios: Sequence[Scenario], config: SimConfig | None = None) -> list[Episode]:
    """Simulate every scenario in closed loop, all stepped together; returns their episodes
    in order. The scenarios must share their shape (agents, horizon, planners, obstacle
    counts, perception); :func:`ipgsim.sim.run` gives the same episodes one at a time."""
    config = config or SimConfig()
    scenarios = list(scenarios)
    if not scenarios:
        return []
    keys = {_shape_key(sc) for sc in scenarios}
    if len(keys) > 1:
        raise ValueError(
            "run_lockstep needs scenarios of one shape (agents, horizon, "
            "planners, obstacles, perception)"
        )
    for sc in scenarios:
        check_scenario(sc)
    B = len(scenarios)
    sc0 = scenarios[0]
    n, T, ts = sc0.n_agents, sc0.horizon, sc0.ts
    per_ep = [make_planners(sc, config.planner) for sc in scenarios]
    groups = []
    for j in range(len(per_ep[0])):
        ps = [pl[j] for pl in per_ep]
        groups.append(_GameGroup(ps) if isinstance(ps[0], GamePlanner) else _SingleGroup(ps))
    radii = np.stack([[a.radius for a in sc.params] for sc in scenarios])
    goals = [sc.goals for sc in scenarios]
    u_lo = np.stack([[a.u_min for a in sc.params] for sc in scenarios])
    u_hi = np.stack([[a.u_max for a in sc.params] for sc in scenarios])
    wa = _concat(
        [jax.tree.map(lambda a: jnp.asarray(a)[None], sc.world.arrays()) for sc in scenarios]
    )
    vis_fn = _batched_visibility(sc0.perception)
    runs = []
    for sc in scenarios:
        r = _Run(sc, sc.starts.copy(), np.zeros((n, T, 2)), np.zeros(n, bool), np.zeros(n, int))
        r.states.append(r.x)
        r.rec = {k: [] for k in ("controls", "plans", "predictions", "visible", "faults", *_NAMES)}
        runs.append(r)
    n_steps = [
        steps_in(sc.time_limit if config.max_time is None else config.max_time, ts)
        for sc in scenarios
    ]
    t_start = time.perf_counter()
    k = 0
    while True:
        live = [e for e in range(B) if not runs[e].done and k < n_steps[e]]
        for e in range(B):
            if not runs[e].done and k >= n_steps[e]:
                runs[e].done = True
                runs[e].wall = time.perf_counter() - t_start
        if not live:
            break
        xs = np.stack([r.x for r in runs])
        vis_all = np.asarray(vis_fn(jnp.asarray(xs), jnp.asarray(radii), wa))
        ctxs: list[StepContext | None] = [None] * B
        for e in live:
            ctxs[e] = StepContext(k, runs[e].x, vis_all[e])
        outs = [g.plan(ctxs, live) for g in groups]
        u_all = np.zeros((B, n, 2))
        for e in live:
            u_all[e] = _apply(
                runs[e],
                [g.planners[e] for g in groups],
                [o[e] for o in outs],
                vis_all[e],
                config,
                n,
                T,
                ts,
            )
        u_all = np.clip(u_all, u_lo, u_hi)
        x_next = np.asarray(unicycle_step(jnp.asarray(xs), jnp.asarray(u_all), ts))
        for e in live:
            r, sc = runs[e], scenarios[e]
            r.x = x_next[e]
            r.states.append(r.x)
            r.rec["controls"].append(u_all[e])
            if _finished(r, sc, radii[e], goals[e], config):
                r.done = True
                r.wall = time.perf_counter() - t_start
        k += 1
    return [_episode(r, config, n, T) for r in runs]


def _batched_visibility(cfg):
    def one(x, radii, w):
        return visibility(x, radii, w, cfg)

    return jax.jit(jax.vmap(one))


def _apply(r: _Run, planners, outs, vis, config: SimConfig, n: int, T: int, ts: float):
    """``sim.run``'s handling of one step's plans: record them, replace faulty ones."""
    u, plans, preds, stats, fault = gather_outputs(
        planners, outs, r.x, r.last_plan, r.has_plan, r.scenario
    )
    r.streak = np.where(fault, r.streak + 1, 0)
    r.last_plan = np.concatenate([r.last_plan[:, 1:], r.last_plan[:, -1:]], axis=1)
    r.rec["visible"].append(vis)
    r.rec["faults"].append(fault)
    if config.record_plans:
        r.rec["plans"].append(plans)
        r.rec["predictions"].append(preds)
    for name, row in zip(_NAMES, stats, strict=True):
        r.rec[name].append(row)
    return u


def _finished(r: _Run, sc: Scenario, radii, goals, config: SimConfig) -> bool:
    if (r.streak >= config.max_consecutive_faults).any():
        i = int(np.argmax(r.streak))
        r.failure = (
            f"agent {i} ({sc.planners[i]}): non-finite plan for "
            f"{int(r.streak[i])} consecutive steps"
        )
        return True
    if config.stop_on_collision and collision_at(r.x, radii, sc.world, config.rules.collision_tol):
        return True
    return bool(is_success(r.x[None], goals, config.rules)[0])


def _episode(r: _Run, config: SimConfig, n: int, T: int) -> Episode:
    return build_episode(r.scenario, r.states, r.rec, config, r.failure, r.wall)
