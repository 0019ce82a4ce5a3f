"""Step rate of the test-bed environments (:mod:`ipgsim.env`).

Run: ``python benchmarks/env.py [--steps K]``. Your agent holds a constant command
(``[0.5, 0.0]``: accelerate gently, straight on) while the other agents plan; each case is
run once to compile, then timed over at most ``--steps`` steps (an episode may end sooner).
The last line of stdout is one JSON object: per case, ``steps``, ``wall_s`` and
``steps_per_s``. No target: the figure says what a learner should expect per environment
step, which is one planning step of the other agents.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

CASES = [
    # (label, scenario, your agent or None for ParallelNavEnv with every agent yours)
    ("vs_ipg_narrow_way", "narrow_way", 0),
    ("vs_ipg_hetero_vanilla", "hetero_vanilla", 1),
    ("vs_vanilla_hetero_vanilla", "hetero_vanilla", 0),
    ("vs_ignore_hetero_ignore", "hetero_ignore", 0),
    ("vs_7_ipg_circle_swap_8", "circle_swap_8", 0),
    ("parallel_all_yours_narrow_way", "narrow_way", None),
]


def _episode(env, steps: int, parallel: bool) -> int:
    if parallel:
        env.reset(seed=0)
        n = 0
        while env.agents and n < steps:
            env.step({a: [0.5, 0.0] for a in env.agents})
            n += 1
        return n
    env.reset(seed=0)
    for n in range(1, steps + 1):
        _, _, terminated, truncated, _ = env.step([0.5, 0.0])
        if terminated or truncated:
            return n
    return steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=60)
    args = ap.parse_args()
    from ipgsim.runtime import process

    process.worker_setup("")
    from ipgsim.env import NavEnv, ParallelNavEnv

    out = {}
    for label, scenario, agent in CASES:
        parallel = agent is None
        env = ParallelNavEnv(scenario) if parallel else NavEnv(scenario, agent=agent)
        _episode(env, args.steps, parallel)  # compile
        t = time.perf_counter()
        n = _episode(env, args.steps, parallel)
        wall = time.perf_counter() - t
        out[label] = {"steps": n, "wall_s": round(wall, 3), "steps_per_s": round(n / wall, 1)}
        print(f"{label}: {out[label]}", file=sys.stderr, flush=True)
    print(json.dumps({"benchmark": "env", "cases": out}))


if __name__ == "__main__":
    main()
