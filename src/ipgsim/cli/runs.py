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
    RUN_MARKER,
    FrameSizeOption,
    NeighborsOption,
    ObstacleAgentsOption,
    RowSolvesOption,
    check_frame_size,
    check_out,
    check_seed,
    console,
    load_for_cli,
    note_ipg_only,
    planner_config,
    planner_options,
    print_error,
    staged,
)


def run_cmd(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or YAML file.")],
    method: Annotated[
        str | None,
        typer.Option(help="Planner for every agent (default: each agent's own planner)."),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            help="Recorded with the run only: nothing in a run is random, so it changes nothing."
        ),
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
    size: FrameSizeOption = None,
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
    """Simulate one scenario: figure, animation, summary.json and data into a folder.

    Run again, it replaces the files of the folder it wrote before (its default folder or
    --out); a folder it did not write needs --force."""
    t0 = time.perf_counter()
    check_frame_size(size)
    common.setup()
    from ipgsim.sim.loop import SimConfig
    from ipgsim.storage import run_folder

    if seed is not None:
        check_seed(seed)
        print_error(
            f"note: --seed {seed} is only recorded: nothing in a run is random (a scenario runs "
            "the same every time), so it changes nothing"
        )
    planner = planner_config(row_solves, obstacle_agents, neighbors)
    sc = load_for_cli(scenario, method, time_limit)
    note_ipg_only(planner, sc.planners)
    label = method.lower() if method else run_folder.method_label(sc)  # --method IPG: ipg
    given = out is not None
    out = out or Path("ipgsim-run") / f"{sc.name}-{label}"
    check_out(out, force or _an_earlier_run(out), given=given)
    ep, stop = _simulate(sc, SimConfig(planner=planner), label)
    ep.info.update(method=label, seed=seed, planner=planner_options(planner))
    with staged(out, RUN_FILES) as stage:
        files = _write_outputs(ep, stage, label, seed, animation, size=size)
        (stage / RUN_MARKER).write_text(MARKER_TEXT)
    console.print(_status_line(ep, label, t0))
    console.print(_stop_line(ep, stop), highlight=False)
    _print_files(out, files)


def demo(
    out: Annotated[
        Path | None, typer.Option(help="Output directory (default ./ipgsim-demo).")
    ] = None,
    force: Annotated[
        bool, typer.Option(help="Write into an existing, non-empty --out folder.")
    ] = False,
    size: FrameSizeOption = None,
) -> None:
    """Run the narrow way with IPG agents: figure, animation and data into OUT.

    The trajectory data go in the formats of `ipgsim run`."""
    t0 = time.perf_counter()
    check_frame_size(size)
    given = out is not None
    out = out if given else Path("ipgsim-demo")
    check_out(out, force or _an_earlier_demo(out), given=given)
    common.setup()
    from ipgsim import scenarios

    sc = scenarios.load_scenario("narrow_way")
    ep, stop = _simulate(sc, None, "ipg")
    ep.info.update(method="ipg", seed=None, command="demo")
    with staged(out, RUN_FILES) as stage:
        files = _write_outputs(ep, stage, "ipg", None, animation=True, mp4=False, size=size)
    console.print(_status_line(ep, "ipg", t0))
    console.print(_stop_line(ep, stop), highlight=False)
    _print_files(out, files)


MARKER_TEXT = "written by 'ipgsim run': running it again replaces this folder's run files\n"

STOP_REASONS = {
    "success": "every agent reached its goal",
    "collision": "a collision",
    "failure": "a solver failure",
    None: "the time limit",
}


def _simulate(sc, config, label: str):
    """:func:`ipgsim.sim.run` (the same steps) with a progress bar of the steps and the
    simulated time; returns the episode and why it stopped (:attr:`ClosedLoop.stop`)."""
    from ipgsim.sim.loop import ClosedLoop

    loop = ClosedLoop(sc, config)
    limit = loop.n_steps * sc.ts
    with common.progress() as prog:
        task = prog.add_task(f"{sc.name} ({label}; the first steps compile)", total=loop.n_steps)
        t_start = time.perf_counter()
        for _ in range(loop.n_steps):
            stop = loop.step()
            shown = f"{sc.name} ({label}) t = {loop.k * sc.ts:.1f} of {limit:.1f} s"
            prog.update(task, completed=loop.k, description=shown)
            if stop is not None:
                break
        ep = loop.episode(time.perf_counter() - t_start)
    return ep, loop.stop


def _status_line(ep, label: str, t0: float) -> str:
    """``narrow_way (ipg): success in 7.9 s (80 steps; simulation 3.1 s, total 5.2 s)``: the
    outcome, then the wall time of the simulation and of the whole command."""
    o = ep.outcome()
    return (
        f"[bold]{ep.scenario.name}[/] ({label}): {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps; simulation {ep.wall_s:.1f} s, total "
        f"{time.perf_counter() - t0:.1f} s)"
    )


def _stop_line(ep, stop: str | None) -> str:
    """Why the simulation stopped, and when (simulated time)."""
    return f"stopped at t = {ep.n_steps * ep.scenario.ts:.1f} s: {STOP_REASONS[stop]}"


def _an_earlier_run(out: Path) -> bool:
    """Whether ``out`` is a folder an earlier ``ipgsim run`` wrote (it holds
    :data:`RUN_MARKER`): run again, it replaces that run's files instead of asking for
    ``--force`` (other files in the folder stay, as with ``--force``)."""
    try:
        return out.is_dir() and (out / RUN_MARKER).is_file()
    except OSError:  # a name too long: check_out says so
        return False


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
    ep,
    out: Path,
    method: str,
    seed: int | None,
    animation: bool,
    mp4: bool = True,
    size: int | None = None,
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
            viz.animate(
                ep,
                paths,
                size=size,
                progress=lambda done, total: prog.update(task, completed=done),
            )
        files["animation"] = paths[0]
        if mp4:
            files["video"] = paths[1]
    return files


def _print_files(out: Path, files: dict[str, Path]) -> None:
    names = ", ".join(p.name for p in files.values())
    console.print(f"files in {out}/: {names}", highlight=False, soft_wrap=True)
