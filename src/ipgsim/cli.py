"""Command-line interface (typer + rich). Thin: every command calls the library."""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Multi-agent navigation interactions with Imagined Potential Games.",
)
console = Console()
err = Console(stderr=True)

PAPER_TABLE = {
    "vanilla": {"success": 13, "deadlock": 2, "collision": 5, "aet_s": 2.054},
    "brake": {"success": 12, "deadlock": 8, "collision": 0, "aet_s": 2.308},
    "ipg": {"success": 20, "deadlock": 0, "collision": 0, "aet_s": 0.395},
}


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


def _setup() -> None:
    # A persistent compilation cache makes every run after the first start in seconds.
    cache = os.environ.get("IPGSIM_CACHE", str(Path.home() / ".cache" / "ipgsim" / "jax"))
    import jax

    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
    )


@app.command()
def bench(
    scenario: Annotated[str, typer.Argument(help="Scenario family (narrow_way).")] = "narrow_way",
    cases: Annotated[
        str, typer.Option(help="'paper' (the 20 published cases) or 'random'.")
    ] = "paper",
    trials: Annotated[int, typer.Option(help="Random cases to draw (--cases random).")] = 200,
    seed: Annotated[int, typer.Option(help="Seed of the random cases.")] = 0,
    methods: Annotated[
        str, typer.Option(help="Comma-separated methods.")
    ] = "centralized,ipg,vanilla,brake",
    time_limit: Annotated[float, typer.Option(help="Deadlock time limit (s).")] = 10.0,
    max_time: Annotated[
        float, typer.Option(help="Record runs this long (s), to report longer limits too.")
    ] = 15.0,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write results here.")] = None,
    resume: Annotated[
        bool, typer.Option(help="Reuse finished runs of an interrupted bench.")
    ] = False,
) -> None:
    """Run methods over narrow-way cases and print the paper's Table I."""
    _setup()
    from ipgsim import experiments, scenarios
    from ipgsim.sim import SimConfig

    if scenario != "narrow_way":
        raise UsageError(f"bench supports the narrow_way family, not {scenario!r}")
    ms = [m.strip() for m in methods.split(",") if m.strip()]
    bad = [m for m in ms if m not in scenarios.PLANNER_NAMES]
    if bad:
        raise UsageError(f"unknown method {bad[0]!r}; valid: {', '.join(scenarios.PLANNER_NAMES)}")
    if cases == "paper":
        case_list = scenarios.paper_cases()
    elif cases == "random":
        if trials < 1:
            raise UsageError("--trials must be at least 1")
        case_list = scenarios.random_narrow_way(trials, seed)
    else:
        raise UsageError(f"--cases must be 'paper' or 'random', not {cases!r}")
    if max_time < time_limit:
        max_time = time_limit
    limits = sorted({time_limit, max_time, *[t for t in (10.0, 12.5, 15.0) if t <= max_time]})
    config = SimConfig(max_time=max_time)
    runs_path = json_out.with_name(json_out.name + ".runs.jsonl") if json_out else None
    done: dict[tuple[str, str], experiments.CaseResult] = {}
    if runs_path and runs_path.exists():
        if not resume:
            raise UsageError(
                f"{runs_path} exists (an interrupted bench); pass --resume to "
                "continue it or delete it"
            )
        for line in runs_path.read_text().splitlines():
            if line.strip():
                r = experiments.CaseResult.from_dict(json.loads(line))
                done[(r.case, r.method)] = r
    results = []
    t0 = time.perf_counter()
    with _progress() as prog:
        task = prog.add_task("bench", total=len(case_list) * len(ms))
        for sc in case_list:
            for m in ms:
                r = done.get((sc.name, m))
                if r is None:
                    prog.update(task, description=f"{sc.name} {m}")
                    r = experiments.run_case(sc, m, config, limits)
                    if runs_path:
                        with open(runs_path, "a") as f:
                            f.write(json.dumps(r.to_dict()) + "\n")
                            f.flush()
                            os.fsync(f.fileno())
                results.append(r)
                prog.advance(task)
    wall = time.perf_counter() - t0
    tab = experiments.table(results, time_limit, ms)
    _print_table(tab, time_limit, cases == "paper")
    if json_out:
        payload = {
            "scenario": scenario,
            "cases": cases,
            "trials": len(case_list),
            "seed": seed if cases == "random" else None,
            "time_limit": time_limit,
            "max_time": max_time,
            "methods": tab,
            "by_time_limit": {f"{t:g}": experiments.table(results, t, ms) for t in limits},
            "runs": [r.to_dict() for r in results],
            "wall_s": wall,
        }
        _atomic_write(json_out, json.dumps(payload, indent=1))
        if runs_path and runs_path.exists():
            runs_path.unlink()
        console.print(f"results written to {json_out}")


def _print_table(tab: dict, time_limit: float, with_paper: bool) -> None:
    t = Table(title=f"Narrow way (time limit {time_limit:g} s)")
    for col in ("method", "success", "deadlock", "collision", "AET (s)"):
        t.add_column(col, justify="right" if col != "method" else "left")
    if with_paper:
        t.add_column("paper", justify="right", style="dim")
    for m, row in tab.items():
        n = row["trials"]
        aet = "-" if row["aet_s"] is None or m == "centralized" else f"{row['aet_s']:+.3f}"
        cells = [
            m,
            f"{row['success']}/{n}",
            f"{row['deadlock']}/{n}",
            f"{row['collision']}/{n}",
            aet,
        ]
        if with_paper:
            p = PAPER_TABLE.get(m)
            cells.append(
                f"{p['success']}/{p['deadlock']}/{p['collision']} {p['aet_s']:+.3f}" if p else ""
            )
        t.add_row(*cells)
    console.print(t)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("ipgsim-demo"),
) -> None:
    """Run the narrow-way interaction with IPG agents and report what happened."""
    _setup()
    from ipgsim import scenarios
    from ipgsim.sim import run

    sc = scenarios.load_scenario("narrow_way")
    with console.status("simulating narrow_way with IPG agents (first run compiles)..."):
        ep = run(sc)
    o = ep.outcome()
    console.print(
        f"[bold]{sc.name}[/]: {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps, wall {ep.wall_s:.1f} s)"
    )


@app.command("scenarios")
def list_scenarios() -> None:
    """List the built-in scenarios."""
    from ipgsim import scenarios

    for name in scenarios.builtin_names():
        sc = scenarios.load_scenario(name)
        console.print(f"[bold]{name}[/]: {sc.description or ''} ({sc.n_agents} agents)")


def main() -> None:
    debug = "--debug" in sys.argv
    if debug:
        sys.argv.remove("--debug")
    try:
        app(standalone_mode=False)
    except UsageError as e:
        err.print(f"error: {e}", highlight=False)
        sys.exit(2)
    except Exception as e:  # noqa: BLE001 - the CLI reports, --debug shows the traceback
        import click

        if isinstance(e, click.exceptions.Exit):
            sys.exit(e.exit_code)
        if isinstance(e, click.exceptions.Abort):
            err.print("aborted")
            sys.exit(130)
        if isinstance(e, click.ClickException):
            e.show()
            sys.exit(2)
        from ipgsim.scenarios import ScenarioError

        if isinstance(e, ScenarioError):
            err.print(f"error: {str(e).replace(chr(10), '; ')}", highlight=False)
            sys.exit(2)
        if debug:
            raise
        err.print(f"internal error: {e.__class__.__name__}: {e}", highlight=False)
        sys.exit(1)
