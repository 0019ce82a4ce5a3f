"""``ipgsim run`` and ``ipgsim demo``: one scenario to a folder of figures, animations and
data."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from ipgsim.cli import common
from ipgsim.cli.common import (
    PLOT_ANIMATIONS,
    PLOT_PANELS,
    RUN_FILES,
    NeighborsOption,
    ObstacleAgentsOption,
    RowSolvesOption,
    check_out,
    check_seed,
    console,
    load_for_cli,
    note_ipg_only,
    planner_config,
    planner_options,
    staged,
)


def run_cmd(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or YAML file.")],
    method: Annotated[
        str | None,
        typer.Option(help="Planner for every agent (default: each agent's own planner)."),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed recorded with the run (the simulation is exact).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Output folder (default: SCENARIO-METHOD in ./ipgsim-run, by the scenario "
            "and method names)."
        ),
    ] = None,
    animation: Annotated[
        bool, typer.Option("--animation/--no-animation", help="Write animation.gif and .mp4.")
    ] = True,
    time_limit: Annotated[
        float | None, typer.Option(help="Run this long (s); default the scenario's limit.")
    ] = None,
    force: Annotated[
        bool, typer.Option(help="Write into an existing, non-empty --out folder.")
    ] = False,
    obstacle_agents: ObstacleAgentsOption = "0",
    neighbors: NeighborsOption = "4",
    row_solves: RowSolvesOption = "auto",
) -> None:
    """Simulate one scenario: figure, animation, summary.json and data into a folder."""
    common.setup()
    from ipgsim.sim.loop import SimConfig, run
    from ipgsim.storage import run_folder

    if seed is not None:
        check_seed(seed)
    planner = planner_config(row_solves, obstacle_agents, neighbors)
    sc = load_for_cli(scenario, method, time_limit)
    note_ipg_only(planner, sc.planners)
    label = method or run_folder.method_label(sc)
    given = out is not None
    out = out or Path("ipgsim-run") / f"{sc.name}-{label}"
    check_out(out, force, given=given)
    with console.status(f"simulating {sc.name} ({label}; the first run compiles)..."):
        ep = run(sc, SimConfig(planner=planner))
    ep.info.update(method=label, seed=seed, planner=planner_options(planner))
    with staged(out, RUN_FILES) as stage:
        files = _write_outputs(ep, stage, label, seed, animation)
    o = ep.outcome()
    console.print(
        f"[bold]{sc.name}[/] ({label}): {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps, wall {ep.wall_s:.1f} s)"
    )
    _print_files(out, files)


def demo(
    out: Annotated[
        Path | None, typer.Option(help="Output directory (default ./ipgsim-demo).")
    ] = None,
    force: Annotated[
        bool, typer.Option(help="Write into an existing, non-empty --out folder.")
    ] = False,
) -> None:
    """Run the narrow way with IPG agents: figure, animation and data into OUT.

    The trajectory data go in the formats of `ipgsim run`."""
    t0 = time.perf_counter()
    given = out is not None
    out = out if given else Path("ipgsim-demo")
    check_out(out, force or _an_earlier_demo(out), given=given)
    common.setup()
    from ipgsim import scenarios
    from ipgsim.sim.loop import run

    sc = scenarios.load_scenario("narrow_way")
    with console.status("simulating narrow_way with IPG agents (first run compiles)..."):
        ep = run(sc)
    ep.info.update(method="ipg", seed=None, command="demo")
    with staged(out, RUN_FILES) as stage:
        files = _write_outputs(ep, stage, "ipg", None, animation=True, mp4=False)
    o = ep.outcome()
    console.print(
        f"[bold]{sc.name}[/]: {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps, simulation {ep.wall_s:.1f} s, total "
        f"{time.perf_counter() - t0:.1f} s)"
    )
    _print_files(out, files)


def _an_earlier_demo(out: Path) -> bool:
    """Whether ``out`` holds only what an earlier ``ipgsim demo`` wrote (and ``ipgsim plot``
    drew of it by default, ``plot.*``): a demo run again replaces it (with the same result)
    instead of asking for ``--force``."""
    if not out.is_dir():
        return False
    plots = {f"plot{suffix}" for suffix in PLOT_PANELS + PLOT_ANIMATIONS}
    names = {p.name for p in out.iterdir()}
    if not names or not names <= set(RUN_FILES) | plots or "summary.json" not in names:
        return False
    try:
        run = json.loads((out / "summary.json").read_text())["run"]
        return run["scenario"] == "narrow_way" and run["info"]["command"] == "demo"
    except (OSError, ValueError, KeyError, TypeError):
        return False


# ---------------------------------------------------------------------------------------------
# run / sweep: one scenario to a folder of figures, animations and data (README, "See and share")


def _write_outputs(
    ep, out: Path, method: str, seed: int | None, animation: bool, mp4: bool = True
) -> dict[str, Path]:
    """Data files, the snapshot figure and (optionally) the animation of one run."""
    from ipgsim import viz
    from ipgsim.storage import run_folder

    files = run_folder.write_run(ep, out, method=method, seed=seed)
    files["figure"] = out / "snapshot.png"
    fig = viz.snapshot(ep, path=files["figure"])
    fig.clear()
    if animation:
        paths = [out / "animation.gif"] + ([out / "animation.mp4"] if mp4 else [])
        with common.progress() as prog:
            task = prog.add_task("animation", total=len(ep.states))
            viz.animate(ep, paths, progress=lambda done, total: prog.update(task, completed=done))
        files["animation"] = paths[0]
        if mp4:
            files["video"] = paths[1]
    return files


def _print_files(out: Path, files: dict[str, Path]) -> None:
    names = ", ".join(p.name for p in files.values())
    console.print(f"files in {out}/: {names}", highlight=False, soft_wrap=True)
