"""Closed-loop A/B of closed-loop solver and planner settings: outcomes, arrival times,
iterations, speed.

Every change to the solver's iterations moves knife-edge outcomes (docs/performance.md), so
a faster setting has to be judged on the published cases and on fresh random ones, not on
replayed solves alone. This script runs the ``ipg`` planner with the default
:data:`ipgsim.planning.planners.CLOSED_LOOP_SOLVER` and with each variant you name, on the same
cases, in two worker processes (each on a CPU of its own); a variant's KEY is a field of
:class:`ipgsim.solver.ilqr.SolverConfig` or of :class:`ipgsim.planning.planners.PlannerConfig`
(for example
``rescue_iter``), or ``horizon`` (the scenario's planning horizon, steps; the published cases
plan over 40). It prints one JSON object as its
last line: per variant the success / deadlock / collision counts, the mean completion time of
its successes, iterations and wall milliseconds per step, and the cases that did not succeed.

Usage::

    python benchmarks/studies/solver_variants.py --variant cap=penalty_max=1e4 \\
        [--variant NAME=KEY=VALUE[,KEY=VALUE...]] [--cases paper|random] [--count N]
        [--seed S] [--time-limit 10] [--jobs 2]

Each worker compiles and runs two published cases with every variant before its timed
episodes, so compilation stays out of the per-step figures.
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing as mp
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/_meta.py


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# Scenario settings a variant may change (the rest of a scenario is the case itself).
SCENARIO_KEYS = ("horizon",)


def parse_variant(text: str) -> tuple[str, tuple[dict, dict, dict]]:
    """``NAME=KEY=VALUE[,KEY=VALUE...]`` -> (name, (SolverConfig, PlannerConfig, Scenario
    overrides))."""
    from _meta import setting_overrides

    name, sep, rest = text.partition("=")
    if not sep or not name or not rest:
        raise ValueError(f"--variant {text!r}: expected NAME=KEY=VALUE[,KEY=VALUE...]")
    items = rest.split(",")
    scenario: dict = {}
    try:
        for item in [i for i in items if i.partition("=")[0] in SCENARIO_KEYS]:
            key, _, value = item.partition("=")
            try:
                scenario[key] = int(value)
            except ValueError:
                raise ValueError(f"{item!r}: {key} takes a whole number of steps") from None
            if not 1 <= scenario[key] <= 1000:
                raise ValueError(f"{item!r}: {key} must be 1..1000")
        rest_items = [i for i in items if i.partition("=")[0] not in SCENARIO_KEYS]
        try:
            solver, planner = setting_overrides(rest_items) if rest_items else ({}, {})
        except ValueError as e:
            if "expected KEY=VALUE" in str(e):
                raise ValueError(f"{e}, or {' or '.join(SCENARIO_KEYS)}") from None
            raise
        return name, (solver, planner, scenario)
    except ValueError as e:
        raise ValueError(f"--variant {text!r}: {e}") from None


@functools.lru_cache(1)
def _cases(kind: str, count: int, seed: int):
    from ipgsim import scenarios

    if kind == "paper":
        return scenarios.paper_cases()[:count]
    return scenarios.random_narrow_way(count, seed)


_VARIANTS: dict[str, tuple[dict, dict, dict]] = {}
_SPEC: tuple = ()


def _planner(over: tuple[dict, dict, dict]):
    from ipgsim.planning.planners import CLOSED_LOOP_SOLVER, PlannerConfig

    solver, planner, _ = over
    return PlannerConfig(solver=replace(CLOSED_LOOP_SOLVER, **solver), **planner)


def _scenario(sc, over: tuple[dict, dict, dict]):
    return replace(sc, **over[2]).with_method("ipg")


def _episode(case: int, name: str, time_limit: float) -> dict:
    from ipgsim.sim.loop import SimConfig, run

    cfg = SimConfig(max_time=time_limit, planner=_planner(_VARIANTS[name]))
    sc = _scenario(_cases(*_SPEC)[case], _VARIANTS[name])
    t = time.perf_counter()
    ep = run(sc, cfg)
    wall = time.perf_counter() - t
    o = ep.outcome(time_limit)  # the limit asked for, not the scenario's own (10 s)
    return {
        "case": sc.name,
        "variant": name,
        "status": o.status,
        "completion_s": o.completion_time,
        "wall_s": wall,
        "steps": ep.n_steps,
        "iterations": float(ep.iterations.sum()),
    }


def _setup(variants, spec, time_limit, cores) -> None:
    global _VARIANTS, _SPEC
    from ipgsim.runtime import process

    process.worker_setup("", core=None if cores is None else cores.get(timeout=5))
    _VARIANTS, _SPEC = dict(variants), spec
    from ipgsim import scenarios
    from ipgsim.sim.loop import SimConfig, run

    for over in _VARIANTS.values():  # compile every shape, rescues too, untimed
        for sc in scenarios.paper_cases()[:2]:
            run(_scenario(sc, over), SimConfig(max_time=time_limit, planner=_planner(over)))


def _task(item) -> dict:
    return _episode(*item)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=KEY=VALUE[,...]")
    ap.add_argument("--cases", choices=("paper", "random"), default="paper")
    ap.add_argument("--count", type=int, default=20, help="cases (paper: the first N of 20)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random cases")
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    try:
        variants = [("default", ({}, {}, {}))] + [parse_variant(v) for v in args.variant]
        for name, over in variants:  # the settings' own checks, before any work
            try:
                _planner(over)
            except (TypeError, ValueError) as e:
                raise ValueError(f"--variant {name}: {e}") from None
    except ValueError as e:
        sys.exit(str(e))
    names = [n for n, _ in variants]
    if len(set(names)) != len(names):
        sys.exit("variant names must differ (and not be 'default')")
    spec = (args.cases, args.count, args.seed)
    n_cases = len(_cases(*spec))
    items = [(i, n, args.time_limit) for i in range(n_cases) for n in names]

    ctx = mp.get_context("spawn")
    from ipgsim.runtime.process import worker_cores

    cores = None
    if worker_cores(args.jobs):
        cores = ctx.Queue()
        for c in worker_cores(args.jobs):
            cores.put(c)
    t0 = time.perf_counter()
    results = []
    init = (variants, spec, args.time_limit, cores)
    with ctx.Pool(args.jobs, initializer=_setup, initargs=init) as pool:
        for k, r in enumerate(pool.imap_unordered(_task, items)):
            results.append(r)
            log(f"{k + 1}/{len(items)} {r['variant']} {r['case']}: {r['status']}")
    out: dict = {
        "cases": args.cases,
        "count": n_cases,
        "seed": args.seed if args.cases == "random" else None,
        "time_limit": args.time_limit,
        "wall_s": round(time.perf_counter() - t0, 1),
        "variants": {},
    }
    for name, over in variants:
        rs = [r for r in results if r["variant"] == name]
        status = [r["status"] for r in rs]
        done = [r["completion_s"] for r in rs if r["status"] == "success"]
        steps = sum(r["steps"] for r in rs)
        out["variants"][name] = {
            "solver": over[0],
            "planner": over[1],
            "scenario": over[2],
            "success": status.count("success"),
            "deadlock": status.count("deadlock"),
            "collision": status.count("collision"),
            "mean_completion_s": round(sum(done) / len(done), 3) if done else None,
            "iterations_per_step": round(sum(r["iterations"] for r in rs) / max(steps, 1), 2),
            "ms_per_step": round(1e3 * sum(r["wall_s"] for r in rs) / max(steps, 1), 2),
            "not_success": sorted((r["case"], r["status"]) for r in rs if r["status"] != "success"),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
