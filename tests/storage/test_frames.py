"""DataFrames of runs and datasets (ipgsim.storage.frames) against the arrays they hold."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from ipgsim.scenarios import load_scenario
from ipgsim.sim import run
from ipgsim.storage import dataset, frames, run_folder
from ipgsim.storage.dataset import DatasetError, DatasetSpec


def test_a_runs_trajectories_frame_holds_its_states_and_controls(tmp_path) -> None:
    ep = run(dataclasses.replace(load_scenario("narrow_way"), time_limit=0.5))
    run_folder.write_run(ep, tmp_path / "run", method="ipg", seed=0)
    df = frames.trajectories_frame(tmp_path / "run")
    assert isinstance(df, pd.DataFrame)
    k1, n = ep.states.shape[:2]
    assert len(df) == k1 * n
    assert list(df.columns) == run_folder.TRAJECTORY_SCHEMA.names
    df = df.sort_values(["step", "agent"])
    states = df[["x", "y", "theta", "v"]].to_numpy().reshape(k1, n, 4)
    assert np.array_equal(states, np.asarray(ep.states))
    controls = df[["accel", "yaw_rate"]].to_numpy().reshape(k1, n, 2)
    assert np.array_equal(controls[:-1], np.asarray(ep.controls))
    assert np.isnan(controls[-1]).all()  # the last state has no control
    assert (df["method"] == "ipg").all() and (df["seed"] == 0).all()
    # the file named directly reads the same; a folder without one is one line
    same = frames.trajectories_frame(tmp_path / "run" / run_folder.TRAJECTORIES)
    assert same.equals(frames.trajectories_frame(tmp_path / "run"))
    with pytest.raises(run_folder.RunFolderError, match="no trajectories.parquet"):
        frames.trajectories_frame(tmp_path)


def test_a_datasets_frames_match_its_episodes(tmp_path) -> None:
    out = tmp_path / "ds"
    spec = DatasetSpec("narrow_way", count=2, seed=0, methods=("ipg",), batch=1, time_limit=0.5)
    dataset.generate(spec, out)
    eps = frames.episodes_frame(out)
    assert len(eps) == 2 and list(eps["case_id"]) == [0, 1]
    assert set(eps["method"]) == {"ipg"}
    trs = frames.dataset_trajectories_frame(out)
    assert set(trs["scenario"]) == set(eps["case_name"])
    for k, name in zip(eps["case_id"], eps["case_name"], strict=True):
        ep = dataset.load_episode(out, int(k))
        one = frames.dataset_trajectories_frame(out, method="ipg", episodes=[name])
        by_id = frames.dataset_trajectories_frame(out, episodes=[int(k)])
        assert one.equals(by_id)
        one = one.sort_values(["step", "agent"])
        k1, n = ep.states.shape[:2]
        assert len(one) == k1 * n and (one["scenario"] == name).all()
        states = one[["x", "y", "theta", "v"]].to_numpy().reshape(k1, n, 4)
        assert np.array_equal(states, ep.states)
        row = eps[eps["case_id"] == k].iloc[0]
        assert row["n_steps"] == k1 - 1 and row["status"] == ep.info["status"]
    with pytest.raises(DatasetError, match="holds no method 'vanilla'"):
        frames.dataset_trajectories_frame(out, method="vanilla")
    with pytest.raises(DatasetError, match="not a dataset folder"):
        frames.episodes_frame(tmp_path)
    with pytest.raises(DatasetError, match="a case id or a case name"):
        frames.dataset_trajectories_frame(out, episodes=["nope"])
