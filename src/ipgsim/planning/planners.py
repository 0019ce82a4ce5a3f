"""Planners behind one interface.

A planner drives a set of agents (its *egos*) of one scenario. Each step it receives the joint
state and who sees whom (:class:`StepContext`) and returns, for each ego, its own first control,
its own plan, the predictions it made of the other agents and solver statistics
(:class:`PlanOutput`). Its warm-start memory is an explicit value passed in and returned, so the
planner object itself holds only configuration and precomputed arrays.

Methods (Section V of the paper):

* ``ipg``: each ego solves the potential game it *imagines* over itself and the agents it sees
  (others' parameters are its estimates, by default copies of its own), warm-started from its
  own previous solution, and applies only its own first control. All IPG egos of a step are
  solved in one batched call (on CPU one after another inside it, on an accelerator
  vectorised: :attr:`PlannerConfig.row_solves`).
* ``centralized``: one joint game with every agent's true parameters; each ego applies its part.
* ``vanilla``: a single-agent planner against constant-velocity predictions of the agents it
  sees. When its plan is not collision-free it follows its previous plan (``fallback =
  "previous"``, the paper's rule, default) or re-solves from zero controls and executes that
  (``"resolve"``, the published records).
* ``brake``: like vanilla, but when its plan collides it decelerates at its limit to a stop.
* ``ignore``: plans to its goal as if no other agent existed.

A plan *collides* when it overlaps another (predicted) body, an obstacle or the boundary by
more than ``plan_tol`` metres, or breaks a velocity bound by as much.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ipgsim.core.agents import ESTIMATORS, AgentParams, imagined_pairs
from ipgsim.core.dynamics import constant_velocity, rollout
from ipgsim.game.potential import (
    GAME,
    GameOptions,
    GameParams,
    TerminalMode,
    build_game,
    centralized_game,
    goal_headings_near,
    imagined_game,
)
from ipgsim.planning.tracecache import DiskJit
from ipgsim.scenarios.model import PLANNER_NAMES, Scenario
from ipgsim.solver import ilqr

log = logging.getLogger(__name__)

# Per-step solver budget of the closed loop: at most 30 iterations a step (warm starts need a
# few; a bound keeps the worst step cheap), multipliers carried over between steps, and two
# multiplier updates a step where only the terminal equality is violated (the goal out of
# reach, most of a run) against eight where a safety constraint is. How this split was chosen:
# docs/results.md, "The multiplier budget".
CLOSED_LOOP_SOLVER = ilqr.SolverConfig(
    max_iter=30, rel_tol=1e-4, max_outer=8, max_outer_eq=2, penalty_init=100.0
)


@dataclass(frozen=True)
class PlannerConfig:
    """Settings shared by the planners.

    Attributes:
        solver: iLQR settings of one closed-loop solve.
        terminal: ``"constraint"`` (x(T) = goal, the published records; default) or ``"cost"``
            (terminal cost ``terminal_weight * Q``, the paper's text).
        terminal_weight: multiplier of ``Q`` in the terminal cost.
        estimator: how an IPG ego estimates others' parameters (``copy_own``: the paper;
            ``copy_safety``: only ``s`` and ``D`` copied, the published records).
        fallback: vanilla's rule when its plan collides: ``"previous"`` or ``"resolve"``.
        plan_tol: metres of overlap above which a plan counts as colliding (default 0.05:
            a third of the outcomes' 0.15 m collision tolerance, which leaves the executed
            motion a margin; docs/performance.md, "Closed loop").
        warm_duals: carry the augmented-Lagrangian multipliers over between steps.
        rescue_iter: iteration budget of the rescue solves (0: no rescue).
        stall_speed, stall_distance: an ego slower than ``stall_speed`` (m/s) and farther
            than ``stall_distance`` (m) from its goal is *stalled* and gets a rescue too.
        max_neighbors: an IPG ego's imagined game holds itself and at most this many other
            agents, the nearest it sees, so its solve cost stays bounded as crowds grow
            (``None``: everyone). Default 4: a 5-agent game.
        max_obstacle_agents: an IPG ego also keeps clear of at most this many more agents,
            the nearest it sees beyond its ``max_neighbors``, as moving obstacles on
            constant-velocity predictions (as the single-agent baselines treat everyone);
            ``0`` (default): it leaves them out; ``None``: all it sees. Only the ego avoids
            them (its imagined players do not), so each adds one constraint per stage. What
            it changes in dense crowds: docs/performance.md, "Crowds".
        row_solves: how one call solves a step's stacked games of equal shape: ``"vmap"``
            (vectorised: every row runs until the slowest is done), ``"map"`` (one row after
            another inside the same compiled call, each to its own stop) or ``"auto"`` (the
            default: ``"map"`` on CPU when a step stacks at least :data:`AUTO_MAP_MIN_ROWS`
            games, ``"vmap"`` for a single game and on an accelerator). Each step's solutions
            agree to rounding (~1e-14 m); the speed of each is measured in
            docs/performance.md, "Row after row instead of vectorised".
    """

    solver: ilqr.SolverConfig = CLOSED_LOOP_SOLVER
    terminal: TerminalMode = "constraint"
    terminal_weight: float = 1.0
    estimator: str = "copy_own"
    fallback: Literal["previous", "resolve"] = "previous"
    plan_tol: float = 0.05
    warm_duals: bool = True
    rescue_iter: int = 100
    stall_speed: float = 0.05
    stall_distance: float = 1.0
    max_neighbors: int | None = 4
    max_obstacle_agents: int | None = 0
    row_solves: Literal["auto", "vmap", "map"] = "auto"

    def __post_init__(self) -> None:
        def whole(name: str, low: int, none_ok: bool = False) -> None:
            v = getattr(self, name)
            if v is None and none_ok:
                return
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
                tail = " or None" if none_ok else ""
                raise ValueError(f"{name} must be a whole number >= {low}{tail}, not {v!r}")

        for name, allowed in (
            ("terminal", ("constraint", "cost")),
            ("fallback", ("previous", "resolve")),
            ("row_solves", ROW_SOLVES),
            ("estimator", tuple(ESTIMATORS)),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} must be one of {', '.join(allowed)}, not {getattr(self, name)!r}"
                )
        for name in ("terminal_weight", "plan_tol", "stall_distance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, not {v}")
        if not (math.isfinite(self.stall_speed) and self.stall_speed >= 0):
            raise ValueError(
                f"stall_speed must be a finite speed >= 0 (m/s), not {self.stall_speed}"
            )
        whole("rescue_iter", 0)
        whole("max_neighbors", 1, none_ok=True)
        whole("max_obstacle_agents", 0, none_ok=True)


ROW_SOLVES = ("auto", "vmap", "map")
#: from this many games in one episode's step on, ``row_solves="auto"`` solves them row after
#: row on CPU (a single game, the centralized planner's, is the same work either way)
AUTO_MAP_MIN_ROWS = 2


def row_mode(config: PlannerConfig, rows: int) -> str:
    """``"vmap"`` or ``"map"``: ``config.row_solves`` with ``"auto"`` resolved for the default
    JAX backend and ``rows``, the number of games one episode's step stacks (see
    :attr:`PlannerConfig.row_solves`)."""
    if config.row_solves not in ROW_SOLVES:
        raise ValueError(f"row_solves must be one of {ROW_SOLVES}, not {config.row_solves!r}")
    if config.row_solves == "auto":
        cpu = jax.default_backend() == "cpu"
        return "map" if cpu and rows >= AUTO_MAP_MIN_ROWS else "vmap"
    return config.row_solves


@dataclass(frozen=True)
class StepContext:
    """What the planners see at one step: joint ``states (N, 4)`` and ``visible (N, N)``
    (``visible[i, j]``: agent i sees agent j)."""

    step: int
    states: np.ndarray
    visible: np.ndarray


class Externals(NamedTuple):
    """Agents outside a game's slots that its ego keeps clear of as moving obstacles.

    Attributes:
        idx: ``(rows, P)`` agent index of each external slot (agents outside the row's game
            slots, chosen by :meth:`GamePlanner.externals`; in index order).
        traj: ``(rows, T+1, P, 4)`` their constant-velocity predictions.
        seen: ``(rows, P)`` 1 where the row's ego sees the agent (else it is switched off).
    """

    idx: np.ndarray
    traj: np.ndarray
    seen: np.ndarray


class PlanOutput(NamedTuple):
    """One ego's decision at one step.

    Attributes:
        u: control to apply ``[accel, yaw_rate]``.
        plan: the ego's own planned states ``(T+1, 4)``.
        controls: the ego's own planned controls ``(T, 2)`` (``u`` is the first).
        predictions: predicted states of every agent ``(T+1, N, 4)``; NaN for the ego itself
            and for agents it does not predict (unseen, or the ``ignore`` method).
        iterations, converged, violation, cost: statistics of the solve behind the plan.
        fallback: the planner did not execute its fresh solution (vanilla kept its previous
            plan or re-solved; brake braked).
        solve_ms: wall time of the (batched) solve that produced it, milliseconds.
    """

    u: np.ndarray
    plan: np.ndarray
    controls: np.ndarray
    predictions: np.ndarray
    iterations: int
    converged: bool
    violation: float
    cost: float
    fallback: bool
    solve_ms: float


class Memory(NamedTuple):
    """Warm-start memory of a planner's egos, stacked along axis 0 (one row per solve)."""

    U: jax.Array
    duals: ilqr.Duals
    reg: jax.Array
    prev_U: jax.Array  # controls of the plan last executed (vanilla's fallback)
    has_prev: jax.Array
    started: jax.Array
    dual_ok: jax.Array  # the stored multipliers still match the game's layout
    slots: np.ndarray  # (rows, S + P): which agent each game slot, then each external, held


