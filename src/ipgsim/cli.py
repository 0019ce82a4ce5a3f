"""Command-line interface (typer + rich). Thin: every command calls the library."""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import gc
import json
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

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
MAX_TRIALS = 10_000  # bench --cases random: 40 000 runs, about a day on two cores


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
            "--version", callback=_show_version, is_eager=True, help="Print the version and exit."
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


_ON_ABORT: dict[str, str | None] = {"hint": None}  # what main() says after Ctrl-C
# and "out": the output path last checked, which main() names when the disk fills up
_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)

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
)
REPORT_FILES = ("report.md", "outcomes.png", "extra_time.png")
SWEEP_FILES = ("sweep.json", "sweep.png", "Q=*", "D=*", "s=*")  # a folder per SWEEP_PARAMS value


def _check_names(path: Path, option: str) -> None:
    """Refuse an output path with a name longer than the file system takes (the staged
    copy's name is the last name plus 14 characters, see :func:`_staged`)."""
    longest = 255
    with contextlib.suppress(OSError, ValueError):
        longest = os.pathconf(path.absolute().anchor, "PC_NAME_MAX")
    for name, room in [(n, 0) for n in path.parent.parts] + [(path.name, 16)]:
        if len(os.fsencode(name)) + room > longest:
            raise UsageError(
                f"{option}: the name {name[:20]}... is too long ({len(name)} characters; "
                f"at most {longest - room} here)"
            )


def _check_writable(path: Path, option: str) -> None:
    """Refuse an output path that cannot be created: under a file, or in a folder where
    nothing can be written (read-only, ``/proc``), or with too long a name. Outputs are
    staged next to ``path``, so its nearest existing parent is tried with an empty folder,
    removed at once."""
    _check_names(path, option)
    _ON_ABORT["out"] = str(path)
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: {parent} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".ipgsim-probe-", dir=parent))
    except OSError as e:
        raise UsageError(f"{option} {path}: cannot write in {parent} ({e.strerror})") from None


def _check_out(out: Path, force: bool, option: str = "--out", given: bool = True) -> None:
    """Refuse an output folder that is a file, that cannot be written, or that exists and
    is not empty (unless ``force``): checked before any work, so a refusal costs nothing.
    ``given``: the user named the folder (else it is the command's default, and the message
    says so)."""
    _check_names(out, option)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out} exists and is not a folder")
    _check_writable(out, option)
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
def _staged(out: Path, replaces: tuple[str, ...] = ()):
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


def _setup() -> None:
    # The workers' settings in this process too: one XLA thread and whole-compiled solver
    # loops (faster at these sizes), and the persistent compilation cache, which makes every
    # run after the first start in seconds.
    from ipgsim.runtime.process import worker_setup

    worker_setup()
    _logging()
    # a name in a script the figure's font lacks (CJK) draws as boxes; matplotlib says so in
    # four lines per character on stderr, which buries the command's one-line outcome
    warnings.filterwarnings("ignore", r"Glyph \d+ .*missing from font", UserWarning)


def _logging() -> None:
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


# bench and generate draw their cases alike, so they describe them alike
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


def _count_or_all(text: str, option: str, minimum: int) -> int | None:
    """A whole number >= ``minimum``, or ``None`` for 'all'; a one-line error otherwise."""
    if text.strip().lower() == "all":
        return None
    # plain digits only: int() would also take "2_0", "+2" and other scripts' digits
    n = int(text) if text.strip().isascii() and text.strip().isdigit() else minimum - 1
    if n < minimum:
        raise UsageError(f"{option} must be a whole number >= {minimum} or 'all', not {text!r}")
    return n


def _planner(row_solves: str, obstacle_agents: str = "0", neighbors: str = "4"):
    """Default planner settings with ``--row-solves``, ``--obstacle-agents`` and
    ``--neighbors`` (checked)."""
    from ipgsim.planning.planners import ROW_SOLVES, PlannerConfig

    if row_solves not in ROW_SOLVES:
        raise UsageError(f"--row-solves must be one of {', '.join(ROW_SOLVES)}, not {row_solves!r}")
    return PlannerConfig(
        row_solves=row_solves,  # type: ignore[arg-type]
        max_obstacle_agents=_count_or_all(obstacle_agents, "--obstacle-agents", 0),
        max_neighbors=_count_or_all(neighbors, "--neighbors", 1),
    )


def _note_ipg_only(planner, methods) -> None:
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
        _print_error(
            f"note: {' and '.join(given)} only shape{'s' * (len(given) == 1)} the games of ipg "
            f"agents, and this run has none ({', '.join(methods)}): no effect"
        )


def _planner_options(planner) -> dict[str, object]:
    """The planner options of a run as the CLI takes them (``None`` shown as 'all'), so the
    run can be repeated from its ``summary.json``."""

    def shown(v):
        return "all" if v is None else v

    return {
        "neighbors": shown(planner.max_neighbors),
        "obstacle_agents": shown(planner.max_obstacle_agents),
        "row_solves": planner.row_solves,
    }


def _progress(disable: bool = False) -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
        disable=disable,
    )


