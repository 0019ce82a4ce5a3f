"""Datasets: ``count`` sampled cases x methods, as sharded Parquet with a manifest.

``ipgsim generate SCENARIO --count K --seed S --methods ipg,vanilla --out DIR`` runs case
``k = 0 .. K-1`` of the family (:mod:`ipgsim.scenarios.families`) with every method (and a
``policy``'s, named by its label) and writes, per method and per *shard* of ``B``
consecutive cases (``first``..``last``, inclusive), into ``DIR``
``episodes-<scenario>-<method>-s<S>-<first:05d>-<last:05d>.parquet``, the same named
``trajectories-...``, and ``manifest.json``.

``episodes-*`` (:data:`EPISODE_SCHEMA`): one row per episode, ordered by ``case_id``: the
case, the outcome, times to goal (s), path lengths and clearances (m), solver figures, the
case as scenario-file YAML. Wall-clock figures are left out of the shards, so equal seeds
give byte-identical shards; they are in the manifest. ``trajectories-*``:
:data:`ipgsim.storage.run_folder.TRAJECTORY_SCHEMA`, the episodes concatenated in
``case_id`` order, ``(scenario, method)`` joining with the episodes' ``(case_name,
method)``. ``manifest.json``: the dataset's definition, its shards with sha256, the versions
(:func:`ipgsim.runtime.provenance.versions`), the executor and timestamps, rewritten
atomically after every finished shard. Every column and key: docs/data-formats.md,
"Datasets".

:func:`load_dataset` reads a dataset back as two tables, :func:`load_episode` one episode as
an :class:`~ipgsim.sim.Episode` (for :mod:`ipgsim.viz`: ``ipgsim plot DIR --episode K``).

Shards are written atomically (temporary file + ``os.replace``) by the worker that computed
them (or, for a remote Dask scheduler, returned as bytes and written here), one task per
shard, so no two workers ever write one file. ``resume`` keeps every shard the manifest lists
whose files are present with the recorded sha256 and computes the rest; shards are
deterministic, so an interrupted and resumed dataset is identical to an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import functools
import hashlib
import json
import logging
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import yaml

from ipgsim.analysis.experiments import PolicyRun, check_label, policy_identity, run_case
from ipgsim.analysis.metrics import (
    min_clearance,
    min_obstacle_clearance,
    path_jerk,
    path_length,
    personal_space_time,
)
from ipgsim.core.perception import visibility
from ipgsim.runtime.compile_cache import default_cache
from ipgsim.runtime.executors import Executor, SerialExecutor, check_jobs, make_executor
from ipgsim.runtime.process import worker_setup
from ipgsim.runtime.provenance import versions
from ipgsim.scenarios import schema
from ipgsim.scenarios.families import Family, case_seed, family_names, file_family, get_family
from ipgsim.scenarios.model import (
    AS_SCENARIO,
    PLANNER_NAMES,
    Scenario,
    ScenarioError,
    check_methods,
    did_you_mean,
    split_methods,
)
from ipgsim.scenarios.schema import read_scenario_data, resolve_scenario_path
from ipgsim.sim.lockstep import choose_engine, run_lockstep
from ipgsim.sim.loop import Episode, SimConfig, run
from ipgsim.sim.outcome import OutcomeRules, check_time_limit, goal_distances, overlaps, steps_in
from ipgsim.storage import run_folder
from ipgsim.storage.run_folder import MAX_SEED

log = logging.getLogger(__name__)


FORMAT = "ipgsim-dataset"


# The episode table's format (what each version added: docs/data-formats.md, "Datasets"). A
# dataset of another format is not resumed (its shards have other columns).
FORMAT_VERSION = 3


MANIFEST = "manifest.json"


MAX_COUNT = 10_000_000  # cases in one dataset: a larger one is several datasets (seeds)


ENGINES = ("loop", "lockstep")


#: The methods of a dataset: each planner driving all agents, and ``AS_SCENARIO``, which
#: keeps each agent's planner as the scenario (family) names it (``hetero_vanilla``: IPG and
#: vanilla).
DATASET_METHODS = (*PLANNER_NAMES, AS_SCENARIO)


STUCK_SPEED = 0.2  # m/s


EPISODE_SCHEMA = pa.schema(
    [
        ("scenario", pa.string()),
        ("case_id", pa.int32()),
        ("case_name", pa.string()),
        ("dataset_seed", pa.int64()),
        ("case_seed", pa.int64()),
        ("method", pa.string()),
        ("n_agents", pa.int32()),
        ("n_steps", pa.int32()),
        ("ts", pa.float64()),
        ("time_limit", pa.float64()),
        ("status", pa.string()),
        ("completion_time", pa.float64()),
        ("end_time", pa.float64()),
        ("collision_time", pa.float64()),
        ("collision_kind", pa.string()),
        ("collisions", pa.int32()),
        ("arrived", pa.int32()),
        ("time_to_goal", pa.list_(pa.float64())),
        ("time_to_goal_mean", pa.float64()),
        ("time_to_goal_max", pa.float64()),
        ("goal_distance_end", pa.list_(pa.float64())),
        ("path_length", pa.list_(pa.float64())),
        ("path_length_total", pa.float64()),
        ("min_distance", pa.float64()),
        ("min_obstacle_distance", pa.float64()),
        ("stuck_time", pa.float64()),
        ("jerk_mean", pa.list_(pa.float64())),
        ("personal_space_time", pa.list_(pa.float64())),
        ("solver_iterations_mean", pa.float64()),
        ("solver_iterations_max", pa.int32()),
        ("converged_fraction", pa.float64()),
        ("fallback_steps", pa.int32()),
        ("faults", pa.int32()),
        ("violation_max", pa.float64()),
        ("safety", pa.list_(pa.float64())),
        ("failure", pa.string()),
        ("scenario_yaml", pa.string()),
    ]
)


class DatasetError(ValueError):
    """A dataset request that cannot be carried out (reported in one line)."""


@dataclass(frozen=True)
class DatasetSpec:
    """What a dataset holds. ``options``: family options as sorted ``(key, value)`` pairs
    (``agents``, ``jitter``); ``time_limit``: run and judge every case this long (s; default
    each case's own); ``engine``: ``loop`` (one episode at a time, :func:`ipgsim.sim.run`) or
    ``lockstep`` (a shard's episodes stepped together, their solves in one batched call;
    :mod:`ipgsim.sim.lockstep`), or ``auto``, resolved when the spec is made by
    :func:`ipgsim.sim.lockstep.choose_engine` (the definition records the resolved one). Errors
    name the settings as ``ipgsim generate``'s options (``--count`` for ``count``).
    ``base``: a scenario file's contents; the cases are then jittered copies of it
    (:func:`ipgsim.scenarios.families.file_family`, option ``jitter``) and ``scenario`` is its name
    (:meth:`from_file` sets both). The text goes into the definition, so a dataset of a
    file is the same on every machine and resumes only with the same file. ``policy``: your
    policy (an :class:`ipgsim.analysis.experiments.PolicyRun`) also drives one agent of every case,
    as the method ``policy.label``, beside ``methods`` (which may then be empty); each
    worker loads it from its reference."""

    scenario: str
    count: int
    seed: int = 0
    methods: tuple[str, ...] = ("ipg",)
    batch: int = 16
    options: tuple[tuple[str, Any], ...] = ()
    time_limit: float | None = None
    engine: str = "loop"
    sim: SimConfig = field(default_factory=lambda: SimConfig(record_plans=False))
    base: str | None = None
    policy: PolicyRun | None = None

    @property
    def runs(self) -> tuple[str, ...]:
        """The dataset's methods as its shards and episode rows name them: ``methods``, then
        the policy's label."""
        return (*self.methods, *([self.policy.label] if self.policy is not None else []))

    def __post_init__(self) -> None:
        methods = self.methods
        if isinstance(methods, str):  # "ipg,vanilla" as on the command line, not 3 letters
            methods = [m.strip() for m in methods.split(",") if m.strip()]
        # forgiving of case ("IPG"); an unknown name is left for validate() to report
        methods = [
            m.lower() if isinstance(m, str) and m.lower() in DATASET_METHODS else m for m in methods
        ]
        object.__setattr__(self, "methods", tuple(methods))
        if self.engine == "auto" and isinstance(self.batch, int | np.integer):
            object.__setattr__(self, "engine", choose_engine(self.batch))
        object.__setattr__(
            self,
            "options",
            tuple(sorted((k, v) for k, v in dict(self.options).items() if v is not None)),
        )

    @classmethod
    def from_file(cls, path: str | Path, **kw: Any) -> DatasetSpec:
        """A spec of jittered copies of the scenario file ``path`` (``kw``: the other fields);
        a :class:`DatasetError` for a file that cannot be read or is not a valid scenario."""

        try:
            path = resolve_scenario_path(path)
            read_scenario_data(path)  # the file's own errors: missing, not text, not YAML
            text = path.read_text(encoding="utf-8")
            name = file_family(text, str(path)).name
        except ScenarioError as e:
            raise DatasetError(e.one_line()) from None
        return cls(scenario=name, base=text, **kw)

    def family(self) -> Family:
        """The family the cases are drawn from: ``scenario``'s, or ``base``'s copies."""
        if self.base is None:
            return get_family(self.scenario)
        fam = file_family(self.base, f"the scenario file of {self.scenario!r}")
        if fam.name != self.scenario:
            raise ScenarioError(f"the scenario file is named {fam.name!r}, not {self.scenario!r}")
        return fam

    def validate(self) -> None:
        for name in ("count", "seed", "batch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise DatasetError(f"--{name} must be a whole number, not {v!r}")
        if self.count < 1:
            raise DatasetError("--count must be at least 1")
        if self.count > MAX_COUNT:  # the plan lists every shard up front
            raise DatasetError(f"--count must be at most {MAX_COUNT}, not {self.count}")
        if not 0 <= self.seed <= MAX_SEED:  # SeedSequence: >= 0; the seed column: int64
            raise DatasetError(f"--seed must be a whole number in 0..{MAX_SEED}, not {self.seed}")
        if self.batch < 1:
            raise DatasetError("--batch must be at least 1")
        if self.sim.max_time is not None:
            raise DatasetError(
                "sim.max_time is not used by datasets (every case runs to its time limit); "
                "set DatasetSpec.time_limit instead"
            )
        if not self.methods and self.policy is None:
            raise DatasetError("--methods needs at least one method")
        try:
            check_methods(self.methods, DATASET_METHODS)
        except ValueError as e:
            raise DatasetError(str(e)) from None
        if self.policy is not None:
            if not isinstance(self.policy, PolicyRun):
                raise DatasetError(
                    f"policy must be an ipgsim.analysis.experiments.PolicyRun, not {self.policy!r}"
                )
            try:
                check_label(self.policy.label, "--policy-label")
            except ValueError as e:
                raise DatasetError(str(e)) from None
            if self.policy.others not in (None, *DATASET_METHODS):
                raise DatasetError(
                    f"unknown --policy-others {self.policy.others!r}; valid: "
                    f"{', '.join(DATASET_METHODS)}"
                )
        if self.engine not in ENGINES:
            raise DatasetError(
                f"--engine must be one of auto, {', '.join(ENGINES)}, not {self.engine!r}"
            )
        if self.time_limit is not None:
            try:
                check_time_limit(self.time_limit, "--time-limit")
            except ValueError as e:
                raise DatasetError(str(e)) from None
        try:
            fam = self.family()
            unknown = [k for k, _ in self.options if k not in fam.options]
            if unknown:
                raise DatasetError(
                    f"option {unknown[0]!r} does not apply to {self.scenario!r}"
                    + (f" (it takes: {', '.join(fam.options)})" if fam.options else "")
                )
            first = fam.case(self.seed, 0, **dict(self.options))
        except ScenarioError as e:
            hint = ""
            if self.base is None and self.scenario not in family_names():
                hint = did_you_mean(self.scenario, family_names())
            raise DatasetError(str(e).replace("\n", "; ") + hint) from None

        agent = None if self.policy is None else self.policy.agent
        if agent is not None and (
            isinstance(agent, bool)
            or not isinstance(agent, int | np.integer)
            or not 0 <= agent < first.n_agents
        ):
            raise DatasetError(
                f"--policy-agent {agent} is not an agent of the cases of {self.scenario} "
                f"(agents 0..{first.n_agents - 1})"
            )
        if self.time_limit is not None and steps_in(self.time_limit, first.ts) < 1:
            raise DatasetError(
                f"--time-limit {self.time_limit:g} s is shorter than one step "
                f"({first.ts:g} s) of {self.scenario!r}"
            )

    def definition(self) -> dict[str, Any]:
        """The JSON form of everything that determines the shards' content (``base`` only
        where there is one: the definitions of earlier datasets have no such key; ``policy``
        likewise: :func:`ipgsim.analysis.experiments.policy_identity`)."""

        return {
            "scenario": self.scenario,
            **({"base": self.base} if self.base is not None else {}),
            "family_version": self.family().version,
            "options": dict(self.options),
            "seed": self.seed,
            "count": self.count,
            "methods": list(self.methods),
            "batch": self.batch,
            "time_limit": self.time_limit,
            "engine": self.engine,
            "sim": run_folder.jsonable(dataclasses.asdict(self.sim)),
            **({"policy": policy_identity(self.policy)} if self.policy is not None else {}),
        }

    def case(self, k: int) -> Scenario:
        """Case ``k`` (every agent with its family's planner; the time limit applied)."""
        sc = self.family().case(self.seed, k, **dict(self.options))
        if self.time_limit is not None:
            sc = replace(sc, time_limit=self.time_limit)
        return sc

    def shards(self) -> list[ShardTask]:
        """The shard plan: batches of ``batch`` consecutive cases, for each method."""
        out = []
        for a in range(0, self.count, self.batch):
            b = min(a + self.batch, self.count)
            out.extend(ShardTask(self, m, a, b) for m in self.runs)
        return out


@dataclass(frozen=True)
class ShardTask:
    """Cases ``first <= k < stop`` of ``spec`` run with ``method``. ``out``: folder the
    worker writes the shard into (None: return the file contents instead)."""

    spec: DatasetSpec
    method: str
    first: int
    stop: int
    out: str | None = None

    @property
    def name(self) -> str:
        s = self.spec
        return f"{s.scenario}-{self.method}-s{s.seed}-{self.first:05d}-{self.stop - 1:05d}"

    @property
    def files(self) -> dict[str, str]:
        return {kind: f"{kind}-{self.name}.parquet" for kind in ("episodes", "trajectories")}


def _collisions(ep: Episode) -> int:
    """Distinct colliding agent pairs plus agent-obstacle and agent-boundary contacts."""
    sc = ep.scenario
    radii = np.array([a.radius for a in sc.params])
    tol = ep.rules.collision_tol
    events: set[tuple] = set()
    for x in np.asarray(ep.states)[1:]:
        o = overlaps(x, radii, sc.world)
        i, j = np.nonzero(np.triu(o["pairs"] > tol, 1))
        events.update(("a", int(a), int(b)) for a, b in zip(i, j, strict=True))
        if o["obstacles"].size:
            a, m = np.nonzero(o["obstacles"] > tol)
            events.update(("o", int(p), int(q)) for p, q in zip(a, m, strict=True))
        events.update(("b", int(a)) for a in np.flatnonzero(o["boundary"] > tol))
    return len(events)


def _stuck_time(ep: Episode) -> float:
    st = np.asarray(ep.states)[1:]
    if not len(st):
        return 0.0
    far = np.linalg.norm(st[..., :2] - ep.scenario.goals[:, :2], axis=-1) > ep.rules.arrive_tol
    slow = np.abs(st[..., 3]) < STUCK_SPEED
    return float((slow & far).sum(axis=0).max() * ep.scenario.ts)


def episode_record(ep: Episode, spec: DatasetSpec, k: int, method: str) -> dict[str, Any]:
    """The :data:`EPISODE_SCHEMA` row of case ``k`` run with ``method``."""
    sc = ep.scenario
    o = ep.outcome()
    radii = np.array([a.radius for a in sc.params])
    clear = min_clearance(np.asarray(ep.states), radii)
    obs = min_obstacle_clearance(ep.states, ep.scenario)
    length = path_length(np.asarray(ep.states))
    arr = [run_folder.finite_or_none(t) for t in o.arrival_times]
    got = [t for t in arr if t is not None]
    # the solver figures are the planning agents': a policy's agent has no solver
    planned = [i for i in range(sc.n_agents) if ep.planner_of(i) != "external"]
    it = np.asarray(ep.iterations)[:, planned]
    converged = np.asarray(ep.converged)[:, planned]
    violation = np.asarray(ep.violation)[:, planned]
    fallback = np.asarray(ep.fallback)[:, planned]
    return {
        "scenario": spec.scenario,
        "case_id": k,
        "case_name": sc.name,
        "dataset_seed": spec.seed,
        "case_seed": case_seed(spec.seed, k),
        "method": method,
        "n_agents": sc.n_agents,
        "n_steps": ep.n_steps,
        "ts": sc.ts,
        "time_limit": o.time_limit,
        "status": o.status,
        "completion_time": run_folder.finite_or_none(o.completion_time),
        "end_time": float(o.end_time),
        "collision_time": round(o.collision.step * sc.ts, 10) if o.collision else None,
        "collision_kind": o.collision.kind if o.collision else None,
        "collisions": _collisions(ep),
        "arrived": len(got),
        "time_to_goal": arr,
        "time_to_goal_mean": float(np.mean(got)) if got else None,
        "time_to_goal_max": float(max(got)) if got and len(got) == len(arr) else None,
        "goal_distance_end": [
            float(v) for v in goal_distances(np.asarray(ep.states[-1]), sc.goals)
        ],
        "path_length": [float(v) for v in length],
        "path_length_total": float(np.sum(length)),
        "min_distance": float(np.min(clear)) if len(clear) else math.inf,
        "min_obstacle_distance": float(np.min(obs)),
        "stuck_time": _stuck_time(ep),
        "jerk_mean": [float(v) for v in path_jerk(ep.states, sc.ts)],
        "personal_space_time": [float(v) for v in personal_space_time(ep.states, radii, sc.ts)],
        "solver_iterations_mean": float(it.mean()) if it.size else 0.0,
        "solver_iterations_max": int(it.max()) if it.size else 0,
        "converged_fraction": float(np.mean(converged)) if it.size else None,
        "fallback_steps": int(fallback.any(axis=1).sum()) if it.size else 0,
        "faults": int(np.asarray(ep.faults).sum()) if ep.faults is not None else 0,
        "violation_max": run_folder.finite_or_none(np.max(violation)) if it.size else None,
        "safety": [a.safety for a in sc.params],
        "failure": ep.failure,
        "scenario_yaml": yaml.safe_dump(
            schema.scenario_to_dict(sc), sort_keys=False, default_flow_style=None
        ),
    }


def parquet_bytes(table: pa.Table) -> bytes:
    """``table`` as Parquet file contents (deterministic for equal tables and versions)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def run_episodes(scenarios: Sequence[Scenario], config: SimConfig, engine: str) -> list[Episode]:
    """Run the cases one after another (``loop``) or stepped together (``lockstep``)."""
    if engine == "lockstep":
        return run_lockstep(list(scenarios), config)

    return [run(sc, config) for sc in scenarios]


def run_shard(task: ShardTask) -> dict[str, Any]:
    """Run a shard's episodes and write (or return) its two files. Returns the shard's
    manifest entry (plus ``data``: the file contents, when ``task.out`` is None)."""
    spec = task.spec
    t0 = time.perf_counter()
    cases = [spec.case(k) for k in range(task.first, task.stop)]
    if task.method in DATASET_METHODS and task.method != AS_SCENARIO:
        cases = [sc.with_method(task.method) for sc in cases]
    config = replace(spec.sim, max_time=None)
    if spec.policy is not None and task.method == spec.policy.label:  # one at a time
        episodes = [spec.policy.episode(sc, config) for sc in cases]
    else:
        episodes = run_episodes(cases, config, spec.engine)
    sim_wall = time.perf_counter() - t0
    rows, trajs = [], []
    for k, ep in zip(range(task.first, task.stop), episodes, strict=True):
        rows.append(episode_record(ep, spec, k, task.method))
        trajs.append(run_folder.trajectory_table(ep, task.method, case_seed(spec.seed, k)))
    tables = {
        "episodes": pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA),
        "trajectories": pa.concat_tables(trajs),
    }
    entry: dict[str, Any] = {
        "name": task.name,
        "method": task.method,
        "first": task.first,
        "last": task.stop - 1,
    }
    data = {}
    for kind, table in tables.items():
        blob = parquet_bytes(table)
        entry[kind] = {
            "file": task.files[kind],
            "rows": table.num_rows,
            "bytes": len(blob),
            "sha256": hashlib.sha256(blob).hexdigest(),
        }
        data[kind] = blob
    if task.out is not None:
        for kind, blob in data.items():
            _write_bytes(Path(task.out) / task.files[kind], blob)
    else:
        entry["data"] = data
    entry["wall_s"] = round(time.perf_counter() - t0, 3)
    entry["sim_wall_s"] = round(sim_wall, 3)
    entry["steps"] = int(sum(ep.n_steps for ep in episodes))
    entry["worker"] = f"{platform.node()}:{os.getpid()}"
    return entry


def _write_bytes(path: Path, blob: bytes) -> None:
    with run_folder.atomic_path(path) as tmp:
        tmp.write_bytes(blob)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _verified(out: Path, entry: dict[str, Any]) -> bool:
    for kind in ("episodes", "trajectories"):
        f = entry.get(kind) or {}
        p = out / f.get("file", "")
        if not f.get("file") or not p.is_file() or sha256_file(p) != f.get("sha256"):
            return False
    return True


def read_manifest(out: str | Path) -> dict[str, Any] | None:
    """The manifest in folder ``out``, None if it has none; ``ValueError`` if it cannot be
    parsed or is not a JSON object."""
    p = Path(out) / MANIFEST
    if not p.is_file():
        return None
    m = json.loads(p.read_text())
    if not isinstance(m, dict):
        raise ValueError(f"a manifest is a JSON object, not {type(m).__name__}")
    return m


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def check_out(
    spec: DatasetSpec, out: str | Path, resume: bool = False, force: bool = False
) -> dict[str, Any] | None:
    """Check ``spec`` and the output folder before any work; returns the manifest already
    in ``out`` (None if there is none). Raises :class:`DatasetError`."""
    spec.validate()
    if resume and force:  # one keeps the finished shards, the other deletes them
        raise DatasetError(
            "--resume keeps a dataset's finished shards and --force deletes them: pass one"
        )
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {out} exists and is not a folder")
    if out.is_dir():  # found now, not as an OS error once the shards before it are computed
        names = [MANIFEST, *sorted(_planned_files(spec.shards()))]
        blocked = [out / n for n in names if (out / n).exists() and not (out / n).is_file()]
        if blocked:
            raise DatasetError(
                f"{blocked[0]} is a folder (or another non-file) where the dataset writes a "
                "file; move it away"
            )
    try:
        old = read_manifest(out)
    except (OSError, ValueError) as e:
        if force:  # replaced whatever it held: an empty manifest removes the shard files
            return {}
        raise DatasetError(f"{out / MANIFEST} cannot be read ({e}); use --force") from None
    if old is None or force:
        return old
    if not resume:
        raise DatasetError(
            f"{out} already holds a dataset; pass --resume to complete it or --force to replace it"
        )
    mine, theirs = spec.definition(), _upgraded(dict(old.get("definition", {})))
    mine.pop("count", None)
    theirs.pop("count", None)
    # another policy (an edited file, another object, agent or planners beside it, or one
    # added): the baselines' shards stand, the policy's are computed again
    stale, why = _changed_policy(mine.get("policy"), theirs.get("policy"))
    if stale:
        theirs["policy"] = mine["policy"]
    diff = _differences(mine, theirs)
    if diff:
        shown = "; ".join(diff[:3]) + (f"; {len(diff) - 3} more" if len(diff) > 3 else "")
        raise DatasetError(
            f"{out} holds a different dataset ({shown}); resume with its settings, or use "
            "another --out or --force"
        )
    fmt = old.get("format_version", FORMAT_VERSION)  # every manifest ipgsim wrote has one
    if fmt != FORMAT_VERSION:
        raise DatasetError(
            f"{out} holds a dataset of format {fmt}, written by another ipgsim version (this "
            f"one writes format {FORMAT_VERSION}, other columns): resume it with that "
            "version, or use another --out or --force"
        )
    if stale:
        old = {**old, "stale_methods": [stale], "stale_why": why}
    return old


def _changed_policy(mine: Any, theirs: Any) -> tuple[str | None, str]:
    """``(label, why)`` where a resume brings a policy other than the dataset's (its shards
    are then computed again under ``label``; a policy's old shards under another label
    leave the folder, as shards out of the plan do), else ``(None, "")``. A resume without
    the dataset's policy is not one of these: it is another dataset."""
    if not isinstance(mine, dict) or mine == theirs:
        return None, ""
    if not isinstance(theirs, dict):
        return mine.get("label"), "added"
    same = {**mine, "source_sha256": None} == {**theirs, "source_sha256": None}
    return mine.get("label"), "edited" if same else "another"


_UNSET = object()  # a key one of two definitions does not have


def _differences(mine: Any, theirs: Any, path: str = "") -> list[str]:
    """Where two definitions differ, as ``key.sub: theirs in the dataset, mine now``; a key
    either side lacks (a family option left off) counts as a difference."""
    if isinstance(mine, dict) and isinstance(theirs, dict):
        out: list[str] = []
        for k in [*mine, *(k for k in theirs if k not in mine)]:
            sub = f"{path}.{k}" if path else k
            out += _differences(mine.get(k, _UNSET), theirs.get(k, _UNSET), sub)
        return out
    if mine == theirs:
        return []
    if path == "base":  # a whole scenario file: say which side has one, not both texts
        have = {True: "a scenario file", False: "none"}
        if mine is _UNSET or theirs is _UNSET:
            return [
                f"base: {have[theirs is not _UNSET]} in the dataset, {have[mine is not _UNSET]} now"
            ]
        return ["base: the scenario file is not the one the dataset was drawn from"]
    if path == "policy" and (mine is _UNSET or theirs is _UNSET):  # one side has none

        def named(v: Any) -> str:
            return "none" if v is _UNSET else f"{v.get('name')!r} as {v.get('label')!r}"

        return [f"policy: {named(theirs)} in the dataset, {named(mine)} now"]

    def shown(v: Any) -> str:
        return "not set" if v is _UNSET else json.dumps(v)

    return [f"{path}: {shown(theirs)} in the dataset, {shown(mine)} now"]


# Planner settings added after datasets were first written, at the values that earlier
# versions used: every step's games were vmapped, and no ego avoided agents outside its game.
_SINCE = {"row_solves": "vmap", "max_obstacle_agents": 0}


def _upgraded(definition: dict[str, Any]) -> dict[str, Any]:
    """A definition written by an earlier version, with the settings added since
    (:data:`_SINCE`) at the values those versions used; every family was at version 1 before
    versions were recorded."""
    if "family_version" not in definition:
        definition = {**definition, "family_version": 1}
    planner = (definition.get("sim") or {}).get("planner")
    if isinstance(planner, dict) and any(k not in planner for k in _SINCE):
        sim = dict(definition["sim"])
        sim["planner"] = {**_SINCE, **planner}
        definition = {**definition, "sim": sim}
    return definition


def generate(
    spec: DatasetSpec,
    out: str | Path,
    executor: Executor | None = None,
    resume: bool = False,
    force: bool = False,
    on_shard: Callable[[dict[str, Any], int, int], None] | None = None,
    on_start: Callable[[int, int], None] | None = None,
    on_damaged: Callable[[list[str]], None] | None = None,
) -> dict[str, Any]:
    """Compute the dataset ``spec`` into folder ``out``; returns the manifest.

    An existing dataset in ``out`` is an error unless ``resume`` (keep its verified shards;
    its definition must match ``spec`` except ``count``) or ``force`` (delete it first).
    ``on_start(episodes_total, episodes_done)`` is called once the plan is known,
    ``on_shard(entry, episodes_done, episodes_total)`` after every finished shard, and
    ``on_damaged(names)`` (on a resume, before any work) with the shards the manifest lists
    whose files are missing or do not match their sha256: they are computed again.
    """
    out = Path(out)
    old = check_out(spec, out, resume, force)
    created = [p for p in (out, *out.parents) if not p.exists()]  # deepest first
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _generate(
            spec, out, old, executor or SerialExecutor(), force, on_shard, on_start, on_damaged
        )
    except BaseException:
        # interrupted or failed before any shard was finished: no partial output is left. A
        # dataset this call began (none was there, or --force replaced it) goes, manifest
        # and all, or the folder would read as a dataset to resume; the folders this call
        # made go with it, a folder that was there stays with its other files. A resumed
        # dataset keeps the manifest it had.
        if (old is None or force) and not _finished_shards(out):
            # only what this call writes: the manifest and its planned shards (other files
            # in a folder that was there, even ones named like shards, are the user's)
            (out / MANIFEST).unlink(missing_ok=True)
            planned = _planned_files(spec.shards())
            _remove_shards(out, lambda name: name in planned)
            _remove_stale_tmp(out)
            with contextlib.suppress(OSError):
                for p in created:
                    p.rmdir()
        raise


def _finished_shards(out: Path) -> list:
    """The shards the manifest in ``out`` lists (none where it is missing or unreadable)."""
    try:
        return list((read_manifest(out) or {}).get("shards") or [])
    except (OSError, ValueError):
        return []


def _generate(
    spec: DatasetSpec,
    out: Path,
    old: dict[str, Any] | None,
    executor: Executor,
    force: bool,
    on_shard: Callable[[dict[str, Any], int, int], None] | None,
    on_start: Callable[[int, int], None] | None,
    on_damaged: Callable[[list[str]], None] | None = None,
) -> dict[str, Any]:
    if old is not None and force:
        _remove_dataset(out, old)
        old = None
    plan = spec.shards()
    done: dict[str, dict[str, Any]] = {}
    if old is not None:
        stale = set(old.get("stale_methods") or ())  # another policy's: computed again
        kept = [t for t in plan if t.method not in stale]
        names = {t.name for t in kept}
        listed = [e for e in old.get("shards", []) if e["name"] in names]
        done = {e["name"]: e for e in listed if _verified(out, e)}
        damaged = [e["name"] for e in listed if e["name"] not in done]
        if damaged:
            log.info("dataset %s: %d damaged shards are computed again", out, len(damaged))
            if on_damaged:
                on_damaged(damaged)
        # a resume with another --count splits the cases into other shards: shard files out
        # of the plan go (listed or not: one may have been written just before an
        # interruption), or a reader of the folder would count their episodes twice; so do
        # an edited policy's, lest a reader take its old shards for the new ones
        planned = _planned_files(kept)
        _remove_shards(out, lambda name: name not in planned)
    _remove_stale_tmp(out)
    order = {t.name: i for i, t in enumerate(plan)}
    todo = [t for t in plan if t.name not in done]
    local = getattr(executor, "shared_fs", True)
    tasks = [replace(t, out=str(out) if local else None) for t in todo]
    total = spec.count * len(spec.runs)
    n_done = sum(e["last"] - e["first"] + 1 for e in done.values())
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "definition": spec.definition(),
        **{k: v for k, v in spec.definition().items() if k not in ("sim", "base", "policy")},
        "methods": list(spec.runs),  # the shards' methods: the policy's label too
        **({"policy": spec.policy.describe()} if spec.policy is not None else {}),
        "shards": sorted(done.values(), key=lambda e: order[e["name"]]),
        "complete": not todo,
        "versions": versions(),
        "executor": executor.describe(),
        "cache": default_cache(),
        "created": (old or {}).get("created", _now()),
        "updated": _now(),
    }
    run_folder.write_json(out / MANIFEST, manifest)
    if on_start:
        on_start(total, n_done)
    t0 = time.perf_counter()
    for _, entry in executor.map_unordered(run_shard, tasks):
        data = entry.pop("data", None)
        if data is not None:
            for kind, blob in data.items():
                if hashlib.sha256(blob).hexdigest() != entry[kind]["sha256"]:
                    raise DatasetError(f"shard {entry['name']}: contents do not match sha256")
                _write_bytes(out / entry[kind]["file"], blob)
        manifest["shards"].append(entry)
        manifest["shards"].sort(key=lambda e: order[e["name"]])
        manifest["updated"] = _now()
        run_folder.write_json(out / MANIFEST, manifest)
        n_done += entry["last"] - entry["first"] + 1
        if on_shard:
            on_shard(entry, n_done, total)
    manifest["complete"] = True
    manifest["wall_s"] = round(time.perf_counter() - t0, 3)
    manifest["updated"] = _now()
    run_folder.write_json(out / MANIFEST, manifest)
    return manifest