def _stack(trees: Sequence[Any]) -> Any:
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def _row(tree: Any, i: int) -> Any:
    return jax.tree.map(lambda x: x[i], tree)


def _plan_violation(p: GameParams, X: jax.Array, U: jax.Array) -> jax.Array:
    c, ct, _ = ilqr.constraint_values(GAME, p, X, U)
    return jnp.maximum(jnp.max(c, initial=0.0), jnp.max(ct, initial=0.0))


def _fresh_start(p: GameParams, x0: jax.Array, U: jax.Array, cfg: ilqr.SolverConfig):
    U0 = jnp.zeros_like(U)
    X0 = ilqr.rollout(GAME, p, x0, U0)
    return U0, ilqr.init_duals(GAME, p, X0, U0, cfg)


@functools.cache
def _batched(cfg: ilqr.SolverConfig, warm_duals: bool, rows: str = "vmap"):
    """Jitted, batched pieces of a planning step, compiled once per shape. ``rows``:
    ``"vmap"`` or ``"map"``, how ``solve`` goes through its rows (see
    :attr:`PlannerConfig.row_solves`); the others are vmapped.

    ``prepare``: the warm start of each row (its previous solution shifted by one step, with
    its multipliers if ``warm_duals``; zeros and fresh multipliers at the first step).
    ``solve``: solve every row within ``max_iter`` iterations (a traced budget; with
    ``"map"`` also one per row, shape ``(rows,)``) and measure each plan's constraint
    violation (metres of overlap, the terminal goal not counted).
    ``fresh``: zero controls and fresh multipliers, for a cold restart.
    """
    solver = ilqr.make_solver(GAME, cfg)

    def prepare(p: GameParams, x0, mem: Memory):
        fresh_U, fresh = _fresh_start(p, x0, mem.U, cfg)
        shifted_U, shifted_duals = ilqr.shift(mem.U, mem.duals)
        U0 = jnp.where(mem.started, shifted_U, fresh_U)
        duals0 = jax.tree.map(
            lambda a, b: jnp.where(mem.started & mem.dual_ok & warm_duals, a, b),
            shifted_duals,
            fresh,
        )
        return U0, duals0, jnp.clip(mem.reg, cfg.reg_min, 1.0)

    def solve(p: GameParams, x0, U0, duals0, reg0, max_iter):
        sol = solver(p, x0, U0, duals0, reg0, max_iter)
        return sol, _plan_violation(p, sol.X, sol.U)

    def fresh(p: GameParams, x0, U):
        return _fresh_start(p, x0, U, cfg)

    if rows == "map":

        def solve_rows_(p, x0, U0, duals0, reg0, max_iter):
            # a budget per row (a scalar is every row's): the padding rows of a rescue get 0
            # and cost one iteration (the solver's loop always takes its first) instead of a
            # whole rescue, where a vectorised call runs them alongside anyway
            budgets = jnp.broadcast_to(jnp.asarray(max_iter, jnp.int32), x0.shape[:1])
            return jax.lax.map(lambda a: solve(*a), (p, x0, U0, duals0, reg0, budgets))
    else:
        solve_rows_ = jax.vmap(solve, (0, 0, 0, 0, 0, None))
    # traced once per machine, not once per process (the solve: 2-3 s per shape; tracecache)
    key = (cfg, warm_duals, rows)
    return (
        DiskJit(jax.vmap(prepare), "prepare", key),
        DiskJit(solve_rows_, "solve_rows", key),
        DiskJit(jax.vmap(fresh), "fresh", key),
    )


