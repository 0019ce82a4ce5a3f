"""Trajectory data: write a closed-loop run to a folder and read it back exactly.

A run folder (:func:`write_run`) holds five files; every column, array, shape and unit is
listed in docs/data-formats.md, "Run folders":

``trajectories.parquet``
    One row per agent per recorded state, ``(K+1) * N`` rows ordered by ``step`` then
    ``agent`` (:data:`TRAJECTORY_SCHEMA`): positions (m), heading (rad), speed (m/s), and the
    controls applied *at* state ``k`` (m/s^2, rad/s; NaN at the last state).
``plans.npz``
    Planner records, uncompressed, loadable with ``allow_pickle=False``: ``plans (K, N, T+1,
    4)``, ``predictions (K, N, N, T+1, 4)`` (NaN: none; both absent when the run did not
    record plans), ``visible (K, N, N)`` and per-step solver figures ``(K, N)``
    (:data:`STAT_ARRAYS`; ``solve_ms`` in ms), plus any further array of the episode.
``eth_ucy.txt``
    The ETH/UCY raw format ``frame_id track_id pos_x pos_y`` (tab separated, no header);
    ``frame_id`` is the step index ``k`` (time ``k * Ts``), positions in metres as Python's
    round-trip ``repr``.
``scenario.yaml``
    The scenario in the scenario-file format (``ipgsim run DIR/scenario.yaml`` reruns it).
``summary.json``
    :func:`summary`, and under ``"run"`` what :func:`load_run` needs besides the arrays.

Every file is written atomically: to a temporary file in the same folder, then ``os.replace``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from ipgsim.analysis.metrics import (
    min_clearance,
    min_obstacle_clearance,
    path_jerk,
    path_length,
    personal_space_time,
)
from ipgsim.scenarios.model import Scenario
from ipgsim.scenarios.schema import scenario_from_data, scenario_to_dict
from ipgsim.sim.loop import Episode
from ipgsim.sim.outcome import OutcomeRules

FORMAT_VERSION = 1


TRAJECTORIES = "trajectories.parquet"


PLANS = "plans.npz"


ETH_UCY = "eth_ucy.txt"


SCENARIO = "scenario.yaml"


SUMMARY = "summary.json"


#: The largest seed a file can record: the ``seed`` columns are 64-bit integers.
MAX_SEED = 2**63 - 1


TRAJECTORY_SCHEMA = pa.schema(
    [
        ("scenario", pa.string()),
        ("method", pa.string()),
        ("seed", pa.int64()),
        ("step", pa.int32()),
        ("t", pa.float64()),
        ("agent", pa.int32()),
        ("planner", pa.string()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("theta", pa.float64()),
        ("v", pa.float64()),
        ("accel", pa.float64()),
        ("yaw_rate", pa.float64()),
    ]
)


_UMASK = os.umask(0)


os.umask(_UMASK)


STAT_ARRAYS = ("iterations", "converged", "violation", "cost", "fallback", "solve_ms")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same suffix); on success it replaces ``path``,
    on an exception it is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, data: Any) -> Path:
    """Write strict JSON (NaN and infinities become null) atomically."""
    return write_text(path, json.dumps(jsonable(data), indent=1, allow_nan=False) + "\n")


def jsonable(x: Any) -> Any:
    """``x`` as it reads back from strict JSON: dict keys as text, tuples and arrays as lists,
    NumPy numbers as Python ones, NaN and infinities as None, anything else as its text."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if x is None or isinstance(x, bool | int | float | str):
        return x
    return str(x)


def method_label(scenario: Scenario) -> str:
    """``ipg`` when every agent uses one planner, else the planners in order of first use
    joined with ``+`` (``ipg+vanilla``)."""
    return "+".join(dict.fromkeys(scenario.planners))


def _drivers_label(ep: Episode) -> str:
    """:func:`method_label` of what actually drove the agents, then ``external`` (a policy's
    agents, as the trajectories' ``planner`` column names them): ``ipg+external`` whichever
    agents are yours, so that one experiment has one label."""
    drivers = {ep.planner_of(i) for i in range(ep.scenario.n_agents)}
    planners = [p for p in dict.fromkeys(ep.scenario.planners) if p in drivers]
    return "+".join(planners + (["external"] if "external" in drivers else []))


