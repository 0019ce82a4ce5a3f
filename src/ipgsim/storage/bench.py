"""A bench: methods over narrow-way cases (or any family's), as the paper's Table I.

:func:`plan_bench` checks a :class:`BenchSpec` (one :class:`BenchError` line per bad setting,
the messages ``ipgsim bench`` prints) and resolves its defaults into a :class:`BenchPlan`;
:func:`run_bench` runs it, appending every finished run to the runs log next to the JSON
(``<json>.runs.jsonl``: the first line ``{"bench_settings": {...}}``, then one
:meth:`~ipgsim.analysis.experiments.CaseResult.to_dict` per line, fsynced as it finishes),
from which a resumed bench with the same settings continues; :func:`write_bench_json` writes
the result and removes the log. :func:`bench` does all three.

The result is :func:`ipgsim.analysis.experiments.bench_payload`'s, the same as
:func:`~ipgsim.analysis.experiments.evaluate_policy` returns. This module is in the storage
layer, above analysis: it draws random cases as datasets do
(:func:`ipgsim.storage.dataset.spec_from_options`), runs across processes with the datasets'
executors, and writes files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ipgsim.analysis import experiments
from ipgsim.analysis.experiments import CaseResult, PolicyRun
from ipgsim.core.perception import PerceptionConfig
from ipgsim.planning.planners import ROW_SOLVES, PlannerConfig, row_mode
from ipgsim.runtime.executors import check_jobs
from ipgsim.scenarios.model import (
    AS_SCENARIO,
    PLANNER_NAMES,
    Scenario,
    check_methods,
    split_methods,
)
from ipgsim.scenarios.paper import paper_cases
from ipgsim.sim.loop import SimConfig
from ipgsim.sim.outcome import steps_in
from ipgsim.storage import run_folder
from ipgsim.storage.dataset import (
    DatasetError,
    DatasetSpec,
    open_executor,
    run_cases,
    spec_from_options,
)

MAX_TRIALS = 10_000  # --cases random: 40 000 runs, about a day on two cores
PUBLISHED_LIMITS = (10.0, 12.5, 15.0)  # the published records' limits (s)
CASES_DIFFER = "other cases (an edited scenario file, or other --agents or --jitter)"
DEFAULT_METHODS = "centralized,ipg,vanilla,brake"


class BenchError(ValueError):
    """Bad bench settings, or a runs log that does not fit them: one line."""


@dataclass(frozen=True)
class BenchSpec:
    """A bench's settings as ``ipgsim bench`` takes them (``None``: the default, which
    depends on the scenario; see :func:`plan_bench`). ``json_out``: where the result goes; the
    runs log is next to it. ``resume``: continue that log."""

    scenario: str = "narrow_way"
    cases: str | None = None  # "paper" (narrow_way's default) or "random"
    trials: int | None = None  # --cases random: 200 for narrow_way, else 20
    seed: int | None = None  # --cases random: 0
    methods: str | Sequence[str] = DEFAULT_METHODS
    time_limit: float | None = None  # s; 10 for narrow_way, else the cases' longest
    agents: int | None = None
    jitter: float | None = None
    terminal: str = "constraint"
    max_time: float | None = None  # s; narrow_way max(15, time_limit), else time_limit
    json_out: Path | None = None
    resume: bool = False
    jobs: int = 1
    row_solves: str = "auto"
    policy: str | None = None  # 'module:name' or 'file.py:name'
    policy_agent: int = 0
    policy_others: str = "ipg"
    policy_label: str = "policy"


@dataclass(frozen=True)
class BenchPlan:
    """A checked :class:`BenchSpec` with every default resolved."""

    spec: BenchSpec
    scenario: str  # as the result names it (a scenario file: as it names itself)
    cases: str  # "paper" or "random"
    case_list: tuple[Scenario, ...]
    seed: int
    methods: tuple[str, ...]
    rows: tuple[str, ...]  # the table's rows: the methods, then the policy's label
    time_limit: float
    max_time: float
    limits: tuple[float, ...]  # every limit the result tabulates (by_time_limit)
    config: SimConfig
    row_solves: str  # 'auto' resolved
    options: dict[str, Any]
    scenario_text: str | None  # a scenario file's text
    policy: PolicyRun | None
    runs_path: Path | None

    @property
    def narrow(self) -> bool:
        return self.spec.scenario == "narrow_way"

    @property
    def title(self) -> str:
        """What the printed table is of."""
        return "Narrow way" if self.narrow else self.scenario


@dataclass(frozen=True)
class BenchResult:
    """A finished bench: its runs in table order, the table at the time limit, and the
    result (:func:`ipgsim.analysis.experiments.bench_payload`)."""

    plan: BenchPlan
    results: tuple[CaseResult, ...]
    table: dict[str, Any]
    payload: dict[str, Any] | None  # None: run_bench(with_payload=False)


class Tracker(Protocol):
    """What :func:`run_bench` reports progress to."""

    def describe(self, text: str) -> None: ...

    def advance(self) -> None: ...


class _Silent:
    def describe(self, text: str) -> None:
        pass

    def advance(self) -> None:
        pass


# progress(label, total, done): a context manager giving a Tracker
ProgressFactory = Callable[[str, int, int], AbstractContextManager[Tracker]]


@contextlib.contextmanager
def _no_progress(label: str, total: int, done: int) -> Iterator[Tracker]:
    yield _Silent()


def _ignore(text: str) -> None:
    pass


def check_seed(seed: int) -> None:
    """A seed the files can record: SeedSequence takes >= 0, the seed columns are int64
    (``generate`` checks the same in :meth:`ipgsim.storage.dataset.DatasetSpec.validate`)."""
    if not 0 <= seed <= run_folder.MAX_SEED:
        raise BenchError(f"--seed must be a whole number in 0..{run_folder.MAX_SEED}, not {seed}")


def count_or_all(text: str, option: str, minimum: int) -> int | None:
    """A whole number >= ``minimum``, or ``None`` for 'all'; a one-line error otherwise."""
    if text.strip().lower() == "all":
        return None
    # plain digits only: int() would also take "2_0", "+2" and other scripts' digits
    n = int(text) if text.strip().isascii() and text.strip().isdigit() else minimum - 1
    if n < minimum:
        raise BenchError(f"{option} must be a whole number >= {minimum} or 'all', not {text!r}")
    return n


def planner_config(row_solves: str, obstacle_agents: str = "0", neighbors: str = "4"):
    """Default planner settings with ``--row-solves``, ``--obstacle-agents`` and
    ``--neighbors`` (checked)."""
    if row_solves not in ROW_SOLVES:
        raise BenchError(f"--row-solves must be one of {', '.join(ROW_SOLVES)}, not {row_solves!r}")
    return PlannerConfig(
        row_solves=row_solves,  # type: ignore[arg-type]
        max_obstacle_agents=count_or_all(obstacle_agents, "--obstacle-agents", 0),
        max_neighbors=count_or_all(neighbors, "--neighbors", 1),
    )


def check_policy_options(policy: str | None, agent: int, others: str, label: str) -> None:
    """The --policy options' values, before any work."""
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
            raise BenchError(f"{given[0]} needs --policy")
        return
    try:
        experiments.check_label(label, "--policy-label")
    except ValueError as e:
        raise BenchError(str(e)) from None
    valid = (*PLANNER_NAMES, AS_SCENARIO)
    if others not in valid:
        raise BenchError(f"unknown --policy-others {others!r}; valid: {', '.join(valid)}")