@jax.jit
def _pick(a, b, take_b: jax.Array):
    """Row-wise choice between two batched pytrees."""
    return jax.tree.map(
        lambda x, y: jnp.where(take_b.reshape((-1,) + (1,) * (x.ndim - 1)), y, x), a, b
    )


def _merit(p: GameParams, X, U, duals: ilqr.Duals):
    """Augmented-Lagrangian merit of a plan under given multipliers, to rank candidates."""
    return ilqr.merit(GAME, p, X, U, duals)


_batched_merit = DiskJit(jax.vmap(_merit), "merit")


def solve_rows(
    params: GameParams,
    x0: jax.Array,
    memory: Memory,
    config: PlannerConfig,
    stalled: np.ndarray | None = None,
    ego_slot: np.ndarray | None = None,
    episode_rows: int | None = None,
):
    """Solve a batch of games warm-started from ``memory``, each goal heading taken within
    pi of its agent's heading (:func:`ipgsim.game.goal_headings_near`).

    A row gets a *rescue* when its plan collides, or when its ego is ``stalled`` (standing
    still far from its goal: at ``v = 0`` a unicycle's linearisation has no sideways control,
    so a warm-started iLQR cannot leave a standoff on its own). The rescue solves the row
    again with ``rescue_iter`` more iterations from where it is, cold from zero controls (the
    published code restarted cold too) and, for a stalled ego (slot ``ego_slot``), from two
    detours that start it creeping forward while turning left or right. Each rescued row
    keeps, of its candidates, the collision-free one with the lowest merit under the warm
    multipliers, or else the least violating. Returns ``(solution, violation (E,),
    rescued (E,))``. ``episode_rows``: how many of the rows are one episode's (``"auto"``
    decides by it; default all E); the rescues of a step use the step's mode.
    """
    E = int(np.shape(x0)[0])
    mode = row_mode(config, E if episode_rows is None else episode_rows)
    prepare, solve, fresh = _batched(config.solver, config.warm_duals, mode)
    params = goal_headings_near(params, x0)
    U0, duals0, reg0 = prepare(params, x0, memory)
    sol, viol = solve(params, x0, U0, duals0, reg0, config.solver.max_iter)
    viol = np.asarray(viol)
    bad = ~_finite_rows(sol)
    if bad.any():  # never keep a non-finite solution: fall back to the warm start itself
        X0 = jax.vmap(lambda p, x, u: ilqr.rollout(GAME, p, x, u))(params, x0, U0)
        sol = _pick(sol, sol._replace(X=X0, U=U0, duals=duals0, reg=reg0), bad)
        viol = np.where(bad, np.inf, viol)
    need = viol > config.plan_tol
    if stalled is not None:
        need = need | stalled
    if config.rescue_iter <= 0 or not need.any():
        return sol, viol, np.zeros_like(need)
    # Rescue only the rows that need it: a vmapped solve runs until its slowest row is done,
    # so rescuing every row because one needs it cost a crowd (16 rows) 16x. The subset is
    # padded to a power of two so that few batch shapes are ever compiled.
    idx = np.flatnonzero(need)
    size = min(E, 1 << int(len(idx) - 1).bit_length())
    sel = np.concatenate([idx, np.full(size - len(idx), idx[0])])
    rows = sel
    take = functools.partial(_take, rows=rows)
    slot = np.zeros(E, int) if ego_slot is None else np.asarray(ego_slot)
    st = None if stalled is None else stalled[sel]
    # row after row, the padding rows (copies of the first) get a budget of 0 (one
    # iteration): their candidates are dropped anyway, and the real rows' are the same bit
    # for bit (and crowds' steps faster: docs/performance.md, "Crowds")
    budget = (
        config.rescue_iter
        if mode == "vmap"
        else np.where(np.arange(size) < len(idx), config.rescue_iter, 0).astype(np.int32)
    )
    best, vbest = _rescue(
        solve,
        fresh,
        config,
        budget,
        take(params),
        take(x0),
        take(sol),
        viol[sel],
        take(memory.U),
        take(duals0),
        take(reg0),
        st,
        slot[sel],
    )
    n = len(idx)
    sol = _put(sol, best, idx)
    viol = viol.copy()
    viol[idx] = vbest[:n]
    return sol, viol, need