def _meta(ep: Episode, key: str, default: Any = None) -> Any:
    return ep.info.get(key, default) if ep.info else default


def _check_label(method: Any, seed: Any) -> None:
    """Refuse a method label that is not text, or a seed the files' int64 column cannot hold
    (or that no sampler takes: seeds are >= 0), before anything is written."""
    if method is not None and not isinstance(method, str):
        raise TypeError(f"method must be text (a label such as 'ipg'), not {method!r}")
    if seed is not None and (
        isinstance(seed, bool)
        or not isinstance(seed, int | np.integer)
        or not 0 <= int(seed) <= MAX_SEED
    ):
        raise ValueError(f"seed must be a whole number in 0..{MAX_SEED} or None, not {seed!r}")


def trajectory_table(ep: Episode, method: str | None = None, seed: int | None = None) -> pa.Table:
    """The run as an Arrow table with :data:`TRAJECTORY_SCHEMA` (see the module docstring)."""
    _check_label(method, seed)
    sc = ep.scenario
    method = method or _meta(ep, "method") or _drivers_label(ep)
    seed = seed if seed is not None else _meta(ep, "seed")
    states = np.asarray(ep.states, float)
    k1, n = states.shape[:2]
    controls = np.full((k1, n, 2), np.nan)
    controls[: len(ep.controls)] = ep.controls
    step = np.repeat(np.arange(k1, dtype=np.int32), n)
    agent = np.tile(np.arange(n, dtype=np.int32), k1)
    flat = states.reshape(-1, 4)
    u = controls.reshape(-1, 2)
    rows = k1 * n
    cols = {
        "scenario": pa.array([sc.name] * rows, pa.string()),
        "method": pa.array([method] * rows, pa.string()),
        "seed": pa.array([seed] * rows, pa.int64()),
        "step": pa.array(step, pa.int32()),
        # rounded as every other time of the files is, so that t == 7.3 finds its rows
        "t": pa.array(np.round(step * sc.ts, 10), pa.float64()),
        "agent": pa.array(agent, pa.int32()),
        "planner": pa.array([ep.planner_of(int(i)) for i in agent], pa.string()),
        "x": pa.array(flat[:, 0]),
        "y": pa.array(flat[:, 1]),
        "theta": pa.array(flat[:, 2]),
        "v": pa.array(flat[:, 3]),
        "accel": pa.array(u[:, 0]),
        "yaw_rate": pa.array(u[:, 1]),
    }
    return pa.Table.from_arrays([cols[f.name] for f in TRAJECTORY_SCHEMA], schema=TRAJECTORY_SCHEMA)


def write_trajectories(
    ep: Episode, path: str | Path, method: str | None = None, seed: int | None = None
) -> Path:
    """Write :func:`trajectory_table` to a Parquet file atomically."""
    table = trajectory_table(ep, method, seed)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_trajectories(path: str | Path) -> tuple[np.ndarray, np.ndarray, pa.Table]:
    """States ``(K+1, N, 4)`` and controls ``(K, N, 2)`` from a trajectories file, and the
    table itself."""
    table = pq.read_table(path)
    step = table.column("step").to_numpy()
    agent = table.column("agent").to_numpy()
    k1, n = int(step.max()) + 1, int(agent.max()) + 1
    states = np.full((k1, n, 4), np.nan)
    controls = np.full((k1, n, 2), np.nan)
    for c, name in enumerate(("x", "y", "theta", "v")):
        states[step, agent, c] = table.column(name).to_numpy()
    for c, name in enumerate(("accel", "yaw_rate")):
        controls[step, agent, c] = table.column(name).to_numpy()
    return states, controls[:-1], table


def write_eth_ucy(ep: Episode, path: str | Path) -> Path:
    """ETH/UCY raw format (``frame_id track_id pos_x pos_y``, tab separated, no header)."""
    states = np.asarray(ep.states, float)
    lines = [
        f"{k}\t{i}\t{float(states[k, i, 0])!r}\t{float(states[k, i, 1])!r}"
        for k in range(len(states))
        for i in range(states.shape[1])
    ]
    return write_text(path, "\n".join(lines) + "\n")


