"""Helpers shared by several test modules (a synthetic episode; the CLI run in this
process). ``tests/`` is on ``sys.path`` (its conftest), so tests import it as ``support``."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from ipgsim import cli
from ipgsim.scenarios.schema import scenario_from_dict
from ipgsim.sim.loop import Episode
from ipgsim.sim.outcome import OutcomeRules

N_STEPS, HORIZON = 12, 5


def synthetic_scenario(horizon: int = HORIZON, name: str = "synthetic"):
    return scenario_from_dict(
        {
            "name": name,
            "ts": 0.1,
            "horizon": horizon,
            "time_limit": 1.2,
            "world": {
                "boundary": [-1.0, -2.0, 5.0, 2.0],
                "circles": [{"center": [2.0, 1.6], "radius": 0.3}],
                "rectangles": [[2.0, -2.0, 2.5, -1.4]],
                "polygons": [{"vertices": [[3.5, 1.2], [4.2, 1.2], [3.8, 1.8]]}],
            },
            "agents": [
                {"start": [0.0, 0.0, 0.0, 0.0], "goal": [4.0, 0.5, 0.0, 0.0], "safety": 1.2},
                {
                    "start": [4.0, -0.5, math.pi, 0.0],
                    "goal": [0.0, -0.5, math.pi, 0.0],
                    "safety": 1.6,
                    "planner": "vanilla",
                },
            ],
        }
    )


def synthetic_episode(
    n_steps: int = N_STEPS, record_plans: bool = True, seed: int = 0, name: str = "synthetic"
) -> Episode:
    """Two agents moving towards each other for ``n_steps`` steps with made-up plans and
    predictions; agent 1 does not see agent 0 at steps 3..5 (NaN predictions there)."""
    sc = synthetic_scenario(name=name)
    rng = np.random.default_rng(seed)
    n, T, K = sc.n_agents, sc.horizon, n_steps
    t = np.arange(K + 1)[:, None]
    states = np.zeros((K + 1, n, 4))
    states[:, 0] = np.hstack([0.2 * t, 0.02 * t, 0.05 + 0 * t, 0.2 + 0 * t])
    states[:, 1] = np.hstack([4.0 - 0.2 * t, -0.5 + 0 * t, math.pi + 0 * t, 0.2 + 0 * t])
    states += rng.normal(0, 1e-3, states.shape)
    controls = rng.normal(0, 0.3, (K, n, 2))
    steps = np.arange(T + 1)[:, None]
    plans = np.zeros((K, n, T + 1, 4))
    preds = np.full((K, n, n, T + 1, 4), np.nan)
    for k in range(K):
        for i in range(n):
            d = 1.0 if i == 0 else -1.0
            plans[k, i] = states[k, i] + steps * np.array([0.2 * d, 0.03, 0.0, 0.0])
            j = 1 - i
            preds[k, i, j] = states[k, j] + steps * np.array([-0.15 * d, -0.02, 0.0, 0.0])
    visible = np.ones((K, n, n), bool)
    visible[:, np.arange(n), np.arange(n)] = False
    visible[3:6, 1, 0] = False
    preds[3:6, 1, 0] = np.nan
    return Episode(
        scenario=sc,
        states=states,
        controls=controls,
        plans=plans if record_plans else None,
        predictions=preds if record_plans else None,
        visible=visible,
        iterations=rng.integers(1, 30, (K, n)).astype(np.int32),
        converged=rng.random((K, n)) > 0.3,
        violation=rng.random((K, n)) * 1e-3,
        cost=rng.random((K, n)),
        fallback=rng.random((K, n)) > 0.9,
        solve_ms=rng.random((K, n)) * 20,
        rules=OutcomeRules(),
        wall_s=1.2345678901234567,
    )


def run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """``ipgsim ARGS`` through the console script's entry point, in this process."""
    monkeypatch.setattr(sys, "argv", ["ipgsim", *args])
    monkeypatch.setenv("IPGSIM_CACHE", "")  # leave JAX's compilation cache settings alone
    # after a signal the console script exits at once (os._exit); here, as sys.exit does
    monkeypatch.setattr(cli.entry, "_exit_now", sys.exit)
    with pytest.raises(SystemExit) as e:
        cli.main()
        sys.exit(0)
    out, err = capsys.readouterr()
    return e.value.code, out, err