def _rescue(
    solve, fresh, config, budget, params, x0, sol, viol, mem_U, duals0, reg0, stalled, slot
):
    """The rescue candidates of rows that need one, each solved within ``budget`` iterations
    (a scalar, or one per row), and each row's pick (see :func:`solve_rows`)."""
    more, v_more = solve(params, x0, sol.U, sol.duals, sol.reg, budget)
    Uc, dc = fresh(params, x0, mem_U)
    cold, v_cold = solve(params, x0, Uc, dc, reg0, budget)
    cands = [(sol, viol), (more, np.asarray(v_more)), (cold, np.asarray(v_cold))]
    if stalled is not None and stalled.any():
        ts = float(np.asarray(params.ts).reshape(-1)[0])
        for turn in (1.0, -1.0):
            Ud = _detour(np.asarray(Uc), slot, turn, ts)
            det, v_det = solve(params, x0, Ud, dc, reg0, budget)
            v_det = np.where(stalled, np.asarray(v_det), np.inf)
            cands.append((det, v_det))
    merits = [np.asarray(_batched_merit(params, c.X, c.U, duals0)) for c, _ in cands]
    ok = np.stack([v <= config.plan_tol for _, v in cands])  # (candidates, rows)
    score = np.where(ok, np.stack(merits), np.inf)
    fallback = np.argmin(np.stack([v for _, v in cands]), axis=0)
    choice = np.where(ok.any(axis=0), np.argmin(score, axis=0), fallback)
    if log.isEnabledFor(logging.DEBUG):
        log.debug(
            "rescue: merits %s viol %s choice %s",
            np.round(np.stack(merits), 2).tolist(),
            np.round(np.stack([v for _, v in cands]), 3).tolist(),
            choice.tolist(),
        )
    best, vbest = sol, viol
    for j in range(1, len(cands)):
        take = choice == j
        best = _pick(best, cands[j][0], take)
        vbest = np.where(take, cands[j][1], vbest)
    return best, vbest


@jax.jit
def _take(tree: Any, rows: jax.Array) -> Any:
    return jax.tree.map(lambda a: a[rows], tree)


@jax.jit
def _put(tree: Any, part: Any, rows: jax.Array) -> Any:
    """``tree`` with rows ``rows`` replaced by the first ``len(rows)`` rows of ``part``."""
    n = rows.shape[0]
    return jax.tree.map(lambda a, b: a.at[rows].set(b[:n]), tree, part)


def _detour(U: np.ndarray, slot: np.ndarray, turn: float, ts: float) -> np.ndarray:
    """Initial guesses ``(E, T, 2S)``: the ego creeps forward (0.5 m/s^2 for 1 s) while
    turning at 0.6 rad/s to the left (``turn = 1``) or right; everyone else at rest."""
    U = np.zeros_like(U)
    steps = max(1, int(round(1.0 / ts)))
    for r, s_ in enumerate(slot):
        U[r, :steps, 2 * s_] = 0.5
        U[r, :steps, 2 * s_ + 1] = 0.6 * turn
    return U


def _finite_rows(sol: ilqr.Solution) -> np.ndarray:
    X, U = np.asarray(sol.X), np.asarray(sol.U)
    return np.isfinite(X).all(axis=(1, 2)) & np.isfinite(U).all(axis=(1, 2))


def _init_memory(
    params: GameParams,
    n_solves: int,
    n_game: int,
    horizon: int,
    cfg: ilqr.SolverConfig,
    slots: np.ndarray | None = None,
) -> Memory:
    mem = _init_memory_jit(params, n_solves, n_game, horizon, cfg)
    return mem._replace(slots=np.zeros((n_solves, n_game), int) if slots is None else slots)


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _init_memory_jit(params, n_solves, n_game, horizon, cfg):
    U = jnp.zeros((n_solves, horizon, 2 * n_game))
    x0 = jnp.zeros((n_solves, 4 * n_game))

    def duals(p, x, u):
        return ilqr.init_duals(GAME, p, ilqr.rollout(GAME, p, x, u), u, cfg)

    d = jax.vmap(duals)(params, x0, U)
    reg = jnp.full((n_solves,), cfg.reg_init, dtype=U.dtype)
    f = jnp.zeros((n_solves,), bool)
    return Memory(U, d, reg, U[:, :, :2], f, f, f, None)


