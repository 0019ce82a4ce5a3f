"""Experiments: run methods over sets of cases and tabulate them as in the paper's Table I.

* success / deadlock / collision counts per method, with Wilson 95% intervals on the rates;
* AET (average extra time): the mean, over a method's successful cases, of its completion time
  minus the centralized game's completion time on the same case (cases where the centralized
  game itself did not succeed have no baseline and are left out of AET, and counted).

Every run records up to ``max_time`` seconds, so the same runs answer for any time limit up
to it (:func:`table`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib
import importlib.util
import logging
import math
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ipgsim.analysis.metrics import min_clearance, path_length, wilson_interval
from ipgsim.planning.planners import brake_accel, row_mode
from ipgsim.runtime.provenance import versions
from ipgsim.scenarios.model import AS_SCENARIO, PLANNER_NAMES, Scenario, method_name
from ipgsim.scenarios.paper import paper_cases
from ipgsim.sim.loop import ClosedLoop, Episode, SimConfig, external_control, run
from ipgsim.sim.observation import observation
from ipgsim.sim.outcome import check_time_limit, goal_distances

log = logging.getLogger(__name__)

TABLE_METHODS = ("centralized", "ipg", "vanilla", "brake")


@dataclass(frozen=True)
class CaseResult:
    """One method on one case: the raw times, so that outcomes can be re-derived for any
    time limit up to ``recorded_s``."""

    case: str
    method: str
    status_by_limit: dict[str, str]
    completion_time: float | None  # s, first success within the recorded time (None: never)
    collision_time: float | None  # s, first collision (None: never)
    arrival_times: tuple[float | None, ...]
    min_clearance: float
    path_length: tuple[float, ...]
    recorded_s: float
    wall_s: float
    solver_iterations_mean: float
    fallback_steps: int
    extra: dict[str, Any] = field(default_factory=dict)

    def status(self, time_limit: float) -> str:
        """``success``, ``collision``, ``deadlock`` or ``solver_failure`` under ``time_limit``
        (s), as :meth:`ipgsim.sim.Episode.outcome` says (a solver failure ends the run, so it
        happened at ``recorded_s``)."""
        if (
            self.collision_time is not None
            and self.collision_time <= time_limit + 1e-9
            and (self.completion_time is None or self.collision_time <= self.completion_time)
        ):
            return "collision"
        if self.completion_time is not None and self.completion_time <= time_limit + 1e-9:
            return "success"
        if "solver_failure" in self.status_by_limit.values() and (
            self.recorded_s <= time_limit + 1e-9
        ):
            return "solver_failure"
        return "deadlock"

    def to_dict(self) -> dict[str, Any]:
        return {
            "case": self.case,
            "method": self.method,
            "status": self.status_by_limit,
            "completion_time": self.completion_time,
            "collision_time": self.collision_time,
            "arrival_times": list(self.arrival_times),
            "min_clearance": self.min_clearance,
            "path_length": list(self.path_length),
            "recorded_s": self.recorded_s,
            "wall_s": self.wall_s,
            "solver_iterations_mean": self.solver_iterations_mean,
            "fallback_steps": self.fallback_steps,
            **self.extra,
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> CaseResult:
        known = {
            "case",
            "method",
            "status",
            "completion_time",
            "collision_time",
            "arrival_times",
            "min_clearance",
            "path_length",
            "recorded_s",
            "wall_s",
            "solver_iterations_mean",
            "fallback_steps",
        }
        return CaseResult(
            case=d["case"],
            method=d["method"],
            status_by_limit=dict(d["status"]),
            completion_time=d["completion_time"],
            collision_time=d["collision_time"],
            arrival_times=tuple(d["arrival_times"]),
            min_clearance=d["min_clearance"],
            path_length=tuple(d["path_length"]),
            recorded_s=d["recorded_s"],
            wall_s=d["wall_s"],
            solver_iterations_mean=d["solver_iterations_mean"],
            fallback_steps=d["fallback_steps"],
            extra={k: v for k, v in d.items() if k not in known},
        )


def summarize_episode(ep: Episode, method: str, time_limits: Sequence[float]) -> CaseResult:
    """Reduce an episode to its :class:`CaseResult`."""
    o = ep.outcome(ep.n_steps * ep.scenario.ts)
    radii = np.array([a.radius for a in ep.scenario.params])
    clearance = min_clearance(ep.states, radii)
    return CaseResult(
        case=ep.scenario.name,
        method=method,
        status_by_limit={_key(t): ep.outcome(t).status for t in time_limits},
        completion_time=o.completion_time,
        collision_time=o.end_time if o.status == "collision" else None,
        arrival_times=o.arrival_times,
        min_clearance=float(np.min(clearance)) if np.isfinite(clearance).any() else math.inf,
        path_length=tuple(float(v) for v in path_length(ep.states)),
        recorded_s=round(ep.n_steps * ep.scenario.ts, 10),
        wall_s=ep.wall_s,
        solver_iterations_mean=float(ep.iterations.mean()) if ep.iterations.size else 0.0,
        fallback_steps=int(ep.fallback.any(axis=1).sum()) if ep.fallback.size else 0,
    )


def _key(t: float) -> str:
    return f"{t:g}"


def run_case(
    scenario: Scenario, method: str, config: SimConfig, time_limits: Sequence[float]
) -> CaseResult:
    """Run ``method`` on ``scenario`` (every agent driven by it; ``"scenario"``: each agent
    by the planner its scenario names) and summarize."""
    ep = run(scenario if method == AS_SCENARIO else scenario.with_method(method), config)
    return summarize_episode(ep, method, time_limits)


def iter_runs(
    cases: Sequence[Scenario],
    methods: Sequence[str],
    config: SimConfig,
    time_limits: Sequence[float],
    skip: Callable[[str, str], bool] | None = None,
) -> Iterable[CaseResult]:
    """Yield the result of every (case, method) pair not skipped, case by case."""
    for sc in cases:
        for m in methods:
            if skip is not None and skip(sc.name, m):
                continue
            yield run_case(sc, m, config, time_limits)


def table(
    results: Sequence[CaseResult], time_limit: float, methods: Sequence[str] | None = None
) -> dict[str, dict[str, Any]]:
    """Table I under ``time_limit``: per method ``trials, success, deadlock, collision, aet_s``,
    ``solver_failure`` (runs ended by a planner that kept failing; 0 in the published
    settings), rates with Wilson 95% intervals, and ``aet_cases`` (successes with a
    centralized baseline).
    """
    methods = list(methods or dict.fromkeys(r.method for r in results))
    central = {r.case: r for r in results if r.method == "centralized"}
    out: dict[str, dict[str, Any]] = {}
    for m in methods:
        rs = [r for r in results if r.method == m]
        counts = {"success": 0, "deadlock": 0, "collision": 0, "solver_failure": 0}
        extra = []
        for r in rs:
            s = r.status(time_limit)
            counts[s] += 1
            c = central.get(r.case)
            if s == "success" and c is not None and c.status(time_limit) == "success":
                extra.append(r.completion_time - c.completion_time)
        n = len(rs)
        row: dict[str, Any] = {"trials": n, **counts}
        for k in counts:
            lo, hi = wilson_interval(counts[k], n)
            row[f"{k}_rate"] = counts[k] / n if n else math.nan
            row[f"{k}_ci95"] = [lo, hi]
        row["aet_s"] = float(np.mean(extra)) if extra else None
        row["aet_cases"] = len(extra)
        out[m] = row
    return out


Policy = Callable[[np.ndarray], Any]


# a policy's row label: it names a table row, a Markdown cell and a runs-log method
LABEL_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


def check_label(label: Any, what: str = "label") -> None:
    """A policy's row label, or a ValueError whose message starts with ``what``: a name of
    letters, digits and ``_ . + -``, and not a method's."""
    if not isinstance(label, str) or not LABEL_PATTERN.fullmatch(label):
        raise ValueError(
            f"{what} must be a name of letters, digits and _ . + - (starting with a letter or "
            f"digit), not {label!r}"
        )
    if label in (*PLANNER_NAMES, AS_SCENARIO):
        raise ValueError(f"{what} {label!r} is the name of a method; choose another")


