"""The bench as a library call (:mod:`ipgsim.storage.bench`): the same result as ``ipgsim
bench --json``, a runs log that resumes, and the command line's messages for bad settings."""

from __future__ import annotations

import dataclasses
import json

import pytest

from ipgsim import cli
from ipgsim.storage import bench
from support import run_cli

# two narrow-way cases drawn by the paper's sampler, 3 s each, two cheap methods
ARGS = ("--cases", "random", "--trials", "2", "--time-limit", "3", "--max-time", "3")
SPEC = bench.BenchSpec(cases="random", trials=2, time_limit=3, max_time=3, methods="brake,ipg")


def _main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    return run_cli(monkeypatch, capsys, *args)


def _same(payload: dict) -> dict:
    """A result without what differs between two runs of it (times, the machine)."""
    keep = {k: v for k, v in payload.items() if k not in ("wall_s", "environment")}
    keep["runs"] = [{k: v for k, v in r.items() if k != "wall_s"} for r in payload["runs"]]
    return keep


def test_the_library_gives_the_clis_json_and_its_runs_log_resumes(tmp_path, monkeypatch, capsys):
    out = tmp_path / "cli.json"
    code, _, err = _main(
        monkeypatch, capsys, "bench", *ARGS, "--methods", "brake,ipg", "--json", str(out)
    )
    assert code == 0, err
    want = json.loads(out.read_text())

    mine = tmp_path / "lib.json"
    plan = bench.plan_bench(dataclasses.replace(SPEC, json_out=mine))
    first = bench.run_bench(plan)
    assert _same(first.payload) == _same(want)
    assert first.table == want["methods"] and first.plan.rows == ("brake", "ipg")
    assert plan.runs_path is not None and plan.runs_path.exists()

    # cut the log after its first run, with a half-written line: a resume keeps that run
    # (its own wall_s, read back) and runs the other three again, to the same result
    lines = plan.runs_path.read_text().splitlines()
    plan.runs_path.write_text("\n".join(lines[:2]) + "\n" + lines[2][:20])
    notes: list[str] = []
    with pytest.raises(bench.BenchError, match="pass --resume to continue it"):
        bench.run_bench(plan)
    resumed = bench.plan_bench(dataclasses.replace(SPEC, json_out=mine, resume=True))
    logged: list[int] = []
    again = bench.run_bench(resumed, notes.append, on_log=lambda p, n: logged.append(n))
    assert notes == [f"note: dropped a partly written last line of {plan.runs_path}"]
    assert logged == [1, 2, 3, 4]
    assert again.payload["runs"][0] == first.payload["runs"][0]  # not run again
    assert _same(again.payload) == _same(first.payload)
    assert bench.write_bench_json(resumed, again.payload) == mine
    assert not plan.runs_path.exists()
    assert _same(json.loads(mine.read_text())) == _same(want)


@pytest.mark.parametrize(
    ("spec", "args", "message"),
    [
        (
            {"methods": "ipg,ipg"},
            ("--methods", "ipg,ipg"),
            "--methods lists a method twice",
        ),
        (
            {"methods": "ipg,fast"},
            ("--methods", "ipg,fast"),
            "unknown method 'fast'; valid: ",
        ),
        (
            {"resume": True},
            ("--resume",),
            "--resume needs --json (the runs log next to it is what it continues)",
        ),
        (
            {"scenario": "circle_swap", "cases": "paper"},
            ("circle_swap", "--cases", "paper"),
            "--cases paper: the published cases are narrow-way cases; circle_swap runs "
            "--cases random",
        ),
        (
            {"max_time": 5},
            ("--max-time", "5"),
            "--max-time 5 is shorter than the scenario's time limit 10 s (--time-limit sets "
            "another): runs are recorded at least to the time limit",
        ),
        (
            {"policy_agent": 1},
            ("--policy-agent", "1"),
            "--policy-agent needs --policy",
        ),
        (
            {"terminal": "soft"},
            ("--terminal", "soft"),
            "--terminal must be 'constraint' or 'cost', not 'soft'",
        ),
        (
            {"cases": "random", "trials": 0},
            ("--cases", "random", "--trials", "0"),
            "--trials must be at least 1",
        ),
    ],
)
def test_bad_settings_are_the_clis_one_line_errors(monkeypatch, capsys, spec, args, message):
    with pytest.raises(bench.BenchError) as e:
        bench.plan_bench(bench.BenchSpec(**spec))
    assert str(e.value).startswith(message)
    code, out, err = _main(monkeypatch, capsys, "bench", *args)
    assert (code, out) == (2, "")
    assert err == f"error: {e.value}\n"


def test_notes_on_settings_without_effect_go_to_the_callback():
    notes: list[str] = []
    plan = bench.plan_bench(bench.BenchSpec(trials=3, methods="brake"), notes.append)
    assert notes == ["note: --trials only shapes --cases random; the 20 published cases run"]
    assert plan.cases == "paper" and len(plan.case_list) == 20
    assert plan.limits == (10.0, 12.5, 15.0) and plan.max_time == 15.0
