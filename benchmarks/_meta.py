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


def _typed(item: str, value: str, default):
    """``value`` typed as ``default`` is (``None`` for ``None``)."""
    if value == "None":
        return None
    if isinstance(default, bool):
        if value not in ("True", "False"):
            raise ValueError(f"{item!r}: expected True or False")
        return value == "True"
    if isinstance(default, (int, float)) or default is None:
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"{item!r}: expected a number") from None
        if isinstance(default, float):
            return number
        # int fields (some default to None): 1e3 is fine, 3.5 is not
        if not number.is_integer():
            raise ValueError(f"{item!r}: expected a whole number")
        return int(number)
    return value  # str / Literal fields


def solver_overrides(items: list[str]) -> dict:
    """``KEY=VALUE`` strings as :class:`ipgsim.solver.ilqr.SolverConfig` field values, typed as the
    closed loop's defaults are (``None`` for ``None``). Raises ``ValueError`` naming the bad
    item."""
    return setting_overrides(items, planner_fields=False)[0]


def setting_overrides(items: list[str], planner_fields: bool = True) -> tuple[dict, dict]:
    """``KEY=VALUE`` strings as ``(SolverConfig overrides, PlannerConfig overrides)``: a KEY
    names a field of the closed loop's :class:`ipgsim.solver.ilqr.SolverConfig` or (with
    ``planner_fields``) of :class:`ipgsim.planning.planners.PlannerConfig` (``rescue_iter``,
    ``plan_tol``, ...), typed as its default is. Raises ``ValueError`` naming the bad item."""
    from dataclasses import fields

    from ipgsim.planning.planners import CLOSED_LOOP_SOLVER, PlannerConfig

    planner_default = PlannerConfig()
    known_solver = {f.name for f in fields(CLOSED_LOOP_SOLVER)}
    known_planner = {f.name for f in fields(PlannerConfig)} - {"solver"}
    if not planner_fields:
        known_planner = set()
    what = "a SolverConfig or PlannerConfig field" if planner_fields else "a SolverConfig field"
    solver: dict = {}
    planner: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in known_solver | known_planner:
            raise ValueError(f"{item!r}: expected KEY=VALUE with KEY {what}")
        try:
            if key in known_solver:
                solver[key] = _typed(item, value, getattr(CLOSED_LOOP_SOLVER, key))
            else:
                planner[key] = _typed(item, value, getattr(planner_default, key))
        except ValueError as e:
            raise ValueError(e if str(e).startswith(repr(item)) else f"{item!r}: {e}") from None
    return solver, planner