def _remove_dataset(out: Path, manifest: dict[str, Any]) -> None:
    for e in manifest.get("shards", []):
        for kind in ("episodes", "trajectories"):
            f = (e.get(kind) or {}).get("file")
            if f:
                (out / f).unlink(missing_ok=True)
    for pattern in ("episodes-*.parquet", "trajectories-*.parquet"):
        for p in out.glob(pattern):
            if p.is_file():  # a folder so named is not a shard
                p.unlink()
    (out / MANIFEST).unlink(missing_ok=True)


def _planned_files(plan: Sequence[ShardTask]) -> set[str]:
    return {f for t in plan for f in t.files.values()}


def _remove_shards(out: Path, which: Callable[[str], bool]) -> None:
    """Delete the files in ``out`` named like shards for which ``which(name)`` holds."""
    for pattern in ("episodes-*.parquet", "trajectories-*.parquet"):
        for p in out.glob(pattern):
            if which(p.name) and p.is_file():
                p.unlink()


def _remove_stale_tmp(out: Path) -> None:
    for p in out.glob(".*.tmp.parquet"):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def load_dataset(out: str | Path, verify: bool = True) -> tuple[pa.Table, pa.Table]:
    """The dataset in ``out`` as two tables ``(episodes, trajectories)``, shards in manifest
    order (by first case, then by method as listed); ``verify`` checks every file's sha256
    first. An incomplete dataset (an interrupted ``generate``) gives the episodes finished so
    far, with a logged warning."""
    out = Path(out)
    m = read_manifest(out)
    if m is None:
        raise DatasetError(f"{out}: no {MANIFEST}")
    eps, trs = [], []
    for e in m["shards"]:
        if verify and not _verified(out, e):
            raise DatasetError(f"{out}: shard {e['name']} is missing or corrupt")
        eps.append(pq.read_table(out / e["episodes"]["file"]))
        trs.append(pq.read_table(out / e["trajectories"]["file"]))
    if not m.get("complete"):
        done = sum(e["episodes"]["rows"] for e in m["shards"])
        planned = m.get("count", 0) * len(m.get("methods", ()))
        log.warning(
            "%s is an incomplete dataset (%d of %d episodes); 'ipgsim generate ... --resume' "
            "with its options completes it",
            out,
            done,
            planned,
        )
    if not eps:
        return EPISODE_SCHEMA.empty_table(), run_folder.TRAJECTORY_SCHEMA.empty_table()
    return pa.concat_tables(eps), pa.concat_tables(trs)