class PolicyError(Exception):
    """A policy could not be loaded by reference, or failed during a run (the message is one
    line that names the case and time; the policy's own exception is chained as the cause)."""


def _when(k: int, ts: float, scenario: Scenario) -> str:
    """Where a policy failed, for its error (built only then: the loop is a hot path)."""
    return f"at t = {k * ts:.1f} s of case {scenario.name}"


def _one_line(e: BaseException) -> str:
    text = str(e).strip()
    return type(e).__name__ + (f": {text.splitlines()[0]}" if text else "")


def _source_file(obj: Any) -> str | None:
    mod = sys.modules.get(getattr(obj, "__module__", None) or "")
    return getattr(mod, "__file__", None)


def load_policy(ref: str, root: str | Path | None = None) -> Policy:
    """The policy that ``ref`` names: ``"package.module:name"`` or ``"path/to/file.py:name"``
    (``name`` may be dotted: ``module:holder.policy``). Module names and relative paths are
    found from ``root`` (default: the working folder) before ``sys.path``, and a file can
    import the modules beside it, as a script can; a file is run again once it has changed
    (a module is imported as Python imports it: once). A class is
    instantiated with no arguments, afresh on every call, so that each case gets a policy of
    its own; any other callable (a function, an object with ``__call__``) is the policy
    itself. Raises :class:`PolicyError` with one line saying what is wrong."""
    root_dir = Path(root) if root is not None else Path.cwd()
    where, sep, name = str(ref).rpartition(":")
    if not sep or not where.strip() or not name.strip():
        raise PolicyError(
            f"policy {ref!r} is not 'module:name' or 'file.py:name' (e.g. 'my_policies:to_goal')"
        )
    path = _policy_file(where, root_dir)
    if path is not None:
        if not path.is_file():
            raise PolicyError(f"policy file {where} does not exist (looked for {path})")
        mod_name = _file_module(path)
        module = sys.modules.get(mod_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(mod_name, path)
            if spec is None or spec.loader is None:
                raise PolicyError(f"policy file {where} cannot be imported as Python")
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module  # before running it: dataclasses look it up
            try:
                with _first_on_path(path.parent):  # as `python file.py` puts it
                    spec.loader.exec_module(module)
            except Exception as e:
                del sys.modules[mod_name]
                raise PolicyError(f"importing policy file {where} failed: {_one_line(e)}") from e
    else:
        try:
            with _first_on_path(root_dir.resolve()):  # as `python -m` puts it
                module = importlib.import_module(where)
        except ModuleNotFoundError as e:
            if e.name and (where == e.name or where.startswith(e.name + ".")):
                raise PolicyError(
                    f"cannot import policy module {where!r}: no module {e.name!r} on the "
                    f"path or in {root_dir}"
                ) from e
            raise PolicyError(f"importing policy module {where!r} failed: {e}") from e
        except Exception as e:
            raise PolicyError(f"importing policy module {where!r} failed: {_one_line(e)}") from e
    obj: Any = module
    for part in name.split("."):
        if not hasattr(obj, part):
            raise PolicyError(f"{where} has no {name!r} (policy {ref!r})")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as e:
            raise PolicyError(
                f"making a policy from class {name} ({ref!r}) with no arguments failed: "
                f"{_one_line(e)}"
            ) from e
    if not callable(obj):
        raise PolicyError(
            f"{ref!r} is of type {type(obj).__name__}, not a policy (a callable obs -> "
            "[accel, yaw_rate], or a class whose instances are)"
        )
    return obj


@contextlib.contextmanager
def _first_on_path(folder: Path) -> Iterator[None]:
    """``folder`` first on ``sys.path`` while a policy's module is imported (its imports at
    the top find their neighbours), and not after: a user's ``random.py`` there must not
    shadow the standard library for the rest of the process."""
    entry = str(folder)
    added = entry not in sys.path
    if added:
        sys.path.insert(0, entry)
    try:
        yield
    finally:
        if added:
            with contextlib.suppress(ValueError):
                sys.path.remove(entry)


def policy_digest(ref: str, root: str | Path | None = None) -> str | None:
    """sha256 over the source files of the policy ``ref`` names: the file or module ``ref``
    names and, where another, the one that defines the object (a name bound to a function
    of a neighbouring module); None where there is none. A resumed bench tells an edited
    policy by it. Modules the policy imports besides are not covered."""
    return _digest(load_policy(ref, root), ref, root)


def _digest(obj: Any, ref: str, root: str | Path | None) -> str | None:
    named = sys.modules.get(_module_name(ref, root))
    files = [getattr(named, "__file__", None), _source_file(obj) or _source_file(type(obj))]
    files = list(dict.fromkeys(f for f in files if f and Path(f).is_file()))
    if not files:
        return None
    h = hashlib.sha256()
    for f in files:
        h.update(Path(f).read_bytes())
    return h.hexdigest()


def _policy_file(where: str, root_dir: Path) -> Path | None:
    """The file a reference's module part names (``x.py``, ``dir/x``), None for a module."""
    if where.endswith(".py") or "/" in where:
        return (root_dir / Path(where).expanduser()).resolve()
    return None


def _file_module(path: Path) -> str:
    # one module per file and contents, whatever reference names it: loading again reuses
    # it, and an edited file (in a notebook's long session, say) is run afresh
    where = hashlib.sha1(str(path).encode()).hexdigest()[:12]
    what = hashlib.sha1(path.read_bytes()).hexdigest()[:12] if path.is_file() else "none"
    return f"_ipgsim_policy_{where}_{what}"


def _module_name(ref: str, root: str | Path | None) -> str:
    """The ``sys.modules`` name under which :func:`load_policy` imported ``ref``'s module."""
    where = str(ref).rpartition(":")[0]
    path = _policy_file(where, Path(root) if root is not None else Path.cwd())
    return where if path is None else _file_module(path)


@dataclass(frozen=True)
class PolicyRun:
    """A policy by reference (see :func:`load_policy`) and how it takes part in a bench: it
    drives ``agent``, the others plan with ``others``, and its runs are the method
    ``label``. Small and picklable, so worker processes load the policy themselves.
    ``sha``: :func:`policy_digest` of ``ref`` at the start, by which a run refuses a source
    edited since and a resumed dataset tells an edited policy; None turns both off."""

    ref: str
    root: str
    agent: int = 0
    others: str | None = "ipg"
    label: str = "policy"
    sha: str | None = None  # policy_digest at the bench's start; None: not checked

    def describe(self) -> dict[str, Any]:
        """How a bench's JSON and runs log and a dataset's manifest describe the policy
        (``source_sha256``: :func:`policy_digest` at the start)."""
        return {
            "ref": self.ref,
            "label": self.label,
            "agent": self.agent,
            "others": self.others,
            "source_sha256": self.sha,
        }

    def run(
        self, scenario: Scenario, config: SimConfig, time_limits: Sequence[float]
    ) -> CaseResult:
        """One case with a freshly loaded policy: :func:`run_policy_case`'s CaseResult. A
        source that no longer has the digest ``sha`` is a :class:`PolicyError`: the rows of
        one bench are one policy's."""
        return self._run(scenario, config, time_limits, "bench")[0]

    def episode(self, scenario: Scenario, config: SimConfig) -> Episode:
        """One case with a freshly loaded policy, judged at the case's own time limit: its
        :class:`~ipgsim.sim.Episode` (``ipgsim generate --policy``); checked as :meth:`run`."""
        return self._run(scenario, config, (scenario.time_limit,), "dataset")[1]

    def _run(
        self, scenario: Scenario, config: SimConfig, time_limits: Sequence[float], what: str
    ) -> tuple[CaseResult, Episode]:
        policy = load_policy(self.ref, self.root)
        if self.sha is not None and _digest(policy, self.ref, self.root) != self.sha:
            raise PolicyError(  # the CLI adds what is kept and how to go on
                f"the source of policy {self.label!r} ({self.ref}) changed since the {what} "
                f"started, before {scenario.name}"
            )
        if not 0 <= self.agent < scenario.n_agents:
            raise PolicyError(
                f"policy {self.label!r}: agent {self.agent} is not an agent of case "
                f"{scenario.name} (agents 0..{scenario.n_agents - 1})"
            )
        return run_policy_case(
            scenario, policy, self.agent, self.others, config, time_limits, self.label
        )


# what makes two policies' runs the same runs: not the reference's spelling of the path
POLICY_IDENTITY = ("name", "label", "agent", "others", "source_sha256")


def policy_identity(info: Any) -> dict[str, Any] | None:
    """The part of :meth:`PolicyRun.describe` (or of a PolicyRun) that tells two policies'
    runs apart: the reference's object name, not its path's spelling; None for no policy."""
    if isinstance(info, PolicyRun):
        info = info.describe()
    if not isinstance(info, dict):
        return None
    return {
        **{k: info.get(k) for k in POLICY_IDENTITY},
        "name": str(info.get("ref")).rpartition(":")[2],
    }


def run_policy_case(
    scenario: Scenario,
    policy: Policy,
    agent: int = 0,
    others: str | None = "ipg",
    config: SimConfig | None = None,
    time_limits: Sequence[float] = (10.0,),
    label: str = "policy",
    brake_on_arrival: bool = True,
) -> tuple[CaseResult, Episode]:
    """Your ``policy`` drives ``agent`` of ``scenario``; the others plan with ``others``
    (a planner name; None or ``"scenario"``: each keeps the scenario's). Returns the run's
    :class:`CaseResult` (as method ``label``) and its :class:`~ipgsim.sim.Episode`.

    ``policy(obs) -> [accel m/s^2, yaw_rate rad/s]`` gets the observation of
    :class:`ipgsim.env.NavEnv` (float32 ``(8 + 5 (N-1),)``), so a policy trained there runs
    here as it is; a policy with a ``reset(scenario)`` method has it called before each run.
    The run goes on until it ends as :func:`ipgsim.sim.run`'s do (success by ``config``'s
    rules, by default the published ones, a collision, or ``config.max_time``, default the
    largest of ``time_limits``); once your agent has arrived (within ``arrive_tol`` of its
    goal) it brakes to a stop there, as an arrived agent of :class:`ipgsim.env.ParallelNavEnv`
    does, and the policy is no longer called (``brake_on_arrival=False``: it is, to the end).
    A policy that raises, or returns anything but two finite numbers, ends the run with a
    :class:`PolicyError` naming the case and the time.
    """

    if others not in (None, AS_SCENARIO):
        scenario = scenario.with_method(others)
    config = config or SimConfig()
    if config.max_time is None:
        config = dataclasses.replace(config, max_time=max(time_limits))
    loop = ClosedLoop(scenario, config, external=[agent])
    if hasattr(policy, "reset"):
        try:
            policy.reset(scenario)
        except (Exception, SystemExit) as e:
            raise PolicyError(
                f"policy {label!r}: reset raised {_one_line(e)} before case {scenario.name}"
            ) from e
    goals, p, ts = scenario.goals, scenario.params[agent], scenario.ts
    arrived = False
    t0 = time.perf_counter()
    while not loop.finished:
        arrived = arrived or goal_distances(loop.x, goals)[agent] < config.rules.arrive_tol
        if arrived and brake_on_arrival:
            u = np.array([brake_accel(loop.x[agent, 3], p, ts), 0.0])
        else:
            try:
                u = policy(observation(loop.x, goals, loop.vis[agent], agent))
            except (Exception, SystemExit) as e:  # sys.exit in a policy: its error too
                raise PolicyError(
                    f"policy {label!r} raised {_one_line(e)} {_when(loop.k, ts, scenario)}"
                ) from e
            try:
                u = external_control(u, f"policy {label!r}")
            except Exception as e:  # a tensor's own conversion may raise anything
                text = str(e) if isinstance(e, ValueError) else f"its control: {_one_line(e)}"
                raise PolicyError(f"{text} {_when(loop.k, ts, scenario)}") from e
        loop.step({agent: u})
    ep = loop.episode()
    ep.wall_s = time.perf_counter() - t0
    return summarize_episode(ep, label, time_limits), ep


def evaluate_policy(
    policy: Policy,
    cases: Sequence[Scenario],
    agent: int = 0,
    others: str | None = "ipg",
    baselines: Sequence[str] = ("centralized",),
    time_limit: float = 10.0,
    config: SimConfig | None = None,
    label: str = "policy",
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Your ``policy`` as a row of Table I: it drives ``agent`` in every case (the others
    planning with ``others``, see :func:`run_policy_case`), beside ``baselines`` run on the
    same cases with every agent driven by them; ``"centralized"`` is always among them, for
    AET. Returns what ``ipgsim bench --json`` writes (:func:`bench_payload`), so ``ipgsim
    report`` takes it saved as JSON: ``methods`` (the table under ``time_limit``, s),
    ``by_time_limit`` (the same, under its one limit), ``runs`` (every run's
    :meth:`CaseResult.to_dict`), ``time_limit``, ``max_time``, ``cases`` (``"paper"`` for
    the 20 published cases in order, else ``"custom"``), ``trials``, ``seed`` (None), the
    settings (``terminal``, ``row_solves``), ``wall_s``, ``environment`` and ``policy``
    (``label``, ``agent``, ``others``). ``progress(done, total)`` is called after each run. Settings
    are checked before the first run.
    """

    cases = list(cases)
    if not cases:
        raise ValueError("cases must hold at least one scenario")
    for sc in cases:
        if not isinstance(sc, Scenario):
            raise TypeError(
                f"cases must be Scenario objects (scenarios.load_scenario(name) makes one), "
                f"not {type(sc).__name__} {sc!r}"
            )
    time_limit = check_time_limit(time_limit)
    methods = list(dict.fromkeys(["centralized", *baselines]))
    valid = (*PLANNER_NAMES, AS_SCENARIO)
    methods = list(dict.fromkeys(method_name(m, valid) for m in methods))
    if others is not None:
        others = method_name(others, valid)
    check_label(label)
    for sc in cases:
        if isinstance(agent, bool) or not isinstance(agent, int | np.integer):
            raise TypeError(f"agent must be an agent index, not {agent!r}")
        if not 0 <= agent < sc.n_agents:
            raise ValueError(
                f"agent {agent} is not an agent of case {sc.name} (agents 0..{sc.n_agents - 1})"
            )
    config = config or SimConfig()
    if config.max_time is None:  # every run, yours and the baselines', recorded to the limit
        config = dataclasses.replace(config, max_time=time_limit)
    elif config.max_time < time_limit - 1e-9:
        raise ValueError(
            f"config.max_time ({config.max_time:g} s) is shorter than time_limit "
            f"({time_limit:g} s): the runs would end before the limit they are counted at"
        )
    limits = (time_limit,)
    total = len(cases) * (1 + len(methods))
    results: list[CaseResult] = []

    def finished(r: CaseResult) -> None:
        results.append(r)
        if progress is not None:
            progress(len(results), total)

    t0 = time.perf_counter()
    for sc in cases:
        finished(run_policy_case(sc, policy, int(agent), others, config, limits, label)[0])
        for m in methods:
            finished(run_case(sc, m, config, limits))
        log.info("policy evaluation: %s done (%d of %d runs)", sc.name, len(results), total)

    published = [c.name for c in paper_cases()] == [c.name for c in cases]
    return bench_payload(
        results,
        scenario="narrow_way" if published else f"{len(cases)} cases of your own",
        cases="paper" if published else "custom",
        trials=len(cases),
        time_limit=time_limit,
        max_time=config.max_time,
        limits=limits,
        terminal=config.planner.terminal,
        row_solves=row_mode(config.planner, max(sc.n_agents for sc in cases)),
        rows=[label, *methods],
        policy={"label": label, "agent": int(agent), "others": others},
        wall_s=time.perf_counter() - t0,
    )


def bench_payload(
    results: Sequence[CaseResult],
    *,
    scenario: str,
    cases: str,
    trials: int,
    time_limit: float,
    max_time: float,
    limits: Sequence[float],
    terminal: str,
    row_solves: str,
    rows: Sequence[str],
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    scenario_text: str | None = None,
    scenario_planners: list[str] | None = None,
    policy: dict[str, Any] | None = None,
    wall_s: float,
) -> dict[str, Any]:
    """A bench's result, as ``ipgsim bench --json`` writes it and :func:`evaluate_policy`
    returns it (``ipgsim report`` reads it): the settings, ``methods`` (:func:`table` of
    ``results`` over ``rows`` at ``time_limit``), ``by_time_limit`` (the same at each of
    ``limits``, by ``f"{t:g}"``), ``runs`` (every :meth:`CaseResult.to_dict`), ``wall_s``
    and ``environment`` (:func:`~ipgsim.runtime.provenance.versions`). ``options``,
    ``scenario_text`` (a scenario file's text), ``scenario_planners`` and ``policy`` are
    left out where not given."""
    rows = list(rows)
    return {
        "scenario": scenario,
        "cases": cases,
        "trials": trials,
        "seed": seed,
        "time_limit": time_limit,
        "max_time": max_time,
        "terminal": terminal,
        "row_solves": row_solves,
        **({"options": options} if options else {}),
        # a scenario file's text: the result says which cases it ran, file or no file
        **({"scenario_text": scenario_text} if scenario_text else {}),
        **({"scenario_planners": scenario_planners} if scenario_planners is not None else {}),
        "methods": table(results, time_limit, rows),
        "by_time_limit": {f"{t:g}": table(results, t, rows) for t in limits},
        **({"policy": policy} if policy else {}),
        "runs": [r.to_dict() for r in results],
        "wall_s": wall_s,
        "environment": versions(),  # outcomes agree to the bit only on a like machine
    }