def read_eth_ucy(path: str | Path) -> np.ndarray:
    """Positions ``(K+1, N, 2)`` from an ETH/UCY file written by :func:`write_eth_ucy`."""
    a = np.loadtxt(path, delimiter="\t", ndmin=2)
    frame, track = a[:, 0].astype(int), a[:, 1].astype(int)
    out = np.full((frame.max() + 1, track.max() + 1, 2), np.nan)
    out[frame, track] = a[:, 2:4]
    return out


def _episode_arrays(ep: Episode) -> dict[str, np.ndarray]:
    """Every array field of the episode except ``states`` and ``controls`` (those live in the
    trajectories file): the documented planner records plus any that later versions of
    :class:`Episode` add (such as ``faults``)."""
    out = {}
    for f in fields(Episode):
        v = getattr(ep, f.name)
        if f.name not in ("states", "controls") and isinstance(v, np.ndarray):
            out[f.name] = v
    return out


def _episode_scalars(ep: Episode) -> dict[str, Any]:
    """The JSON-able scalar fields of the episode (``wall_s``, ``failure``, ...)."""
    out = {}
    for f in fields(Episode):
        v = getattr(ep, f.name)
        if isinstance(v, bool | int | float | str) or (v is None and f.name not in _ARRAYISH):
            out[f.name] = v
    return out


_ARRAYISH = ("plans", "predictions", "faults")


def write_plans(ep: Episode, path: str | Path) -> Path:
    """Write the planner records (see the module docstring) as an ``.npz`` atomically."""
    arrays = _episode_arrays(ep)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    return Path(path)


def write_scenario(sc: Scenario, path: str | Path) -> Path:
    """``sc`` as a scenario file (YAML, every parameter spelled out), written atomically."""
    return write_text(
        path, yaml.safe_dump(scenario_to_dict(sc), sort_keys=False, default_flow_style=None)
    )