class Planner:
    """Base class: a method driving ``egos`` of ``scenario``."""

    name = "base"

    def __init__(self, scenario: Scenario, egos: Sequence[int], config: PlannerConfig):
        self.scenario = scenario
        self.egos = tuple(egos)
        self.config = config
        self.options = GameOptions(
            config.terminal, config.terminal_weight, scenario.horizon, scenario.ts
        )
        self.world_arrays = scenario.world.arrays()

    def init_memory(self) -> Memory:
        raise NotImplementedError

    def slow_agents(self, ctx: StepContext) -> np.ndarray:
        """Per agent ``(N,)``: it stands still (below ``stall_speed``) farther than
        ``stall_distance`` from its goal, after the first step."""
        if ctx.step == 0:
            return np.zeros(self.scenario.n_agents, bool)
        goals = self.scenario.goals
        st = ctx.states
        return (np.abs(st[:, 3]) < self.config.stall_speed) & (
            np.linalg.norm(st[:, :2] - goals[:, :2], axis=1) > self.config.stall_distance
        )

    def _stalled(self, ctx: StepContext) -> np.ndarray:
        """Per solve row: its ego(s) are stalled (see :meth:`slow_agents`)."""
        return self.rows_stalled(self.slow_agents(ctx))

    def _n_rows(self) -> int:
        return len(self.egos)

    def rows_stalled(self, slow: np.ndarray) -> np.ndarray:
        return slow[list(self.egos)]

    def plan(self, ctx: StepContext, memory: Memory) -> tuple[list[PlanOutput], Memory]:
        raise NotImplementedError


def _nan_predictions(T: int, n: int) -> np.ndarray:
    return np.full((T + 1, n, 4), np.nan)