def load_policy_run(policy: str, agent: int, others: str, label: str) -> PolicyRun:
    """The policy of --policy, loaded here once so that a wrong reference fails before any
    run, with its source files' digest; workers load it again from the working folder."""
    try:
        sha = experiments.policy_digest(policy)
    except experiments.PolicyError as e:
        raise BenchError(str(e)) from None
    return PolicyRun(policy, str(Path.cwd()), agent, others, label, sha)


def _methods(methods: str | Sequence[str]) -> list[str]:
    try:
        ms = split_methods(methods) if isinstance(methods, str) else list(methods)
        return check_methods(ms)
    except ValueError as e:
        raise BenchError(str(e)) from None


def _cases(
    s: BenchSpec, cases: str, ms: list[str], note: Callable[[str], None]
) -> tuple[list[Scenario], DatasetSpec | None, int]:
    """The cases of the bench, the dataset spec that drew random ones, and the seed."""
    narrow = s.scenario == "narrow_way"
    given = [opt for opt, v in (("--trials", s.trials), ("--seed", s.seed)) if v is not None]
    trials = (200 if narrow else 20) if s.trials is None else s.trials
    seed = 0 if s.seed is None else s.seed
    if cases == "paper":
        if not narrow:
            raise BenchError(
                f"--cases paper: the published cases are narrow-way cases; {s.scenario} runs "
                "--cases random"
            )
        for opt, v in (("--agents", s.agents), ("--jitter", s.jitter)):
            if v is not None:
                raise BenchError(f"{opt} does not apply to the published cases")
        if given:
            note(
                f"note: {' and '.join(given)} only shape{'s' * (len(given) == 1)} --cases "
                "random; the 20 published cases run"
            )
        return paper_cases(), None, seed
    if cases == "random":
        if trials < 1:
            raise BenchError("--trials must be at least 1")
        if trials > MAX_TRIALS:  # the cases are drawn before the first run (~1 ms each)
            raise BenchError(f"--trials must be at most {MAX_TRIALS}, not {trials}")
        check_seed(seed)
        try:  # drawn as generate draws them: the family's case k of seed S
            spec = spec_from_options(s.scenario, trials, seed, ms, 1, s.agents, s.jitter)
            return [spec.case(k) for k in range(trials)], spec, seed
        except DatasetError as e:
            raise BenchError(str(e)) from None
    raise BenchError(f"--cases must be 'paper' or 'random', not {cases!r}")