def load_episode(
    out: str | Path, case: int | str, method: str | None = None, verify: bool = True
) -> Episode:
    """One episode of the dataset in ``out`` as an :class:`~ipgsim.sim.Episode`, for
    :mod:`ipgsim.viz` (``ipgsim plot DATASET --episode``) and :mod:`ipgsim.sim.outcome`.

    ``case`` is the episode's ``case_id`` (an int, or a string of digits) or its
    ``case_name`` (``narrow_way_s0_0017``); ``method`` may be left out when the dataset has
    one. Only that episode's shard is read (``verify``: its two files' sha256 checked
    first). The scenario comes from the row's ``scenario_yaml``, states and controls from the
    trajectories, the outcome rules from the dataset's simulation settings, ``failure`` from
    the row; ``visible`` is computed again from the states by the scenario's perception, the
    rule the run itself applied. A dataset records neither plans nor per-step solver figures:
    ``plans`` and ``predictions`` are None, ``iterations`` is -1 and ``violation``, ``cost``
    and ``solve_ms`` NaN throughout. ``info``: ``method``, ``seed`` (the case's), ``case_id``,
    ``dataset`` (the folder), ``status`` (as the episode table records it) and, for a
    policy's episode, ``external`` (the agent it drove). Raises
    :class:`DatasetError` (one line) for an unknown episode or method and for damaged files.
    """

    out = Path(out)
    try:
        m = read_manifest(out)
    except ValueError as e:
        raise DatasetError(f"{out}: {MANIFEST} cannot be read ({e})") from None
    if m is None:
        raise DatasetError(f"{out}: no {MANIFEST}; not a dataset folder")
    methods = list(m.get("methods") or [])
    if method is None:
        if len(methods) != 1:
            raise DatasetError(f"{out} holds the methods {', '.join(methods)}; name one (--method)")
        method = methods[0]
    elif method not in methods:
        raise DatasetError(f"{out} holds no method {method!r}; it holds {', '.join(methods)}")
    name = str(case).strip()
    prefix = f"{m.get('scenario')}_s{m.get('seed')}_"
    tail = name[len(prefix) :]

    def digits(text: str) -> bool:  # "²".isdigit() is True, and int() refuses it
        return text.isascii() and text.isdigit()

    if isinstance(case, bool):
        raise DatasetError(f"an episode is a case id or name, not {case!r}")
    if isinstance(case, int | np.integer) or digits(name):
        k = int(name)
    elif name.startswith(prefix) and digits(tail):
        k = int(tail)
    else:
        raise DatasetError(
            f"no episode {name!r} in {out}: give a case id (0..{m.get('count', 0) - 1}) or a "
            f"case name such as {prefix}0000"
        )
    try:
        found = [e for e in m["shards"] if e["method"] == method and e["first"] <= k <= e["last"]]
        for e in found:  # what is read of it below
            _ = (e["name"], e["episodes"]["file"], e["trajectories"]["file"])
    except (KeyError, TypeError) as e:
        raise DatasetError(f"{out}: {MANIFEST} is damaged (its shards lack {e})") from None
    shard = found[0] if found else None
    if shard is None:
        count = int(m.get("count", 0))
        why = (
            f"case ids run 0..{count - 1}"
            if not 0 <= k < count
            else "its shard is not finished yet ('ipgsim generate ... --resume' completes it)"
        )
        raise DatasetError(f"no episode {k} of {method} in {out}: {why}")
    if verify and not _verified(out, shard):
        raise DatasetError(f"{out}: shard {shard['name']} is missing or corrupt")
    try:
        eps = pq.read_table(out / shard["episodes"]["file"])
        trs = pq.read_table(out / shard["trajectories"]["file"])
    except (OSError, pa.ArrowException) as e:
        raise DatasetError(f"{out}: shard {shard['name']} cannot be read ({e})") from None
    rows = [r for r in eps.to_pylist() if r["case_id"] == k]
    if len(rows) != 1:
        raise DatasetError(f"{out}: shard {shard['name']} holds {len(rows)} rows of case {k}")
    row = rows[0]
    try:
        sc = schema.scenario_from_data(yaml.safe_load(row["scenario_yaml"]))
        rules = OutcomeRules(**m["definition"]["sim"]["rules"])
    except (ScenarioError, KeyError, TypeError, ValueError, yaml.YAMLError) as e:
        raise DatasetError(f"{out}: case {k} cannot be rebuilt ({e})") from None
    mine = trs.filter(pc.equal(trs.column("scenario"), row["case_name"]))
    n, k1 = sc.n_agents, int(row["n_steps"]) + 1
    step = mine.column("step").to_numpy()
    agent = mine.column("agent").to_numpy()
    cover = np.zeros((k1, n), int)
    if len(step) and (step.min() < 0 or step.max() >= k1 or agent.min() < 0 or agent.max() >= n):
        cover = None
    else:
        np.add.at(cover, (step, agent), 1)
    if cover is None or not (cover == 1).all():
        raise DatasetError(
            f"{out}: the trajectories of {row['case_name']} ({method}) are not one row per step "
            f"and agent ({k1} x {n})"
        )
    states = np.empty((k1, n, 4))
    controls = np.empty((k1, n, 2))
    for c, col in enumerate(("x", "y", "theta", "v")):
        states[step, agent, c] = mine.column(col).to_numpy()
    for c, col in enumerate(("accel", "yaw_rate")):
        controls[step, agent, c] = mine.column(col).to_numpy()
    radii = np.array([a.radius for a in sc.params])
    wa = sc.world.arrays()  # as the closed loop computes it
    visible = np.array(
        [np.asarray(visibility(x, radii, wa, sc.perception)) for x in states[:-1]], bool
    ).reshape(k1 - 1, n, n)
    K = k1 - 1
    pol = m.get("policy") if isinstance(m.get("policy"), dict) else None
    pol = pol if pol and pol.get("label") == method and "agent" in pol else None
    return Episode(
        scenario=sc,
        states=states,
        controls=controls[:-1],
        plans=None,
        predictions=None,
        visible=visible,
        iterations=np.full((K, n), -1, np.int32),
        converged=np.zeros((K, n), bool),
        violation=np.full((K, n), np.nan),
        cost=np.full((K, n), np.nan),
        fallback=np.zeros((K, n), bool),
        solve_ms=np.full((K, n), np.nan),
        rules=rules,
        failure=row.get("failure"),
        info={
            "method": method,
            "seed": row.get("case_seed"),
            "case_id": k,
            "dataset": str(out),
            "status": row.get("status"),
            **({"external": [int(pol["agent"])]} if pol else {}),
        },
    )


