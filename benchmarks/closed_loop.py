"""Closed-loop benchmark: the published-case Table I (4 methods x 20 cases) and real-time factor.

Run: ``python benchmarks/closed_loop.py [--jobs J] [--cases N] [--time-limit S]``. Progress
goes to stderr; the last line of stdout is one JSON object:

* ``jobs``: worker processes (default 2: the issue's target is for 2 CPU cores; ``--jobs 1``
  runs everything in this process);
* ``compile_s``: the longest wall time a worker spent on one short warm-up episode per
  method (that compiles the solver shapes of a step; the persistent compilation cache is
  switched off here, so the figure is a cold compile);
* ``warmup_s``: each worker then also runs the first ``--warmup-cases`` cases (default 3) with
  every method, which compiles the rarer shapes (rescue solves of one or two rows), so that
  the timed table is free of compilation; the longest worker's total;
* ``table_wall_s``: wall time of the whole table after every worker's warm-up (a barrier
  holds the workers until all are warm): first task start to last task end;
* ``table``: the Table I figures, to check that the timed runs are the real ones;
* ``realtime_factor_ipg_2agents``: simulated seconds / wall seconds over the IPG episodes
  (each episode's own wall time, in its worker);
* ``per_method``: wall time, steps and solver iterations per method (summed over workers);
* ``targets``: the issue's targets (table <= 60 s on 2 cores, >= 50x real time) and whether
  they were met (the table's: null unless the whole table ran, 20 cases at 10 s).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import replace

os.environ.setdefault("IPGSIM_CACHE", "")

_BARRIER = None
_WARM: dict = {}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _setup(barrier, methods, warmup_cases, time_limit, cores=None) -> None:
    """Pool initializer: one thread per library and a CPU of its own (from the queue
    ``cores``, as the package's own worker pools do), compile, warm up, then wait for the
    others."""
    global _BARRIER
    from ipgsim.runtime import process

    process.worker_setup("", core=None if cores is None else cores.get(timeout=5))
    from ipgsim import scenarios
    from ipgsim.sim.loop import SimConfig, run

    cases = scenarios.paper_cases()
    t0 = time.perf_counter()
    for m in methods:  # every shape of an ordinary step, on a 0.3 s episode
        run(replace(cases[0], time_limit=0.3).with_method(m), SimConfig())
    _WARM["compile_s"] = time.perf_counter() - t0
    for sc in cases[:warmup_cases]:  # rescues of one and two rows, stall detours
        for m in methods:
            run(sc.with_method(m), SimConfig(max_time=time_limit))
    _WARM["warmup_s"] = time.perf_counter() - t0
    _BARRIER = barrier
    barrier.wait()


def _task(item):
    """Run one (case, method); return its summary and timings."""
    from ipgsim import scenarios
    from ipgsim.analysis import experiments
    from ipgsim.sim.loop import SimConfig, run

    i, m, time_limit = item
    sc = scenarios.paper_cases()[i]
    start = time.time()
    t = time.perf_counter()
    ep = run(sc.with_method(m), SimConfig(max_time=time_limit))
    wall = time.perf_counter() - t
    res = experiments.summarize_episode(ep, m, [time_limit])
    return {
        "result": res.to_dict(),
        "method": m,
        "wall_s": wall,
        "steps": ep.n_steps,
        "iterations": float(ep.iterations.sum()),
        "start": start,
        "end": time.time(),
        "warm": dict(_WARM),
        "pid": os.getpid(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (1: this process)")
    ap.add_argument("--cases", type=int, default=20, help="number of published cases")
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--warmup-cases", type=int, default=3)
    args = ap.parse_args()

    from ipgsim.analysis import experiments

    methods = experiments.TABLE_METHODS
    items = [(i, m, args.time_limit) for i in range(args.cases) for m in methods]
    outs = []
    if args.jobs == 1:
        _setup(_NoBarrier(), methods, args.warmup_cases, args.time_limit)
        for k, it in enumerate(items):
            outs.append(_task(it))
            log(f"{k + 1}/{len(items)} done")
    else:
        ctx = mp.get_context("spawn")
        from ipgsim.runtime.process import worker_cores

        barrier = ctx.Barrier(args.jobs)
        cores = None
        if worker_cores(args.jobs):
            cores = ctx.Queue()
            for c in worker_cores(args.jobs):
                cores.put(c)
        init = (barrier, methods, args.warmup_cases, args.time_limit, cores)
        with ctx.Pool(args.jobs, initializer=_setup, initargs=init) as pool:
            for k, o in enumerate(pool.imap_unordered(_task, items)):
                outs.append(o)
                log(f"{k + 1}/{len(items)} done")

    import jax

    results = [experiments.CaseResult.from_dict(o["result"]) for o in outs]
    tab = experiments.table(results, args.time_limit, methods)
    per_method = {m: {"wall_s": 0.0, "steps": 0, "iterations": 0.0} for m in methods}
    for o in outs:
        pm = per_method[o["method"]]
        pm["wall_s"] += o["wall_s"]
        pm["steps"] += o["steps"]
        pm["iterations"] += o["iterations"]
    for pm in per_method.values():
        pm["ms_per_step"] = round(1e3 * pm["wall_s"] / max(pm["steps"], 1), 2)
        pm["iterations_per_step"] = round(pm["iterations"] / max(pm["steps"], 1), 2)
        pm["wall_s"] = round(pm["wall_s"], 2)
    table_wall = max(o["end"] for o in outs) - min(o["start"] for o in outs)
    warm = {o["pid"]: o["warm"] for o in outs}
    ipg = per_method["ipg"]
    rtf = ipg["steps"] * 0.1 / ipg["wall_s"] if ipg["wall_s"] else float("nan")
    out = {
        "jobs": args.jobs,
        "compile_s": round(max(w["compile_s"] for w in warm.values()), 2),
        "warmup_s": round(max(w["warmup_s"] for w in warm.values()), 2),
        "table_wall_s": round(table_wall, 2),
        "cases": args.cases,
        "methods": list(methods),
        "table": {
            m: {k: tab[m][k] for k in ("success", "deadlock", "collision", "aet_s")}
            for m in methods
        },
        "realtime_factor_ipg_2agents": round(rtf, 3),
        "per_method": per_method,
        "targets": {
            # the target is for the whole table (4 methods x 20 cases, 10 s): null for a part
            "table_wall_s<=60": (table_wall <= 60)
            if args.cases == 20 and args.time_limit == 10.0 and len(methods) == 4
            else None,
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


class _NoBarrier:
    def wait(self) -> None:
        pass


if __name__ == "__main__":
    main()