class GamePlanner(Planner):
    """``ipg`` and ``centralized``: plans are joint games.

    A game has ``S`` *slots*; each step every solve row decides which agent sits in which slot
    (:meth:`game_slots`). The parameters of all ``N`` agents as the row believes them are kept in
    full and gathered into the slots, and the warm start follows each agent to its new slot
    (a newly seen agent starts from zero controls; multipliers restart when the layout
    changes). With ``S = N`` the slots are simply the agents in index order.
    """

    def _templates(self) -> list[GameParams]:
        raise NotImplementedError

    def __init__(self, scenario: Scenario, egos: Sequence[int], config: PlannerConfig):
        super().__init__(scenario, egos, config)
        n = scenario.n_agents
        self.full = _stack(self._templates())  # every agent, pairs in triu order
        self.n_solves = int(self.full.goal.shape[0])
        self.n_slots = self._n_slots()
        self.n_external = self._n_external()
        i, j = np.triu_indices(n, 1)
        d = np.zeros((self.n_solves, n, n))
        w = np.zeros((self.n_solves, n, n))
        d[:, i, j], w[:, i, j] = np.asarray(self.full.d_safe), np.asarray(self.full.D)
        self.pair_d = jnp.asarray(d + d.transpose(0, 2, 1))
        self.pair_w = jnp.asarray(w + w.transpose(0, 2, 1))
        self._true = jnp.ones((self.n_solves,), bool)  # immutable, so shared between steps

    def _n_slots(self) -> int:
        return self.scenario.n_agents

    def game_slots(self, ctx: StepContext) -> np.ndarray:
        """``(rows, S)`` agent index of each slot."""
        return np.tile(np.arange(self.scenario.n_agents), (self.n_solves, 1))

    def init_memory(self) -> Memory:
        slots = self._initial_slots()
        ext = self.externals(None, slots)
        params = gather_slots(self.full, self.pair_d, self.pair_w, slots, *ext)
        return _init_memory(
            params,
            self.n_solves,
            self.n_slots,
            self.scenario.horizon,
            self.config.solver,
            _layout(slots, ext.idx),
        )

    def _initial_slots(self) -> np.ndarray:
        return np.tile(np.arange(self.n_slots), (self.n_solves, 1))

    def active_in_game(self, ctx: StepContext, slots: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _n_external(self) -> int:
        return 0

    def externals(self, ctx: StepContext | None, slots: np.ndarray) -> Externals:
        """The ``n_external`` agents outside each row's ``slots (rows, S)`` that the row's ego
        (slot 0) keeps clear of, the nearest it sees (then the nearest unseen, switched off),
        in index order, and what it knows of them at ``ctx`` (``None``: before the first
        step: the first by index, all switched off)."""
        n, T = self.scenario.n_agents, self.scenario.horizon
        P = self.n_external
        rows = slots.shape[0]
        if P == 0:
            return Externals(
                np.zeros((rows, 0), int), np.zeros((rows, T + 1, 0, 4)), np.zeros((rows, 0))
            )
        outside = np.ones((rows, n), bool)
        np.put_along_axis(outside, slots, False, axis=1)
        if ctx is None:
            idx = np.stack([np.flatnonzero(o)[:P] for o in outside])
            return Externals(idx, np.zeros((rows, T + 1, P, 4)), np.zeros((rows, P)))
        picks = []
        for r in range(rows):
            order = [j for j in _nearest_seen_first(ctx, slots[r, 0]) if outside[r, j]]
            picks.append(np.sort(order[:P]))
        idx = np.stack(picks)  # (rows, P)
        preds = np.asarray(constant_velocity(ctx.states, T, self.scenario.ts))  # (T+1, N, 4)
        traj = np.transpose(preds[:, idx], (1, 0, 2, 3))
        seen = np.take_along_axis(ctx.visible[slots[:, 0]], idx, axis=1)
        return Externals(idx, traj, seen.astype(float))

    def plan(self, ctx: StepContext, memory: Memory) -> tuple[list[PlanOutput], Memory]:
        T, S = self.scenario.horizon, self.n_slots
        slots = self.game_slots(ctx)
        active = self.active_in_game(ctx, slots)
        ext = self.externals(ctx, slots)
        memory = follow_slots(memory, slots, ext.idx)
        # numpy arrays go straight into the jitted calls (no eager jnp.asarray: ~25 us each)
        params = gather_slots(self.full, self.pair_d, self.pair_w, slots, *ext)
        params = params._replace(active=np.asarray(active, float))
        x0 = ctx.states[slots].reshape(self.n_solves, 4 * S)
        t0 = time.perf_counter()
        slow = self.slow_agents(ctx)
        sol, viol, _ = solve_rows(
            params,
            x0,
            memory,
            self.config,
            self.rows_stalled(slow),
            self.detour_slots(slots, slow),
        )
        X = np.asarray(sol.X).reshape(self.n_solves, T + 1, S, 4)
        U = np.asarray(sol.U).reshape(self.n_solves, T, S, 2)
        ms = (time.perf_counter() - t0) * 1e3
        stats = jax.tree.map(np.asarray, (sol.iterations, sol.converged, viol, sol.cost))
        out = self.outputs(X, U, slots, active, stats, ms, ext=ext)
        new = memory._replace(
            U=sol.U,
            duals=sol.duals,
            reg=sol.reg,
            started=self._true,
            dual_ok=self._true,
        )
        return out, new

    def _row_of(self, e: int) -> int:
        return e

    def detour_slots(self, slots: np.ndarray, slow: np.ndarray) -> np.ndarray:
        """Per solve row ``(rows,)``: the slot of the agent that a stall rescue's detours
        start moving (:func:`solve_rows`): the row's ego. ``slow``: :meth:`slow_agents`."""
        return np.array(
            [int(np.flatnonzero(slots[e] == ego)[0]) for e, ego in enumerate(self.egos)]
        )

    def outputs(
        self,
        X,
        U,
        slots,
        active,
        stats,
        ms: float,
        first_row: int = 0,
        ext: Externals | None = None,
    ):
        """Each ego's :class:`PlanOutput` from solved rows ``X (rows, T+1, S, 4)``,
        ``U (rows, T, S, 2)`` (this planner's rows start at ``first_row``); ``stats``:
        per-row iterations, converged, violation, cost; ``ext``: the rows' external agents,
        whose predictions are the ego's too."""
        n, T = self.scenario.n_agents, self.scenario.horizon
        out = []
        for e, ego in enumerate(self.egos):
            r = first_row + self._row_of(e)
            me = int(np.flatnonzero(slots[r] == ego)[0])
            pred = np.full((T + 1, n, 4), np.nan)
            for s_, agent in enumerate(slots[r]):
                if active[r, s_] > 0 and agent != ego:
                    pred[:, agent] = X[r, :, s_]
            if ext is not None:
                for q, agent in enumerate(ext.idx[r]):
                    if ext.seen[r, q] > 0:
                        pred[:, agent] = ext.traj[r, :, q]
            out.append(
                PlanOutput(
                    U[r, 0, me].copy(),
                    X[r, :, me].copy(),
                    U[r, :, me].copy(),
                    pred,
                    int(stats[0][r]),
                    bool(stats[1][r]),
                    float(stats[2][r]),
                    float(stats[3][r]),
                    False,
                    ms,
                )
            )
        return out


_PER_AGENT = (
    "goal",
    "Q",
    "R",
    "B",
    "Qf",
    "eq_on",
    "radius",
    "v_min",
    "v_max",
    "u_min",
    "u_max",
    "active",
)


@jax.jit
def gather_slots(
    full: GameParams,
    pair_d: jax.Array,
    pair_w: jax.Array,
    slots: jax.Array,
    ext_idx: jax.Array,
    ext_traj: jax.Array,
    ext_seen: jax.Array,
) -> GameParams:
    """Game parameters of each row's slots: per-agent arrays gathered, pairs re-indexed, and
    the external agents (:class:`Externals`) as moving obstacles of slot 0, the ego, with
    the parameters the row believes they have."""
    S = slots.shape[1]
    a, b = np.triu_indices(S, 1)
    ego_only = np.zeros((S, 1))
    ego_only[0] = 1.0

    def row(p, d, w, idx, eidx, etraj, eseen):
        fields = {f: getattr(p, f)[idx] for f in _PER_AGENT}
        return p._replace(
            d_safe=d[idx[a], idx[b]],
            D=w[idx[a], idx[b]],
            ext_traj=etraj,
            ext_radius=p.radius[eidx],
            ext_d_safe=ego_only * d[idx[0], eidx][None],
            ext_D=ego_only * w[idx[0], eidx][None],
            ext_on=ego_only * eseen[None],
            **fields,
        )

    return jax.vmap(row)(full, pair_d, pair_w, slots, ext_idx, ext_traj, ext_seen)


def _nearest_seen_first(ctx: StepContext, ego: int) -> np.ndarray:
    """Every agent ranked for ``ego``: the ones it sees by distance, then the unseen by
    distance (ties by index). Fills game slots and picks obstacle agents."""
    p = ctx.states[:, :2]
    d = np.linalg.norm(p - p[ego], axis=1)
    return np.lexsort((d, ~ctx.visible[ego]))


def _layout(slots: np.ndarray, ext_idx: np.ndarray | None = None) -> np.ndarray:
    """``(rows, S + P)``: the agents of each row's game slots, then its external agents."""
    if ext_idx is None or ext_idx.shape[1] == 0:
        return slots
    return np.concatenate([slots, ext_idx], axis=1)


def follow_slots(memory: Memory, slots: np.ndarray, ext_idx: np.ndarray | None = None) -> Memory:
    """Move each agent's warm-start controls to its new slot; zeros for newcomers. The
    multipliers restart in a row whose slots or external agents (``ext_idx (rows, P)``)
    changed: they belong to the constraints of the old layout."""
    layout = _layout(slots, ext_idx)
    if memory.slots is not None and np.array_equal(memory.slots, layout):
        return memory
    old = memory.slots
    U = np.asarray(memory.U)
    rows, T, _ = U.shape
    S = slots.shape[1]
    Uo = U.reshape(rows, T, S, 2)
    Un = np.zeros_like(Uo)
    same = np.ones(rows, bool)
    for r in range(rows):
        for s_, agent in enumerate(slots[r]):
            hit = np.flatnonzero(old[r, :S] == agent)
            if len(hit):
                Un[r, :, s_] = Uo[r, :, hit[0]]
        same[r] = np.array_equal(old[r], layout[r])
    return memory._replace(
        U=jnp.asarray(Un.reshape(rows, T, 2 * S)),
        dual_ok=jnp.asarray(np.asarray(memory.dual_ok) & same),
        slots=layout.copy(),
    )


class IPGPlanner(GamePlanner):
    """Each ego solves the potential game it imagines (one batched call for all egos)."""

    name = "ipg"

    def _templates(self) -> list[GameParams]:
        agents, world = self.scenario.params, self.scenario.world
        return [
            imagined_game(
                agents,
                ego,
                world,
                self.options,
                estimator=self.config.estimator,
                world_arrays=self.world_arrays,
            )
            for ego in self.egos
        ]

    def _n_slots(self) -> int:
        k = self.config.max_neighbors
        n = self.scenario.n_agents
        return n if k is None else min(n, k + 1)

    def _n_external(self) -> int:
        m = self.config.max_obstacle_agents
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 0):
            raise ValueError(f"max_obstacle_agents must be an integer >= 0 or None, not {m!r}")
        rest = self.scenario.n_agents - self.n_slots
        return rest if m is None else min(m, rest)

    def _initial_slots(self) -> np.ndarray:
        if self.n_slots == self.scenario.n_agents:
            return super()._initial_slots()
        return np.array(
            [
                [ego] + [j for j in range(self.scenario.n_agents) if j != ego][: self.n_slots - 1]
                for ego in self.egos
            ]
        )

    def game_slots(self, ctx: StepContext) -> np.ndarray:
        """All agents in index order when they fit; otherwise the ego and its
        ``max_neighbors`` nearest *seen* agents (then the nearest unseen, switched off)."""
        n = self.scenario.n_agents
        if self.n_slots == n:
            return super().game_slots(ctx)
        rows = []
        for ego in self.egos:
            others = [j for j in _nearest_seen_first(ctx, ego) if j != ego]
            rows.append([ego] + others[: self.n_slots - 1])
        return np.asarray(rows)

    def active_in_game(self, ctx: StepContext, slots: np.ndarray) -> np.ndarray:
        vis = np.stack([ctx.visible[ego] for ego in self.egos])
        return np.take_along_axis(vis, slots, axis=1)


