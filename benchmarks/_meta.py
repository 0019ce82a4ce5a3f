"""Helpers the benchmarks share: what every benchmark's JSON records about the machine and
the run (``meta``), and solver settings given on the command line."""

from __future__ import annotations

import os
import time


def run_meta(t0: float, **settings) -> dict:
    """Versions, CPUs, load average, the run's ``settings`` and its wall time since ``t0``
    (``time.perf_counter()``), in seconds."""
    import jax

    import ipgsim

    return {
        "ipgsim": ipgsim.__version__,
        "jax": jax.__version__,
        "cpu_count": os.cpu_count(),
        "load_avg": os.getloadavg(),
        **settings,
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def solver_overrides(items: list[str]) -> dict:
    """``KEY=VALUE`` strings as :class:`ipgsim.ilqr.SolverConfig` field values, typed as the
    closed loop's defaults are (``None`` for ``None``). Raises ``ValueError`` naming the bad
    item."""
    from dataclasses import fields

    from ipgsim.planners import CLOSED_LOOP_SOLVER

    known = {f.name for f in fields(CLOSED_LOOP_SOLVER)}
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in known:
            raise ValueError(f"{item!r}: expected KEY=VALUE with KEY a SolverConfig field")
        default = getattr(CLOSED_LOOP_SOLVER, key)
        if value == "None":
            out[key] = None
        elif isinstance(default, float):
            out[key] = float(value)
        else:  # int fields (max_outer_eq's default may be None)
            out[key] = int(float(value))
    return out
