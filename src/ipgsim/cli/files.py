"""``ipgsim scenarios``, ``cache``, ``schema`` and ``validate``: the built-ins, the
compilation cache, the scenario file format."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from ipgsim.cli.common import (
    UsageError,
    check_names,
    check_writable,
    console,
    err,
)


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

    check_names(out, "--out")
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder")
    if out.exists() and not force and not _holds(out, text):
        # like every other output: a mistyped --out must not replace a scenario file
        raise UsageError(f"--out {out} exists; pass --force to overwrite it")
    check_writable(out, "--out")
    run_folder.write_text(out, text)
    err.print(f"schema written to {out}", highlight=False, soft_wrap=True)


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
