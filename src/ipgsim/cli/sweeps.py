"""``ipgsim sweep``: vary one parameter of one agent and overlay the paths."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer

from ipgsim.cli import common
from ipgsim.cli.common import (
    SWEEP_FILES,
    NeighborsOption,
    ObstacleAgentsOption,
    RowSolvesOption,
    UsageError,
    check_out,
    comma_numbers,
    console,
    load_for_cli,
    note_ipg_only,
    planner_config,
    planner_options,
    staged,
)

SWEEP_PARAMS = ("Q", "D", "s")
# each parameter's own scale: the paper's D = 40, Q as a factor, s in metres (0.8-2.3 sampled)
SWEEP_DEFAULTS = {"D": "10,40,160", "Q": "0.1,1,10", "s": "0.8,1.6,2.4"}


def _value_folder(param: str, v: float) -> str:
    """The run folder of one swept value: ``D=40``, ``D=0.1``; the shortest text that reads
    back as the same number, so that two different values never share a folder."""
    text = repr(float(v))
    return f"{param}={text[:-2] if text.endswith('.0') else text}"


def _parse_values(text: str) -> list[float]:
    vals: list[float] = []
    for v in comma_numbers(text, "--values"):
        if v in vals:  # one run folder per value: the second would overwrite the first
            raise UsageError(f"--values lists {v:.10g} twice")
        vals.append(v)
    if not 1 <= len(vals) <= 10:
        raise UsageError("--values takes 1 to 10 numbers")
    return vals


def sweep(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or YAML file.")],
    param: Annotated[
        str, typer.Option(help="Q (a factor on the agent's Q), D (safety weight) or s (safety).")
    ] = "D",
    values: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated values (default: D 10,40,160; Q 0.1,1,10; s 0.8,1.6,2.4)."
        ),
    ] = None,
    agent: Annotated[int, typer.Option(help="The agent whose parameter varies.")] = 0,
    method: Annotated[
        str | None, typer.Option(help="Planner for every agent (default: the scenario's).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Output folder (default: SCENARIO-PARAM in ./ipgsim-sweep, by the scenario "
            "and parameter names)."
        ),
    ] = None,
    time_limit: Annotated[
        float | None, typer.Option(help="Run this long (s); default the scenario's limit.")
    ] = None,
    data: Annotated[
        bool, typer.Option("--data/--no-data", help="Also write each run's data to a sub-folder.")
    ] = True,
    force: Annotated[
        bool, typer.Option(help="Write into an existing, non-empty --out folder.")
    ] = False,
    obstacle_agents: ObstacleAgentsOption = "0",
    neighbors: NeighborsOption = "4",
    row_solves: RowSolvesOption = "auto",
) -> None:
    """Vary one parameter of one agent and overlay the resulting paths.

    The paper's parameter-effect figure: sweep.png, sweep.json and, per value, the run's
    data."""

    if param not in SWEEP_PARAMS:
        raise UsageError(f"--param must be one of {', '.join(SWEEP_PARAMS)}, not {param!r}")
    # an empty --values (an unset shell variable) is refused, not taken for the defaults
    vals = _parse_values(SWEEP_DEFAULTS[param] if values is None else values)
    common.setup()
    from ipgsim import viz
    from ipgsim.sim.loop import SimConfig, run
    from ipgsim.storage import run_folder

    planner = planner_config(row_solves, obstacle_agents, neighbors)
    sc = load_for_cli(scenario, method, time_limit)
    note_ipg_only(planner, sc.planners)
    if not 0 <= agent < sc.n_agents:
        raise UsageError(f"--agent must be in 0..{sc.n_agents - 1}, not {agent}")
    label = method or run_folder.method_label(sc)
    given = out is not None
    out = out or Path("ipgsim-sweep") / f"{sc.name}-{param}"
    check_out(out, force, given=given)

    def with_value(v: float):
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

    episodes = []
    with common.progress() as prog:
        task = prog.add_task("sweep", total=len(vals))
        for v in vals:
            prog.update(task, description=f"{param} = {v:g}")
            ep = run(with_value(v), SimConfig(planner=planner))
            ep.info.update(
                method=label,
                seed=None,
                planner=planner_options(planner),
                sweep={"param": param, "value": v},
            )
            episodes.append(ep)
            prog.advance(task)
    rows = []
    with staged(out, SWEEP_FILES) as stage:
        for v, ep in zip(vals, episodes, strict=True):
            s = run_folder.summary(ep, method=label)
            rows.append({"value": v, "outcome": s["outcome"], "agents": s["agents"]})
            if data:
                run_folder.write_run(ep, stage / _value_folder(param, v), method=label)
        run_folder.write_json(
            stage / "sweep.json",
            {"scenario": sc.name, "method": label, "param": param, "agent": agent, "runs": rows},
        )
        fig = viz.sweep_figure(episodes, vals, param, agent, path=stage / "sweep.png")
        fig.clear()
    for v, ep in zip(vals, episodes, strict=True):
        o = ep.outcome()
        console.print(
            f"{param} = {v:g}: {o.status}"
            + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        )
    console.print(f"files in {out}/: sweep.png, sweep.json", highlight=False, soft_wrap=True)
