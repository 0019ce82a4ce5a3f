"""Compile time and step time under XLA:CPU's two fusion emitters.

Run: ``python benchmarks/studies/compile.py [--rounds R] [--cases narrow_way,circle_swap_8]``
(4-6 min on 2 cores). ipgsim's process settings (``executors.worker_env``) choose XLA:CPU's
elemental fusion emitters (``--xla_cpu_use_fusion_emitters=false``) on the jaxlib releases
where that was measured; this script measures both choices again, interleaved, each in a
fresh process with no compilation cache and no stored traces, so every shape is traced and
compiled anew:

* ``first_s``: the first closed-loop run of the case (tracing, compiling and running);
* ``xla_compile_s``: the part of it that XLA spent compiling (JAX's compile log);
* ``ms_per_step``: the same run repeated, compiled, per closed-loop step;
* ``state_digest``: a hash of the repeated run's states: equal digests mean the two
  emitters gave the same trajectories to the bit (they need not: they round differently).

The last line of stdout is one JSON object: per case and emitter the median over the rounds,
and the ratios ``mlir / elemental`` (above 1: the elemental emitters are faster).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/_meta.py

EMITTERS = {"mlir": "true", "elemental": "false"}
CASES = {"narrow_way": 10.0, "circle_swap_8": 0.5}  # simulated seconds per run
TIMES = ("first_s", "xla_compile_s", "ms_per_step")


def _child(case: str, max_time: float) -> dict:
    """One measurement in this (fresh) process."""
    import logging
    import re

    from ipgsim.runtime.process import worker_setup

    worker_setup(cache="")
    import jax

    jax.config.update("jax_log_compiles", True)
    compile_s = []

    class _Log(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            m = re.search(r"Finished XLA compilation of .* in ([0-9.e-]+) sec", record.getMessage())
            if m:
                compile_s.append(float(m.group(1)))

    logger = logging.getLogger("jax")
    logger.addHandler(_Log())
    logger.setLevel(logging.DEBUG)
    logger.propagate = False

    from ipgsim.scenarios.families import get_family
    from ipgsim.scenarios.schema import load_scenario
    from ipgsim.sim.loop import SimConfig, run

    sc = get_family("narrow_way").case(5, 0) if case == "narrow_way" else load_scenario(case)
    cfg = SimConfig(max_time=max_time)
    t0 = time.perf_counter()
    run(sc, cfg)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ep = run(sc, cfg)
    again = time.perf_counter() - t0
    return {
        "first_s": round(first, 2),
        "xla_compile_s": round(sum(compile_s), 2),
        "ms_per_step": round(1000 * again / ep.n_steps, 2),
        "steps": ep.n_steps,
        "status": ep.outcome().status,
        "state_digest": hashlib.sha256(ep.states.tobytes()).hexdigest()[:16],
    }


def _measure(case: str, emitter: str) -> dict:
    flags = " ".join(
        f for f in os.environ.get("XLA_FLAGS", "").split() if "xla_cpu_use_fusion_emitters" not in f
    )
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"{flags} --xla_cpu_use_fusion_emitters={EMITTERS[emitter]}".strip()
    env["IPGSIM_CACHE"] = ""
    out = subprocess.run(
        [sys.executable, __file__, "--child", case, str(CASES[case])],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (>= 1)")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated: " + ", ".join(CASES))
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.child[0], float(args.child[1]))))
        return
    cases = [c for c in args.cases.split(",") if c]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases or args.rounds < 1:
        sys.exit(f"error: --cases takes {', '.join(CASES)}; --rounds at least 1")

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _meta import run_meta

    t0 = time.perf_counter()
    raw: dict[str, dict[str, list[dict]]] = {c: {e: [] for e in EMITTERS} for c in cases}
    for r in range(args.rounds):
        for case in cases:
            for emitter in EMITTERS:
                m = _measure(case, emitter)
                raw[case][emitter].append(m)
                print(f"round {r + 1} {case} {emitter}: {json.dumps(m)}", file=sys.stderr)
    result: dict = {}
    for case in cases:
        med = {
            e: {k: round(statistics.median(m[k] for m in runs), 2) for k in TIMES}
            for e, runs in raw[case].items()
        }
        for e, runs in raw[case].items():
            med[e]["status"] = sorted({m["status"] for m in runs})
            med[e]["state_digest"] = sorted({m["state_digest"] for m in runs})
        med["mlir_over_elemental"] = {
            k: round(med["mlir"][k] / med["elemental"][k], 2) for k in TIMES
        }
        med["same_states"] = med["mlir"]["state_digest"] == med["elemental"]["state_digest"]
        result[case] = med
    result["meta"] = run_meta(t0, rounds=args.rounds, sim_seconds=CASES)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
