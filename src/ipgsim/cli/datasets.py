"""``ipgsim generate``: sampled cases x methods into a sharded dataset
(:mod:`ipgsim.storage.dataset`)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import typer

from ipgsim.cli import common
from ipgsim.cli.common import (
    FAMILY_HELP,
    METHODS_HELP,
    ON_ABORT,
    AgentsOption,
    JitterOption,
    NeighborsOption,
    ObstacleAgentsOption,
    PolicyAgentOption,
    PolicyOption,
    PolicyOthersOption,
    RowSolvesOption,
    UsageError,
    check_policy_options,
    check_writable,
    console,
    err,
    load_policy,
    note_ipg_only,
    planner_config,
    policy_failed,
    print_error,
)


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
        int | None,
        typer.Option(help="Worker processes (default: the CPUs this process may use)."),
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
    common.setup()
    from ipgsim.analysis import experiments
    from ipgsim.sim.loop import SimConfig
    from ipgsim.storage import dataset

    sim = SimConfig(
        record_plans=False, planner=planner_config(row_solves, obstacle_agents, neighbors)
    )
    check_policy_options(policy, policy_agent, policy_others, policy_label)
    check_writable(out, "--out")
    try:
        policy_run = (
            None
            if policy is None
            else load_policy(policy, policy_agent, policy_others, policy_label)
        )
        plan = dataset.plan_generate(
            scenario, out, count, seed, methods, batch, jobs, dask, resume, force,
            agents, jitter, time_limit, engine, sim, policy_run,
        )  # fmt: skip
        for note in plan.notes:
            print_error(note)
        note_ipg_only(sim.planner, plan.spec.methods)
        kept = f"finished shards are kept in {out}; the same command with --resume completes it"
        ON_ABORT["hint"] = "no shard was finished yet"
        before = {"episodes": 0}  # kept from an earlier run (--resume)

        def started(total: int, done: int) -> None:
            prog.update(task, total=total, completed=done)
            before["episodes"] = done
            if done:
                ON_ABORT["hint"] = kept

        def damaged(names: list[str]) -> None:
            more = f" (and {len(names) - 1} more)" if len(names) > 1 else ""
            print_error(
                f"note: --resume: shard {names[0]}{more} is missing or does not match its "
                "sha256; computed again"
            )

        def finished(entry: dict, done: int, total: int) -> None:
            prog.update(task, completed=done)
            ON_ABORT["hint"] = kept

        where = "starting a local Dask cluster" if dask == "local" else f"connecting to {dask}"
        with err.status(f"{where}...") if dask else contextlib.nullcontext():
            ex = dataset.open_executor(plan.jobs, dask, dask_timeout)
        with ex, common.progress() as prog:
            task = prog.add_task(f"{scenario} ({ex.label})", total=None)
            manifest = dataset.generate(
                plan.spec, out, ex, resume=resume, force=force,
                on_start=started, on_shard=finished, on_damaged=damaged,
            )  # fmt: skip
    except dataset.DatasetError as e:
        raise UsageError(str(e)) from None
    except experiments.PolicyError as e:  # the user's code, not ipgsim's: one line, exit 1
        policy_failed(e)
    console.print(dataset.generated_line(manifest, out, before["episodes"]), highlight=False)
    print_tally(dataset.outcome_tally(out))


def print_tally(tally: list[dict]) -> None:
    """The outcomes of a dataset's episodes per method, as a table on stdout."""
    from rich.table import Table

    other = any(row["other"] for row in tally)
    table = Table("method", "episodes", "success", "deadlock", "collision", box=None)
    if other:
        table.add_column("other")
    table.add_column("mean completion (s)")
    for row in tally:
        mean = row["mean_completion_s"]
        cells = [row["method"], *(str(row[k]) for k in ("episodes", "success", "deadlock"))]
        cells += [str(row["collision"]), *([str(row["other"])] if other else [])]
        table.add_row(*cells, "-" if mean is None else f"{mean:.2f}")
    console.print(table, highlight=False)