def finite_or_none(x: float | None) -> float | None:
    """``x`` as a Python float, or None where it is None, NaN or infinite (strict JSON)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"mean": None, "p50": None, "p95": None, "max": None}
    return {
        "mean": finite_or_none(x.mean()),
        "p50": finite_or_none(np.percentile(x, 50)),
        "p95": finite_or_none(np.percentile(x, 95)),
        "max": finite_or_none(x.max()),
    }


def summary(
    ep: Episode,
    method: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
) -> dict[str, Any]:
    """What happened in a run, as JSON-ready data.

    Keys: ``outcome`` (status, completion/end time, time limit, first collision), ``agents``
    (per agent: planner, safety ``s``, arrival time, minimum clearance to other bodies and to
    obstacles/boundary, path length, mean jerk (m/s^3), time with another body within 0.45 m
    (s), solver statistics), ``solver`` (over all agents and
    steps), and ``run`` (scenario, method, seed, Ts, horizon, sizes, outcome rules, wall time,
    format version).
    """
    sc = ep.scenario
    drivers = [ep.planner_of(i) for i in range(sc.n_agents)]  # "external": a policy's agent
    method = method or _meta(ep, "method") or _drivers_label(ep)
    seed = seed if seed is not None else _meta(ep, "seed")
    planned = np.array([i for i, d in enumerate(drivers) if d != "external"], int)
    o = ep.outcome(time_limit)
    radii = np.array([a.radius for a in sc.params])
    clear = min_clearance(np.asarray(ep.states), radii)
    obs = min_obstacle_clearance(ep.states, ep.scenario)
    length = path_length(np.asarray(ep.states))
    jerk = path_jerk(ep.states, sc.ts)
    personal = personal_space_time(ep.states, radii, sc.ts)

    def solver(sl) -> dict[str, Any]:
        it = np.asarray(ep.iterations)[:, sl]
        return {
            "iterations": _stats(it),
            "converged_fraction": finite_or_none(np.mean(ep.converged[:, sl])) if it.size else None,
            "fallback_steps": int(np.sum(ep.fallback[:, sl])),
            "violation_max": finite_or_none(np.max(ep.violation[:, sl])) if it.size else None,
            "solve_ms": _stats(np.asarray(ep.solve_ms)[:, sl]),
        }

    col = None
    if o.collision is not None:
        c = o.collision
        col = {
            "step": c.step,
            "time": round(c.step * sc.ts, 10),
            "kind": c.kind,
            "agents": list(c.agents),
            "depth": c.depth,
        }
    return {
        "outcome": {
            "status": o.status,
            "completion_time": o.completion_time,
            "end_time": o.end_time,
            "time_limit": o.time_limit,
            "collision": col,
            "reason": getattr(o, "reason", None),
        },
        "agents": [
            {
                "agent": i,
                "planner": drivers[i],
                "safety": a.params.safety,
                "radius": a.params.radius,
                "arrival_time": o.arrival_times[i],
                "min_clearance_agents": finite_or_none(clear[i]),
                "min_clearance_obstacles": finite_or_none(obs[i]),
                "path_length": float(length[i]),
                "jerk_mean": float(jerk[i]),
                "personal_space_time": float(personal[i]),
                "solver": solver(slice(i, i + 1)) if drivers[i] != "external" else None,
            }
            for i, a in enumerate(sc.agents)
        ],
        "solver": solver(planned),  # over the agents ipgsim planned for
        "run": {
            "format_version": FORMAT_VERSION,
            "scenario": sc.name,
            "method": method,
            "seed": seed,
            "ts": sc.ts,
            "horizon": sc.horizon,
            "n_agents": sc.n_agents,
            "n_steps": ep.n_steps,
            "rules": asdict(ep.rules),
            "wall_s": ep.wall_s,
            "episode": _episode_scalars(ep),
            "info": ep.info or {},
        },
    }


def write_summary(ep: Episode, path: str | Path, **kw: Any) -> Path:
    """:func:`summary` of ``ep`` (``kw``: its options) as JSON, written atomically."""
    return write_json(path, summary(ep, **kw))


def write_run(
    ep: Episode, out: str | Path, method: str | None = None, seed: int | None = None
) -> dict[str, Path]:
    """Write every data file of a run into folder ``out`` (created if needed). Returns the
    paths by kind: ``trajectories``, ``plans``, ``eth_ucy``, ``scenario``, ``summary``.

    All or nothing: the files are written into a hidden folder inside ``out`` and moved into
    place once every one of them is written, so a failure (or an interruption) leaves the
    files ``out`` had, and removes ``out`` again if this call made it."""
    _check_label(method, seed)
    out = Path(out)
    created = [p for p in (out, *out.parents) if not p.exists()]  # deepest first
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".write-run.", suffix=".tmp", dir=out))
    names = {
        "trajectories": TRAJECTORIES,
        "plans": PLANS,
        "eth_ucy": ETH_UCY,
        "scenario": SCENARIO,
        "summary": SUMMARY,
    }
    try:
        write_trajectories(ep, tmp / TRAJECTORIES, method, seed)
        write_plans(ep, tmp / PLANS)
        write_eth_ucy(ep, tmp / ETH_UCY)
        write_scenario(ep.scenario, tmp / SCENARIO)
        write_summary(ep, tmp / SUMMARY, method=method, seed=seed)
        for name in names.values():
            os.replace(tmp / name, out / name)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        with contextlib.suppress(OSError):
            for p in created:
                p.rmdir()
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {kind: out / name for kind, name in names.items()}


class RunFolderError(ValueError):
    """A run folder that :func:`load_run` cannot read back: a file missing, unreadable, or
    not matching the others (``str()`` is one line naming the folder and the file)."""


def _read_part(path: Path, name: str, read: Any) -> Any:
    """``read(path / name)``, with any failure to find or parse it as a RunFolderError."""
    f = path / name
    if not f.is_file():
        raise RunFolderError(f"{path}: no {name} (not a run folder written by ipgsim run?)")
    try:
        return read(f)
    except RunFolderError:
        raise
    except Exception as e:  # each reader's own error types: JSON, YAML, Arrow, NumPy
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise RunFolderError(f"{path}: {name} cannot be read: {first}") from None


def _check_trajectories(path: Path, table: pa.Table, n_agents: int, n_steps: int) -> None:
    """Every (step, agent) of ``n_steps + 1`` states and ``n_agents`` agents exactly once."""
    where = f"{path}: {TRAJECTORIES}"
    missing = [c for c in ("step", "agent", "x", "y", "theta", "v", "accel", "yaw_rate")
               if c not in table.column_names]  # fmt: skip
    if missing:
        raise RunFolderError(f"{where} has no column {missing[0]!r}")
    step = table.column("step").to_numpy(zero_copy_only=False)
    agent = table.column("agent").to_numpy(zero_copy_only=False)
    expected = (n_steps + 1) * n_agents
    ok = (
        len(step) == expected
        and step.min(initial=0) >= 0
        and step.max(initial=-1) == n_steps
        and agent.min(initial=0) >= 0
        and agent.max(initial=-1) == n_agents - 1
        and len(np.unique(step.astype(np.int64) * n_agents + agent)) == expected
    )
    if not ok:
        raise RunFolderError(
            f"{where} holds {len(step)} rows, not one per agent and step "
            f"({n_agents} agents x {n_steps + 1} states = {expected}, as {SUMMARY} records)"
        )


def load_run(path: str | Path) -> Episode:
    """Read a run folder written by :func:`write_run` back into an :class:`Episode`.

    Arrays come back bit-for-bit; ``info`` holds the recorded ``method`` and ``seed`` (and
    whatever JSON-able ``info`` the run had). A folder whose files are missing, damaged or
    do not match one another (rows missing from the trajectories, plans of another length)
    raises :class:`RunFolderError`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunFolderError(
            f"{path} is a file, not a run folder (the folder that ipgsim run, demo or "
            "generate wrote)"
        )
    if not path.is_dir():
        raise RunFolderError(f"{path}: no such run folder")
    summ = _read_part(path, SUMMARY, lambda f: json.loads(f.read_text()))
    try:
        meta = summ["run"]
        n_agents, n_steps = int(meta["n_agents"]), int(meta["n_steps"])
        rules = OutcomeRules(**meta["rules"])
        method, seed = meta["method"], meta["seed"]
    except (KeyError, TypeError, ValueError) as e:
        raise RunFolderError(f"{path}: {SUMMARY} lacks its run record ({e})") from None
    sc = _read_part(path, SCENARIO, lambda f: scenario_from_data(yaml.safe_load(f.read_text())))
    if sc.n_agents != n_agents:
        raise RunFolderError(
            f"{path}: {SCENARIO} has {sc.n_agents} agents, {SUMMARY} records {n_agents}"
        )

    def trajectories(f: Path) -> tuple[np.ndarray, np.ndarray]:
        states, controls, table = read_trajectories(f)
        _check_trajectories(path, table, n_agents, n_steps)
        return states, controls

    states, controls = _read_part(path, TRAJECTORIES, trajectories)

    def plans(f: Path) -> dict[str, np.ndarray]:
        with np.load(f, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    arrays = _read_part(path, PLANS, plans)
    for k, a in arrays.items():
        if a.ndim < 2 or a.shape[:2] != (n_steps, n_agents):
            raise RunFolderError(
                f"{path}: {PLANS} holds {k} of shape {a.shape}, not one row per step and "
                f"agent ({n_steps} x {n_agents}, as {SUMMARY} records)"
            )
    info = dict(meta.get("info") or {})
    info["method"] = method
    info["seed"] = seed
    names = {f.name for f in fields(Episode)}
    kw: dict[str, Any] = {k: v for k, v in (meta.get("episode") or {}).items() if k in names}
    kw.update({k: v for k, v in arrays.items() if k in names})
    kw.setdefault("plans", None)
    kw.setdefault("predictions", None)
    kw["wall_s"] = float(meta.get("wall_s", kw.get("wall_s", 0.0)))
    return Episode(
        scenario=sc,
        states=states,
        controls=controls,
        rules=rules,
        info=info,
        **kw,
    )
