"""``ipgsim sweep``: vary one parameter of one agent and overlay the paths."""

from __future__ import annotations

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
    common.setup()
    from ipgsim import viz
    from ipgsim.storage import run_folder
    from ipgsim.storage import sweep as sweeps

    try:
        sweeps.check_param(param)
        # an empty --values (an unset shell variable) is refused, not taken for the defaults
        text = sweeps.SWEEP_DEFAULTS[param] if values is None else values
        vals = sweeps.check_values(comma_numbers(text, "--values"))
        planner = planner_config(row_solves, obstacle_agents, neighbors)
        sc = load_for_cli(scenario, method, time_limit)
        note_ipg_only(planner, sc.planners)
        sweeps.check_agent(sc, agent)
    except sweeps.SweepError as e:
        raise UsageError(str(e)) from None
    label = method.lower() if method else run_folder.method_label(sc)  # --method IPG: ipg
    given = out is not None
    out = out or Path("ipgsim-sweep") / f"{sc.name}-{param}"
    check_out(out, force, given=given)
    with common.progress() as prog:
        task = prog.add_task("sweep", total=len(vals))
        episodes = sweeps.run_sweep(
            sc,
            param,
            vals,
            agent,
            planner,
            label,
            planner_info=planner_options(planner),
            on_value=lambda v: prog.update(task, description=f"{param} = {v:g}"),
            on_done=lambda v: prog.advance(task),
        )
    with staged(out, SWEEP_FILES) as stage:
        sweeps.write_sweep(stage, sc, param, agent, vals, episodes, label, data)
        fig = viz.sweep_figure(episodes, vals, param, agent, path=stage / "sweep.png")
        fig.clear()
    for line in sweeps.outcome_lines(param, vals, episodes):
        console.print(line)
    console.print(f"files in {out}/: sweep.png, sweep.json", highlight=False, soft_wrap=True)
