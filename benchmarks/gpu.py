"""Batching across episodes on whatever device JAX finds (GPU when there is one): episodes/s of
lockstep narrow-way IPG episodes for batch sizes 1, 4, 16, ..., 4096.

Run: ``python benchmarks/gpu.py [--budget 150] [--max-batch 4096] [--sim-time 1.0]``. A short
prepared script for a GPU machine (at most ~3 minutes with the default budget); on CPU it runs
too (``--max-batch 16`` for a check). For each batch size ``B``: ``B`` narrow-way family cases
(:func:`ipgsim.scenarios.families.get_family`), one warm-up
:func:`ipgsim.sim.lockstep.run_lockstep`, the
timed run itself once (compiles the ``2B``-row solver and every rescue shape the run needs;
``warmup_s``), then the timed run of ``--sim-time`` seconds
(``wall_s``, ``episodes_per_s``, ``episode_steps_per_s``, ``ms_per_step``: wall ms of one
lockstep step of all ``B`` episodes). The sizes stop growing once the next one is not expected
to fit the wall-clock ``--budget`` (its time is estimated as 4x the last size's warm-up plus
timed run); a size that was started always finishes, and the JSON is printed on Ctrl-C too.

Progress goes to stderr; the last line of stdout is one JSON object with ``devices``,
``backend``, ``by_batch`` (per size), ``episodes_per_s`` (per size), ``best_batch``, ``stopped``
(why the sizes stopped growing), ``choose_engine`` (what ``ipgsim generate --engine auto``
picks per size here) and ``wall_s``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from ipgsim.runtime.compile_cache import default_cache
from ipgsim.runtime.process import worker_setup

worker_setup(threads=False)  # the persistent compilation cache; all threads of the device

import jax  # noqa: E402
import numpy as np  # noqa: E402

import ipgsim  # noqa: E402,F401
from ipgsim.scenarios.families import get_family  # noqa: E402
from ipgsim.sim.lockstep import choose_engine, run_lockstep  # noqa: E402
from ipgsim.sim.loop import SimConfig  # noqa: E402

SIZES = (1, 4, 16, 64, 256, 1024, 4096)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budget", type=float, default=150.0, help="wall-clock budget, s")
    ap.add_argument("--max-batch", type=int, default=4096)
    ap.add_argument("--sim-time", type=float, default=1.0, help="simulated s per episode")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t_all = time.perf_counter()
    devices = [str(d) for d in jax.devices()]
    log(f"devices {devices}, backend {jax.default_backend()}, cache {default_cache() or '(off)'}")
    fam = get_family("narrow_way")
    cfg = SimConfig(max_time=args.sim_time, record_plans=False)
    # the warm-up is the timed run itself: a shorter one missed shapes (rescues of some rows)
    # that the timed run then compiled (B=4 read 2.8x too slow)
    warm_cfg = cfg
    by_batch: dict[str, dict] = {}
    stopped = "all sizes done"
    cases: list = []
    prev = 0
    try:
        for b in (s for s in SIZES if s <= args.max_batch):
            elapsed = time.perf_counter() - t_all
            if by_batch:
                last = by_batch[str(prev)]
                guess = 4.0 * (last["warmup_s"] + last["wall_s"])
                if elapsed + guess > args.budget:
                    stopped = (
                        f"B={b} expected to take ~{guess:.0f} s, {args.budget - elapsed:.0f} s "
                        "of the budget left"
                    )
                    log(stopped)
                    break
            cases += [fam.case(args.seed, k) for k in range(len(cases), b)]
            batch = cases[:b]
            t0 = time.perf_counter()
            run_lockstep(batch, warm_cfg)
            warm_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            eps = run_lockstep(batch, cfg)
            wall = time.perf_counter() - t0
            steps = int(sum(e.n_steps for e in eps))
            k = max(e.n_steps for e in eps)
            r = {
                "episodes_per_s": round(b / wall, 3),
                "episode_steps_per_s": round(steps / wall, 1),
                "ms_per_step": round(1e3 * wall / max(k, 1), 2),
                "wall_s": round(wall, 3),
                "warmup_s": round(warm_s, 2),
                "steps": steps,
                "finite": bool(all(np.isfinite(e.states).all() for e in eps)),
            }
            by_batch[str(b)] = r
            prev = b
            log(
                f"B={b}: {r['episodes_per_s']} episodes/s, {r['ms_per_step']} ms/step "
                f"(warm-up {warm_s:.1f} s, run {wall:.1f} s)"
            )
    except KeyboardInterrupt:
        stopped = "interrupted"
        log(stopped)
    eps_s = {b: r["episodes_per_s"] for b, r in by_batch.items()}
    out = {
        "devices": devices,
        "backend": jax.default_backend(),
        "sim_time_s": args.sim_time,
        "episodes_per_s": eps_s,
        "best_batch": max(eps_s, key=eps_s.get) if eps_s else None,
        "by_batch": by_batch,
        "stopped": stopped,
        "choose_engine": {b: choose_engine(int(b)) for b in by_batch},
        "budget_s": args.budget,
        "wall_s": round(time.perf_counter() - t_all, 1),
        "meta": {
            "jax": jax.__version__,
            "cpu_count": os.cpu_count(),
            "load_avg": os.getloadavg(),
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
