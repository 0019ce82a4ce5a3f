"""What every command shares: the typer ``app``, the consoles, :class:`UsageError`, the
checks of output paths, staged output folders, process setup, progress bars, the planner
and policy options."""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import logging
import math
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

app = typer.Typer(
    add_completion=False,
    # Markdown joins a paragraph's lines: the docstrings' line breaks (kept short for the
    # source) would otherwise break the help text mid-sentence
    rich_markup_mode="markdown",
    no_args_is_help=True,
    help="Multi-agent navigation interactions with Imagined Potential Games.",
    epilog="Add --debug to any command for the traceback of an internal error.",
)
console = Console()
err = Console(stderr=True)


def _show_version(value: bool) -> None:
    if value:
        from ipgsim import __version__

        console.print(f"ipgsim {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_show_version,
            is_eager=True,
            metavar="",  # a flag: no "<bool>" after it in the help
            help="Print the version and exit.",
        ),
    ] = False,
) -> None:
    """Multi-agent navigation interactions with Imagined Potential Games."""


PAPER_TABLE = {
    "vanilla": {"success": 13, "deadlock": 2, "collision": 5, "aet_s": 2.054},
    "brake": {"success": 12, "deadlock": 8, "collision": 0, "aet_s": 2.308},
    "ipg": {"success": 20, "deadlock": 0, "collision": 0, "aet_s": 0.395},
}


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


ON_ABORT: dict[str, str | None] = {"hint": None}  # what main() says after Ctrl-C
# and "out": the output path last checked, which main() names when the disk fills up
FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)

# what `run` leaves in its folder, so that it knows the folder for its own when run again
RUN_MARKER = ".ipgsim-run"
# What a run / a report / a sweep writes into its folder: with --force these replace an
# earlier run's, and those this run does not write (an animation, a sweep value) go
RUN_FILES = (
    "trajectories.parquet",
    "plans.npz",
    "eth_ucy.txt",
    "scenario.yaml",
    "summary.json",
    "snapshot.png",
    "animation.gif",
    "animation.mp4",
    RUN_MARKER,
)
REPORT_FILES = ("report.md", "outcomes.png", "extra_time.png")
SWEEP_FILES = ("sweep.json", "sweep.png", "Q=*", "D=*", "s=*")  # a folder per SWEEP_PARAMS value


PLOT_PANELS = (".png", ".pdf", ".svg")
PLOT_ANIMATIONS = (".gif", ".mp4")


def check_names(path: Path, option: str) -> None:
    """Refuse an output path with a name longer than the file system takes (the staged
    copy's name is the last name plus 14 characters, see :func:`staged`)."""
    longest = 255
    with contextlib.suppress(OSError, ValueError):
        longest = os.pathconf(path.absolute().anchor, "PC_NAME_MAX")
    for name, room in [(n, 0) for n in path.parent.parts] + [(path.name, 16)]:
        if len(os.fsencode(name)) + room > longest:
            raise UsageError(
                f"{option}: the name {name[:20]}... is too long ({len(name)} characters; "
                f"at most {longest - room} here)"
            )


def check_writable(path: Path, option: str) -> None:
    """Refuse an output path that cannot be created: under a file, or in a folder where
    nothing can be written (read-only, ``/proc``), or with too long a name. Outputs are
    staged next to ``path``, so its nearest existing parent is tried with an empty folder,
    removed at once."""
    check_names(path, option)
    ON_ABORT["out"] = str(path)
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: {parent} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".ipgsim-probe-", dir=parent))
    except OSError as e:
        raise UsageError(f"{option} {path}: cannot write in {parent} ({e.strerror})") from None


def check_out(out: Path, force: bool, option: str = "--out", given: bool = True) -> None:
    """Refuse an output folder that is a file, that cannot be written, or that exists and
    is not empty (unless ``force``): checked before any work, so a refusal costs nothing.
    ``given``: the user named the folder (else it is the command's default, and the message
    says so)."""
    check_names(out, option)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out} exists and is not a folder")
    check_writable(out, option)
    if out.is_dir() and not force and any(out.iterdir()):
        if not given:
            raise UsageError(
                f"the default output folder {out} exists and is not empty; pass --force to "
                f"overwrite its files, or {option} to write elsewhere"
            )
        raise UsageError(
            f"{option} {out} exists and is not empty; pass --force to overwrite its files"
        )


