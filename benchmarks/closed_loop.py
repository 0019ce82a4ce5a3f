"""Closed-loop benchmark: the published-case Table I (4 methods x 20 cases) and real-time factor.

Run: ``python benchmarks/closed_loop.py [--cases N] [--time-limit S]``. Progress goes to stderr;
the last line of stdout is one JSON object:

* ``compile_s``: wall time of one short warm-up episode per method (compiles every solver
  shape the table needs; the persistent compilation cache is switched off here so the figure
  is a cold compile);
* ``table_wall_s``: wall time of the whole table after the warm-up (compilation excluded);
* ``table``: the Table I figures, to check that the timed runs are the real ones;
* ``realtime_factor_ipg_2agents``: simulated seconds / wall seconds over the IPG runs;
* ``per_method``: wall time, steps and solver iterations per method;
* ``targets``: the issue's targets (table <= 60 s on 2 cores, >= 50x real time) and whether
  they were met.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace

os.environ.setdefault("IPGSIM_CACHE", "")

import jax  # noqa: E402

import ipgsim  # noqa: E402,F401
from ipgsim import experiments, scenarios  # noqa: E402
from ipgsim.sim import SimConfig, run  # noqa: E402


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=20, help="number of published cases")
    ap.add_argument("--time-limit", type=float, default=10.0)
    args = ap.parse_args()
    cases = scenarios.paper_cases()[: args.cases]
    methods = experiments.TABLE_METHODS
    config = SimConfig(max_time=args.time_limit)

    t0 = time.perf_counter()
    for m in methods:  # warm-up: compile every shape once on a 0.3 s episode
        run(replace(cases[0], time_limit=0.3).with_method(m), SimConfig())
    compile_s = time.perf_counter() - t0
    log(f"warm-up (compilation) {compile_s:.1f} s")

    results, per_method = [], {m: {"wall_s": 0.0, "steps": 0, "iterations": 0.0} for m in methods}
    t0 = time.perf_counter()
    for i, sc in enumerate(cases):
        for m in methods:
            t = time.perf_counter()
            ep = run(sc.with_method(m), config)
            w = time.perf_counter() - t
            results.append(experiments.summarize_episode(ep, m, [args.time_limit]))
            pm = per_method[m]
            pm["wall_s"] += w
            pm["steps"] += ep.n_steps
            pm["iterations"] += float(ep.iterations.sum())
        log(f"case {i + 1}/{len(cases)} done, {time.perf_counter() - t0:.1f} s")
    table_wall = time.perf_counter() - t0
    tab = experiments.table(results, args.time_limit, methods)
    ipg = per_method["ipg"]
    sim_s = ipg["steps"] * cases[0].ts
    rtf = sim_s / ipg["wall_s"] if ipg["wall_s"] else float("nan")
    for pm in per_method.values():
        pm["ms_per_step"] = 1e3 * pm["wall_s"] / max(pm["steps"], 1)
        pm["iterations_per_step"] = pm["iterations"] / max(pm["steps"], 1)
    out = {
        "compile_s": round(compile_s, 2),
        "table_wall_s": round(table_wall, 2),
        "cases": len(cases),
        "methods": list(methods),
        "table": {
            m: {k: tab[m][k] for k in ("success", "deadlock", "collision", "aet_s")}
            for m in methods
        },
        "realtime_factor_ipg_2agents": round(rtf, 3),
        "per_method": per_method,
        "targets": {
            "table_wall_s<=60": table_wall <= 60,
            "realtime_factor>=50": rtf >= 50,
        },
        "meta": {
            "jax": jax.__version__,
            "devices": [str(d) for d in jax.devices()],
            "cpu_count": os.cpu_count(),
            "time_limit": args.time_limit,
            "load_avg": os.getloadavg(),
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
