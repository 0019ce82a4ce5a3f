"""The neighbour limit's trade: crowd outcomes against speed, per ``max_neighbors``.

Run: ``python benchmarks/studies/neighbors.py [--neighbors 1,2,3,4] [--row-solves vmap,map]
[--jobs 2] [--quick]``. Progress goes to stderr; the last line of stdout is one JSON object:

* ``runs``: for each setting (``K:rows``, ``PlannerConfig(max_neighbors=K, row_solves=rows)``)
  and built-in crowd (``counterflow_16``, ``corridor_crowd``, ``circle_swap_8``,
  ``circle_swap_16``), the outcome, its time, the collision's depth, the smallest gap between
  two bodies (centre distance minus both radii, m; negative: they overlapped, which the
  collision rule counts beyond 0.15 m), wall ms per step and the real-time factor (simulated
  over wall time). Each run goes whole (up to the scenario's limit, ``--time`` to change it;
  a run cut short there reads ``deadlock``) twice in one worker; the second is timed (the
  first compiles every shape it meets, rescues included: ``first_run_wall_s``);
* ``realtime_factor_16``: per setting, that of ``counterflow_16`` (the 16-agent crowd every
  setting measured so far gets through; issue #6's target is >= 2 on 2 cores);
* ``meta``: versions, load average, the settings (K values, rows, cases, jobs, time limit).

Every worker runs single-threaded (``executors.worker_setup``); on 2 cores the whole run
takes about 8 minutes, and ``--quick`` (1 s runs, K 1 and 4, map only) checks the script in
under one. The table under "The neighbour limit" in docs/performance.md is this
benchmark's ``runs``.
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

CASES = ("counterflow_16", "corridor_crowd", "circle_swap_8", "circle_swap_16")
ROWS = ("vmap", "map")


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _init() -> None:
    from ipgsim.runtime.process import worker_setup

    worker_setup()


def _run(task: tuple[int, str, str, float | None]) -> dict:
    """Two whole runs of one (K, rows, case); the figures of the second."""
    import numpy as np

    from ipgsim.planning.planners import PlannerConfig
    from ipgsim.scenarios.schema import load_scenario
    from ipgsim.sim.loop import SimConfig, run

    k, rows, case, max_time = task
    sc = load_scenario(case)
    planner = PlannerConfig(max_neighbors=k, row_solves=rows)  # type: ignore[arg-type]
    config = SimConfig(max_time=max_time, record_plans=False, planner=planner)
    first = run(sc, config)
    ep = run(sc, config)
    o = ep.outcome(max_time)
    pos = ep.states[:, :, :2]
    radii = np.array([a.params.radius for a in sc.agents])
    gap = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1) - (radii[:, None] + radii)
    i = np.arange(sc.n_agents)
    gap[:, i, i] = np.inf  # not an agent with itself
    simulated = ep.n_steps * sc.ts
    return {
        "setting": f"{k}:{rows}",
        "case": case,
        "status": o.status,
        "time_s": o.completion_time if o.status == "success" else o.end_time,
        "depth_m": None if o.collision is None else round(float(o.collision.depth), 3),
        "min_gap_m": round(float(gap.min()), 3),
        "ms_per_step": round(1e3 * ep.wall_s / ep.n_steps, 1),
        "realtime_factor": round(simulated / ep.wall_s, 3),
        "first_run_wall_s": round(first.wall_s, 1),
    }


def _ints(text: str, ap: argparse.ArgumentParser) -> list[int]:
    try:
        out = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        ap.error(f"--neighbors: {text!r} is not a comma list of whole numbers")
    if not out or min(out) < 1:
        ap.error(f"--neighbors: {text!r}: each value must be >= 1")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--neighbors", default="1,2,3,4", help="max_neighbors values")
    ap.add_argument("--row-solves", default="vmap,map", help="row_solves values")
    ap.add_argument("--cases", default=",".join(CASES), help="built-in scenarios")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--time", type=float, help="run length (s); default the scenario's limit")
    ap.add_argument("--quick", action="store_true", help="1 s runs; K 1 and 4, map only")
    args = ap.parse_args()
    ks = [1, 4] if args.quick else _ints(args.neighbors, ap)
    rows = ["map"] if args.quick else [r.strip() for r in args.row_solves.split(",") if r.strip()]
    for r in rows:
        if r not in ROWS:
            ap.error(f"--row-solves: {r!r} is not one of {', '.join(ROWS)}")
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    max_time = 1.0 if args.quick else args.time
    # the slowest (largest K, vmapped) first, so two workers finish together
    tasks = [(k, r, c, max_time) for k in sorted(ks, reverse=True) for r in rows for c in cases]
    t0 = time.perf_counter()
    runs = []
    with mp.get_context("spawn").Pool(args.jobs, initializer=_init) as pool:
        for n, o in enumerate(pool.imap_unordered(_run, tasks)):
            runs.append(o)
            log(
                f"{n + 1}/{len(tasks)} {o['setting']} {o['case']}: {o['status']} "
                f"{o['time_s']} s, {o['ms_per_step']} ms/step"
            )
    settings = [f"{k}:{r}" for k in ks for r in rows]
    result = {
        "runs": {s: {o["case"]: o for o in runs if o["setting"] == s} for s in settings},
        "realtime_factor_16": {
            s: o["realtime_factor"]
            for s in settings
            for o in runs
            if o["setting"] == s and o["case"] == "counterflow_16"
        },
        "meta": run_meta(
            t0, neighbors=ks, row_solves=rows, cases=cases, jobs=args.jobs, time_limit=max_time
        ),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