class CentralizedPlanner(GamePlanner):
    """One joint game with every agent's true parameters; every ego applies its own part."""

    name = "centralized"

    def _templates(self) -> list[GameParams]:
        return [
            centralized_game(
                self.scenario.params,
                self.scenario.world,
                self.options,
                world_arrays=self.world_arrays,
            )
        ]

    def active_in_game(self, ctx: StepContext, slots: np.ndarray) -> np.ndarray:
        return np.ones((1, self.scenario.n_agents))

    def _row_of(self, e: int) -> int:
        return 0

    def _n_rows(self) -> int:
        return 1

    def rows_stalled(self, slow: np.ndarray) -> np.ndarray:
        return np.array([slow[list(self.egos)].any()])

    def detour_slots(self, slots: np.ndarray, slow: np.ndarray) -> np.ndarray:
        # the one joint row is stalled when any agent is: nudge the first stalled agent, not
        # always the first agent (who may be on its way while another stands in a standoff)
        stuck = [ego for ego in self.egos if slow[ego]]
        who = stuck[0] if stuck else self.egos[0]
        return np.array([int(np.flatnonzero(slots[0] == who)[0])])


class SinglePlanner(Planner):
    """``vanilla``, ``brake`` and ``ignore``: a single-agent game per ego, the other agents
    (if any) as moving obstacles with constant-velocity predictions."""

    uses_predictions = True

    def __init__(self, scenario: Scenario, egos: Sequence[int], config: PlannerConfig):
        super().__init__(scenario, egos, config)
        agents = scenario.params
        n, T = scenario.n_agents, scenario.horizon
        self.others = [[j for j in range(n) if j != ego] for ego in self.egos]
        templates = []
        for ego, others in zip(self.egos, self.others, strict=True):
            a = agents[ego]
            P = len(others) if self.uses_predictions else 0
            kw = {}
            if P:
                kw = dict(
                    ext_traj=np.zeros((T + 1, P, 4)),
                    ext_radius=[agents[j].radius for j in others],
                    ext_d_safe=np.array([[a.keep_distance(agents[j]) for j in others]]),
                    ext_D=np.full((1, P), a.D),
                    ext_on=np.ones((1, P)),
                )
            templates.append(
                build_game(
                    [a],
                    scenario.world,
                    imagined_pairs([a], 0),
                    self.options,
                    world_arrays=self.world_arrays,
                    **kw,
                )
            )
        self.params = _stack(templates)
        self._true = jnp.ones((len(self.egos),), bool)  # immutable, so shared between steps

    def init_memory(self) -> Memory:
        return _init_memory(
            self.params, len(self.egos), 1, self.scenario.horizon, self.config.solver
        )

    def plan(self, ctx: StepContext, memory: Memory) -> tuple[list[PlanOutput], Memory]:
        n, T, ts = self.scenario.n_agents, self.scenario.horizon, self.scenario.ts
        E = len(self.egos)
        params = self.params
        preds = np.asarray(constant_velocity(ctx.states, T, ts))  # (T+1, N, 4)
        if self.uses_predictions and n > 1:
            ext = np.stack([preds[:, others] for others in self.others])
            on = np.stack(
                [
                    ctx.visible[ego, others]
                    for ego, others in zip(self.egos, self.others, strict=True)
                ]
            )[:, None, :]
            params = params._replace(ext_traj=ext, ext_on=np.asarray(on, float))
        x0 = ctx.states[list(self.egos)]
        params = goal_headings_near(params, x0)  # here too for the re-solve below
        t0 = time.perf_counter()
        # single-agent baselines get the collision rescue but not the standoff one: standing
        # still is how their deadlocks look, and their definition says what they do then
        sol, viol, _ = solve_rows(params, x0, memory, self.config)
        collides = viol > self.config.plan_tol
        cold = None
        if self.config.fallback == "resolve" and self.name == "vanilla" and collides.any():
            _, solve, fresh = _batched(
                self.config.solver, self.config.warm_duals, row_mode(self.config, E)
            )
            Uc, dc = fresh(params, x0, memory.U)
            cold = solve(
                params,
                x0,
                Uc,
                dc,
                jnp.full((E,), self.config.solver.reg_init),
                self.config.solver.max_iter,
            )
        ms = (time.perf_counter() - t0) * 1e3
        X = np.asarray(sol.X)
        U = np.asarray(sol.U)
        prev_U = np.asarray(memory.prev_U)
        has_prev = np.asarray(memory.has_prev)
        # one host copy each: indexing a device array per ego is an eager dispatch per item
        iters, conv, cost = (np.asarray(a) for a in (sol.iterations, sol.converged, sol.cost))
        out, new_prev = [], []
        for e, ego in enumerate(self.egos):
            x = ctx.states[ego]
            Ue, fell = self._choose(
                e, x, U[e], prev_U[e], bool(has_prev[e]), bool(collides[e]), cold
            )
            plan = X[e] if not fell else np.asarray(rollout(x, np.asarray(Ue), ts))
            pred = _nan_predictions(T, n)
            if self.uses_predictions:
                seen = ctx.visible[ego].copy()
                seen[ego] = False
                pred[:, seen] = preds[:, seen]
            out.append(
                PlanOutput(
                    Ue[0].copy(),
                    plan,
                    Ue.copy(),
                    pred,
                    int(iters[e]),
                    bool(conv[e]),
                    float(viol[e]),
                    float(cost[e]),
                    fell,
                    ms,
                )
            )
            new_prev.append(np.concatenate([Ue[1:], Ue[-1:]], axis=0))
        new = memory._replace(
            U=sol.U,
            duals=sol.duals,
            reg=sol.reg,
            prev_U=jnp.asarray(np.stack(new_prev)),
            has_prev=self._true,
            started=self._true,
            dual_ok=self._true,
        )
        return out, new

    def _choose(self, e, x, U, prev_U, has_prev, collides, cold):
        return U, False