@contextlib.contextmanager
def staged(out: Path, replaces: tuple[str, ...] = ()):
    """A fresh folder next to ``out`` to write into. On success its contents move into
    ``out`` (created if needed; entries of the same name are replaced, and entries matching
    a pattern of ``replaces``, the names this command writes, are removed when this run did
    not write them, so an earlier run's files do not pass for this one's; others are kept);
    on any failure it is removed, with the parent folders it created, so no partial output
    is left."""
    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; give the usual permissions
    try:
        yield tmp
        if not out.exists():
            os.replace(tmp, out)
            return
        written = {entry.name for entry in tmp.iterdir()}
        stale = [
            p
            for p in out.iterdir()
            if p.name not in written and any(fnmatch.fnmatchcase(p.name, r) for r in replaces)
        ]
        for entry in sorted(tmp.iterdir()):
            target = out / entry.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(entry, target)
        tmp.rmdir()
        for p in stale:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for p in created:  # deepest first
            try:
                p.rmdir()
            except OSError:
                break
        raise


def setup() -> None:
    # The workers' settings in this process too: one XLA thread and whole-compiled solver
    # loops (faster at these sizes), and the persistent compilation cache, which makes every
    # run after the first start in seconds.
    from ipgsim.runtime.process import worker_setup

    worker_setup()
    configure_logging()
    # a name in a script the figure's font lacks (CJK) draws as boxes; matplotlib says so in
    # four lines per character on stderr, which buries the command's one-line outcome
    warnings.filterwarnings("ignore", r"Glyph \d+ .*missing from font", UserWarning)


def configure_logging() -> None:
    """Warnings and errors to stderr; Dask sets its own loggers to INFO, which flooded stderr
    around the progress bar (33 lines for a 4-episode ``generate --dask local``). Its import
    (later, when ``--dask`` is used) sets those levels again, so a filter on the handler
    keeps its INFO records out whatever the loggers' levels are."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    for name in ("distributed", "dask"):
        logging.getLogger(name).setLevel(logging.WARNING)
    for handler in logging.getLogger().handlers:
        if _quiet_dask not in handler.filters:
            handler.addFilter(_quiet_dask)


def _quiet_dask(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.WARNING or not record.name.startswith(("distributed", "dask"))


FAMILY_HELP = (
    "Scenario family (narrow_way, circle_swap, corridor), or a built-in scenario or a "
    "scenario file (.yaml; jittered copies, --jitter)."
)
METHODS_HELP = (
    "Comma-separated methods, each driving every agent; 'scenario' keeps each agent's planner "
    "as the scenario names it (e.g. hetero_vanilla's ipg + vanilla)."
)
AgentsOption = Annotated[int | None, typer.Option(help="Agents (circle_swap, corridor; 2..256).")]
JitterOption = Annotated[
    float | None,
    typer.Option(
        help="Start jitter, m and rad, of the copies of a built-in scenario or a scenario "
        "file (default 0.15; not for the families narrow_way, circle_swap, corridor)."
    ),
]


RowSolvesOption = Annotated[
    str,
    typer.Option(
        help="How a step's games are solved: 'auto' (the default: 'map' on CPU from 2 games "
        "per step, where it is 1.3-3x faster; 'vmap' for one game and on a GPU), 'vmap' "
        "(vectorised: every game runs until the slowest is done) or 'map' (row after row)."
    ),
]


ObstacleAgentsOption = Annotated[
    str,
    typer.Option(
        help="IPG in crowds: how many more seen agents, beyond the --neighbors nearest in its "
        "game, each ego keeps clear of as constant-velocity obstacles: a number or 'all'."
    ),
]

PolicyOption = Annotated[
    str | None,
    typer.Option(
        help="Your policy: 'module:name' or 'file.py:name', a callable obs -> [accel, "
        "yaw_rate] (NavEnv's observation) or a class making one."
    ),
]
PolicyAgentOption = Annotated[int, typer.Option(help="The agent your policy drives.")]
PolicyOthersOption = Annotated[
    str,
    typer.Option(help="How the other agents plan beside your policy ('scenario': as it names)."),
]


NeighborsOption = Annotated[
    str,
    typer.Option(
        help="IPG in crowds: how many of the nearest seen agents each ego's imagined game holds "
        "besides itself: a number >= 1 or 'all' (a step's cost grows with the cube of the "
        "game's size)."
    ),
]


@contextlib.contextmanager
def usage_errors():
    """The library's one-line ``ValueError`` about an option (a
    :class:`~ipgsim.storage.bench.BenchError`, a
    :class:`~ipgsim.storage.dataset.DatasetError`) as a :class:`UsageError`. The library is
    imported in the commands, after :func:`setup` (its process settings come before JAX)."""
    from ipgsim.storage.bench import BenchError
    from ipgsim.storage.dataset import DatasetError

    try:
        yield
    except (BenchError, DatasetError) as e:
        raise UsageError(str(e)) from None


def planner_config(row_solves: str, obstacle_agents: str = "0", neighbors: str = "4"):
    """Default planner settings with ``--row-solves``, ``--obstacle-agents`` and
    ``--neighbors`` (checked: :func:`ipgsim.storage.bench.planner_config`)."""
    from ipgsim.storage import bench

    with usage_errors():
        return bench.planner_config(row_solves, obstacle_agents, neighbors)


def note_ipg_only(planner, methods) -> None:
    """A note on stderr when ``--neighbors`` / ``--obstacle-agents`` were set away from their
    defaults but no agent of the run is an IPG agent, the only planner that reads them (the
    run goes on: the settings are harmless, only without effect)."""
    from ipgsim.planning.planners import PlannerConfig

    default = PlannerConfig()
    given = [
        option
        for option, field in (
            ("--neighbors", "max_neighbors"),
            ("--obstacle-agents", "max_obstacle_agents"),
        )
        if getattr(planner, field) != getattr(default, field)
    ]
    methods = list(dict.fromkeys(methods))
    if given and "ipg" not in methods and "scenario" not in methods:  # 'scenario': its own
        print_error(
            f"note: {' and '.join(given)} only shape{'s' * (len(given) == 1)} the games of ipg "
            f"agents, and this run has none ({', '.join(methods)}): no effect"
        )


def planner_options(planner) -> dict[str, object]:
    """The planner options of a run as the CLI takes them (``None`` shown as 'all'), so the
    run can be repeated from its ``summary.json``."""

    def shown(v):
        return "all" if v is None else v

    return {
        "neighbors": shown(planner.max_neighbors),
        "obstacle_agents": shown(planner.max_obstacle_agents),
        "row_solves": planner.row_solves,
    }


def progress(disable: bool = False) -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
        disable=disable,
    )


def policy_failed(e: Exception) -> None:
    """A policy's error in one line, with what is kept; exit 1. The same command with
    --resume runs the policy again, so it goes on once the policy is fixed (an edited
    policy's runs or shards are computed again, the other methods' kept)."""
    hint = ON_ABORT["hint"] or ""
    hint = hint.replace("; the same command with --resume", "; once the policy is fixed, --resume")
    print_error(f"error: {e}" + (f"; {hint}" if hint else ""))
    raise typer.Exit(1) from None


def check_policy_options(policy: str | None, agent: int, others: str, label: str) -> None:
    """The --policy options' values, before any work (a UsageError: one line)."""
    from ipgsim.storage import bench

    with usage_errors():
        bench.check_policy_options(policy, agent, others, label)


