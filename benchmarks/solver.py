"""Solver benchmark: cold and warm (receding-horizon) solve times of the joint potential game,
and a comparison with CasADi + IPOPT on the identical joint problem.

Run ``python benchmarks/solver.py``: progress goes to stderr and one JSON object is printed as
the last line of stdout. ``casadi`` comes from the optional ``bench`` extra; without it the
IPOPT fields are ``null``.

Scenarios (all centralized games, ``GameOptions(terminal="cost")``, T = 40, Ts = 0.1 s):

* ``n2``: the published narrow-way case ``2_agent_0903131308`` (boundary + the two circles that
  leave a 1 m gap; the two agents cross through the gap in opposite directions).
* ``n4`` / ``n8``: agents with default :class:`ipgsim.core.agents.AgentParams` evenly spaced on a
  circle of radius 4 m, each heading to the antipodal point (a side swap), in a 12 m x 12 m
  boundary with two small circle obstacles placed off-centre (which also breaks the symmetry).

Measurements (float64, wall clock around ``jax.block_until_ready``):

* ``cold``: solve from zero controls to convergence with the
  :class:`ipgsim.solver.ilqr.SolverConfig`
  defaults (``solve_game(params, x0)``), median over repeats. Compilation is excluded and
  reported separately (first call minus a steady call, per call signature: the cold call with
  ``duals0=None`` and the warm call with duals and regulariser compile separately).
* ``warm`` (n2, n8): a receding-horizon run of ``WARM_STEPS`` steps with the closed loop's
  solver settings, :data:`ipgsim.planning.planners.CLOSED_LOOP_SOLVER` (30 iterations at most per
  step,
  ``rel_tol`` 1e-4, ``penalty_init`` 100), warm-started as the planners do it: apply the first
  control to the true state with :func:`ipgsim.core.dynamics.unicycle_step`, shift the previous
  solution with :func:`ipgsim.solver.ilqr.shift_warm_start` (controls and multipliers), carry the
  regulariser over clipped to ``[reg_min, 1]``, re-solve. The run starts from a cold solve with
  these settings. The whole run is repeated; each step's time is the median over repeats;
  ``warm_ms_median`` / ``warm_ms_worst`` are the median / maximum over the steps. n4 is
  measured cold only (``WARM_NS``), which keeps the whole benchmark within about 3 minutes.
* ``ipopt``: the same joint problem written by hand in CasADi (multiple shooting, SX, exact
  Hessian), solved by IPOPT (mumps) from the same initial guess (zero controls, states rolled
  out from ``x0``, i.e. held at ``x0``). Both optima are evaluated with
  :func:`ipgsim.solver.ilqr.objective` on states re-simulated from the controls with ipgsim's
  dynamics,
  and their constraint violations with :func:`ipgsim.solver.ilqr.max_violation` (plus the input
  box).
  Done at each scenario's initial state (``nK.ipopt``; the top-level ``ipopt_ratio`` and
  ``cost_gap_rel`` are those of ``n2``) and, for n2, at a harder mid-run state
  (``nK.ipopt_mid``). IPOPT is capped at ``IPOPT_MAX_ITER`` iterations: where the optimum sits
  on the kink of the reverse cost ``B max(-v, 0)`` (an agent stopping with v = 0) it cannot
  certify optimality and runs to the cap (``ipopt_success: false``).
* ``compile_s``: compile time of the n2 solver, cold call + warm call (first call minus steady
  call, so tracing and lowering included); per-N figures in ``nK.compile_s_*``.
* Diagnostics: ``cold_at_warm_states`` (cold solves at the true states of the warm run: does
  warm starting save iterations, and does it end at the same cost?), ``warm_augmented_lagrangian``
  (multiplier updates and the penalties they left behind), ``warm_fit`` (time = fixed +
  per_iter x iterations over the warm steps).
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict

from ipgsim.runtime.process import worker_setup

# the settings every worker and CLI run uses (one XLA thread, whole-compiled loops); no
# persistent cache, so the compile times are cold ones
worker_setup("")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import ipgsim  # noqa: E402,F401  (switches JAX to float64)
from ipgsim import scenarios  # noqa: E402
from ipgsim.core.agents import AgentParams, centralized_pairs  # noqa: E402
from ipgsim.core.dynamics import unicycle_step  # noqa: E402
from ipgsim.core.world import Circle, World  # noqa: E402
from ipgsim.game.potential import GAME, GameOptions, GameParams, centralized_game, solve_game  # noqa: E402
from ipgsim.planning.planners import CLOSED_LOOP_SOLVER  # noqa: E402
from ipgsim.solver.ilqr import (  # noqa: E402
    SolverConfig,
    init_duals,
    max_violation,
    objective,
    rollout,
    shift_warm_start,
)

N2_CASE = "2_agent_0903131308"
HORIZON = 40
TS = 0.1
WARM_STEPS = 30
WARM_NS = (2, 8)  # scenarios with a receding-horizon (warm) run
COLD_REPEATS = {2: 15, 4: 7, 8: 3}
WARM_REPEATS = {2: 5, 4: 3, 8: 2}
IPOPT_REPEATS = {2: 5, 4: 3, 8: 2}
IPOPT_MID = {2: 20}  # also compare at the true state after this many warm steps
IPOPT_MAX_ITER = 1000
COLD_AT_STRIDE = {2: 1, 4: 1, 8: 10}  # cold re-solves at every k-th state of the warm run
CONFIG = SolverConfig()  # cold solves
WARM_CONFIG = CLOSED_LOOP_SOLVER  # warm solves: the closed loop's per-step settings
WARM_CONFIG_SOURCE = "ipgsim.planning.planners.CLOSED_LOOP_SOLVER"
OPTIONS = GameOptions(terminal="cost", horizon=HORIZON, ts=TS)
IPOPT_TOL = 1e-6  # IPOPT's scaled NLP error; ipgsim's inner rel_tol is 1e-6
IPOPT_CONSTR_TOL = CONFIG.constraint_tol  # 1e-4, as ipgsim's constraint_tol


def log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- scenarios


def narrow_way(name: str = N2_CASE):
    """Agents, world and initial joint state ``(N, 4)`` of a published narrow-way case."""
    sc = next(c for c in scenarios.paper_cases() if c.name == name)
    x0 = np.array([a.start for a in sc.agents], float)
    return list(sc.params), sc.world, x0, f"narrow-way case {name} (published), centralized"


def circle_swap(n: int, radius: float = 4.0):
    """``n`` default agents on a circle swapping to the antipodal points, two circle obstacles."""
    agents, x0 = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        p = np.array([radius * math.cos(a), radius * math.sin(a)])
        heading = a + math.pi
        x0.append([p[0], p[1], heading, 0.0])
        agents.append(AgentParams(goal=(-p[0], -p[1], heading, 0.0)))
    world = World((-6.0, -6.0, 6.0, 6.0), (Circle((0.8, 0.9), 0.5), Circle((-1.2, -0.7), 0.4)))
    desc = (
        f"{n} default agents on a circle of radius {radius} m swapping to antipodal points "
        "(goal heading = initial heading, v = 0), boundary [-6,-6,6,6], circles "
        "(0.8,0.9) r0.5 and (-1.2,-0.7) r0.4, centralized"
    )
    return agents, world, np.array(x0), desc


# ----------------------------------------------------------------------------- ipgsim timing


def _timed(fn):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t


def solve_cold(params: GameParams, x0):
    return solve_game(params, x0, config=CONFIG)


def solve_warm(params: GameParams, x, U, duals, reg):
    return solve_game(params, x, U, config=WARM_CONFIG, duals0=duals, reg0=reg)


def solve_warm_first(params: GameParams, x0):
    """Cold solve with the warm-run settings: where a receding-horizon run starts."""
    return solve_game(params, x0, config=WARM_CONFIG)


def warm_reg(sol):
    """The regulariser carried over, clipped as the planners do (``planners._batched``)."""
    return jnp.clip(sol.reg, WARM_CONFIG.reg_min, 1.0)


def _sol_summary(sol) -> dict:
    return {
        "iterations": int(sol.iterations),
        "outer": int(sol.outer),
        "converged": bool(sol.converged),
        "cost": float(sol.cost),
        "max_violation": float(sol.max_violation),
    }


def warm_run(params: GameParams, x0: np.ndarray, sol0, steps: int):
    """One receding-horizon run from the solution ``sol0`` at ``x0`` (closed-loop settings).

    Returns per-step solve times (s), the solutions and the true states each solve started from.
    """
    n = x0.shape[0]
    x = jnp.asarray(x0, float).reshape(-1)
    sol = sol0
    times, sols, states = [], [], []
    for _ in range(steps):
        u0 = sol.U[0].reshape(n, 2)
        x = jax.block_until_ready(unicycle_step(x.reshape(n, 4), u0, TS).reshape(-1))
        U, duals = jax.block_until_ready(shift_warm_start(sol))
        reg = warm_reg(sol)
        sol, dt = _timed(lambda x=x, U=U, d=duals, r=reg: solve_warm(params, x, U, d, r))
        times.append(dt)
        sols.append(sol)
        states.append(np.asarray(x))
    return times, sols, states


def _fit(iters, times) -> dict:
    """Least-squares ``time = fixed + per_iter * iterations`` over the warm steps (ms)."""
    it = np.asarray(iters, float)
    if np.ptp(it) == 0:
        return {"fixed_ms": None, "per_iter_ms": None}
    A = np.stack([np.ones_like(it), it], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, 1e3 * np.asarray(times), rcond=None)
    return {"fixed_ms": float(a), "per_iter_ms": float(b)}


def bench_ipgsim(n: int, params: GameParams, x0: np.ndarray) -> tuple[dict, object, list]:
    log(f"[n{n}] compiling cold solver ...")
    _, t_first = _timed(lambda: solve_cold(params, x0))
    cold_times = []
    sol = None
    for _ in range(COLD_REPEATS[n]):
        sol, dt = _timed(lambda: solve_cold(params, x0))
        cold_times.append(dt)
    cold = statistics.median(cold_times)
    compile_cold = max(t_first - cold, 0.0)
    log(
        f"[n{n}] cold: {cold * 1e3:.2f} ms median, {sol.iterations} iters, outer {sol.outer}, "
        f"converged {bool(sol.converged)}, cost {float(sol.cost):.4f}; compile {compile_cold:.2f} s"
    )

    cold_res = {
        "cold_ms_median": 1e3 * cold,
        "cold_ms_min": 1e3 * min(cold_times),
        "iters_cold": int(sol.iterations),
        "outer_cold": int(sol.outer),
        "cold_converged": bool(sol.converged),
        "cold_cost": float(sol.cost),
        "cold_max_violation": float(sol.max_violation),
        "cold_ms_per_iter": 1e3 * cold / max(int(sol.iterations), 1),
        "cold_repeats": COLD_REPEATS[n],
        "compile_s_cold_call": compile_cold,
    }
    if n not in WARM_NS:
        return cold_res, sol, []

    # the warm call signature (closed-loop settings, duals and regulariser given) compiles
    # separately; its first solve starts as the planners' first step: zero controls, fresh
    # multipliers
    log(f"[n{n}] compiling warm solver ...")
    xf = jnp.asarray(x0, float).reshape(-1)
    U0 = jnp.zeros_like(sol.U)
    d0 = init_duals(GAME, params, rollout(GAME, params, xf, U0), U0, WARM_CONFIG)
    r0 = jnp.asarray(WARM_CONFIG.reg_init)
    sol_w0, t_first_w = _timed(lambda: solve_warm(params, xf, U0, d0, r0))
    _, t_second_w = _timed(lambda: solve_warm(params, xf, U0, d0, r0))
    compile_warm = max(t_first_w - t_second_w, 0.0)

    runs = []
    for r in range(WARM_REPEATS[n]):
        times, sols, states = warm_run(params, x0, sol_w0, WARM_STEPS)
        runs.append((times, [int(s.iterations) for s in sols]))
        log(
            f"[n{n}] warm run {r}: median {statistics.median(times) * 1e3:.2f} ms, "
            f"worst {max(times) * 1e3:.2f} ms, iters {runs[-1][1]}"
        )
    all_t = np.array([t for t, _ in runs])
    per_step = np.median(all_t, axis=0)
    per_step_min = all_t.min(axis=0)
    iters = runs[0][1]
    deterministic = all(r[1] == iters for r in runs)
    outer = [int(s.outer) for s in sols]
    conv = [bool(s.converged) for s in sols]
    worst_step = int(np.argmax(per_step))

    # diagnostic: cold solves at the true states of the warm run (same compiled cold solver)
    sub = slice(COLD_AT_STRIDE[n] - 1, None, COLD_AT_STRIDE[n])
    cold_at = [_timed(lambda x=x: solve_cold(params, x)) for x in states[sub]]
    c_it = [int(s.iterations) for s, _ in cold_at]
    c_ms = [1e3 * t for _, t in cold_at]
    excess = [
        (float(w.cost) - float(c.cost)) / abs(float(c.cost))
        for w, (c, _) in zip(sols[sub], cold_at, strict=True)
    ]
    log(
        f"[n{n}] cold at warm-run states: iters median {np.median(c_it)}, max {max(c_it)}; "
        f"ms median {np.median(c_ms):.2f}, max {max(c_ms):.2f}"
    )
    # which constraints the augmented Lagrangian worked on: multipliers / penalties by type
    m = int(params.world.circles.shape[0] + params.world.edges_a.shape[0])
    kinds = np.array(
        ["velocity"] * (2 * n)
        + ["boundary"] * (4 * n)
        + ["obstacle"] * (m * n)
        + ["body_overlap"] * (n * (n - 1) // 2)
    )
    lam_any = np.zeros(len(kinds), bool)
    for w in sols:
        lam_any |= (np.asarray(w.duals.lam) > 0).any(axis=0)
    mu_end = np.asarray(sols[-1].duals.mu).max(axis=0)
    al = {
        "outer_updates_total": int(sum(outer)),
        "stage_kinds_with_positive_multiplier": sorted(set(kinds[lam_any].tolist())),
        "stage_penalty_max_end": {k: float(mu_end[kinds == k].max()) for k in sorted(set(kinds))},
        "terminal_penalty_max_end": float(np.asarray(sols[-1].duals.mu_t).max()),
    }
    x_end = states[-1].reshape(n, 4)
    goal_err = float(np.linalg.norm(x_end[:, :2] - np.asarray(params.goal)[:, :2], axis=1).sum())
    res = cold_res | {
        "warm_ms_median": 1e3 * float(np.median(per_step)),
        "warm_ms_worst": 1e3 * float(per_step.max()),
        "warm_ms_p90": 1e3 * float(np.percentile(per_step, 90)),
        "warm_ms_median_of_min": 1e3 * float(np.median(per_step_min)),
        "iters_warm_median": float(np.median(iters)),
        "iters_warm_max": int(max(iters)),
        "iters_warm": iters,
        "outer_warm": outer,
        "warm_ms_steps": [round(1e3 * float(t), 3) for t in per_step],
        "warm_worst_step": worst_step,
        "warm_fit": _fit(iters, per_step),
        "warm_ms_per_iter_median": float(
            np.median([1e3 * t / max(i, 1) for t, i in zip(per_step, iters, strict=True)])
        ),
        "warm_start_iterations": int(sol_w0.iterations),
        "warm_not_converged_steps": int(sum(not c for c in conv)),
        "warm_max_violation": float(max(float(s.max_violation) for s in sols)),
        "warm_steps": WARM_STEPS,
        "warm_repeats": WARM_REPEATS[n],
        "warm_iters_deterministic": deterministic,
        "warm_augmented_lagrangian": al,
        "cold_at_warm_states": {
            "stride": COLD_AT_STRIDE[n],
            "iters_median": float(np.median(c_it)),
            "iters_max": int(max(c_it)),
            "ms_median": float(np.median(c_ms)),
            "ms_max": float(max(c_ms)),
            "warm_cost_excess_rel_median": float(np.median(excess)),
            "warm_cost_excess_rel_max": float(max(excess)),
            "not_converged": int(sum(not bool(s.converged) for s, _ in cold_at)),
        },
        "goal_error_sum_m": {
            "start": float(
                np.linalg.norm(x0[:, :2] - np.asarray(params.goal)[:, :2], axis=1).sum()
            ),
            "after_warm_run": goal_err,
        },
        "compile_s_warm_call": compile_warm,
    }
    return res, sol, states


# ----------------------------------------------------------------------------- CasADi / IPOPT


def build_ipopt(agents, world: World, x0: np.ndarray, params: GameParams, extra_opts=None):
    """The joint game of :mod:`ipgsim.game` (terminal="cost") as a multiple-shooting NLP.

    Decision variables ``w = [U_0..U_{T-1}, X_1..X_T]`` (``X_0 = x0`` fixed). Mirrors
    ``stage_cost`` / ``terminal_cost`` / ``_state_constraints``: input box at every stage,
    velocity bounds from stage 1, boundary / circle clearance / body overlap from stage 2, all
    at T; pair distances use ``safe_norm`` (``sqrt(d^2 + 1e-12)``) and the pair's ``d_safe``,
    ``D`` of :func:`ipgsim.core.agents.centralized_pairs`.
    """
    import casadi as ca

    n, T = len(agents), HORIZON
    eps = 1e-12
    rule = centralized_pairs(agents)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    goal = np.asarray(params.goal)
    Q, R, B = np.asarray(params.Q), np.asarray(params.R), np.asarray(params.B)
    Qf = np.asarray(params.Qf)
    rad = [a.radius for a in agents]
    bnd = world.boundary
    circles = [(c.center[0], c.center[1], c.radius) for c in world.circles]
    assert not world.polygons

    U = [ca.SX.sym(f"u{k}", 2 * n) for k in range(T)]
    X = [ca.DM(x0.reshape(-1))] + [ca.SX.sym(f"x{k}", 4 * n) for k in range(1, T + 1)]

    def step(x, u):
        out = []
        for i in range(n):
            px, py, th, v = x[4 * i], x[4 * i + 1], x[4 * i + 2], x[4 * i + 3]
            a, w = u[2 * i], u[2 * i + 1]
            out += [px + TS * v * ca.cos(th), py + TS * v * ca.sin(th), th + TS * w, v + TS * a]
        return ca.vertcat(*out)

    def dist(x, i, j):
        dx, dy = x[4 * i] - x[4 * j], x[4 * i + 1] - x[4 * j + 1]
        return ca.sqrt(dx * dx + dy * dy + eps)

    J = 0
    for k in range(T):
        x, u = X[k], U[k]
        for i in range(n):
            e = x[4 * i : 4 * i + 4] - goal[i]
            J += ca.dot(Q[i] * e, e) + ca.dot(R[i] * u[2 * i : 2 * i + 2], u[2 * i : 2 * i + 2])
            J += B[i] * ca.fmax(-x[4 * i + 3], 0)
        for i, j in pairs:
            gap = ca.fmin(dist(x, i, j) - rule.d_safe[i, j], 0)
            J += rule.D[i, j] * gap * gap
    for i in range(n):
        e = X[T][4 * i : 4 * i + 4] - goal[i]
        J += ca.dot(Qf[i] * e, e)

    g, lbg, ubg = [], [], []
    for k in range(T):  # dynamics
        g.append(X[k + 1] - step(X[k], U[k]))
        lbg += [0.0] * 4 * n
        ubg += [0.0] * 4 * n
    for k in range(2, T + 1):  # obstacles and body overlap (c <= 0)
        x = X[k]
        for i in range(n):
            for cx, cy, cr in circles:
                dx, dy = x[4 * i] - cx, x[4 * i + 1] - cy
                g.append(rad[i] - (ca.sqrt(dx * dx + dy * dy + eps) - cr))
                lbg.append(-ca.inf)
                ubg.append(0.0)
        for i, j in pairs:
            g.append(rad[i] + rad[j] - dist(x, i, j))
            lbg.append(-ca.inf)
            ubg.append(0.0)

    # simple bounds: input box; velocity from stage 1; boundary (linear in p) from stage 2
    lbx, ubx = [], []
    for _ in range(T):
        for a in agents:
            lbx += list(a.u_min)
            ubx += list(a.u_max)
    for k in range(1, T + 1):
        for i, a in enumerate(agents):
            pos = k >= 2
            lbx += [bnd[0] + rad[i] if pos else -ca.inf, bnd[1] + rad[i] if pos else -ca.inf]
            ubx += [bnd[2] - rad[i] if pos else ca.inf, bnd[3] - rad[i] if pos else ca.inf]
            lbx += [-ca.inf, a.v_bounds[0]]
            ubx += [ca.inf, a.v_bounds[1]]

    w = ca.vertcat(*U, *X[1:])
    nlp = {"x": w, "f": J, "g": ca.vertcat(*g)}
    opts = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.tol": IPOPT_TOL,
        "ipopt.constr_viol_tol": IPOPT_CONSTR_TOL,
        "ipopt.max_iter": IPOPT_MAX_ITER,
        "ipopt.linear_solver": "mumps",
        **(extra_opts or {}),
    }
    solver = ca.nlpsol("ipopt", "ipopt", nlp, opts)
    return solver, {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}


def evaluate(params: GameParams, x0: np.ndarray, U: np.ndarray, agents) -> dict:
    """Objective and constraint violation of controls ``U (T, 2N)``, states re-simulated."""
    U = jnp.asarray(U, float)
    X = rollout(GAME, params, jnp.asarray(x0, float).reshape(-1), U)
    lo = np.concatenate([a.u_min for a in agents])
    hi = np.concatenate([a.u_max for a in agents])
    box = float(np.max(np.maximum(np.maximum(lo - np.asarray(U), np.asarray(U) - hi), 0.0)))
    return {
        "J": float(objective(GAME, params, X, U)),
        "max_violation": max(float(max_violation(GAME, params, X, U)), box),
    }


def bench_ipopt(n: int, agents, world, x0, params, label: str = "", repeats=None) -> dict:
    """IPOPT vs ipgsim, both cold from zero controls at the joint state ``x0 (N, 4)``."""
    import casadi as ca

    T = HORIZON
    ipg_times = []
    repeats = IPOPT_REPEATS.get(n, 1) if repeats is None else repeats
    for _ in range(repeats + 2):
        ipg_sol, dt = _timed(lambda: solve_cold(params, x0))
        ipg_times.append(dt)
    ipg_cold_s = statistics.median(ipg_times)
    log(f"[n{n}{label}] building CasADi/IPOPT problem ...")
    t = time.perf_counter()
    solver, bounds = build_ipopt(agents, world, x0, params)
    build_s = time.perf_counter() - t
    # same initial guess as ipgsim's cold solve: zero controls, states rolled out (= x0)
    w0 = np.concatenate([np.zeros(T * 2 * n), np.tile(x0.reshape(-1), T)])
    times, res = [], None
    for r in range(repeats):
        t = time.perf_counter()
        res = solver(x0=w0, **bounds)
        times.append(time.perf_counter() - t)
        log(f"[n{n}{label}] ipopt run {r}: {times[-1]:.3f} s")
    stats = solver.stats()
    wopt = np.asarray(res["x"]).reshape(-1)
    U_ip = wopt[: T * 2 * n].reshape(T, 2 * n)
    X_ip = wopt[T * 2 * n :].reshape(T, 4 * n)
    X_sim = np.asarray(rollout(GAME, params, jnp.asarray(x0).reshape(-1), jnp.asarray(U_ip)))
    defect = float(np.max(np.abs(X_sim[1:] - X_ip)))
    ev_ip = evaluate(params, x0, U_ip, agents)
    ev_ipg = evaluate(params, x0, np.asarray(ipg_sol.U), agents)
    t_ip = statistics.median(times)
    gap = abs(ev_ip["J"] - ev_ipg["J"]) / abs(ev_ip["J"])
    out = {
        "ipopt_s_median": t_ip,
        "ipopt_s_runs": times,
        "ipopt_iterations": int(stats.get("iter_count", -1)),
        "ipopt_status": str(stats.get("return_status")),
        "ipopt_success": bool(stats.get("success")),
        "ipopt_build_s": build_s,
        "ipgsim_cold_s": ipg_cold_s,
        "ipgsim_iterations": int(ipg_sol.iterations),
        "ipgsim_converged": bool(ipg_sol.converged),
        "ipopt_ratio": t_ip / ipg_cold_s,
        "J_ipopt": ev_ip["J"],
        "J_ipopt_nlp": float(res["f"]),
        "J_ipgsim": ev_ipg["J"],
        "cost_gap_rel": gap,
        "max_violation_ipopt": ev_ip["max_violation"],
        "max_violation_ipgsim": ev_ipg["max_violation"],
        "ipopt_dynamics_defect": defect,
        "control_diff_max": float(np.max(np.abs(U_ip - np.asarray(ipg_sol.U)))),
        "position_diff_max_m": float(
            np.max(np.abs(X_sim - np.asarray(ipg_sol.X)).reshape(T + 1, n, 4)[..., :2])
        ),
        "ipopt_options": {
            "tol": IPOPT_TOL,
            "constr_viol_tol": IPOPT_CONSTR_TOL,
            "linear_solver": "mumps",
            "hessian": "exact",
            "formulation": "multiple shooting, SX",
        },
        "casadi_version": ca.__version__,
    }
    log(
        f"[n{n}{label}] ipopt {t_ip:.3f} s ({out['ipopt_iterations']} it, {out['ipopt_status']}), "
        f"ratio {out['ipopt_ratio']:.1f}, J ipopt {ev_ip['J']:.5f} vs ipgsim {ev_ipg['J']:.5f} "
        f"(gap {gap:.2e}), viol {ev_ip['max_violation']:.1e} / {ev_ipg['max_violation']:.1e}"
    )
    return out


# ----------------------------------------------------------------------------- main


LOAD0 = os.getloadavg()[0]


def main() -> None:
    t_start = time.perf_counter()
    try:
        import casadi  # noqa: F401

        have_casadi = True
    except ImportError:
        have_casadi = False
        log("casadi not installed (pip install -e '.[bench]'): skipping IPOPT comparison")

    out: dict = {}
    problems = {2: narrow_way(), 4: circle_swap(4), 8: circle_swap(8)}
    for n, (agents, world, x0, desc) in problems.items():
        params = centralized_game(agents, world, OPTIONS)
        res, sol, states = bench_ipgsim(n, params, x0)
        res["scenario"] = desc
        if have_casadi and n in IPOPT_REPEATS:
            res["ipopt"] = bench_ipopt(n, agents, world, x0, params)
            if n in IPOPT_MID:
                # a harder state: the true state after IPOPT_MID[n] receding-horizon steps
                k = IPOPT_MID[n]
                xm = states[k - 1].reshape(n, 4)
                res["ipopt_mid"] = bench_ipopt(n, agents, world, xm, params, f"@step{k}", 1)
                res["ipopt_mid"]["state_step"] = k
        out[f"n{n}"] = res

    n2 = out["n2"]
    out["compile_s"] = n2["compile_s_cold_call"] + n2["compile_s_warm_call"]
    out["compile_s_note"] = (
        "n2 cold-call (SolverConfig defaults) + warm-call (closed-loop settings) compile, first "
        "call minus steady call, tracing included; per-N figures in nK.compile_s_*"
    )
    ip = n2.get("ipopt")
    out["ipopt_ratio"] = ip["ipopt_ratio"] if ip else None
    out["cost_gap_rel"] = ip["cost_gap_rel"] if ip else None
    out["max_violation_ipopt"] = ip["max_violation_ipopt"] if ip else None
    out["max_violation_ipgsim"] = ip["max_violation_ipgsim"] if ip else None
    out["ipopt_problem"] = (
        "n2 scenario at its initial state, GameOptions(terminal='cost'), T=40, both cold from "
        "zero controls (states held at x0); per-N comparisons in nK.ipopt, harder mid-run states "
        "in nK.ipopt_mid"
    )
    out["ipopt_ratio_by_case"] = {}
    for k, v in list(out.items()):
        if not (isinstance(v, dict) and k.startswith("n")):
            continue
        for key, suffix in (("ipopt", ""), ("ipopt_mid", "_mid")):
            if key in v:
                out["ipopt_ratio_by_case"][f"{k}{suffix}"] = {
                    "ratio": v[key]["ipopt_ratio"],
                    "ipopt_success": v[key]["ipopt_success"],
                    "cost_gap_rel": v[key]["cost_gap_rel"],
                }
    targets = {
        "warm_n2_median_ms<=1": n2["warm_ms_median"] <= 1.0,
        "cold_n2_ms<=15": n2["cold_ms_median"] <= 15.0,
        "warm_n8_median_ms<=15": out["n8"]["warm_ms_median"] <= 15.0,
        "ipopt_ratio>=20": bool(ip and ip["ipopt_ratio"] >= 20),
        "cost_gap_rel<=0.01": bool(ip and ip["cost_gap_rel"] <= 0.01),
    }
    out["targets_met"] = targets
    out["meta"] = {
        "loadavg_start_end": [LOAD0, os.getloadavg()[0]],
        "jax_version": jax.__version__,
        "jaxlib_version": getattr(jax.lib, "__version__", None) or _jaxlib_version(),
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "x64": bool(jax.config.jax_enable_x64),
        "solver_config": asdict(CONFIG),
        "solver_config_use": "cold solves and the IPOPT comparison",
        "warm_solver_config": asdict(WARM_CONFIG),
        "warm_solver_config_source": WARM_CONFIG_SOURCE,
        "warm_start_rule": (
            "previous solution shifted by one step (controls and stage multipliers), "
            "regulariser carried over clipped to [reg_min, 1], as ipgsim.planning.planners "
            "does; the "
            "run starts from zero controls and fresh multipliers"
        ),
        "game_options": asdict(OPTIONS),
        "horizon": HORIZON,
        "warm_steps": WARM_STEPS,
        "timing": (
            "wall clock, jax.block_until_ready, compile excluded; a shared machine inflates "
            "medians: compare *_min figures and loadavg"
        ),
    }
    out["wall_s"] = time.perf_counter() - t_start
    log(f"done in {out['wall_s']:.1f} s")
    print(json.dumps(out))


def _jaxlib_version() -> str | None:
    try:
        import jaxlib

        return jaxlib.__version__
    except Exception:  # pragma: no cover
        return None


if __name__ == "__main__":
    main()