@app.command()
def bench(
    scenario: Annotated[str, typer.Argument(help=FAMILY_HELP)] = "narrow_way",
    cases: Annotated[
        str | None,
        typer.Option(
            help="'paper' (the 20 published narrow-way cases; narrow_way's default) or "
            "'random' (cases drawn from the family; the default for the others)."
        ),
    ] = None,
    trials: Annotated[
        int | None,
        typer.Option(
            help="Random cases to draw (--cases random; default 200 for narrow_way, else 20)."
        ),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed of the random cases (--cases random; default 0).")
    ] = None,
    methods: Annotated[str, typer.Option(help=METHODS_HELP)] = "centralized,ipg,vanilla,brake",
    time_limit: Annotated[
        float | None,
        typer.Option(
            help="Deadlock time limit (s; default 10 for narrow_way, else the scenario's own)."
        ),
    ] = None,
    agents: AgentsOption = None,
    jitter: JitterOption = None,
    terminal: Annotated[
        str,
        typer.Option(help="Planners' terminal condition: 'constraint' (x(T) = goal) or 'cost'."),
    ] = "constraint",
    max_time: Annotated[
        float | None,
        typer.Option(
            help="Record runs this long (s; at least --time-limit), to report longer limits "
            "too (default for narrow_way: 15 s, or --time-limit where that is longer; else "
            "the time limit)."
        ),
    ] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write results here.")] = None,
    resume: Annotated[
        bool, typer.Option(help="Reuse finished runs of an interrupted bench.")
    ] = False,
    force: Annotated[bool, typer.Option(help="Overwrite an existing --json file.")] = False,
    jobs: Annotated[
        int, typer.Option(help="Worker processes (results are the same for any number).")
    ] = 1,
    report: Annotated[
        Path | None,
        typer.Option(help="Also write a Markdown report with figures into this folder."),
    ] = None,
    row_solves: RowSolvesOption = "auto",
    policy: PolicyOption = None,
    policy_agent: PolicyAgentOption = 0,
    policy_others: PolicyOthersOption = "ipg",
    policy_label: Annotated[str, typer.Option(help="Your policy's row in the table.")] = "policy",
) -> None:
    """Run methods over narrow-way cases (or any family's) and print the paper's Table I.

    With --json, every finished run is also appended to JSON.runs.jsonl (first line: the
    settings); after an interruption the same command with --resume continues from there and
    gives the same final numbers. With --policy, your policy drives one agent of every case
    beside the methods (the others plan with --policy-others); its row's AET is measured
    against centralized, as the others' are. Any other family, built-in scenario or scenario
    file runs --trials cases drawn as ipgsim generate draws them (case k of --seed S is the
    same case in both)."""
    _setup()
    from ipgsim import scenarios
    from ipgsim.analysis import experiments
    from ipgsim.runtime.executors import check_jobs
    from ipgsim.runtime.provenance import versions
    from ipgsim.sim.loop import SimConfig
    from ipgsim.sim.outcome import steps_in
    from ipgsim.storage.dataset import DatasetError, spec_from_options

    narrow = scenario == "narrow_way"
    if cases is None:
        cases = "paper" if narrow else "random"
    try:
        ms = scenarios.split_methods(methods)
    except ValueError as e:
        raise UsageError(str(e)) from None
    valid = (*scenarios.PLANNER_NAMES, scenarios.AS_SCENARIO)
    bad = [m for m in ms if m not in valid]
    if bad:
        raise UsageError(f"unknown method {bad[0]!r}; valid: {', '.join(valid)}")
    if len(set(ms)) != len(ms):
        raise UsageError("--methods lists a method twice")
    if resume and json_out is None:
        raise UsageError("--resume needs --json (the runs log next to it is what it continues)")
    _check_policy_options(policy, policy_agent, policy_others, policy_label)
    given = [opt for opt, v in (("--trials", trials), ("--seed", seed)) if v is not None]
    trials = (200 if narrow else 20) if trials is None else trials
    seed = 0 if seed is None else seed
    spec = None
    if cases == "paper":
        if not narrow:
            raise UsageError(
                f"--cases paper: the published cases are narrow-way cases; {scenario} runs "
                "--cases random"
            )
        for opt, v in (("--agents", agents), ("--jitter", jitter)):
            if v is not None:
                raise UsageError(f"{opt} does not apply to the published cases")
        if given:
            _print_error(
                f"note: {' and '.join(given)} only shape{'s' * (len(given) == 1)} --cases "
                "random; the 20 published cases run"
            )
        case_list = scenarios.paper_cases()
    elif cases == "random":
        if trials < 1:
            raise UsageError("--trials must be at least 1")
        if trials > MAX_TRIALS:  # the cases are drawn before the first run (~1 ms each)
            raise UsageError(f"--trials must be at most {MAX_TRIALS}, not {trials}")
        _check_seed(seed)
        try:  # drawn as generate draws them: the family's case k of seed S
            spec = spec_from_options(scenario, trials, seed, ms, 1, agents, jitter)
            case_list = [spec.case(k) for k in range(trials)]
        except DatasetError as e:
            raise UsageError(str(e)) from None
    else:
        raise UsageError(f"--cases must be 'paper' or 'random', not {cases!r}")
    limit_given = time_limit is not None
    if time_limit is None:  # the published limit; a family's cases carry their own
        time_limit = 10.0 if narrow else max(sc.time_limit for sc in case_list)
    ts = min(sc.ts for sc in case_list)
    if 0 < time_limit < float("inf") and steps_in(time_limit, ts) < 1:
        raise UsageError(f"--time-limit {time_limit:g} s is shorter than one step ({ts:g} s)")
    try:
        check_jobs(jobs)
    except ValueError as e:
        raise UsageError(str(e)) from None
    policy_run = None
    if policy is not None:
        bad_agent = [sc.name for sc in case_list if not 0 <= policy_agent < sc.n_agents]
        if bad_agent:
            n = next(sc.n_agents for sc in case_list if sc.name == bad_agent[0])
            raise UsageError(
                f"--policy-agent {policy_agent} is not an agent of case {bad_agent[0]} "
                f"(agents 0..{n - 1})"
            )
        policy_run = _policy_run(policy, policy_agent, policy_others, policy_label)
    rows_of = [*ms, policy_label] if policy_run else ms  # the table's rows, runs' methods
    for opt, v in (("--time-limit", time_limit), ("--max-time", max_time)):
        if v is not None and not (v > 0 and v < float("inf")):
            raise UsageError(f"{opt} must be a positive number of seconds, not {v}")
    if max_time is not None and max_time < time_limit:
        limit = f"--time-limit {time_limit:g}"
        if not limit_given:
            limit = f"the scenario's time limit {time_limit:g} s (--time-limit sets another)"
        raise UsageError(
            f"--max-time {max_time:g} is shorter than {limit}: runs are recorded at least to "
            "the time limit"
        )
    if json_out is not None:
        _check_names(json_out, "--json")
        if json_out.is_dir():
            raise UsageError(f"--json {json_out} is a folder")
        if json_out.exists() and not force:
            raise UsageError(f"--json {json_out} exists; pass --force to overwrite it")
        _check_writable(json_out, "--json")
    if report is not None:
        _check_out(report, force, "--report")
    if max_time is None:  # the published records' limits were 10 to 15 s (README)
        max_time = max(15.0, time_limit) if narrow else time_limit
    published = (10.0, 12.5, 15.0) if narrow else ()
    limits = sorted({time_limit, max_time, *[t for t in published if t <= max_time]})
    if terminal not in ("constraint", "cost"):
        raise UsageError(f"--terminal must be 'constraint' or 'cost', not {terminal!r}")
    import dataclasses

    planner = dataclasses.replace(_planner(row_solves), terminal=terminal)
    config = SimConfig(max_time=max_time, planner=planner)
    from ipgsim.planning.planners import row_mode

    # how a step's games are solved ('auto' resolved): IPG solves one game per agent
    rows = row_mode(planner, max(sc.n_agents for sc in case_list))
    options = {k: v for k, v in (("agents", agents), ("jitter", jitter)) if v is not None}
    if spec is not None and spec.base is not None:  # a file: as it names itself, not its path
        scenario = spec.scenario
    runs_path = json_out.with_name(json_out.name + ".runs.jsonl") if json_out else None
    done: dict[tuple[str, str], experiments.CaseResult] = {}
    if runs_path:
        settings = {
            "scenario": scenario,
            "cases": cases,
            "trials": len(case_list),
            "seed": seed if cases == "random" else None,
            "methods": ms,
            "time_limit": time_limit,
            "max_time": max_time,
            "terminal": terminal,
            "row_solves": rows,
            "case_digest": _case_digest(case_list),
            "options": options or None,  # None: as in the logs from before the options
            **_planner_settings(planner),
            # compared apart: another policy (an edited file) re-runs only the policy's runs
            "policy": policy_run.describe() if policy_run else None,
        }
        done = _bench_log(runs_path, settings, resume)
        _ON_ABORT["hint"] = _runs_kept(runs_path) if done else "no run was finished yet"
    results = []
    t0 = time.perf_counter()
    try:
        if jobs != 1:  # the missing runs across processes; the loop below then collects them
            done = _bench_parallel(
                [(sc, m) for sc in case_list for m in rows_of],
                config,
                limits,
                done,
                runs_path,
                jobs,
                policy_run,
            )
        left = any((sc.name, m) not in done for sc in case_list for m in rows_of)
        # after --jobs every run is done: no second progress bar running to its end at once
        with _progress(disable=not left) as prog:
            task = prog.add_task("bench", total=len(case_list) * len(rows_of))
            for sc in case_list:
                for m in rows_of:
                    r = done.get((sc.name, m))
                    if r is None:
                        prog.update(task, description=f"{sc.name} {m}")
                        if policy_run and m == policy_run.label:
                            r = policy_run.run(sc, config, limits)
                        else:
                            r = experiments.run_case(sc, m, config, limits)
                        if runs_path:
                            _append_run(runs_path, r)
                    results.append(r)
                    prog.advance(task)
    except experiments.PolicyError as e:  # the user's code, not ipgsim's: one line, exit 1
        _policy_failed(e)
    wall = time.perf_counter() - t0
    tab = experiments.table(results, time_limit, rows_of)
    _print_table(tab, time_limit, cases == "paper", "Narrow way" if narrow else scenario)
    if json_out or report:
        payload = {
            "scenario": scenario,
            "cases": cases,
            "trials": len(case_list),
            "seed": seed if cases == "random" else None,
            "time_limit": time_limit,
            "max_time": max_time,
            "terminal": terminal,
            "row_solves": rows,
            **({"options": options} if options else {}),
            # a scenario file's text: the result says which cases it ran, file or no file
            **({"scenario_text": spec.base} if spec is not None and spec.base else {}),
            **(
                {"scenario_planners": sorted({" + ".join(sc.planners) for sc in case_list})}
                if scenarios.AS_SCENARIO in ms
                else {}
            ),
            "methods": tab,
            "by_time_limit": {f"{t:g}": experiments.table(results, t, rows_of) for t in limits},
            **({"policy": policy_run.describe()} if policy_run else {}),
            "runs": [r.to_dict() for r in results],
            "wall_s": wall,
            "environment": versions(),  # outcomes agree to the bit only on a like machine
        }
    if report:
        _write_report(payload, report, cases == "paper")
    if json_out:
        _atomic_write(json_out, json.dumps(payload, indent=1))
        if runs_path and runs_path.exists():
            runs_path.unlink()
        console.print(f"results written to {json_out}")