def _limits(
    s: BenchSpec, case_list: list[Scenario]
) -> tuple[float, float | None, bool]:  # time_limit, max_time as given, time limit given
    time_limit = s.time_limit
    if time_limit is None:  # the published limit; a family's cases carry their own
        time_limit = 10.0 if s.scenario == "narrow_way" else max(sc.time_limit for sc in case_list)
    ts = min(sc.ts for sc in case_list)
    if 0 < time_limit < float("inf") and steps_in(time_limit, ts) < 1:
        raise BenchError(f"--time-limit {time_limit:g} s is shorter than one step ({ts:g} s)")
    return time_limit, s.max_time, s.time_limit is not None


def _check_limits(time_limit: float, max_time: float | None, limit_given: bool) -> None:
    for opt, v in (("--time-limit", time_limit), ("--max-time", max_time)):
        if v is not None and not (v > 0 and v < float("inf")):
            raise BenchError(f"{opt} must be a positive number of seconds, not {v}")
    if max_time is not None and max_time < time_limit:
        limit = f"--time-limit {time_limit:g}"
        if not limit_given:
            limit = f"the scenario's time limit {time_limit:g} s (--time-limit sets another)"
        raise BenchError(
            f"--max-time {max_time:g} is shorter than {limit}: runs are recorded at least to "
            "the time limit"
        )


def _policy(s: BenchSpec, case_list: list[Scenario]) -> PolicyRun | None:
    if s.policy is None:
        return None
    bad_agent = [sc.name for sc in case_list if not 0 <= s.policy_agent < sc.n_agents]
    if bad_agent:
        n = next(sc.n_agents for sc in case_list if sc.name == bad_agent[0])
        raise BenchError(
            f"--policy-agent {s.policy_agent} is not an agent of case {bad_agent[0]} "
            f"(agents 0..{n - 1})"
        )
    return load_policy_run(s.policy, s.policy_agent, s.policy_others, s.policy_label)


