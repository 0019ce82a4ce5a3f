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
    """Run the narrow-way interaction with IPG agents; write a figure, an animation and the
    trajectory data into OUT."""
    t0 = time.perf_counter()
    _setup()
    from ipgsim import scenarios
    from ipgsim.sim import run

    sc = scenarios.load_scenario("narrow_way")
    with console.status("simulating narrow_way with IPG agents (first run compiles)..."):
        ep = run(sc)
    ep.info.update(method="ipg", seed=None)
    files = _write_outputs(ep, out, "ipg", None, animation=True, mp4=False)
    o = ep.outcome()
    console.print(
        f"[bold]{sc.name}[/]: {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps, simulation {ep.wall_s:.1f} s, total "
        f"{time.perf_counter() - t0:.1f} s)"
    )
    _print_files(out, files)


# ---------------------------------------------------------------------------------------------
# run / sweep: one scenario to a folder of figures, animations and data (see docs/VIZ.md)

SWEEP_PARAMS = ("Q", "D", "s")


def _load_for_cli(name: str, method: str | None, time_limit: float | None):
    """Scenario ``name`` (built-in or YAML), driven by ``method`` if given, with
    ``time_limit`` if given; every problem is a one-line :class:`UsageError`."""
    import dataclasses
    import math

    from ipgsim import scenarios

    if method is not None and method not in scenarios.PLANNER_NAMES:
        raise UsageError(f"unknown method {method!r}; valid: {', '.join(scenarios.PLANNER_NAMES)}")
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise UsageError(f"--time-limit must be a positive number of seconds, not {time_limit}")
    try:
        sc = scenarios.load_scenario(name)
    except scenarios.ScenarioError as e:
        raise UsageError(str(e).replace("\n", "; ")) from None
    if method is not None:
        sc = sc.with_method(method)
    if time_limit is not None:
        sc = dataclasses.replace(sc, time_limit=time_limit)
    return sc


def _write_outputs(
    ep, out: Path, method: str, seed: int | None, animation: bool, mp4: bool = True
) -> dict[str, Path]:
    """Data files, the snapshot figure and (optionally) the animation of one run."""
    from ipgsim import io, viz

    files = io.write_run(ep, out, method=method, seed=seed)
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
        typer.Option(help="Output folder (default ./ipgsim-run/<scenario>-<method>/)."),
    ] = None,
    animation: Annotated[
        bool, typer.Option("--animation/--no-animation", help="Write animation.gif and .mp4.")
    ] = True,
    time_limit: Annotated[
        float | None, typer.Option(help="Run this long (s); default the scenario's limit.")
    ] = None,
) -> None:
    """Simulate one scenario and write a figure, an animation, summary.json and the
    trajectory data into a folder."""
    _setup()
    from ipgsim import io
    from ipgsim.sim import run

    sc = _load_for_cli(scenario, method, time_limit)
    label = method or io.method_label(sc)
    out = out or Path("ipgsim-run") / f"{sc.name}-{label}"
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    with console.status(f"simulating {sc.name} ({label}; the first run compiles)..."):
        ep = run(sc)
    ep.info.update(method=label, seed=seed)
    files = _write_outputs(ep, out, label, seed, animation)
    o = ep.outcome()
    console.print(
        f"[bold]{sc.name}[/] ({label}): {o.status}"
        + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        + f" ({ep.n_steps} steps, wall {ep.wall_s:.1f} s)"
    )
    _print_files(out, files)


def _parse_values(text: str) -> list[float]:
    import math

    vals = []
    for part in text.split(","):
        part = part.strip()
        try:
            v = float(part)
        except ValueError:
            raise UsageError(f"--values must be comma-separated numbers, not {part!r}") from None
        if not math.isfinite(v) or v < 0:
            raise UsageError(f"--values must be finite and non-negative, not {part!r}")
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
    values: Annotated[str, typer.Option(help="Comma-separated values, e.g. 10,40,160.")] = (
        "10,40,160"
    ),
    agent: Annotated[int, typer.Option(help="The agent whose parameter varies.")] = 0,
    method: Annotated[
        str | None, typer.Option(help="Planner for every agent (default: the scenario's).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder (default ./ipgsim-sweep/<scenario>-<param>/)."),
    ] = None,
    time_limit: Annotated[
        float | None, typer.Option(help="Run this long (s); default the scenario's limit.")
    ] = None,
    data: Annotated[
        bool, typer.Option("--data/--no-data", help="Also write each run's data to a sub-folder.")
    ] = True,
) -> None:
    """Vary one parameter of one agent and overlay the resulting paths (the paper's
    parameter-effect figure): sweep.png, sweep.json and, per value, the run's data."""
    import dataclasses

    if param not in SWEEP_PARAMS:
        raise UsageError(f"--param must be one of {', '.join(SWEEP_PARAMS)}, not {param!r}")
    vals = _parse_values(values)
    _setup()
    from ipgsim import io, viz
    from ipgsim.sim import run

    sc = _load_for_cli(scenario, method, time_limit)
    if not 0 <= agent < sc.n_agents:
        raise UsageError(f"--agent must be in 0..{sc.n_agents - 1}, not {agent}")
    label = method or io.method_label(sc)
    out = out or Path("ipgsim-sweep") / f"{sc.name}-{param}"
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")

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
            ep = run(with_value(v))
            ep.info.update(method=label, seed=None, sweep={"param": param, "value": v})
            episodes.append(ep)
            prog.advance(task)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for v, ep in zip(vals, episodes, strict=True):
        s = io.summary(ep, method=label)
        rows.append({"value": v, "outcome": s["outcome"], "agents": s["agents"]})
        if data:
            io.write_run(ep, out / f"{param}={v:g}", method=label)
    io.write_json(
        out / "sweep.json",
        {"scenario": sc.name, "method": label, "param": param, "agent": agent, "runs": rows},
    )
    fig = viz.sweep_figure(episodes, vals, param, agent, path=out / "sweep.png")
    fig.clear()
    for v, ep in zip(vals, episodes, strict=True):
        o = ep.outcome()
        console.print(
            f"{param} = {v:g}: {o.status}"
            + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        )
    console.print(f"files in {out}/: sweep.png, sweep.json", highlight=False, soft_wrap=True)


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