def spec_from_options(
    scenario: str,
    count: int,
    seed: int,
    methods: str | Sequence[str],
    batch: int,
    agents: int | None = None,
    jitter: float | None = None,
    time_limit: float | None = None,
    engine: str = "auto",
    sim: SimConfig | None = None,
    policy: PolicyRun | None = None,
) -> DatasetSpec:
    """A validated :class:`DatasetSpec` from command-line values (``methods`` comma
    separated; ``engine = "auto"`` resolved by :func:`ipgsim.sim.lockstep.choose_engine`).
    ``scenario`` is a family or built-in name, or a scenario file (:meth:`DatasetSpec.from_file`:
    a path that exists or ends in ``.yaml``, ``.yml`` or ``.json``). ``methods`` may be
    empty (``""``) where a ``policy`` gives the dataset its runs."""
    if isinstance(methods, str) and not methods.strip() and policy is not None:
        ms: list[str] = []
    elif isinstance(methods, str):
        try:
            ms = split_methods(methods)
        except ValueError as e:
            raise DatasetError(str(e)) from None
    else:
        ms = list(methods)
    path = Path(scenario)
    if scenario not in family_names() and scenario.lower() in family_names() and not path.exists():
        scenario = scenario.lower()  # a family's name in any case (CIRCLE_SWAP)
    # a family or built-in name wins over a stray file of that name in the current folder
    is_file = path.suffix.lower() in (".yaml", ".yml", ".json") or (
        path.is_file() and scenario not in family_names()
    )
    make = functools.partial(DatasetSpec.from_file, path) if is_file else DatasetSpec
    spec = make(
        **({} if is_file else {"scenario": scenario}),
        count=count,
        seed=seed,
        methods=tuple(ms),
        batch=batch,
        options=(("agents", agents), ("jitter", jitter)),
        time_limit=time_limit,
        engine=engine,
        sim=sim or SimConfig(record_plans=False),
        policy=policy,
    )
    spec.validate()
    return spec