def plan_bench(
    s: BenchSpec,
    note: Callable[[str], None] = _ignore,
    check_outputs: Callable[[], None] | None = None,
) -> BenchPlan:
    """Check ``s`` before any run and resolve its defaults; the first bad setting is a
    :class:`BenchError` (one line). ``note`` receives the notes on settings without effect;
    ``check_outputs`` (the command line's checks of its output paths) is called where those
    are checked, after the time limits, so the first error is the same either way."""
    narrow = s.scenario == "narrow_way"
    cases = s.cases if s.cases is not None else ("paper" if narrow else "random")
    try:
        ms = _methods(s.methods)
    except ValueError as e:
        raise BenchError(str(e)) from None
    if s.resume and s.json_out is None:
        raise BenchError("--resume needs --json (the runs log next to it is what it continues)")
    check_policy_options(s.policy, s.policy_agent, s.policy_others, s.policy_label)
    case_list, drawn, seed = _cases(s, cases, ms, note)
    time_limit, max_time, limit_given = _limits(s, case_list)
    try:
        check_jobs(s.jobs)
    except ValueError as e:
        raise BenchError(str(e)) from None
    policy = _policy(s, case_list)
    _check_limits(time_limit, max_time, limit_given)
    if check_outputs is not None:
        check_outputs()
    if max_time is None:  # the published records' limits were 10 to 15 s (README)
        max_time = max(15.0, time_limit) if narrow else time_limit
    published = PUBLISHED_LIMITS if narrow else ()
    limits = sorted({time_limit, max_time, *[t for t in published if t <= max_time]})
    if s.terminal not in ("constraint", "cost"):
        raise BenchError(f"--terminal must be 'constraint' or 'cost', not {s.terminal!r}")
    planner = dataclasses.replace(planner_config(s.row_solves), terminal=s.terminal)
    options = {k: v for k, v in (("agents", s.agents), ("jitter", s.jitter)) if v is not None}
    from_file = drawn is not None and drawn.base is not None
    text = drawn.base if drawn is not None and drawn.base else None
    json_out = s.json_out
    return BenchPlan(
        spec=s,
        scenario=drawn.scenario if from_file else s.scenario,  # a file: as it names itself
        cases=cases,
        case_list=tuple(case_list),
        seed=seed,
        methods=tuple(ms),
        rows=(*ms, policy.label) if policy else tuple(ms),
        time_limit=time_limit,
        max_time=max_time,
        limits=tuple(limits),
        config=SimConfig(max_time=max_time, planner=planner),
        # how a step's games are solved ('auto' resolved): IPG solves one game per agent
        row_solves=row_mode(planner, max(sc.n_agents for sc in case_list)),
        options=options,
        scenario_text=text,
        policy=policy,
        runs_path=json_out.with_name(json_out.name + ".runs.jsonl") if json_out else None,
    )


def planner_settings(planner) -> dict[str, object]:
    """Every planner and solver setting of a bench, flat (``planner.solver.max_iter``) and as
    it reads back from JSON, so that a resume under other settings, an option or a changed
    default alike, is refused naming each field. ``row_solves`` is left to the resolved mode
    recorded beside it (on CPU, ``auto`` and ``map`` logs of the narrow way resume each other)."""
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


def case_digest(case_list) -> str:
    """A short digest of the cases a runs log was recorded on."""

    def key(sc) -> tuple:
        k = (sc.name, sc.agents, sc.world, sc.ts, sc.horizon)
        # a scenario file's perception too; left out where it is the default, so that the
        # logs written before it was in the key (the narrow way's) still resume
        return k if sc.perception == PerceptionConfig() else (*k, sc.perception)

    text = repr([key(sc) for sc in case_list])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def bench_settings(plan: BenchPlan) -> dict[str, object]:
    """The settings line of ``plan``'s runs log: a resume must match it."""
    return {
        "scenario": plan.scenario,
        "cases": plan.cases,
        "trials": len(plan.case_list),
        "seed": plan.seed if plan.cases == "random" else None,
        "methods": list(plan.methods),
        "time_limit": plan.time_limit,
        "max_time": plan.max_time,
        "terminal": plan.spec.terminal,
        "row_solves": plan.row_solves,
        "case_digest": case_digest(plan.case_list),
        "options": plan.options or None,  # None: as in the logs from before the options
        **planner_settings(plan.config.planner),
        # compared apart: another policy (an edited file) re-runs only the policy's runs
        "policy": plan.policy.describe() if plan.policy else None,
    }


def _runs(n: int) -> str:
    return f"{n} run{'s' * (n != 1)}"


