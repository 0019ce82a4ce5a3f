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
    common.setup()
    from ipgsim.analysis import experiments
    from ipgsim.sim.loop import SimConfig
    from ipgsim.storage import dataset

    sim = SimConfig(
        record_plans=False, planner=planner_config(row_solves, obstacle_agents, neighbors)
    )
    check_policy_options(policy, policy_agent, policy_others, policy_label)
    if methods is None:
        methods = "" if policy is not None else "ipg"
    check_writable(out, "--out")
    try:
        policy_run = (
            None
            if policy is None
            else load_policy(policy, policy_agent, policy_others, policy_label)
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
            print_error(f"note: --resume: {out} holds no dataset yet; starting one there")
        for label in (old or {}).get("stale_methods") or ():
            what = {
                "edited": f"the source of policy {label!r} changed since {out} was started",
                "added": f"{out} had no policy yet",
                "another": f"{out} was started with another policy",
            }[old.get("stale_why", "edited")]
            print_error(
                f"note: --resume: {what}; its shards are computed again, the other methods' "
                "are kept"
            )
        note_ipg_only(sim.planner, spec.methods)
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
        with ex, common.progress() as prog:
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
        policy_failed(e)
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
