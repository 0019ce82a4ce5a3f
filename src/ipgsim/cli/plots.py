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
        typer.Option(
            help="Resolution, dots per inch (default 150 for panels; an animation is sized by "
            "--size unless --dpi is given)."
        ),
    ] = None,
    size: Annotated[
        int | None,
        typer.Option(
            help="An animation's frame size: its short side in pixels (default 720); "
            "panels take --dpi."
        ),
    ] = None,
    view: Annotated[
        str,
        typer.Option(
            help="agents: zoomed to where the agents go (their paths, starts and goals); "
            "world: the whole world."
        ),
    ] = "agents",
    speed_colors: Annotated[
        bool, typer.Option(help="Colour each path by the agent's speed (a colour bar shows it).")
    ] = False,
    force: Annotated[bool, typer.Option(help="Overwrite an existing --out file.")] = False,
) -> None:
    """Draw a recorded run again: panels at chosen times, one agent's planner view, or an
    animation (past paths solid, own plans dark dotted, predictions light dotted).

    A dataset's episode (ipgsim generate records no plans) shows the paths, and with
    --agent what that agent saw."""
    common.setup()
    from ipgsim import viz

    given = out is not None
    suffix = _check_options(run_dir, out, episode, method, times, prediction_colors, dpi)
    _check_frame_options(suffix, size, dpi, view)
    ep, out = _load(run_dir, out, episode, method)
    n = ep.scenario.n_agents
    if agent is not None and not 0 <= agent < n:
        raise UsageError(f"--agent must be an agent index in 0..{n - 1}, not {agent}")
    at = None if times is None else _parse_times(times, ep.n_steps * ep.scenario.ts)
    _check_out_file(out, given, force)
    options = dict(prediction_colors=prediction_colors, dpi=dpi, size=size, view=view)
    options["speed_colors"] = speed_colors
    if suffix in PLOT_ANIMATIONS:
        with common.progress() as prog:
            task = prog.add_task("animation", total=len(ep.states))
            done = lambda d, total: prog.update(task, completed=d)  # noqa: E731
            viz.draw_episode(ep, out, agent=agent, progress=done, **options)
    else:
        viz.draw_episode(ep, out, at, agent, **options)
    console.print(f"figure written to {out}", highlight=False, soft_wrap=True)


def _check_options(run_dir, out, episode, method, times, prediction_colors, dpi) -> str:
    """The checks before any reading; returns the output's suffix."""
    from ipgsim.storage import dataset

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
    suffix = out.suffix.lower() if out is not None else ".png"
    if suffix not in PLOT_PANELS + PLOT_ANIMATIONS:
        raise UsageError(
            f"--out {out}: the suffix must be one of {', '.join(PLOT_PANELS + PLOT_ANIMATIONS)}"
        )
    if dpi is not None and not (math.isfinite(dpi) and 10 <= dpi <= 1200):
        raise UsageError(f"--dpi must be between 10 and 1200, not {dpi:g}")
    if suffix in PLOT_ANIMATIONS and times is not None:
        raise UsageError("--times chooses panels; an animation (.gif, .mp4) shows every step")
    return suffix


def _check_frame_options(suffix: str, size: int | None, dpi: float | None, view: str) -> None:
    from ipgsim import viz

    if view not in viz.VIEWS:
        raise UsageError(f"--view must be one of {', '.join(viz.VIEWS)}, not {view!r}")
    if size is None:
        return
    if suffix not in PLOT_ANIMATIONS:
        raise UsageError("--size sizes an animation (.gif, .mp4); panels take --dpi")
    if dpi is not None:
        raise UsageError("--size and --dpi both size an animation; give one")
    if not 64 <= size <= 4096:
        raise UsageError(f"--size must be between 64 and 4096 pixels, not {size}")


def _load(run_dir: Path, out: Path | None, episode, method):
    """The episode to draw, and the output path (its default by what was read)."""
    from ipgsim.storage import dataset, run_folder

    ep = None
    if (run_dir / dataset.MANIFEST).is_file():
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
    return ep, out


def _check_out_file(out: Path, given: bool, force: bool) -> None:
    check_names(out, "--out")
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder; name a file")
    if out.exists() and not force:
        what = "--out" if given else "the default output"
        raise UsageError(f"{what} {out} exists; pass --force to overwrite it")
    check_writable(out, "--out")
