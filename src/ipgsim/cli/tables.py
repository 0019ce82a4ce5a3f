"""``ipgsim bench`` (Table I over cases and methods: :mod:`ipgsim.storage.bench`) and
``ipgsim report`` (its Markdown report: :mod:`ipgsim.report`)."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ipgsim.cli import common
from ipgsim.cli.common import (
    FAMILY_HELP,
    METHODS_HELP,
    ON_ABORT,
    PAPER_TABLE,
    REPORT_FILES,
    AgentsOption,
    JitterOption,
    PolicyAgentOption,
    PolicyOption,
    PolicyOthersOption,
    RowSolvesOption,
    UsageError,
    check_names,
    check_out,
    check_writable,
    console,
    policy_failed,
    print_error,
    staged,
    usage_errors,
)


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
    common.setup()
    from ipgsim.analysis.experiments import PolicyError
    from ipgsim.storage import bench as lib

    spec = lib.BenchSpec(
        scenario, cases, trials, seed, methods, time_limit, agents, jitter, terminal, max_time,
        json_out, resume, jobs, row_solves, policy, policy_agent, policy_others, policy_label,
    )  # fmt: skip

    def check_outputs() -> None:  # where the bench checks them, so the first error is the same
        if json_out is not None:
            check_names(json_out, "--json")
            if json_out.is_dir():
                raise UsageError(f"--json {json_out} is a folder")
            if json_out.exists() and not force:
                raise UsageError(f"--json {json_out} exists; pass --force to overwrite it")
            check_writable(json_out, "--json")
        if report is not None:
            check_out(report, force, "--report")

    with usage_errors():
        plan = lib.plan_bench(spec, print_error, check_outputs)
    try:
        with usage_errors():
            result = lib.run_bench(
                plan, print_error, _tracked, _on_log, with_payload=bool(json_out or report)
            )
    except PolicyError as e:  # the user's code, not ipgsim's: one line, exit 1
        policy_failed(e)
    print_table(result.table, plan.time_limit, plan.cases == "paper", plan.title)
    if report:
        write_report(result.payload, report, plan.cases == "paper")
    if json_out:
        lib.write_bench_json(plan, result.payload)
        console.print(f"results written to {json_out}")


def _on_log(runs_path: Path, finished: int) -> None:
    """What main() says after Ctrl-C: whether the runs log keeps any run."""
    ON_ABORT["hint"] = (
        f"finished runs are kept in {runs_path}; the same command with --resume continues"
        if finished
        else "no run was finished yet"
    )


class _Tracker:
    def __init__(self, prog, task) -> None:
        self.prog, self.task = prog, task

    def describe(self, text: str) -> None:
        self.prog.update(self.task, description=text)

    def advance(self) -> None:
        self.prog.advance(self.task)


@contextlib.contextmanager
def _tracked(label: str, total: int, done: int):
    """A progress bar for :func:`ipgsim.storage.bench.run_bench`."""
    with common.progress() as prog:
        yield _Tracker(prog, prog.add_task(label, total=total, completed=done))


def write_report(payload: dict, out: Path, with_paper: bool) -> None:
    from ipgsim import report as rep

    with staged(out, REPORT_FILES) as stage:
        rep.write_report(payload, stage, PAPER_TABLE if with_paper else None)
    console.print(f"report written to {out / 'report.md'}")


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

    check_out(out, force)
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
    write_report(payload, out, payload.get("cases") == "paper")


def print_table(tab: dict, time_limit: float, with_paper: bool, what: str) -> None:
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