def open_executor(
    jobs: int | None = None, dask: str | None = None, dask_timeout: float = 10.0
) -> Executor:
    """The executor of ``--jobs`` / ``--dask`` / ``--dask-timeout`` (seconds to wait for a
    scheduler to answer): ``--dask local`` defaults to one worker per CPU, everything else to
    one process. With one local process the work runs here, with the workers' single-thread
    settings (so it shares their compilation cache entries)."""

    if jobs is not None and (not dask or dask == "local"):
        try:
            check_jobs(jobs)
        except ValueError as e:
            raise DatasetError(str(e)) from None
    if dask is not None and not dask.strip():  # an unset shell variable, not "no Dask"
        raise DatasetError("--dask needs 'local' or a scheduler address tcp://host:port")
    if not (math.isfinite(dask_timeout) and dask_timeout > 0):
        raise DatasetError(f"--dask-timeout must be a number of seconds > 0, not {dask_timeout}")
    if dask:
        try:
            return make_executor(jobs or (os.cpu_count() or 1), dask, dask_timeout=dask_timeout)
        except (OSError, ValueError, TimeoutError) as e:  # a bad address, nobody listening
            where = "start a local Dask cluster" if dask == "local" else f"reach --dask {dask}"
            raise DatasetError(f"cannot {where}: {e}") from None
    jobs = jobs or 1
    if jobs == 1:
        worker_setup()
    return make_executor(jobs)


