"""Convergence of the closed loop's solves (issue #38): how often a solve meets its tolerance,
how many iterations it takes, and how much the outcomes depend on rounding.

Run: ``python benchmarks/convergence.py [--random 200] [--jobs 2]
[--variant NAME=KEY=VALUE[,KEY=VALUE]]``. IPG agents, closed loop, the 20 published cases and
``--random`` random narrow-way cases (seed 0, drawn as ``ipgsim bench --cases random`` draws
them), each recorded for 10 s; every variant (solver or planner settings, as
``benchmarks/studies/solver_variants.py`` takes them) runs beside today's settings
(``today``) in the same run. Progress goes to stderr; the last line of stdout is one JSON
object with, per setting:

* ``converged_fraction``: solves that met the tolerance before the iteration cap;
* ``iterations_per_solve_median``, ``iterations_per_step_mean`` (both egos together);
* ``ipg_step_ms``: median over episodes of wall time per step (planning and the loop; each
  worker compiles on a 1 s episode first);
* ``flip_fraction``: the fraction of the random cases whose outcome at 10 s (success,
  deadlock, collision) changes when every start is moved by 1e-9 m in x;
* ``paper`` and ``random``: success / deadlock / collision counts and, on the published
  cases, the mean completion time;
* ``line_search_failure_fraction``, ``trial_rollouts_per_iteration``: null (the solver does
  not report them yet);
* ``targets``: the issue's, and whether each is met.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _meta.py

from _meta import run_meta, setting_overrides  # noqa: E402

os.environ.setdefault("IPGSIM_CACHE", "")
TIME_LIMIT = 10.0
SHIFT = 1e-9  # m


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _init() -> None:
    """One thread per library, then a short IPG episode to compile the step's shapes, so
    that no timed episode includes compilation."""
    from ipgsim.runtime import process

    process.worker_setup("")
    from ipgsim.scenarios.paper import paper_cases
    from ipgsim.sim.loop import SimConfig, run

    run(replace(paper_cases()[0], time_limit=1.0).with_method("ipg"), SimConfig())


def _one(task):
    """``(setting name, planner overrides, solver overrides, case key, scenario)`` -> stats."""
    name, planner_kw, solver_kw, key, sc = task
    import numpy as np

    from ipgsim.planning.planners import CLOSED_LOOP_SOLVER, PlannerConfig
    from ipgsim.sim.loop import SimConfig, run

    solver = replace(CLOSED_LOOP_SOLVER, **solver_kw)
    config = SimConfig(max_time=TIME_LIMIT, planner=PlannerConfig(solver=solver, **planner_kw))
    ep = run(sc.with_method("ipg"), config)
    o = ep.outcome(TIME_LIMIT)
    return {
        "setting": name,
        "key": key,
        "status": o.status,
        "completion_time": o.completion_time,
        "iterations": np.asarray(ep.iterations).ravel().tolist(),
        "converged": np.asarray(ep.converged).ravel().astype(int).tolist(),
        "steps": int(ep.n_steps),
        "wall_s": float(ep.wall_s),
        "iterations_per_step": np.asarray(ep.iterations).sum(axis=1).tolist(),
    }


def _cases(n_random: int):
    from ipgsim.scenarios.paper import paper_cases
    from ipgsim.storage.dataset import spec_from_options

    out = [(("paper", sc.name), sc) for sc in paper_cases()]
    if n_random:
        spec = spec_from_options("narrow_way", n_random, 0, ["ipg"], 1, None, None)
        for k in range(n_random):
            sc = spec.case(k)
            out.append((("random", sc.name), sc))
            moved = tuple(replace(a, start=(a.start[0] + SHIFT, *a.start[1:])) for a in sc.agents)
            out.append((("moved", sc.name), replace(sc, agents=moved)))
    return out


def _summary(rows: list[dict]) -> dict:
    its = [i for r in rows if r["key"][0] != "moved" for i in r["iterations"]]
    conv = [c for r in rows if r["key"][0] != "moved" for c in r["converged"]]
    per_step = [s for r in rows if r["key"][0] != "moved" for s in r["iterations_per_step"]]
    step_ms = [1e3 * r["wall_s"] / r["steps"] for r in rows if r["steps"]]
    by = {(r["key"][0], r["key"][1]): r for r in rows}

    def counts(kind):
        rs = [r for r in rows if r["key"][0] == kind]
        c = {s: sum(r["status"] == s for r in rs) for s in ("success", "deadlock", "collision")}
        done = [r["completion_time"] for r in rs if r["status"] == "success"]
        mean = statistics.fmean(done) if done else None
        return {**c, "cases": len(rs), "mean_completion_s": mean}

    randoms = [name for kind, name in by if kind == "random"]
    flips = [n for n in randoms if by[("random", n)]["status"] != by[("moved", n)]["status"]]
    return {
        "converged_fraction": sum(conv) / len(conv) if conv else None,
        "iterations_per_solve_median": statistics.median(its) if its else None,
        "iterations_per_step_mean": statistics.fmean(per_step) if per_step else None,
        "ipg_step_ms": statistics.median(step_ms) if step_ms else None,
        "flip_fraction": len(flips) / len(randoms) if randoms else None,
        "flipped_cases": sorted(flips),
        "line_search_failure_fraction": None,
        "trial_rollouts_per_iteration": None,
        "paper": counts("paper"),
        "random": counts("random"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=200, help="random cases (0: none)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        help="NAME=KEY=VALUE[,KEY=VALUE]: solver or planner settings run beside today's",
    )
    args = ap.parse_args()
    t0 = time.perf_counter()
    settings = {"today": ({}, {})}
    for v in args.variant:
        name, _, items = v.partition("=")
        solver_kw, planner_kw = setting_overrides(items.split(","), planner_fields=True)
        settings[name] = (planner_kw, solver_kw)
    cases = _cases(args.random)
    tasks = [(name, pk, sk, key, sc) for name, (pk, sk) in settings.items() for key, sc in cases]
    log(f"{len(tasks)} episodes ({len(cases)} cases x {len(settings)} settings), {args.jobs} jobs")
    rows: list[dict] = []
    with mp.get_context("spawn").Pool(args.jobs, initializer=_init) as pool:
        for i, r in enumerate(pool.imap_unordered(_one, tasks, chunksize=2)):
            rows.append(r)
            if (i + 1) % 20 == 0:
                log(f"{i + 1}/{len(tasks)} episodes")
    result = {name: _summary([r for r in rows if r["setting"] == name]) for name in settings}
    for name, s in result.items():
        today = result["today"]
        s["targets"] = {
            "converged_fraction>=0.95": (s["converged_fraction"] or 0) >= 0.95,
            "iterations_per_solve_median<=8": (s["iterations_per_solve_median"] or 99) <= 8,
            "ipg_step_ms<=2": (s["ipg_step_ms"] or 99) <= 2,
            "flip_fraction<=today/3": (
                None
                if today["flip_fraction"] is None or name == "today"
                else s["flip_fraction"] <= today["flip_fraction"] / 3
            ),
            "paper_ipg_20/0/0": s["paper"]["success"] == 20,
        }
    result["meta"] = run_meta(t0, jobs=args.jobs, random=args.random, time_limit=TIME_LIMIT)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