def load_policy(policy: str, agent: int, others: str, label: str):
    """The policy of --policy, loaded once here, so that a wrong reference fails first."""
    from ipgsim.storage import bench

    with usage_errors():
        return bench.load_policy_run(policy, agent, others, label)


FrameSizeOption = Annotated[
    int | None,
    typer.Option(help="The animation's frame size: its short side in pixels (default 720)."),
]


def check_frame_size(size: int | None) -> None:
    """``--size`` of an animation: 64 to 4096 pixels on the short side."""
    if size is not None and not 64 <= size <= 4096:
        raise UsageError(f"--size must be between 64 and 4096 pixels, not {size}")


def check_seed(seed: int) -> None:
    """A seed the files can record (:func:`ipgsim.storage.bench.check_seed`)."""
    from ipgsim.storage import bench

    with usage_errors():
        bench.check_seed(seed)


def comma_numbers(text: str, option: str) -> list[float]:
    """The comma-separated numbers of ``option``'s ``text``, each finite and >= 0."""
    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            v = float(part)
        except ValueError:
            raise UsageError(f"{option} must be comma-separated numbers, not {part!r}") from None
        if not math.isfinite(v) or v < 0:
            raise UsageError(f"{option} must be finite and non-negative, not {part!r}")
        out.append(v)
    return out


def load_for_cli(name: str, method: str | None, time_limit: float | None):
    """Scenario ``name`` (built-in or YAML), driven by ``method`` if given, with
    ``time_limit`` if given. Bad options are a one-line :class:`UsageError`; an invalid
    scenario is a :class:`~ipgsim.scenarios.ScenarioError` listing every problem (main()
    prints it as ``ipgsim validate`` does)."""
    import dataclasses
    import math

    from ipgsim import scenarios
    from ipgsim.scenarios.model import method_name

    if method is not None:
        try:
            method = method_name(method, scenarios.PLANNER_NAMES)
        except ValueError as e:
            raise UsageError(str(e)) from None
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise UsageError(f"--time-limit must be a positive number of seconds, not {time_limit}")
    sc = scenarios.load_scenario(name)
    for note in scenarios.scenario_notes(sc):  # valid, so it runs, but likely not meant
        print_error(f"note: {name}: {note}")
    if method is not None:
        sc = sc.with_method(method)
    if time_limit is not None:
        if time_limit < sc.ts:
            raise UsageError(f"--time-limit {time_limit:g} is shorter than one step ({sc.ts:g} s)")
        sc = dataclasses.replace(sc, time_limit=time_limit)
    return sc


def print_error(text: str) -> None:
    err.print(text, highlight=False, markup=False, soft_wrap=True)