class VanillaPlanner(SinglePlanner):
    """Constant-velocity predictions; keeps its previous plan (or re-solves) when its fresh
    plan collides."""

    name = "vanilla"

    def _choose(self, e, x, U, prev_U, has_prev, collides, cold):
        if not collides:
            return U, False
        if self.config.fallback == "resolve":
            return np.asarray(cold[0].U[e]), True
        if has_prev:
            return prev_U, True
        return U, False  # nothing to fall back on at the first step


def brake_accel(v: float, a: AgentParams, ts: float) -> float:
    """Acceleration (m/s^2) that brakes at the agent's limit towards standstill without
    overshooting it within one step of ``ts`` seconds."""
    limit = a.u_max[0] if v < 0 else -a.u_min[0]
    return float(-np.sign(v) * min(limit, abs(v) / ts))


class BrakePlanner(SinglePlanner):
    """Constant-velocity predictions; when its plan collides it brakes at its deceleration
    limit to a stop, steering as its plan does (the plan keeps clear of obstacles, so braking
    along it does not drive into a wall)."""

    name = "brake"

    def _choose(self, e, x, U, prev_U, has_prev, collides, cold):
        if not collides:
            return U, False
        a = self.scenario.params[self.egos[e]]
        ts = self.scenario.ts
        v = float(x[3])
        steps = []
        for k in range(U.shape[0]):
            acc = brake_accel(v, a, ts)
            steps.append((acc, float(U[k, 1])))
            v += ts * acc
        return np.asarray(steps, float), True


class IgnorePlanner(SinglePlanner):
    """Plans to its goal as if no other agent existed."""

    name = "ignore"
    uses_predictions = False


PLANNERS: dict[str, type[Planner]] = {
    "ipg": IPGPlanner,
    "centralized": CentralizedPlanner,
    "vanilla": VanillaPlanner,
    "brake": BrakePlanner,
    "ignore": IgnorePlanner,
}
assert set(PLANNERS) == set(PLANNER_NAMES)


def make_planners(
    scenario: Scenario, config: PlannerConfig, exclude: Sequence[int] = ()
) -> list[Planner]:
    """One planner per method present in the scenario, each driving its agents (except
    those in ``exclude``, controlled from outside)."""
    out = []
    for name in PLANNER_NAMES:
        egos = [i for i, p in enumerate(scenario.planners) if p == name and i not in exclude]
        if egos:
            out.append(PLANNERS[name](scenario, egos, config))
    return out
