"""Scaling benchmark: dataset throughput per executor, step cost by crowd size, and batching
across episodes (lockstep vs loop).

Run: ``python benchmarks/scale.py [--quick]``. Progress goes to stderr; the last line of stdout
is one JSON object:

* ``episodes_per_min``: ``jobs1`` (in this process), ``jobs2`` (a pool of 2 spawned processes)
  and ``dask2`` (a Dask ``LocalCluster`` of 2 workers) computing the same narrow-way IPG dataset
  (:func:`ipgsim.storage.dataset.generate`, one case per shard) into a temporary folder; executor
  start
  and the workers' compiles are excluded (each executor first runs a warm-up dataset of three
  whole episodes per worker on other cases; its workers load the solver from the persistent
  compilation cache of :func:`ipgsim.runtime.compile_cache.default_cache`, filled by this process);
* ``speedup_2_workers`` = jobs2 / jobs1 (target >= 1.7), ``dask_speedup_2_workers`` = dask2 /
  jobs1 (target >= 1.6);
* ``step_ms_by_n``: wall ms per closed-loop step of the un-jittered all-IPG circle swap
  (:func:`ipgsim.scenarios.families.circle_swap`) with N = 2, 4, 8, 16 agents over ``--sim-time``
  seconds
  after a warm-up, with the default neighbour limit (``PlannerConfig.max_neighbors``); ``by_n``
  adds solve ms, iterations and rescue steps per N; ``step_growth`` the ratios of consecutive N
  (target: no worse than linear, i.e. ``step_ms(16) / step_ms(8) <= 2`` within 25 %, where
  every game already has ``max_neighbors + 1`` agents). Steps with rescue solves (up to four
  extra solves of 100 iterations; ``rescue_steps``) cost several times a plain step and
  dominate the mean in short runs; ``solve_ms_median`` shows a plain step;
* ``realtime_factor_16``: simulated / wall time of the 16-agent run (target >= 2 on 2 cores),
  at the default neighbour limit; ``benchmarks/studies/neighbors.py`` measures it for smaller games
  with what each costs in crowd outcomes;
* ``batch_vs_loop``: episodes/s of :func:`ipgsim.sim.lockstep.run_lockstep` on B narrow-way family
  cases of ``--batch-time`` s vs :func:`ipgsim.sim.run` one by one (both after a warm-up at
  that B), for B = 1, 4, 8 (``--quick``: 1, 4), the largest state difference between the two,
  and ``lockstep.choose_engine(B)``;
* ``targets``: each target and whether it was met; ``meta``: versions, devices, load average.

Every measurement runs single-threaded per process (``executors.worker_setup``: one thread
in XLA's CPU pool), as the workers do; local pool and Dask workers also get a CPU each, the
in-process ``jobs1`` run does not (it is not pinned). On a machine shared with other jobs the
figures are lower than on an idle one (``meta.load_avg``). Measured wall time of ``--quick``
on 2 cores shared with another job (load average ~5.5): 401 s, most of it executor starts,
warm-ups and the 16-agent steps.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

from ipgsim.runtime.compile_cache import default_cache
from ipgsim.runtime.process import worker_setup

worker_setup()  # one thread for XLA (before JAX starts) and the persistent compile cache

import jax  # noqa: E402
import numpy as np  # noqa: E402

import ipgsim  # noqa: E402,F401
from ipgsim.planning.planners import PlannerConfig  # noqa: E402
from ipgsim.scenarios.families import circle_swap, get_family  # noqa: E402
from ipgsim.sim import lockstep  # noqa: E402
from ipgsim.sim.loop import SimConfig, run  # noqa: E402
from ipgsim.storage.dataset import DatasetSpec, generate, open_executor  # noqa: E402


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def dataset_throughput(kind: str, count: int, time_limit: float, seed: int) -> dict:
    """Episodes per minute of one executor on a narrow-way IPG dataset (warm workers)."""
    jobs, dask = {"jobs1": (1, None), "jobs2": (2, None), "dask2": (2, "local")}[kind]
    t0 = time.perf_counter()
    ex = open_executor(jobs, dask)
    start_s = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory(prefix="ipgsim-scale-") as tmp:
            # warm-up: three whole episodes per worker (other cases than the timed ones), so
            # every worker has compiled (or loaded) the solver, and most of the rarer shapes
            # too (rescue solves of one or two rows): without, the first timed case of every
            # worker spent 3-5 s compiling, once in jobs1 but in each worker of jobs2 / dask2
            warm = DatasetSpec("narrow_way", 3 * jobs, seed + 1, ("ipg",), 1, time_limit=time_limit)
            t0 = time.perf_counter()
            mw = generate(warm, os.path.join(tmp, "warm"), executor=ex)
            warm_s = time.perf_counter() - t0
            spec = DatasetSpec("narrow_way", count, seed, ("ipg",), 1, time_limit=time_limit)
            t0 = time.perf_counter()
            m = generate(spec, os.path.join(tmp, "data"), executor=ex)
            wall = time.perf_counter() - t0
    finally:
        ex.close()
    steps = sum(e["steps"] for e in m["shards"])
    workers = sorted({e["worker"] for e in m["shards"]})
    out = {
        "episodes": count,
        "wall_s": round(wall, 3),
        "episodes_per_min": round(60 * count / wall, 2),
        "steps": steps,
        "executor_start_s": round(start_s, 2),
        "warmup_s": round(warm_s, 2),
        "workers_used": len(workers),
        "workers_warmed": len({e["worker"] for e in mw["shards"]}),
    }
    log(f"{kind}: {out['episodes_per_min']} episodes/min ({count} in {wall:.1f} s)")
    return out


def step_cost(n: int, sim_time: float) -> dict:
    """Wall ms per closed-loop step of the all-IPG circle swap with ``n`` agents."""
    sc = circle_swap(n)
    t0 = time.perf_counter()
    run(sc, SimConfig(max_time=0.2, record_plans=False))  # compiles this N's shapes
    warm_s = time.perf_counter() - t0
    ep = run(sc, SimConfig(max_time=sim_time, record_plans=False))
    k = ep.n_steps
    its = np.asarray(ep.iterations)
    out = {
        "step_ms": round(1e3 * ep.wall_s / k, 2),
        "solve_ms_per_step": round(float(np.asarray(ep.solve_ms)[:, 0].mean()), 2),
        "solve_ms_median": round(float(np.median(np.asarray(ep.solve_ms)[:, 0])), 2),
        "steps": k,
        "sim_s": round(k * sc.ts, 3),
        "wall_s": round(ep.wall_s, 3),
        "iterations_mean": round(float(its.mean()), 2),
        "rescue_steps": int((its > PlannerConfig().solver.max_iter).any(axis=1).sum()),
        "game_agents": min(n, (PlannerConfig().max_neighbors or n) + 1),
        "outcome": ep.outcome(sim_time).status,
        "finite": bool(np.isfinite(ep.states).all()),
        "warmup_s": round(warm_s, 2),
    }
    log(
        f"N={n}: {out['step_ms']} ms/step over {k} steps ({out['rescue_steps']} with rescues), "
        f"{out['outcome']} at {out['sim_s']} s"
    )
    return out


def batch_vs_loop(sizes: list[int], sim_time: float, seed: int) -> dict:
    fam = get_family("narrow_way")
    config = SimConfig(max_time=sim_time, record_plans=False)
    warm = SimConfig(max_time=0.3, record_plans=False)
    out = {}
    for b in sizes:
        cases = [fam.case(seed, k) for k in range(b)]
        lockstep.run_lockstep(cases, warm)
        run(cases[0], warm)
        t0 = time.perf_counter()
        eps_b = lockstep.run_lockstep(cases, config)
        lock_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        eps_l = [run(sc, config) for sc in cases]
        loop_s = time.perf_counter() - t0
        diff = max(
            float(np.abs(a.states - c.states).max())
            if a.states.shape == c.states.shape
            else math.inf
            for a, c in zip(eps_b, eps_l, strict=True)
        )
        r = {
            "lockstep_eps": round(b / lock_s, 3),
            "loop_eps": round(b / loop_s, 3),
            "lockstep_over_loop": round(loop_s / lock_s, 3),
            "steps": int(sum(e.n_steps for e in eps_l)),
            "max_state_diff_m": diff,
            "choose_engine": lockstep.choose_engine(b),
        }
        out[str(b)] = r
        log(
            f"B={b}: lockstep {r['lockstep_eps']} eps/s, loop {r['loop_eps']} eps/s "
            f"(x{r['lockstep_over_loop']}), auto picks {r['choose_engine']}"
        )
    wins = [b for b, r in out.items() if r["lockstep_over_loop"] > 1.0]
    return {
        "sim_time_s": sim_time,
        "backend": jax.default_backend(),
        "by_batch": out,
        "lockstep_wins_at": wins,
        "auto_engine": {b: r["choose_engine"] for b, r in out.items()},
        "auto_matches_measurement": all(
            (r["choose_engine"] == "lockstep") == (r["lockstep_over_loop"] > 1.0)
            for r in out.values()
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (about a third)")
    ap.add_argument("--episodes", type=int, help="dataset episodes per executor")
    ap.add_argument("--episode-time", type=float, default=6.0, help="dataset episode length, s")
    ap.add_argument("--sim-time", type=float, help="simulated s per crowd size")
    ap.add_argument("--batch-time", type=float, default=1.0, help="batch_vs_loop episodes, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip", default="", help="comma list of parts to skip: data,steps,batch")
    args = ap.parse_args()
    # 32: at 16 a one-process run lasts ~8 s, and the last uneven tasks dominate the ratios
    count = args.episodes or (8 if args.quick else 32)
    sim_time = args.sim_time or (1.0 if args.quick else 2.0)
    sizes = [1, 4] if args.quick else [1, 4, 8]
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    t_all = time.perf_counter()
    log(f"devices {jax.devices()}, cache {default_cache() or '(off)'}")

    # this process's warm-up fills the persistent cache the workers load from
    t0 = time.perf_counter()
    run(get_family("narrow_way").case(args.seed, 0), SimConfig(max_time=0.3, record_plans=False))
    log(f"warm-up {time.perf_counter() - t0:.1f} s")

    eps: dict = {}
    if "data" not in skip:
        for kind in ("jobs1", "jobs2", "dask2"):
            eps[kind] = dataset_throughput(kind, count, args.episode_time, args.seed)
    per_min = {k: v["episodes_per_min"] for k, v in eps.items()}
    sp2 = per_min["jobs2"] / per_min["jobs1"] if eps else None
    spd = per_min["dask2"] / per_min["jobs1"] if eps else None

    by_n: dict = {}
    if "steps" not in skip:
        for n in (2, 4, 8, 16):
            by_n[str(n)] = step_cost(n, sim_time)
    step_ms = {n: r["step_ms"] for n, r in by_n.items()}
    growth = {}
    for a, b in (("2", "4"), ("4", "8"), ("8", "16")):
        if a in step_ms and b in step_ms:
            growth[f"{b}/{a}"] = round(step_ms[b] / step_ms[a], 3)
    rtf16 = by_n["16"]["sim_s"] / by_n["16"]["wall_s"] if "16" in by_n else None

    bvl = batch_vs_loop(sizes, args.batch_time, args.seed) if "batch" not in skip else None

    targets = {
        "speedup_2_workers>=1.7": None if sp2 is None else sp2 >= 1.7,
        "dask_speedup_2_workers>=1.6": None if spd is None else spd >= 1.6,
        "step_ms_growth_8_to_16<=linear": (
            None if "16/8" not in growth else growth["16/8"] <= 2.0 * 1.25
        ),
        "realtime_factor_16>=2": None if rtf16 is None else rtf16 >= 2.0,
    }
    out = {
        "episodes_per_min": per_min,
        "speedup_2_workers": None if sp2 is None else round(sp2, 3),
        "dask_speedup_2_workers": None if spd is None else round(spd, 3),
        "step_ms_by_n": step_ms,
        "step_growth": growth,
        "realtime_factor_16": None if rtf16 is None else round(rtf16, 3),
        "batch_vs_loop": bvl,
        "targets": targets,
        "datasets": eps,
        "by_n": by_n,
        "settings": {
            "quick": args.quick,
            "dataset": {
                "scenario": "narrow_way",
                "methods": ["ipg"],
                "batch": 1,
                "episodes": count,
                "episode_time_s": args.episode_time,
                "seed": args.seed,
            },
            "crowd": {"scenario": "circle_swap(N)", "sim_time_s": sim_time},
            "max_neighbors": PlannerConfig().max_neighbors,
            "batch_sizes": sizes,
            "batch_time_s": args.batch_time,
        },
        "wall_s": round(time.perf_counter() - t_all, 1),
        "meta": {
            "jax": jax.__version__,
            "devices": [str(d) for d in jax.devices()],
            "cpu_count": os.cpu_count(),
            "load_avg": os.getloadavg(),
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