@dataclass(frozen=True)
class CaseTask:
    """Some ``(case, method)`` runs of a bench, run one after another by one worker."""

    pairs: tuple[tuple[Scenario, str], ...]
    config: SimConfig
    time_limits: tuple[float, ...]
    policy: PolicyRun | None = None  # its label's runs are the policy's


def run_case_task(task: CaseTask) -> list:

    def one(sc: Scenario, m: str):
        if task.policy is not None and m == task.policy.label:
            return task.policy.run(sc, task.config, task.time_limits)
        return run_case(sc, m, task.config, task.time_limits)

    return [one(sc, m) for sc, m in task.pairs]


def run_cases(
    pairs: Sequence[tuple[Scenario, str]],
    config: SimConfig,
    time_limits: Sequence[float],
    executor: Executor | None = None,
    on_result: Callable[[Any], None] | None = None,
    policy: PolicyRun | None = None,
) -> dict[tuple[str, str], Any]:
    """Run ``(case, method)`` pairs on ``executor`` (several per task); returns their
    :class:`ipgsim.analysis.experiments.CaseResult` by ``(case name, method)``, the same whichever
    executor ran them. ``on_result`` sees each result as it arrives. With ``policy`` (an
    :class:`ipgsim.analysis.experiments.PolicyRun`), the pairs whose method is its label run it;
    each
    worker loads it from its reference."""
    executor = executor or SerialExecutor()
    per_task = 1 if executor.workers <= 1 else max(1, len(pairs) // (4 * executor.workers))
    tasks = [
        CaseTask(tuple(pairs[i : i + per_task]), config, tuple(time_limits), policy)
        for i in range(0, len(pairs), per_task)
    ]
    out = {}
    for _, results in executor.map_unordered(run_case_task, tasks):
        for r in results:
            out[(r.case, r.method)] = r
            if on_result:
                on_result(r)
    return out


def default_jobs() -> int:
    """The CPUs this process may run on (its affinity, where the system tells it; else the
    machine's): ``ipgsim generate``'s default ``--jobs``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # macOS, Windows
        return os.cpu_count() or 1


@dataclass(frozen=True)
class GeneratePlan:
    """What :func:`plan_generate` found: the validated ``spec``, the manifest already in the
    folder (``old``; None where there is none), the local worker processes to start
    (``jobs``; None: the executor's default, for a Dask scheduler) and the notes to show
    before the work (``note: ...`` lines)."""

    spec: DatasetSpec
    old: dict[str, Any] | None
    jobs: int | None
    notes: tuple[str, ...] = ()


def plan_generate(
    scenario: str,
    out: str | Path,
    count: int = 16,
    seed: int = 0,
    methods: str | Sequence[str] | None = None,
    batch: int = 16,
    jobs: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    force: bool = False,
    agents: int | None = None,
    jitter: float | None = None,
    time_limit: float | None = None,
    engine: str = "auto",
    sim: SimConfig | None = None,
    policy: PolicyRun | None = None,
) -> GeneratePlan:
    """``ipgsim generate``'s options checked before any work (a :class:`DatasetError` in
    one line for a bad one): the spec (:func:`spec_from_options`; ``methods`` None is
    ``ipg``, or none beside a ``policy``), the folder (:func:`check_out`), the notes on a
    resume and the local workers: ``jobs`` (default :func:`default_jobs`, unless ``dask``
    names a scheduler or ``local``) checked and cut to the shards to compute."""
    if methods is None:
        methods = "" if policy is not None else "ipg"
    spec = spec_from_options(
        scenario, count, seed, methods, batch, agents, jitter, time_limit, engine, sim, policy
    )
    old = check_out(spec, out, resume, force)
    notes = []
    if old is None and resume:
        # a mistyped --out would otherwise start a new dataset without a word
        notes.append(f"note: --resume: {out} holds no dataset yet; starting one there")
    for _label in (old or {}).get("stale_methods") or ():
        what = {
            "edited": f"the source of policy {_label!r} changed since {out} was started",
            "added": f"{out} had no policy yet",
            "another": f"{out} was started with another policy",
        }[old.get("stale_why", "edited")]
        notes.append(
            f"note: --resume: {what}; its shards are computed again, the other methods' are kept"
        )
    if jobs is None and not dask:
        jobs = default_jobs()
    # a scheduler nobody answers at is refused only after --dask-timeout
    if jobs is not None and (not dask or dask == "local"):
        try:
            check_jobs(jobs)
        except ValueError as e:
            raise DatasetError(str(e)) from None
        jobs = min(jobs, len(spec.shards()))  # no idle worker processes
    return GeneratePlan(spec, old, jobs, tuple(notes))


def generated_line(manifest: dict[str, Any], out: str | Path, kept: int) -> str:
    """The line that ends ``ipgsim generate``: the episodes and shards in ``out`` and, on a
    resume, how many of them (``kept``) were there before."""
    n = sum(e["episodes"]["rows"] for e in manifest["shards"])
    k = len(manifest["shards"])
    held = f"{n} episode{'s' * (n != 1)} in {k} shard{'s' * (k != 1)}"
    if not kept:
        return f"{held} written to {out}/ ({manifest['wall_s']:.1f} s)"
    if kept == n:
        return f"{out}/ already holds all {held}; nothing to compute"
    return (
        f"{held} in {out}/: {n - kept} computed now, {kept} kept from before "
        f"({manifest['wall_s']:.1f} s)"
    )


#: The outcomes :func:`outcome_tally` counts in columns of their own; any other (a solver
#: failure) is counted under ``other``.
TALLY_OUTCOMES = ("success", "deadlock", "collision")


def outcome_tally(out: str | Path) -> list[dict[str, Any]]:
    """Every episode of the dataset in ``out`` counted by method (in the manifest's order):
    ``method``, ``episodes``, one count per :data:`TALLY_OUTCOMES`, ``other`` and
    ``mean_completion_s`` (the mean completion time of the successes, s; None without one)."""
    out = Path(out)
    m = read_manifest(out) or {}
    columns = ["method", "status", "completion_time"]
    tables = [pq.read_table(out / e["episodes"]["file"], columns=columns) for e in m["shards"]]
    rows = pa.concat_tables(tables).to_pylist() if tables else []
    order = list(dict.fromkeys([*(m.get("methods") or []), *(r["method"] for r in rows)]))
    tally = []
    for method in order:
        mine = [r for r in rows if r["method"] == method]
        if not mine:
            continue
        times = [r["completion_time"] for r in mine if r["status"] == "success"]
        times = [t for t in times if t is not None and math.isfinite(t)]
        counts = {s: sum(r["status"] == s for r in mine) for s in TALLY_OUTCOMES}
        tally.append(
            {
                "method": method,
                "episodes": len(mine),
                **counts,
                "other": len(mine) - sum(counts.values()),
                "mean_completion_s": sum(times) / len(times) if times else None,
            }
        )
    return tally
