"""A parameter sweep (``ipgsim sweep``): one parameter of one agent varied over a few values,
a run per value, written as ``sweep.json`` and, per value, the run's folder."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ipgsim.planning.planners import PlannerConfig
from ipgsim.scenarios.model import Scenario
from ipgsim.sim.loop import Episode, SimConfig, run
from ipgsim.storage import run_folder

#: The parameters a sweep varies: a factor on the agent's ``Q``, its safety weight ``D``, its
#: safety distance ``s`` (m).
SWEEP_PARAMS = ("Q", "D", "s")
#: Each parameter's values by default, on its own scale: the paper's D = 40, Q as a factor, s
#: in metres (0.8-2.3 sampled).
SWEEP_DEFAULTS = {"D": "10,40,160", "Q": "0.1,1,10", "s": "0.8,1.6,2.4"}
MAX_VALUES = 10


class SweepError(ValueError):
    """A sweep that cannot be run as asked (reported in one line, as ``ipgsim sweep``'s
    options name it)."""


def check_param(param: str) -> None:
    if param not in SWEEP_PARAMS:
        raise SweepError(f"--param must be one of {', '.join(SWEEP_PARAMS)}, not {param!r}")


def check_values(values: Sequence[float]) -> list[float]:
    """The swept values: 1 to :data:`MAX_VALUES` of them, none twice (one run folder per
    value: the second would overwrite the first)."""
    vals: list[float] = []
    for v in values:
        if v in vals:
            raise SweepError(f"--values lists {v:.10g} twice")
        vals.append(v)
    if not 1 <= len(vals) <= MAX_VALUES:
        raise SweepError(f"--values takes 1 to {MAX_VALUES} numbers")
    return vals


def check_agent(sc: Scenario, agent: int) -> None:
    if not 0 <= agent < sc.n_agents:
        raise SweepError(f"--agent must be in 0..{sc.n_agents - 1}, not {agent}")


def value_folder(param: str, v: float) -> str:
    """The run folder of one swept value: ``D=40``, ``D=0.1``; the shortest text that reads
    back as the same number, so that two different values never share a folder."""
    text = repr(float(v))
    return f"{param}={text[:-2] if text.endswith('.0') else text}"


def with_value(sc: Scenario, agent: int, param: str, v: float) -> Scenario:
    """``sc`` with ``agent``'s parameter ``param`` at ``v`` (``Q``: its ``Q`` times ``v``)."""
    p = sc.agents[agent].params
    if param == "Q":
        p = dataclasses.replace(p, Q=tuple(q * v for q in p.Q))
    elif param == "D":
        p = dataclasses.replace(p, D=v)
    else:
        p = dataclasses.replace(p, safety=v)
    agents = list(sc.agents)
    agents[agent] = dataclasses.replace(agents[agent], params=p)
    return dataclasses.replace(sc, agents=tuple(agents))


def run_sweep(
    sc: Scenario,
    param: str,
    values: Sequence[float],
    agent: int,
    planner: PlannerConfig,
    label: str,
    planner_info: dict[str, Any] | None = None,
    on_value: Callable[[float], None] | None = None,
    on_done: Callable[[float], None] | None = None,
) -> list[Episode]:
    """A run of ``sc`` per value of ``param`` for ``agent``, each recorded as method
    ``label`` with ``planner_info`` (the planner options as given) and the swept value;
    ``on_value(v)`` before and ``on_done(v)`` after each run."""
    check_param(param)
    check_agent(sc, agent)
    episodes = []
    for v in values:
        if on_value:
            on_value(v)
        ep = run(with_value(sc, agent, param, v), SimConfig(planner=planner))
        ep.info.update(
            method=label,
            seed=None,
            planner=planner_info,
            sweep={"param": param, "value": v},
        )
        episodes.append(ep)
        if on_done:
            on_done(v)
    return episodes


def write_sweep(
    out: Path,
    sc: Scenario,
    param: str,
    agent: int,
    values: Sequence[float],
    episodes: Sequence[Episode],
    label: str,
    data: bool = True,
) -> dict[str, Any]:
    """``sweep.json`` (the outcome of each value's run) into folder ``out`` and, with
    ``data``, each run's data into ``out/PARAM=VALUE`` (:func:`value_folder`); returns what
    ``sweep.json`` holds."""
    rows = []
    for v, ep in zip(values, episodes, strict=True):
        s = run_folder.summary(ep, method=label)
        rows.append({"value": v, "outcome": s["outcome"], "agents": s["agents"]})
        if data:
            run_folder.write_run(ep, out / value_folder(param, v), method=label)
    record = {"scenario": sc.name, "method": label, "param": param, "agent": agent, "runs": rows}
    run_folder.write_json(out / "sweep.json", record)
    return record


def outcome_lines(param: str, values: Sequence[float], episodes: Sequence[Episode]) -> list[str]:
    """A line per value: ``D = 40: success in 7.9 s``."""
    lines = []
    for v, ep in zip(values, episodes, strict=True):
        o = ep.outcome()
        done = f" in {o.completion_time:.1f} s" if o.completion_time else ""
        lines.append(f"{param} = {v:g}: {o.status}{done}")
    return lines
