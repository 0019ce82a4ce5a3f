"""Nothing lost: an interrupted `ipgsim bench --json` keeps every finished run, and the same
command with --resume finishes with exactly the numbers of an uninterrupted bench."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ipgsim import cli
from ipgsim.planning.planners import PlannerConfig, row_mode
from ipgsim.storage import bench as storage_bench

IPGSIM = Path(sys.executable).with_name("ipgsim")
BENCH = [
    "bench",
    "narrow_way",
    "--cases",
    "random",
    "--trials",
    "3",
    "--seed",
    "5",
    "--methods",
    "ipg,vanilla",
    "--time-limit",
    "1",
    "--max-time",
    "1",
]
TIMING = {"wall_s"}


def _bench(json_out: Path, *extra: str, cache: Path) -> subprocess.Popen:
    env = {**os.environ, "IPGSIM_CACHE": str(cache)}
    # A shell starts background jobs with SIGINT ignored and children inherit that (Python
    # then never raises KeyboardInterrupt); give the bench Ctrl-C as a terminal delivers it.
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(
            [str(IPGSIM), *BENCH, "--json", str(json_out), *extra],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        signal.signal(signal.SIGINT, old)


def _finish(p: subprocess.Popen, timeout: float = 900) -> tuple[int, str, str]:
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


def _comparable(path: Path) -> dict:
    d = json.loads(path.read_text())
    d.pop("wall_s")
    for r in d["runs"]:
        for k in TIMING:
            r.pop(k)
    return d


def test_interrupted_bench_resumes_to_identical_numbers(monkeypatch, capsys, tmp_path, jax_cache):
    # The interrupted bench: stopped by Ctrl-C once two runs are on disk.
    part = tmp_path / "part.json"
    log = tmp_path / "part.json.runs.jsonl"
    p = _bench(part, cache=jax_cache)
    deadline = time.monotonic() + 900
    while len(_lines(log)) < 3 and p.poll() is None:  # the settings line and two runs
        assert time.monotonic() < deadline, "bench made no progress"
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    code, _, err = _finish(p)
    assert code == 130, err
    assert f"aborted; finished runs are kept in {log}; the same command with --resume" in err
    assert "Traceback" not in err
    lines = _lines(log)
    settings = json.loads(lines[0])["bench_settings"]
    assert settings["methods"] == ["ipg", "vanilla"]
    # --row-solves is recorded as the mode the narrow way's two games are solved by, so a
    # log of the default (auto: map for two games on CPU) and of map resume each other
    assert settings["row_solves"] == row_mode(PlannerConfig(), 2)
    assert 2 <= len(lines) - 1 < 6 and not part.exists()
    # a kill in the middle of a write leaves half a line: it is dropped, not fatal
    with open(log, "a") as f:
        f.write('{"case": "narrow_way_s5_0002", "method": "vani')

    # --resume with other settings is refused, and changes nothing
    before = log.read_bytes()
    monkeypatch.setenv("IPGSIM_CACHE", "")
    args = [*BENCH[:-4], "--time-limit", "2", "--max-time", "2", "--json", str(part), "--resume"]
    monkeypatch.setattr(sys, "argv", ["ipgsim", *args])
    with pytest.raises(SystemExit) as e:
        cli.main()
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert err.startswith(f"error: --resume: {log} was recorded with other settings (")
    assert "time_limit 1, not 2" in err and "max_time 1, not 2" in err
    assert log.read_bytes() == before

    # the same command with --resume runs only what is missing
    code, out, err = _finish(_bench(part, "--resume", cache=jax_cache))
    assert code == 0, err
    assert f"note: dropped a partly written last line of {log}" in err
    assert not log.exists() and part.exists()

    # an uninterrupted bench: the same numbers
    full = tmp_path / "full.json"
    code, _, err = _finish(_bench(full, cache=jax_cache))
    assert code == 0, err
    a, b = _comparable(part), _comparable(full)
    assert a["methods"] == b["methods"]
    assert a["by_time_limit"] == b["by_time_limit"]
    assert a["runs"] == b["runs"]
    assert a == b and a["row_solves"] == row_mode(PlannerConfig(), 2)
    assert [(r["case"], r["method"]) for r in a["runs"]] == [
        (f"narrow_way_s5_{k:04d}", m) for k in range(3) for m in ("ipg", "vanilla")
    ]


def test_resume_refuses_foreign_or_damaged_logs(monkeypatch, capsys, tmp_path):
    """Without running anything: logs that cannot be trusted are refused with one line."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("IPGSIM_CACHE", "")
    log = tmp_path / "r.json.runs.jsonl"

    def bench(*extra):
        monkeypatch.setattr(sys, "argv", ["ipgsim", *BENCH, "--json", "r.json", *extra])
        with pytest.raises(SystemExit) as e:
            cli.main()
        return e.value.code, capsys.readouterr().err

    log.write_text('{"case": "x", "method": "ipg"}\n')
    assert bench() == (
        2,
        "error: r.json.runs.jsonl exists (an interrupted bench); pass --resume to continue it "
        "or delete it\n",
    )
    code, err = bench("--resume")
    assert code == 2 and "is not a bench runs log (its first line is not the settings" in err
    log.write_bytes(b"")  # empty too
    code, err = bench("--resume")
    assert code == 2 and "is not a bench runs log" in err
    log.unlink()
    log.mkdir()
    code, err = bench("--resume")
    assert (code, err) == (2, "error: r.json.runs.jsonl (the runs log of --json) is a folder\n")
    log.rmdir()
    log.write_text('{"bench_settings": {}}\nnot json\n{"case": "x"}\n')
    code, err = bench("--resume")
    assert code == 2 and err == (
        "error: r.json.runs.jsonl: line 2 is not a bench record; delete the file to start over\n"
    )
    log.write_text('{"bench_settings": {"methods": ["ipg"], "trials": 3}}\n')
    code, err = bench("--resume")
    assert code == 2 and "methods ipg, not ipg,vanilla" in err
    assert "; no planner settings (an earlier ipgsim, whose defaults have changed" in err
    assert len(err.splitlines()) == 1
    # a log of this ipgsim, but under another planner default (plan_tol 0.15 m, before
    # 2026-12-18): refused naming the field, although every CLI option is the same
    from ipgsim.planning.planners import PlannerConfig

    header = {**storage_bench.planner_settings(PlannerConfig()), "planner.plan_tol": 0.15}
    log.write_text(json.dumps({"bench_settings": header}) + "\n")
    code, err = bench("--resume")
    assert code == 2 and "planner.plan_tol 0.15, not 0.05" in err
    assert "planner.solver" not in err  # the fields that agree are not listed
    assert not (tmp_path / "r.json").exists()
