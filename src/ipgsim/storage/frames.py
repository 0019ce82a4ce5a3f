"""Runs and datasets as pandas DataFrames.

* :func:`trajectories_frame`: a run folder's ``trajectories.parquet``, one row per agent and
  recorded state, ordered by ``step`` then ``agent``;
* :func:`episodes_frame`: a dataset's episodes, one row per episode (shards in manifest
  order);
* :func:`dataset_trajectories_frame`: a dataset's trajectories, optionally of one method and
  some episodes only.

The columns are the Parquet files' (docs/data-formats.md); a nullable integer column (a
run's ``seed`` where none was given) comes back as float with NaN, as pandas reads it.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ipgsim.storage import run_folder
from ipgsim.storage.dataset import MANIFEST, DatasetError, read_manifest, sha256_file


def trajectories_frame(folder: str | Path) -> pd.DataFrame:
    """The trajectories of the run folder ``folder`` (or of a ``trajectories.parquet`` file
    named directly): columns ``scenario, method, seed, step, t, agent, planner, x, y, theta,
    v, accel, yaw_rate``, ``(K+1)·N`` rows. Raises
    :class:`~ipgsim.storage.run_folder.RunFolderError` where there is no such file."""
    p = Path(folder)
    if p.is_dir():
        p = p / run_folder.TRAJECTORIES
    if not p.is_file():
        raise run_folder.RunFolderError(
            f"{folder}: no {run_folder.TRAJECTORIES} (not a run folder written by ipgsim run?)"
        )
    return pq.read_table(p).to_pandas()


def _manifest(folder: Path) -> dict[str, Any]:
    try:
        m = read_manifest(folder)
    except ValueError as e:
        raise DatasetError(f"{folder}: {MANIFEST} cannot be read ({e})") from None
    if m is None:
        raise DatasetError(f"{folder}: no {MANIFEST}; not a dataset folder")
    return m


def _read(folder: Path, shard: dict[str, Any], kind: str, verify: bool) -> pa.Table:
    try:
        f = shard[kind]
        p = folder / f["file"]
        if verify and (not p.is_file() or sha256_file(p) != f.get("sha256")):
            raise DatasetError(f"{folder}: shard {shard['name']} is missing or corrupt")
        return pq.read_table(p)
    except (KeyError, TypeError) as e:
        raise DatasetError(f"{folder}: {MANIFEST} is damaged (its shards lack {e})") from None
    except (OSError, pa.ArrowException) as e:
        raise DatasetError(f"{folder}: {kind} file of a shard cannot be read ({e})") from None


def episodes_frame(folder: str | Path, verify: bool = True) -> pd.DataFrame:
    """The episodes of the dataset in ``folder``, one row per episode (the columns of the
    episodes Parquet: ``case_id``, ``case_name``, ``method``, ``status``,
    ``completion_time``, ...; per-agent columns hold arrays), shards in manifest order.
    ``verify`` checks each file's sha256 first. Raises
    :class:`~ipgsim.storage.dataset.DatasetError` for a folder that is not a dataset or a
    damaged shard."""
    folder = Path(folder)
    m = _manifest(folder)
    tables = [_read(folder, s, "episodes", verify) for s in m.get("shards", [])]
    if not tables:
        return pd.DataFrame()
    return pa.concat_tables(tables).to_pandas()


def _case_ids(m: dict[str, Any], episodes: Iterable[int | str]) -> set[int]:
    prefix = f"{m.get('scenario')}_s{m.get('seed')}_"
    out = set()
    for e in [episodes] if isinstance(episodes, int | str) else episodes:
        name = str(e).strip()
        tail = name[len(prefix) :] if name.startswith(prefix) else name
        if isinstance(e, bool) or not (tail.isascii() and tail.isdigit()):
            raise DatasetError(
                f"an episode is a case id or a case name such as {prefix}0000, not {e!r}"
            )
        out.add(int(tail))
    return out


def dataset_trajectories_frame(
    folder: str | Path,
    method: str | None = None,
    episodes: Iterable[int | str] | None = None,
    verify: bool = True,
) -> pd.DataFrame:
    """The trajectories of the dataset in ``folder``: one row per agent and step of every
    episode (the columns of ``trajectories.parquet``; ``scenario`` is the episode's
    ``case_name``, ``seed`` its ``case_seed``), or only of ``method`` and of ``episodes``
    (case ids or case names). Only the shards that hold them are read. Raises
    :class:`~ipgsim.storage.dataset.DatasetError` for an unknown method or damaged files."""
    folder = Path(folder)
    m = _manifest(folder)
    methods = list(m.get("methods") or [])
    if method is not None and method not in methods:
        raise DatasetError(f"{folder} holds no method {method!r}; it holds {', '.join(methods)}")
    ids = None if episodes is None else _case_ids(m, episodes)
    tables = []
    for s in m.get("shards", []):
        if method is not None and s.get("method") != method:
            continue
        if ids is not None and not any(s["first"] <= k <= s["last"] for k in ids):
            continue
        t = _read(folder, s, "trajectories", verify)
        if ids is not None:
            names = [f"{m.get('scenario')}_s{m.get('seed')}_{k:04d}" for k in sorted(ids)]
            t = t.filter(pc.is_in(t.column("scenario"), value_set=pa.array(names)))
        tables.append(t)
    if not tables:
        return run_folder.TRAJECTORY_SCHEMA.empty_table().to_pandas()
    return pa.concat_tables(tables).to_pandas()
