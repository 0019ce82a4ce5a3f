"""Crowd benchmark: dense 16-agent circle swaps under ``PlannerConfig.max_obstacle_agents``.

Run: ``python benchmarks/studies/crowd.py [--settings 0,4,all] [--jobs 2] [--quick]``. Progress goes
to stderr; the last line of stdout is one JSON object:

* ``outcomes``: for each setting (``0``, ``4``, ``all``) and case (the built-in
  ``circle_swap_16`` and ``circle_swap(16, rng)`` with seeds 1 and 2), the outcome, its time,
  the deepest overlap of two bodies at a collision (m; the rule counts more than 0.15 m), the
  closest two bodies came (centre distance, m), the wall time and the fraction of steps with a
  rescue;
* ``step_ms``: for each setting, wall ms per step over the first ``--cost-time`` seconds of the
  un-jittered ``circle_swap(N)``, N = 8 and 16: the second of two identical runs in one
  worker (the first compiles the shapes it meets, rescues included; ``first_run_ms``);
* ``meta``: versions, load average, the settings.

Each (setting, case) runs whole (up to the scenario's 25 s limit, ``--time`` to change it) in a
pool of ``--jobs`` single-threaded worker processes. Measured on 2 cores (2026-12-16): the nine
full runs take 3-6 minutes each; ``--quick`` (1 s runs, 0.3 s of step cost) checks the script
in about 5 minutes. The "Crowds" table of docs/performance.md is this benchmark's ``outcomes``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/_meta.py

from _meta import run_meta  # noqa: E402

CASES = ("builtin", "1", "2")
SIZES = (8, 16)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _init() -> None:
    from ipgsim.runtime.process import worker_setup

    worker_setup()


def _setting(text: str) -> int | None:
    return None if text == "all" else int(text)


def _scenario(case: str, n: int = 16):
    import numpy as np

    from ipgsim.scenarios.families import circle_swap
    from ipgsim.scenarios.schema import load_scenario

    if case == "builtin":
        return load_scenario("circle_swap_16")
    if case == "plain":
        return circle_swap(n)
    return circle_swap(n, np.random.default_rng(int(case)))


def _config(setting: str, max_time: float | None):
    from ipgsim.planning.planners import PlannerConfig
    from ipgsim.sim.loop import SimConfig

    planner = PlannerConfig(max_obstacle_agents=_setting(setting))
    return SimConfig(max_time=max_time, record_plans=False, planner=planner)


def _outcome(task: tuple[str, str, float | None]) -> dict:
    """One whole run: ``(setting, case, time limit or None)``."""
    import numpy as np

    setting, case, max_time = task
    sc = _scenario(case)
    t0 = time.perf_counter()
    ep = _run(sc, _config(setting, max_time))
    wall = time.perf_counter() - t0
    o = ep.outcome(max_time)
    pos = ep.states[:, :, :2]
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    i = np.arange(sc.n_agents)
    d[:, i, i] = np.inf  # not an agent with itself
    its = np.asarray(ep.iterations)
    return {
        "setting": setting,
        "case": case,
        "status": o.status,
        "time_s": o.completion_time if o.status == "success" else o.end_time,
        "depth_m": None if o.collision is None else round(float(o.collision.depth), 3),
        "closest_centres_m": round(float(d.min()), 3),
        "wall_s": round(wall, 1),
        "rescue_step_fraction": round(float((its > 30).any(axis=1).mean()), 2),
    }


def _step_ms(task: tuple[str, int, float]) -> dict:
    """Wall ms per step of the un-jittered swap of ``n`` agents over ``sim_time`` s."""
    setting, n, sim_time = task
    sc = _scenario("plain", n)
    # the first run compiles every shape it meets (rescues of 1, 2, 4... rows included);
    # the second, identical run is the one timed
    first = _run(sc, _config(setting, sim_time))
    ep = _run(sc, _config(setting, sim_time))
    return {
        "setting": setting,
        "n": n,
        "ms": round(1e3 * ep.wall_s / ep.n_steps, 1),
        "first_run_ms": round(1e3 * first.wall_s / first.n_steps, 1),
    }


def _run(sc, config):
    from ipgsim.sim.loop import run

    return run(sc, config)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--settings", default="0,4,all", help="max_obstacle_agents values")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--time", type=float, help="run length (s); default the scenario's limit")
    ap.add_argument("--cost-time", type=float, default=2.0, help="simulated s of step cost")
    ap.add_argument("--quick", action="store_true", help="1 s runs and 0.3 s of step cost")
    ap.add_argument("--parts", default="outcomes,cost", help="comma list: outcomes, cost")
    args = ap.parse_args()
    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    for s in settings:
        if s != "all" and not (s.isdigit()):
            ap.error(f"--settings: {s!r} is neither a whole number nor 'all'")
    max_time = 1.0 if args.quick else args.time
    cost_time = 0.3 if args.quick else args.cost_time
    parts = {p.strip() for p in args.parts.split(",")}
    runs = [(s, c, max_time) for s in settings for c in CASES] if "outcomes" in parts else []
    costs = [(s, n, cost_time) for s in settings for n in SIZES] if "cost" in parts else []
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs, initializer=_init) as pool:
        outs = []
        for k, o in enumerate(pool.imap_unordered(_outcome, runs)):
            outs.append(o)
            log(f"{k + 1}/{len(runs)} {o['setting']} {o['case']}: {o['status']} {o['time_s']} s")
        steps = []
        for k, r in enumerate(pool.imap_unordered(_step_ms, costs)):
            steps.append(r)
            log(f"step cost {k + 1}/{len(costs)} {r['setting']} N={r['n']}: {r['ms']} ms")
    result = {
        "outcomes": {s: {o["case"]: o for o in outs if o["setting"] == s} for s in settings},
        "step_ms": {
            s: {str(r["n"]): r["ms"] for r in steps if r["setting"] == s} for s in settings
        },
        "first_run_ms": {
            s: {str(r["n"]): r["first_run_ms"] for r in steps if r["setting"] == s}
            for s in settings
        },
        "meta": run_meta(t0, jobs=args.jobs, time_limit=max_time, cost_time_s=cost_time),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
