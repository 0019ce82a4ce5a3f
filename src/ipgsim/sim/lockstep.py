"""Batching across episodes: a closed loop that steps ``B`` episodes in lockstep.

:func:`run_lockstep` runs episodes of one shape (same number of agents, horizon, planners per
agent, obstacle counts and perception settings; e.g. the cases of one sampled family) step by
step together. At each step the game rows (IPG: one per ego; centralized: one per episode) of
*all* episodes are stacked into one batched solve (:func:`ipgsim.planning.planners.solve_rows`,
the same compiled pieces :class:`ipgsim.planning.planners.GamePlanner` uses, ``vmap`` or
``map`` as ``PlannerConfig.row_solves`` resolves), so ``B`` episodes cost one call of ``B``
times the rows instead of ``B`` calls. The single-agent baselines (``vanilla``, ``brake``,
``ignore``) step in lockstep too but plan episode by episode.

Each episode's step is the one closed loop's (:class:`ipgsim.sim.loop.EpisodeState`: fault
handling, recording and the stopping rules), with the same perception, clipping and dynamics,
so an episode comes out as :func:`ipgsim.sim.run` gives it up to floating-point rounding: XLA
compiles a different kernel for each batch size, and a closed loop amplifies differences in
the last bits (the test suite checks 1e-6 m and equal outcomes; docs/performance.md,
"Lockstep", has the measured drift). A dataset therefore records its engine, and equal seeds
give identical shards for equal engines.

An episode that has ended stays in the batch as a copy of a running one (its rows are not
used), so the batch shape, and with it the compiled solver, never changes. A vectorised
adaptive solve runs until its slowest row is done, and a rescue of one row is paid by every
row of the batch: on CPU, where rows are compute-bound, lockstep is slower than the loop; it
is for accelerators (:func:`choose_engine`, the rule of ``ipgsim generate --engine auto``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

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
from ipgsim.sim.loop import Episode, EpisodeState, SimConfig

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
    n, ts = sc0.n_agents, sc0.ts
    per_ep = [make_planners(sc, config.planner) for sc in scenarios]
    groups = []
    for j in range(len(per_ep[0])):
        ps = [pl[j] for pl in per_ep]
        groups.append(_GameGroup(ps) if isinstance(ps[0], GamePlanner) else _SingleGroup(ps))
    radii = np.stack([[a.radius for a in sc.params] for sc in scenarios])
    u_lo = np.stack([[a.u_min for a in sc.params] for sc in scenarios])
    u_hi = np.stack([[a.u_max for a in sc.params] for sc in scenarios])
    wa = _concat(
        [jax.tree.map(lambda a: jnp.asarray(a)[None], sc.world.arrays()) for sc in scenarios]
    )
    vis_fn = _batched_visibility(sc0.perception)
    runs = [EpisodeState.start(sc, config) for sc in scenarios]
    walls = [0.0] * B
    done = [False] * B
    t_start = time.perf_counter()
    k = 0
    while True:
        live = [e for e in range(B) if not done[e] and k < runs[e].n_steps]
        for e in range(B):
            if not done[e] and k >= runs[e].n_steps:
                done[e] = True
                walls[e] = time.perf_counter() - t_start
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
            planners = [g.planners[e] for g in groups]
            u_all[e] = runs[e].controls(planners, [o[e] for o in outs], vis_all[e])
        u_all = np.clip(u_all, u_lo, u_hi)
        x_next = np.asarray(unicycle_step(jnp.asarray(xs), jnp.asarray(u_all), ts))
        for e in live:
            if runs[e].advance(u_all[e], x_next[e], radii[e]) is not None:
                done[e] = True
                walls[e] = time.perf_counter() - t_start
        k += 1
    return [r.episode(w) for r, w in zip(runs, walls, strict=True)]


def _batched_visibility(cfg):
    def one(x, radii, w):
        return visibility(x, radii, w, cfg)

    return jax.jit(jax.vmap(one))
