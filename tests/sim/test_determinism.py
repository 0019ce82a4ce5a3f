"""Same scenario, same method, same seed: the same bits. Two `ipgsim run` processes write
byte-identical trajectory data (the only differing records are wall-clock timings)."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import yaml

from ipgsim import scenarios

IPGSIM = Path(sys.executable).with_name("ipgsim")
TIMING = {"wall_s", "solve_ms"}  # wall-clock measurements: the only records allowed to differ


def _without_timing(x):
    if isinstance(x, dict):
        return {k: _without_timing(v) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [_without_timing(v) for v in x]
    return x


def _npz_members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def test_two_runs_write_identical_bytes(tmp_path, jax_cache):
    d = yaml.safe_load(scenarios.builtin_path("narrow_way").read_text())
    d.update(name="determinism", time_limit=0.5)
    scen = tmp_path / "short.yaml"
    scen.write_text(yaml.safe_dump(d, sort_keys=False))
    env = {**os.environ, "IPGSIM_CACHE": str(jax_cache)}
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        r = subprocess.run(
            [str(IPGSIM), "run", str(scen), "--seed", "3", "--no-animation", "--out", str(out)],
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert r.returncode == 0, r.stderr
        outs.append(out)
    a, b = outs
    for name in ("trajectories.parquet", "eth_ucy.txt", "scenario.yaml"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # plans.npz: the same members in the same order, each byte-identical except solve_ms
    # (solver wall time in ms, a measurement); the container itself carries no timestamps
    ma, mb = _npz_members(a / "plans.npz"), _npz_members(b / "plans.npz")
    assert list(ma) == list(mb) and "plans.npy" in ma and "solve_ms.npy" in ma
    for name in ma:
        if name != "solve_ms.npy":
            assert ma[name] == mb[name], name
    with zipfile.ZipFile(a / "plans.npz") as z:
        assert {i.date_time for i in z.infolist()} == {(1980, 1, 1, 0, 0, 0)}
    sa, sb = (json.loads((o / "summary.json").read_text()) for o in outs)
    assert _without_timing(sa) == _without_timing(sb)
    assert sa["run"]["seed"] == 3 and sa["run"]["n_steps"] == 5
    # the data are the run itself: states read back bit for bit, and finite
    import numpy as np
    import pyarrow.parquet as pq

    t = pq.read_table(io.BytesIO((a / "trajectories.parquet").read_bytes()))
    x = np.stack([t.column(c).to_numpy() for c in ("x", "y", "theta", "v")], axis=1)
    assert x.shape == (6 * 2, 4) and np.isfinite(x).all()
