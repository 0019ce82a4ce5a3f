"""``ipgsim plot``: a recorded run (or a dataset's episode) drawn again."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from ipgsim.cli import common
from ipgsim.cli.common import (
    PLOT_ANIMATIONS,
    PLOT_PANELS,
    UsageError,
    check_names,
    check_writable,
    comma_numbers,
    console,
)


def _parse_times(text: str, end: float) -> list[float]:
    """``--times``: seconds, comma separated, each within the run (0 to ``end``)."""
    out = comma_numbers(text, "--times")
    for t in out:
        if t > end + 1e-9:
            raise UsageError(f"--times: {t:g} s is after the run's end ({end:g} s)")
    return out


def plot(
    run_dir: Annotated[
        Path,
        typer.Argument(
            help="A run folder written by ipgsim run, demo or sweep, or a dataset folder "
            "written by ipgsim generate (with --episode)."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            help="The file to write: .png, .pdf or .svg for panels, .gif or .mp4 for an "
            "animation (default RUN_DIR/plot.png; for a dataset's episode, "
            "CASE_NAME-METHOD.png here)."
        ),
    ] = None,
    episode: Annotated[
        str | None,
        typer.Option(
            help="A dataset's episode: its case id (17) or case name (narrow_way_s0_0017)."
        ),
    ] = None,
    method: Annotated[
        str | None,
        typer.Option(help="The dataset's method to draw (needed where it holds several)."),
    ] = None,
    times: Annotated[
        str | None,
        typer.Option(
            help="Panel times in seconds, comma separated, e.g. 0,1.6,2.7 (default: the "
            "start, 1/3, 2/3 and the end of the run)."
        ),
    ] = None,
    agent: Annotated[
        int | None,
        typer.Option(
            help="Draw this agent's planner view: its own plan and its predictions only, "
            "the agents it does not see faded."
        ),
    ] = None,
    prediction_colors: Annotated[
        str,
        typer.Option(
            help="predicted: a prediction in the (light) colour of the agent it predicts; "
            "predictor: in that of the agent whose planner made it, as in the paper's figures."
        ),
    ] = "predicted",
    dpi: Annotated[
        float | None,
        typer.Option(help="Resolution, dots per inch (default 150 for panels, 80 for animations)."),
    ] = None,
    force: Annotated[bool, typer.Option(help="Overwrite an existing --out file.")] = False,
) -> None:
    """Draw a recorded run again: panels at chosen times, one agent's planner view, or an
    animation (past paths solid, own plans dark dotted, predictions light dotted).

    A dataset's episode (ipgsim generate records no plans) shows the paths, and with
    --agent what that agent saw."""
    common.setup()
    from ipgsim import viz
    from ipgsim.storage import dataset, run_folder

    if prediction_colors not in ("predicted", "predictor"):
        raise UsageError(
            f"--prediction-colors must be predicted or predictor, not {prediction_colors!r}"
        )
    is_dataset = (run_dir / dataset.MANIFEST).is_file()
    if is_dataset and episode is None:
        raise UsageError(
            f"{run_dir} is a dataset; pick an episode with --episode (a case id or name)"
        )
    if not is_dataset:
        for opt, v in (("--episode", episode), ("--method", method)):
            if v is not None and not run_dir.is_dir():
                raise UsageError(f"{run_dir}: no such folder")
            if v is not None:
                raise UsageError(f"{opt} picks from a dataset; {run_dir} is not a dataset folder")
    given = out is not None
    suffix = out.suffix.lower() if given else ".png"  # the cheap checks before any reading
    if suffix not in PLOT_PANELS + PLOT_ANIMATIONS:
        raise UsageError(
            f"--out {out}: the suffix must be one of {', '.join(PLOT_PANELS + PLOT_ANIMATIONS)}"
        )
    if dpi is not None and not (math.isfinite(dpi) and 10 <= dpi <= 1200):
        raise UsageError(f"--dpi must be between 10 and 1200, not {dpi:g}")
    if suffix in PLOT_ANIMATIONS and times is not None:
        raise UsageError("--times chooses panels; an animation (.gif, .mp4) shows every step")
    ep = None
    if is_dataset:
        try:
            ep = dataset.load_episode(run_dir, episode, method)
        except dataset.DatasetError as e:
            raise UsageError(str(e)) from None
    if out is None:  # not into a dataset's folder: its files are its manifest's
        out = Path(f"{ep.scenario.name}-{ep.info['method']}.png") if ep else run_dir / "plot.png"
    if ep is None:
        try:
            ep = run_folder.load_run(run_dir)
        except run_folder.RunFolderError as e:
            raise UsageError(str(e)) from None
    n = ep.scenario.n_agents
    if agent is not None and not 0 <= agent < n:
        raise UsageError(f"--agent must be an agent index in 0..{n - 1}, not {agent}")
    at = None if times is None else _parse_times(times, ep.n_steps * ep.scenario.ts)
    check_names(out, "--out")
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder; name a file")
    if out.exists() and not force:
        what = "--out" if given else "the default output"
        raise UsageError(f"{what} {out} exists; pass --force to overwrite it")
    check_writable(out, "--out")
    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    try:  # written atomically (viz), into folders made for it
        if suffix in PLOT_ANIMATIONS:
            with common.progress() as prog:
                task = prog.add_task("animation", total=len(ep.states))
                viz.animate(
                    ep,
                    out,
                    ego=agent,
                    prediction_colors=prediction_colors,
                    progress=lambda done, total: prog.update(task, completed=done),
                    dpi=dpi or 80,
                )
        else:
            fig = viz.snapshot(
                ep, at, agent, out, prediction_colors=prediction_colors, dpi=dpi or 150
            )
            fig.clear()
    except BaseException:
        for p in created:  # deepest first; a folder something else wrote into stays
            try:
                p.rmdir()
            except OSError:
                break
        raise
    console.print(f"figure written to {out}", highlight=False, soft_wrap=True)