def _write_report(payload: dict, out: Path, with_paper: bool) -> None:
    from ipgsim import report as rep

    with _staged(out, REPORT_FILES) as stage:
        rep.write_report(payload, stage, PAPER_TABLE if with_paper else None)
    console.print(f"report written to {out / 'report.md'}")


@app.command()
def report(
    results: Annotated[Path, typer.Argument(help="A JSON file written by ipgsim bench --json.")],
    out: Annotated[Path, typer.Option(help="Report folder.")] = Path("ipgsim-report"),
    force: Annotated[
        bool, typer.Option(help="Write into an existing, non-empty --out folder.")
    ] = False,
) -> None:
    """Build the Markdown report of a saved bench result.

    Table I, outcome bars and the distribution of extra times."""
    from ipgsim import report as rep

    _check_out(out, force)
    if results.is_dir():
        raise UsageError(f"{results}: is a folder, not a JSON file")
    if results.exists() and not results.is_file():  # a FIFO would block the read
        raise UsageError(f"{results}: not a regular file")
    try:
        payload = json.loads(results.read_text())
    except FileNotFoundError:
        raise UsageError(f"{results}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UsageError(f"{results}: not a JSON file ({e})") from None
    if not isinstance(payload, dict):
        raise UsageError(f"{results}: not an ipgsim bench result")
    try:
        rep.check_payload(payload)
    except rep.ReportError as e:
        raise UsageError(f"{results}: {e}") from None
    _write_report(payload, out, payload.get("cases") == "paper")


def _policy_failed(e: Exception) -> None:
    """A policy's error in one line, with what is kept; exit 1. The same command with
    --resume runs the policy again, so it goes on once the policy is fixed (an edited
    policy's runs or shards are computed again, the other methods' kept)."""
    hint = _ON_ABORT["hint"] or ""
    hint = hint.replace("; the same command with --resume", "; once the policy is fixed, --resume")
    _print_error(f"error: {e}" + (f"; {hint}" if hint else ""))
    raise typer.Exit(1) from None


def _check_policy_options(policy: str | None, agent: int, others: str, label: str) -> None:
    """The --policy options' values, before any work (a UsageError: one line)."""
    from ipgsim.analysis import experiments
    from ipgsim.scenarios.model import AS_SCENARIO, PLANNER_NAMES

    given = [
        opt
        for opt, v, default in (
            ("--policy-agent", agent, 0),
            ("--policy-others", others, "ipg"),
            ("--policy-label", label, "policy"),
        )
        if v != default
    ]
    if policy is None:
        if given:
            raise UsageError(f"{given[0]} needs --policy")
        return
    try:
        experiments.check_label(label, "--policy-label")
    except ValueError as e:
        raise UsageError(str(e)) from None
    valid = (*PLANNER_NAMES, AS_SCENARIO)
    if others not in valid:
        raise UsageError(f"unknown --policy-others {others!r}; valid: {', '.join(valid)}")


def _policy_run(policy: str, agent: int, others: str, label: str):
    """The policy of --policy, loaded here once so that a wrong reference fails before any
    run, with its source files' digest; workers load it again from the working folder."""
    from ipgsim.analysis import experiments

    try:
        sha = experiments.policy_digest(policy)
    except experiments.PolicyError as e:
        raise UsageError(str(e)) from None
    return experiments.PolicyRun(policy, str(Path.cwd()), agent, others, label, sha)


def _bench_parallel(
    pairs, config, limits, done: dict, runs_path: Path | None, jobs: int, policy_run=None
) -> dict:
    """``bench --jobs``: the runs not in ``done``, on ``jobs`` worker processes (each loads
    ``policy_run``'s policy from its reference)."""
    from ipgsim.storage.dataset import DatasetError, open_executor, run_cases

    todo = [(sc, m) for sc, m in pairs if (sc.name, m) not in done]
    with _progress() as prog:
        task = prog.add_task(
            f"bench ({jobs} processes)", total=len(pairs), completed=len(pairs) - len(todo)
        )

        def record(r) -> None:
            if runs_path:
                _append_run(runs_path, r)
            prog.advance(task)

        try:  # no more workers than runs left: each is a process that compiles on its own
            with open_executor(max(1, min(jobs, len(todo)))) as ex:
                ran = run_cases(todo, config, limits, ex, on_result=record, policy=policy_run)
                return {**done, **ran}
        except DatasetError as e:
            raise UsageError(str(e)) from None


def _print_table(tab: dict, time_limit: float, with_paper: bool, what: str) -> None:
    t = Table(title=f"{what} (time limit {time_limit:g} s)")
    # runs ended by a planner that kept failing: a column only when there are any
    failures = any(row.get("solver_failure") for row in tab.values())
    cols = ("method", "success", "deadlock", "collision", *(("failure",) if failures else ()))
    for col in (*cols, "AET (s)"):
        t.add_column(col, justify="right" if col != "method" else "left")
    if with_paper:
        t.add_column("paper", justify="right", style="dim")
    for m, row in tab.items():
        n = row["trials"]
        # "-": no success to measure; "n/a": successes, but no centralized success on their
        # cases to measure them against; centralized is what AET is measured against
        aet = "-" if row["aet_s"] is None else f"{row['aet_s']:+.3f}"
        aet = "n/a" if row["aet_s"] is None and row["success"] else aet
        aet = "baseline" if m == "centralized" else aet
        cells = [
            m,
            f"{row['success']}/{n}",
            f"{row['deadlock']}/{n}",
            f"{row['collision']}/{n}",
            *((f"{row.get('solver_failure', 0)}/{n}",) if failures else ()),
            aet,
        ]
        if with_paper:
            p = PAPER_TABLE.get(m)
            cells.append(
                f"{p['success']}/{p['deadlock']}/{p['collision']} {p['aet_s']:+.3f}" if p else ""
            )
        t.add_row(*cells)
    if "centralized" not in tab:
        t.caption = "AET needs centralized among --methods"
    console.print(t)


def _atomic_write(path: Path, text: str) -> None:
    from ipgsim.storage import run_folder

    run_folder.write_text(path, text)


# The runs log of a bench (<json>.runs.jsonl): the first line is {"bench_settings": {...}},
# every further line one finished run (CaseResult.to_dict()), appended and fsynced as it
# finishes. A kill can cut the last line short; that line is dropped on --resume.


def _planner_settings(planner) -> dict[str, object]:
    """Every planner and solver setting of a bench, flat (``planner.solver.max_iter``) and as
    it reads back from JSON, so that a resume under other settings, an option or a changed
    default alike, is refused naming each field. ``row_solves`` is left to the resolved mode
    recorded beside it (on CPU, ``auto`` and ``map`` logs of the narrow way resume each other)."""
    import dataclasses

    flat: dict[str, object] = {}

    def walk(prefix: str, obj) -> None:
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                walk(f"{prefix}{f.name}.", v)
            elif f.name != "row_solves":
                flat[prefix + f.name] = v

    walk("planner.", planner)
    return json.loads(json.dumps(flat, default=str))


CASES_DIFFER = "other cases (an edited scenario file, or other --agents or --jitter)"


def _case_digest(case_list) -> str:
    import hashlib

    from ipgsim.core.perception import PerceptionConfig

    def key(sc) -> tuple:
        k = (sc.name, sc.agents, sc.world, sc.ts, sc.horizon)
        # a scenario file's perception too; left out where it is the default, so that the
        # logs written before it was in the key (the narrow way's) still resume
        return k if sc.perception == PerceptionConfig() else (*k, sc.perception)

    text = repr([key(sc) for sc in case_list])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _bench_log(runs_path: Path, settings: dict, resume: bool) -> dict:
    """Start the runs log of a bench, or (``resume``) read the finished runs of an interrupted
    one recorded with the same ``settings``."""
    from ipgsim import __version__
    from ipgsim.analysis import experiments
    from ipgsim.storage import run_folder

    settings = {**settings, "ipgsim": __version__}
    header = json.dumps({"bench_settings": settings})
    if runs_path.is_dir():
        raise UsageError(f"{runs_path} (the runs log of --json) is a folder")
    if not runs_path.exists():
        if resume:  # nothing to continue: a mistyped --json would otherwise pass unnoticed
            _print_error(f"note: --resume: there is no runs log {runs_path}; starting afresh")
        run_folder.write_text(runs_path, header + "\n")
        return {}
    if not resume:
        raise UsageError(
            f"{runs_path} exists (an interrupted bench); pass --resume to continue it or delete it"
        )
    text = runs_path.read_bytes().decode("utf-8", errors="replace")
    lines = text.split("\n")
    records, kept, cut = [], [], False
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
            rec = d if n == 1 else experiments.CaseResult.from_dict(d)
        except (ValueError, KeyError, TypeError):
            if all(not rest.strip() for rest in lines[n:]):  # the last line, cut short
                cut = True
                break
            raise UsageError(
                f"{runs_path}: line {n} is not a bench record; delete the file to start over"
            ) from None
        records.append(rec)
        kept.append(line)
    old = records[0].get("bench_settings") if records and isinstance(records[0], dict) else None
    if old is None:
        raise UsageError(
            f"{runs_path} is not a bench runs log (its first line is not the settings line); "
            "delete it to start over"
        )
    old = {"row_solves": "vmap", **old}  # logs from before the option were vmapped
    logged = any(k.startswith("planner.") for k in old)  # earlier logs lack the planner's
    diff = [
        CASES_DIFFER if k == "case_digest" else f"{k} {_show(old.get(k))}, not {_show(v)}"
        for k, v in settings.items()
        if k != "policy" and old.get(k) != v and (logged or not k.startswith("planner."))
    ]
    if not logged and any(k.startswith("planner.") for k in settings):
        diff.append("no planner settings (an earlier ipgsim, whose defaults have changed since)")
    if diff:
        raise UsageError(
            f"--resume: {runs_path} was recorded with other settings ({'; '.join(diff)}); "
            "rerun with those settings or delete the file"
        )
    if cut:  # appends must start on a fresh line
        run_folder.write_text(runs_path, "\n".join(kept) + "\n")
        _print_error(f"note: dropped a partly written last line of {runs_path}")
    done = {(r.case, r.method): r for r in records[1:]}
    mine = experiments.policy_identity(settings.get("policy"))
    theirs = experiments.policy_identity(old.get("policy"))
    if mine is not None and mine != theirs:  # the baselines' runs stand; the policy's do not
        labels = {mine["label"], *([theirs["label"]] if theirs else [])}
        stale = [key for key in done if key[1] in labels]
        for key in stale:
            del done[key]
        # the log goes on as this policy's: its header names it, the stale runs leave it
        lines = [header] + [
            line for line, r in zip(kept[1:], records[1:], strict=True) if r.method not in labels
        ]
        run_folder.write_text(runs_path, "\n".join(lines) + "\n")
        if stale:
            what = (
                "its source files changed"
                if theirs and {**theirs, "source_sha256": None} == {**mine, "source_sha256": None}
                else "another policy"
            )
            _print_error(
                f"note: --resume: {runs_path} recorded {_runs(len(stale))} of "
                f"{theirs['label'] if theirs else mine['label']} with {what}; they run again, "
                f"the other {_runs(len(done))} are kept"
            )
    return done


def _runs(n: int) -> str:
    return f"{n} run{'s' * (n != 1)}"


def _show(v) -> str:
    if isinstance(v, list):
        return ",".join(map(str, v))
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _append_run(runs_path: Path, r) -> None:
    """Append one finished run to the runs log, durably (flushed and fsynced)."""
    with open(runs_path, "a") as f:
        f.write(json.dumps(r.to_dict()) + "\n")
        f.flush()
        os.fsync(f.fileno())
    _ON_ABORT["hint"] = _runs_kept(runs_path)


def _runs_kept(runs_path: Path) -> str:
    return f"finished runs are kept in {runs_path}; the same command with --resume continues"


@app.command()
def generate(
    scenario: Annotated[str, typer.Argument(help=FAMILY_HELP)],
    out: Annotated[Path, typer.Option(help="Dataset folder (shards + manifest.json).")],
    count: Annotated[int, typer.Option(help="Cases to draw.")] = 16,
    seed: Annotated[
        int, typer.Option(help="Seed; case k draws from child k of SeedSequence(seed).")
    ] = 0,
    methods: Annotated[
        str | None,
        typer.Option(help=METHODS_HELP + " Default: ipg, or none beside --policy."),
    ] = None,
    batch: Annotated[int, typer.Option(help="Cases per shard (and per task).")] = 16,
    jobs: Annotated[
        int | None, typer.Option(help="Worker processes (--dask local: workers; default 1 / CPUs).")
    ] = None,
    dask: Annotated[
        str | None,
        typer.Option(help="'local' (a LocalCluster) or a scheduler address tcp://host:port."),
    ] = None,
    dask_timeout: Annotated[
        float, typer.Option(help="Seconds to wait for the --dask scheduler to answer.")
    ] = 10.0,
    resume: Annotated[bool, typer.Option(help="Complete an interrupted dataset in --out.")] = False,
    force: Annotated[bool, typer.Option(help="Replace a dataset already in --out.")] = False,
    agents: AgentsOption = None,
    jitter: JitterOption = None,
    time_limit: Annotated[
        float | None, typer.Option(help="Run and judge each case this long (s).")
    ] = None,
    engine: Annotated[
        str, typer.Option(help="loop, lockstep (batched episodes) or auto (lockstep on GPU).")
    ] = "auto",
    row_solves: RowSolvesOption = "auto",
    obstacle_agents: ObstacleAgentsOption = "0",
    neighbors: NeighborsOption = "4",
    policy: PolicyOption = None,
    policy_agent: PolicyAgentOption = 0,
    policy_others: PolicyOthersOption = "ipg",
    policy_label: Annotated[
        str, typer.Option(help="Your policy's method name in the dataset.")
    ] = "policy",
) -> None:
    """Run sampled cases x methods into a sharded Parquet dataset (see ipgsim.storage.dataset).

    With --policy, your policy also drives one agent of every case (the others plan with
    --policy-others), as the method --policy-label: its episodes are shards of their own."""
    _setup()
    from ipgsim.analysis import experiments
    from ipgsim.sim.loop import SimConfig
    from ipgsim.storage import dataset

    sim = SimConfig(record_plans=False, planner=_planner(row_solves, obstacle_agents, neighbors))
    _check_policy_options(policy, policy_agent, policy_others, policy_label)
    if methods is None:
        methods = "" if policy is not None else "ipg"
    _check_writable(out, "--out")
    try:
        policy_run = (
            None
            if policy is None
            else _policy_run(policy, policy_agent, policy_others, policy_label)
        )
        spec = dataset.spec_from_options(
            scenario,
            count,
            seed,
            methods,
            batch,
            agents,
            jitter,
            time_limit,
            engine,
            sim,
            policy_run,
        )
        old = dataset.check_out(spec, out, resume, force)
        if old is None and resume:
            # a mistyped --out would otherwise start a new dataset without a word
            _print_error(f"note: --resume: {out} holds no dataset yet; starting one there")
        for label in (old or {}).get("stale_methods") or ():
            what = {
                "edited": f"the source of policy {label!r} changed since {out} was started",
                "added": f"{out} had no policy yet",
                "another": f"{out} was started with another policy",
            }[old.get("stale_why", "edited")]
            _print_error(
                f"note: --resume: {what}; its shards are computed again, the other methods' "
                "are kept"
            )
        _note_ipg_only(sim.planner, spec.methods)
        kept = f"finished shards are kept in {out}; the same command with --resume completes it"
        _ON_ABORT["hint"] = "no shard was finished yet"
        before = {"episodes": 0}  # kept from an earlier run (--resume)

        def started(total: int, done: int) -> None:
            prog.update(task, total=total, completed=done)
            before["episodes"] = done
            if done:
                _ON_ABORT["hint"] = kept

        def damaged(names: list[str]) -> None:
            more = f" (and {len(names) - 1} more)" if len(names) > 1 else ""
            _print_error(
                f"note: --resume: shard {names[0]}{more} is missing or does not match its "
                "sha256; computed again"
            )

        def finished(entry: dict, done: int, total: int) -> None:
            prog.update(task, completed=done)
            _ON_ABORT["hint"] = kept

        where = "starting a local Dask cluster" if dask == "local" else f"connecting to {dask}"
        # a scheduler nobody answers at is refused only after --dask-timeout
        if jobs is not None and (not dask or dask == "local"):
            from ipgsim.runtime.executors import check_jobs

            try:
                check_jobs(jobs)
            except ValueError as e:
                raise UsageError(str(e)) from None
            jobs = min(jobs, len(spec.shards()))  # no idle worker processes
        with err.status(f"{where}...") if dask else contextlib.nullcontext():
            ex = dataset.open_executor(jobs, dask, dask_timeout)
        with ex, _progress() as prog:
            task = prog.add_task(f"{scenario} ({ex.label})", total=None)
            manifest = dataset.generate(
                spec,
                out,
                ex,
                resume=resume,
                force=force,
                on_start=started,
                on_shard=finished,
                on_damaged=damaged,
            )
    except dataset.DatasetError as e:
        raise UsageError(str(e)) from None
    except experiments.PolicyError as e:  # the user's code, not ipgsim's: one line, exit 1
        _policy_failed(e)
    n = sum(e["episodes"]["rows"] for e in manifest["shards"])
    k = len(manifest["shards"])
    held = f"{n} episode{'s' * (n != 1)} in {k} shard{'s' * (k != 1)}"
    old = before["episodes"]
    if not old:
        line = f"{held} written to {out}/ ({manifest['wall_s']:.1f} s)"
    elif old == n:
        line = f"{out}/ already holds all {held}; nothing to compute"
    else:
        line = (
            f"{held} in {out}/: {n - old} computed now, {old} kept from before "
            f"({manifest['wall_s']:.1f} s)"
        )
    console.print(line, highlight=False)


@app.command()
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
    _check_out(out, force or _an_earlier_demo(out), given=given)
    _setup()
    from ipgsim import scenarios
    from ipgsim.sim.loop import run

    sc = scenarios.load_scenario("narrow_way")
    with console.status("simulating narrow_way with IPG agents (first run compiles)..."):
        ep = run(sc)
    ep.info.update(method="ipg", seed=None, command="demo")
    with _staged(out, RUN_FILES) as stage:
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

SWEEP_PARAMS = ("Q", "D", "s")
# each parameter's own scale: the paper's D = 40, Q as a factor, s in metres (0.8-2.3 sampled)
SWEEP_DEFAULTS = {"D": "10,40,160", "Q": "0.1,1,10", "s": "0.8,1.6,2.4"}


def _load_for_cli(name: str, method: str | None, time_limit: float | None):
    """Scenario ``name`` (built-in or YAML), driven by ``method`` if given, with
    ``time_limit`` if given. Bad options are a one-line :class:`UsageError`; an invalid
    scenario is a :class:`~ipgsim.scenarios.ScenarioError` listing every problem (main()
    prints it as ``ipgsim validate`` does)."""
    import dataclasses
    import math

    from ipgsim import scenarios

    if method is not None and method not in scenarios.PLANNER_NAMES:
        raise UsageError(f"unknown method {method!r}; valid: {', '.join(scenarios.PLANNER_NAMES)}")
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise UsageError(f"--time-limit must be a positive number of seconds, not {time_limit}")
    sc = scenarios.load_scenario(name)
    for note in scenarios.scenario_notes(sc):  # valid, so it runs, but likely not meant
        _print_error(f"note: {name}: {note}")
    if method is not None:
        sc = sc.with_method(method)
    if time_limit is not None:
        if time_limit < sc.ts:
            raise UsageError(f"--time-limit {time_limit:g} is shorter than one step ({sc.ts:g} s)")
        sc = dataclasses.replace(sc, time_limit=time_limit)
    return sc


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
        with _progress() as prog:
            task = prog.add_task("animation", total=len(ep.states))
            viz.animate(ep, paths, progress=lambda done, total: prog.update(task, completed=done))
        files["animation"] = paths[0]
        if mp4:
            files["video"] = paths[1]
    return files


def _print_files(out: Path, files: dict[str, Path]) -> None:
    names = ", ".join(p.name for p in files.values())
    console.print(f"files in {out}/: {names}", highlight=False, soft_wrap=True)


@app.command("run")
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
    _setup()
    from ipgsim.sim.loop import SimConfig, run
    from ipgsim.storage import run_folder

    if seed is not None:
        _check_seed(seed)
    planner = _planner(row_solves, obstacle_agents, neighbors)
    sc = _load_for_cli(scenario, method, time_limit)
    _note_ipg_only(planner, sc.planners)
    label = method or run_folder.method_label(sc)
    given = out is not None
    out = out or Path("ipgsim-run") / f"{sc.name}-{label}"
    _check_out(out, force, given=given)
    with console.status(f"simulating {sc.name} ({label}; the first run compiles)..."):
        ep = run(sc, SimConfig(planner=planner))
    ep.info.update(method=label, seed=seed, planner=_planner_options(planner))
    with _staged(out, RUN_FILES) as stage:
        files = _write_outputs(ep, stage, label, seed, animation)
    o = ep.outcome()
    console.print(
        f"[bold]{sc.name}[/] ({label}): {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps, wall {ep.wall_s:.1f} s)"
    )
    _print_files(out, files)


def _check_seed(seed: int) -> None:
    """A seed the files can record: SeedSequence takes >= 0, the seed columns are int64
    (``generate`` checks the same in :meth:`ipgsim.storage.dataset.DatasetSpec.validate`)."""
    from ipgsim.storage import run_folder

    if not 0 <= seed <= run_folder.MAX_SEED:
        raise UsageError(f"--seed must be a whole number in 0..{run_folder.MAX_SEED}, not {seed}")


def _value_folder(param: str, v: float) -> str:
    """The run folder of one swept value: ``D=40``, ``D=0.1``; the shortest text that reads
    back as the same number, so that two different values never share a folder."""
    text = repr(float(v))
    return f"{param}={text[:-2] if text.endswith('.0') else text}"


def _comma_numbers(text: str, option: str) -> list[float]:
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


def _parse_values(text: str) -> list[float]:
    vals: list[float] = []
    for v in _comma_numbers(text, "--values"):
        if v in vals:  # one run folder per value: the second would overwrite the first
            raise UsageError(f"--values lists {v:.10g} twice")
        vals.append(v)
    if not 1 <= len(vals) <= 10:
        raise UsageError("--values takes 1 to 10 numbers")
    return vals


@app.command()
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
    import dataclasses

    if param not in SWEEP_PARAMS:
        raise UsageError(f"--param must be one of {', '.join(SWEEP_PARAMS)}, not {param!r}")
    # an empty --values (an unset shell variable) is refused, not taken for the defaults
    vals = _parse_values(SWEEP_DEFAULTS[param] if values is None else values)
    _setup()
    from ipgsim import viz
    from ipgsim.sim.loop import SimConfig, run
    from ipgsim.storage import run_folder

    planner = _planner(row_solves, obstacle_agents, neighbors)
    sc = _load_for_cli(scenario, method, time_limit)
    _note_ipg_only(planner, sc.planners)
    if not 0 <= agent < sc.n_agents:
        raise UsageError(f"--agent must be in 0..{sc.n_agents - 1}, not {agent}")
    label = method or run_folder.method_label(sc)
    given = out is not None
    out = out or Path("ipgsim-sweep") / f"{sc.name}-{param}"
    _check_out(out, force, given=given)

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
    with _progress() as prog:
        task = prog.add_task("sweep", total=len(vals))
        for v in vals:
            prog.update(task, description=f"{param} = {v:g}")
            ep = run(with_value(v), SimConfig(planner=planner))
            ep.info.update(
                method=label,
                seed=None,
                planner=_planner_options(planner),
                sweep={"param": param, "value": v},
            )
            episodes.append(ep)
            prog.advance(task)
    rows = []
    with _staged(out, SWEEP_FILES) as stage:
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


PLOT_PANELS = (".png", ".pdf", ".svg")
PLOT_ANIMATIONS = (".gif", ".mp4")


def _parse_times(text: str, end: float) -> list[float]:
    """``--times``: seconds, comma separated, each within the run (0 to ``end``)."""
    out = _comma_numbers(text, "--times")
    for t in out:
        if t > end + 1e-9:
            raise UsageError(f"--times: {t:g} s is after the run's end ({end:g} s)")
    return out


@app.command()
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
    _setup()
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
    _check_names(out, "--out")
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder; name a file")
    if out.exists() and not force:
        what = "--out" if given else "the default output"
        raise UsageError(f"{what} {out} exists; pass --force to overwrite it")
    _check_writable(out, "--out")
    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    try:  # written atomically (viz), into folders made for it
        if suffix in PLOT_ANIMATIONS:
            with _progress() as prog:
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


@app.command("scenarios")
def list_scenarios() -> None:
    """List the built-in scenarios."""
    from ipgsim import scenarios

    for name in scenarios.builtin_names():
        sc = scenarios.load_scenario(name)
        console.print(
            f"[bold]{name}[/]: {sc.description or ''} ({sc.n_agents} agents)", soft_wrap=True
        )


def _mb(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"  # the unit of IPGSIM_CACHE_MAX_MB


@app.command()
def cache(
    clear: Annotated[
        bool, typer.Option(help="Remove every compiled function and stored trace from it.")
    ] = False,
) -> None:
    """Show (or clear) the compilation cache: where it is and how much it holds.

    The cache (IPGSIM_CACHE, default ~/.cache/ipgsim/jax) keeps its compiled functions under
    IPGSIM_CACHE_MAX_MB (default 2048 MiB), removing the least recently used first; stored
    traces are not bounded, and a new ipgsim or JAX version writes new ones. Clearing is safe
    at any time: the next run compiles again (tens of seconds for a first narrow-way run on
    two cores)."""
    from ipgsim.runtime import compile_cache

    folder = compile_cache.default_cache()
    if not folder:
        console.print("the compilation cache is switched off (IPGSIM_CACHE is empty)")
        return
    path = Path(folder)  # as the workers use it (JAX does not expand "~" either)
    if path.exists() and not path.is_dir():
        raise UsageError(f"the compilation cache {path} is not a folder")
    if clear:
        try:
            gone = compile_cache.clear_cache(path)
        except OSError as e:
            raise UsageError(f"cannot clear the compilation cache {path}: {e.strerror}") from None
        console.print(
            f"removed {gone.compiled_entries} compiled functions and {gone.traced_entries} "
            f"stored traces ({_mb(gone.compiled_bytes + gone.traced_bytes)}) from {path}",
            soft_wrap=True,
            highlight=False,
        )
        return
    try:
        use = compile_cache.cache_usage(path)
    except OSError as e:
        raise UsageError(f"cannot read the compilation cache {path}: {e.strerror}") from None
    where = "IPGSIM_CACHE" if "IPGSIM_CACHE" in os.environ else "the default; IPGSIM_CACHE moves it"
    console.print(f"compilation cache: {path} ({where})", soft_wrap=True, highlight=False)
    console.print(
        f"  compiled functions: {use.compiled_entries} ({_mb(use.compiled_bytes)}; at most "
        f"{compile_cache.cache_max_bytes() // 2**20} MiB, IPGSIM_CACHE_MAX_MB)\n"
        f"  stored traces:      {use.traced_entries} ({_mb(use.traced_bytes)})\n"
        f"  total:              {_mb(use.compiled_bytes + use.traced_bytes)}"
        + ("" if path.exists() else " (not created yet)"),
        soft_wrap=True,
        highlight=False,
    )


# ---------------------------------------------------------------------------------------------
# schema / validate: the scenario file format


def _holds(path: Path, text: str) -> bool:
    """``path`` is a readable file that holds exactly ``text`` (rewriting it changes nothing)."""
    try:
        return path.is_file() and path.read_bytes() == text.encode("utf-8")
    except OSError:
        return False


def schema_text() -> str:
    """The JSON Schema of the scenario file format, as ``ipgsim schema`` prints it (and as
    docs/scenario.schema.json holds it)."""
    from ipgsim import scenarios

    return json.dumps(scenarios.json_schema(), indent=2, allow_nan=False) + "\n"


@app.command()
def schema(
    out: Annotated[
        Path | None, typer.Option(help="Write the schema to this file instead of stdout.")
    ] = None,
    force: Annotated[
        bool, typer.Option(help="Overwrite an existing --out file that holds something else.")
    ] = False,
) -> None:
    """Print the JSON Schema of the scenario file format.

    It gives keys, types, shapes and bounds; what a schema cannot express (placements, no
    NaN, ordered bounds, convex polygons) is checked by `ipgsim validate`."""
    text = schema_text()
    if out is None:
        sys.stdout.write(text)
        return
    from ipgsim.storage import run_folder

    _check_names(out, "--out")
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder")
    if out.exists() and not force and not _holds(out, text):
        # like every other output: a mistyped --out must not replace a scenario file
        raise UsageError(f"--out {out} exists; pass --force to overwrite it")
    _check_writable(out, "--out")
    run_folder.write_text(out, text)
    err.print(f"schema written to {out}", highlight=False, soft_wrap=True)


@app.command()
def validate(
    files: Annotated[list[str], typer.Argument(help="Scenario files (YAML) or built-in names.")],
) -> None:
    """Check scenario files without running them.

    Prints one line per problem on stdout, `FILE: FIELD.PATH: what is wrong` (or `FILE:
    valid, N agents`, then `FILE: note: ...` for what is valid but likely not meant: goals
    where two bodies overlap, a start at its goal); exit code 0 when every file is valid, 2
    otherwise (with a one-line summary on stderr)."""
    from ipgsim import scenarios

    bad, total = [], 0
    for name in files:
        try:
            sc, problems = scenarios.validate_file(name)
        except scenarios.ScenarioError as e:  # missing, unreadable, not YAML
            print(e.summary, flush=True)
            bad.append(name)
            total += 1
            continue
        if sc is not None:
            print(f"{name}: valid, {sc.n_agents} agent{'s' if sc.n_agents != 1 else ''}")
            for note in scenarios.scenario_notes(sc):
                print(f"{name}: note: {note}")
            continue
        for p in problems:
            print(f"{name}: {p}")
        sys.stdout.flush()
        bad.append(name)
        total += len(problems)
    if bad:
        if len(files) == 1:
            what = f"{bad[0] if bad[0].strip() else repr(bad[0])}: not a valid scenario"
        else:
            what = f"{len(bad)} of {len(files)} scenarios not valid"
        raise UsageError(f"{what} ({total} problem{'s' if total != 1 else ''})")


def _is_click_error(e: BaseException) -> bool:
    """Whether ``e`` is a click ``ClickException`` (a usage error): by class name, since
    newer typer releases (0.29 here) raise those of their own copy of click."""
    return any(c.__name__ == "ClickException" for c in type(e).__mro__) and hasattr(
        e, "format_message"
    )


def _print_error(text: str) -> None:
    err.print(text, highlight=False, markup=False, soft_wrap=True)


def _scenario_error_line(e) -> str:
    """One line for an invalid scenario (:meth:`ScenarioError.one_line`)."""
    return f"error: {e.one_line()}"


class _Terminated(BaseException):
    """SIGTERM (a ``kill``, a batch system's time limit), raised in the main thread so that
    output staging cleans up as on Ctrl-C. A BaseException: no ``except Exception`` eats it."""


def _discarding(frame) -> bool:
    """Whether ``frame`` runs where Python discards exceptions ("Exception ignored in ..."):
    a garbage-collector callback (JAX registers one) or a finaliser."""
    codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        if frame.f_code in codes or frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


_DEFERRED = {"count": 0}  # signals put off in a row (see _on_signal)
_MAX_DEFERRED = 50  # 50 x 20 ms: then raise anyway, so a finaliser that hangs can be stopped


def _on_signal(signum, frame) -> None:
    """Ctrl-C (SIGINT) and SIGTERM: raise in the main thread, unless that exception would be
    discarded (the run would go on, and even exit 0); then the signal comes again shortly,
    for at most a second."""
    if _discarding(frame) and _DEFERRED["count"] < _MAX_DEFERRED:
        _DEFERRED["count"] += 1
        timer = threading.Timer(0.02, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    _DEFERRED["count"] = 0
    raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated


def _install_signal_handlers() -> dict:
    """:func:`_on_signal` for SIGINT and SIGTERM, where they have their default handling: a
    signal the caller ignores (a shell's background job ignores SIGINT, ``trap '' INT``)
    stays ignored. Returns the handlers it replaced, for :func:`_restore_signal_handlers`."""
    replaced = {}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        replaced[signal.SIGINT] = signal.signal(signal.SIGINT, _on_signal)
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        replaced[signal.SIGTERM] = signal.signal(signal.SIGTERM, _on_signal)
    return replaced


def _restore_signal_handlers(replaced: dict) -> None:
    """Once the command is done: a signal arriving in the interpreter's exit (its atexit
    callbacks) then acts as it would without ipgsim (SIGTERM ends the process with 143),
    instead of raising there, where Python prints "Exception ignored ..." with a traceback
    and exits 0."""
    for signum, handler in replaced.items():
        if signal.getsignal(signum) is _on_signal:
            signal.signal(signum, handler)


def _exit_now(code: int) -> NoReturn:
    """Exit with ``code`` at once after a signal, skipping the interpreter's teardown: the
    outputs are cleaned up by then, and a teardown with XLA's threads mid-compile crashed
    (SIGSEGV, exit 139) in 3 of 5 runs killed during their first compile."""
    if "multiprocessing" in sys.modules:
        # what multiprocessing's own exit hook does: release a pool's semaphores and stop
        # its resource tracker (else it warns of "leaked semaphore objects" after our line)
        from multiprocessing import util

        with contextlib.suppress(Exception):
            util._exit_function()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    logging.shutdown()
    os._exit(code)


PATH_OPTIONS = ("--out", "--json", "--report")
FILE_OPTIONS = {"bench": ("--json",), "schema": ("--out",), "plot": ("--out",)}  # others: folders


def _check_raw_paths(argv: list[str]) -> None:
    """What a path option's parsed ``Path`` no longer shows: an empty value (``Path("")`` is
    the current folder) and, for an option that names a file, a trailing ``/`` (a folder was
    meant, and a file of that name would be written)."""
    command = next((a for a in argv if not a.startswith("-")), "")
    for k, arg in enumerate(argv):
        name, eq, value = arg.partition("=")
        if name not in PATH_OPTIONS:
            continue
        if not eq:
            if k + 1 >= len(argv):
                continue  # click says the value is missing
            value = argv[k + 1]
        if not value.strip():
            raise UsageError(f"{name} needs a path, not an empty value")
        if name in FILE_OPTIONS.get(command, ()) and value.endswith(("/", os.sep)):
            raise UsageError(f"{name} {value}: names a file, but ends with '/' as a folder does")


def main() -> None:
    debug = "--debug" in sys.argv
    if debug:
        sys.argv.remove("--debug")
    replaced = _install_signal_handlers()
    try:
        _main(debug)
    finally:
        _restore_signal_handlers(replaced)


def _main(debug: bool) -> None:
    _ON_ABORT.update(hint=None, out=None)  # nothing carried over from an earlier command
    try:
        _check_raw_paths(sys.argv[1:])
        # without standalone mode, typer *returns* the code of an Exit (Ctrl-C: 130)
        code = app(standalone_mode=False)
        if code == 130:
            raise KeyboardInterrupt
        if isinstance(code, int) and not isinstance(code, bool) and code != 0:
            sys.exit(code)
    except UsageError as e:
        _print_error(f"error: {e}")
        sys.exit(2)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        _print_error("aborted" + (f"; {_ON_ABORT['hint']}" if _ON_ABORT["hint"] else ""))
        _exit_now(130)
    except _Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _print_error("terminated" + (f"; {_ON_ABORT['hint']}" if _ON_ABORT["hint"] else ""))
        _exit_now(143)  # 128 + SIGTERM, as a shell reports a process killed by it
    except Exception as e:  # noqa: BLE001 - the CLI reports, --debug shows the traceback
        if isinstance(e, typer.Exit):
            sys.exit(e.exit_code)
        if isinstance(e, typer.Abort):
            _print_error("aborted" + (f"; {_ON_ABORT['hint']}" if _ON_ABORT["hint"] else ""))
            sys.exit(130)
        if _is_click_error(e) and not e.format_message():
            sys.exit(0)  # a bare "ipgsim": the help, already printed, is the answer
        if _is_click_error(e):  # an unknown option or command, a value of the wrong type
            ctx = getattr(e, "ctx", None)
            path = getattr(ctx, "command_path", "") or "ipgsim"
            _print_error(f"error: {e.format_message()} (see '{path} --help')")
            sys.exit(e.exit_code if isinstance(e.exit_code, int) and e.exit_code else 2)
        from ipgsim.runtime.executors import WorkerDied
        from ipgsim.scenarios.model import ScenarioError

        if isinstance(e, ScenarioError):
            _print_error(_scenario_error_line(e))
            sys.exit(2)
        if isinstance(e, WorkerDied):  # the system's or a task's doing, reported as such
            _print_error(f"error: {e}" + (f"; {_ON_ABORT['hint']}" if _ON_ABORT["hint"] else ""))
            sys.exit(1)
        if debug:
            raise
        if isinstance(e, OSError) and e.strerror:  # the environment, not a bug: no "internal"
            where = f": {e.filename}" if e.filename else ""
            if not e.filename and e.errno in _FULL and _ON_ABORT.get("out"):
                where = f" (writing {_ON_ABORT['out']})"  # a write to an open file names none
            _print_error(f"error: {e.strerror}{where}")
            sys.exit(1)
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        _print_error(
            f"internal error: {e.__class__.__name__}"
            + (f": {first}" if first else "")
            + " (rerun with --debug for the traceback)"
        )
        sys.exit(1)