def _show(v) -> str:
    if isinstance(v, list):
        return ",".join(map(str, v))
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _read_log(runs_path: Path) -> tuple[list, list[str], bool]:
    """The records of a runs log (the settings line, then CaseResults), their lines, and
    whether a last line cut short was dropped."""
    text = runs_path.read_bytes().decode("utf-8", errors="replace")
    lines = text.split("\n")
    records, kept, cut = [], [], False
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
            rec = d if n == 1 else CaseResult.from_dict(d)
        except (ValueError, KeyError, TypeError):
            if all(not rest.strip() for rest in lines[n:]):  # the last line, cut short
                cut = True
                break
            raise BenchError(
                f"{runs_path}: line {n} is not a bench record; delete the file to start over"
            ) from None
        records.append(rec)
        kept.append(line)
    return records, kept, cut


def _check_settings(runs_path: Path, settings: dict, old: dict | None) -> None:
    if old is None:
        raise BenchError(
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
        raise BenchError(
            f"--resume: {runs_path} was recorded with other settings ({'; '.join(diff)}); "
            "rerun with those settings or delete the file"
        )


def _drop_stale_policy(
    runs_path: Path,
    settings: dict,
    old: dict,
    records: list,
    kept: list[str],
    header: str,
    done: dict,
    note: Callable[[str], None],
) -> None:
    """Another policy (or an edited one) than the log's: its runs leave the log and ``done``."""
    mine = experiments.policy_identity(settings.get("policy"))
    theirs = experiments.policy_identity(old.get("policy"))
    if mine is None or mine == theirs:
        return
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
        note(
            f"note: --resume: {runs_path} recorded {_runs(len(stale))} of "
            f"{theirs['label'] if theirs else mine['label']} with {what}; they run again, "
            f"the other {_runs(len(done))} are kept"
        )


def bench_log(
    runs_path: Path, settings: dict, resume: bool, note: Callable[[str], None] = _ignore
) -> dict[tuple[str, str], CaseResult]:
    """Start the runs log of a bench, or (``resume``) read the finished runs of an interrupted
    one recorded with the same ``settings``, by ``(case, method)``."""
    from ipgsim import __version__

    settings = {**settings, "ipgsim": __version__}
    header = json.dumps({"bench_settings": settings})
    if runs_path.is_dir():
        raise BenchError(f"{runs_path} (the runs log of --json) is a folder")
    if not runs_path.exists():
        if resume:  # nothing to continue: a mistyped --json would otherwise pass unnoticed
            note(f"note: --resume: there is no runs log {runs_path}; starting afresh")
        run_folder.write_text(runs_path, header + "\n")
        return {}
    if not resume:
        raise BenchError(
            f"{runs_path} exists (an interrupted bench); pass --resume to continue it or delete it"
        )
    records, kept, cut = _read_log(runs_path)
    old = records[0].get("bench_settings") if records and isinstance(records[0], dict) else None
    _check_settings(runs_path, settings, old)
    if cut:  # appends must start on a fresh line
        run_folder.write_text(runs_path, "\n".join(kept) + "\n")
        note(f"note: dropped a partly written last line of {runs_path}")
    done = {(r.case, r.method): r for r in records[1:]}
    _drop_stale_policy(runs_path, settings, old, records, kept, header, done, note)  # type: ignore[arg-type]
    return done


def append_run(runs_path: Path, r: CaseResult) -> None:
    """Append one finished run to the runs log, durably (flushed and fsynced)."""
    with open(runs_path, "a") as f:
        f.write(json.dumps(r.to_dict()) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _parallel(
    plan: BenchPlan,
    pairs: list,
    done: dict,
    record: Callable[[CaseResult], None],
    progress: ProgressFactory,
) -> dict:
    """``--jobs``: the runs not in ``done``, on worker processes (each loads the policy from
    its reference)."""
    jobs = plan.spec.jobs
    todo = [(sc, m) for sc, m in pairs if (sc.name, m) not in done]
    with progress(f"bench ({jobs} processes)", len(pairs), len(pairs) - len(todo)) as tracker:

        def one(r: CaseResult) -> None:
            record(r)
            tracker.advance()

        try:  # no more workers than runs left: each is a process that compiles on its own
            with open_executor(max(1, min(jobs, len(todo)))) as ex:
                ran = run_cases(
                    todo, plan.config, plan.limits, ex, on_result=one, policy=plan.policy
                )
                return {**done, **ran}
        except DatasetError as e:
            raise BenchError(str(e)) from None


def run_bench(
    plan: BenchPlan,
    note: Callable[[str], None] = _ignore,
    progress: ProgressFactory = _no_progress,
    on_log: Callable[[Path, int], None] | None = None,
    with_payload: bool = True,
) -> BenchResult:
    """Run ``plan``: the runs its log does not hold yet (serially, or with ``spec.jobs``
    worker processes; the results are the same), each appended to the log as it finishes.
    ``on_log(runs_path, finished)`` is called when the log is opened and after each append;
    ``progress(label, total, done)`` tracks the runs. A policy's error is a
    :class:`~ipgsim.analysis.experiments.PolicyError`; the log keeps what was finished.
    ``with_payload=False``: only the table (the result records the environment, which
    imports Dask where it is installed)."""
    runs_path = plan.runs_path
    done: dict[tuple[str, str], CaseResult] = {}
    if runs_path:
        done = bench_log(runs_path, bench_settings(plan), plan.spec.resume, note)
        if on_log:
            on_log(runs_path, len(done))
    logged = {"n": len(done)}

    def record(r: CaseResult) -> None:
        if runs_path:
            append_run(runs_path, r)
            logged["n"] += 1
            if on_log:
                on_log(runs_path, logged["n"])

    pairs = [(sc, m) for sc in plan.case_list for m in plan.rows]
    results = []
    t0 = time.perf_counter()
    if plan.spec.jobs != 1:  # the missing runs across processes; the loop below collects them
        done = _parallel(plan, pairs, done, record, progress)
    left = any((sc.name, m) not in done for sc, m in pairs)
    # after --jobs every run is done: no second progress bar running to its end at once
    with (progress if left else _no_progress)("bench", len(pairs), 0) as tracker:
        for sc, m in pairs:
            r = done.get((sc.name, m))
            if r is None:
                tracker.describe(f"{sc.name} {m}")
                if plan.policy and m == plan.policy.label:
                    r = plan.policy.run(sc, plan.config, plan.limits)
                else:
                    r = experiments.run_case(sc, m, plan.config, plan.limits)
                record(r)
            results.append(r)
            tracker.advance()
    wall = time.perf_counter() - t0
    if not with_payload:
        tab = experiments.table(results, plan.time_limit, plan.rows)
        return BenchResult(plan, tuple(results), tab, None)
    payload = experiments.bench_payload(
        results,
        scenario=plan.scenario,
        cases=plan.cases,
        trials=len(plan.case_list),
        seed=plan.seed if plan.cases == "random" else None,
        time_limit=plan.time_limit,
        max_time=plan.max_time,
        limits=plan.limits,
        terminal=plan.spec.terminal,
        row_solves=plan.row_solves,
        rows=plan.rows,
        options=plan.options or None,
        scenario_text=plan.scenario_text,
        scenario_planners=(
            sorted({" + ".join(sc.planners) for sc in plan.case_list})
            if AS_SCENARIO in plan.methods
            else None
        ),
        policy=plan.policy.describe() if plan.policy else None,
        wall_s=wall,
    )
    return BenchResult(plan, tuple(results), payload["methods"], payload)


def write_bench_json(plan: BenchPlan, payload: dict[str, Any]) -> Path | None:
    """Write ``payload`` to ``plan``'s JSON (atomically) and remove its runs log, now that
    the result holds every run; returns the path (None where the plan has no JSON)."""
    if plan.spec.json_out is None:
        return None
    run_folder.write_text(plan.spec.json_out, json.dumps(payload, indent=1))
    if plan.runs_path and plan.runs_path.exists():
        plan.runs_path.unlink()
    return plan.spec.json_out


def bench(spec: BenchSpec, note: Callable[[str], None] = _ignore) -> BenchResult:
    """Check, run and (with ``spec.json_out``) write a bench: :func:`plan_bench`,
    :func:`run_bench`, :func:`write_bench_json`. An existing ``json_out`` is overwritten.
    Call :func:`ipgsim.runtime.process.worker_setup` first for the workers' settings here."""
    plan = plan_bench(spec, note)
    result = run_bench(plan, note)
    write_bench_json(plan, result.payload)  # type: ignore[arg-type]
    return result
