"""Bench reports from a hand-made bench payload: counts, extra times and files."""

from __future__ import annotations

import json
import sys

import jax
import numpy as np
import pytest
from PIL import Image

from ipgsim import cli, report
from ipgsim.analysis import experiments
from ipgsim.scenarios.paper import paper_cases


def _main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """``ipgsim ARGS`` through the console script's entry point, in this process."""
    monkeypatch.setattr(sys, "argv", ["ipgsim", *args])
    with pytest.raises(SystemExit) as e:
        cli.main()
        sys.exit(0)
    out, err = capsys.readouterr()
    return e.value.code, out, err


def _run(case, method, completion=None, collision=None):
    return {
        "case": case,
        "method": method,
        "status": {},
        "completion_time": completion,
        "collision_time": collision,
        "arrival_times": [],
        "min_clearance": 0.5,
        "path_length": [1.0, 1.0],
        "recorded_s": 15.0,
        "wall_s": 1.0,
        "solver_iterations_mean": 10.0,
        "fallback_steps": 0,
    }


@pytest.fixture
def payload():
    runs = [
        _run("a", "centralized", 6.0),
        _run("a", "ipg", 6.5),
        _run("a", "vanilla", collision=3.0),
        _run("b", "centralized", 7.0),
        _run("b", "ipg", 7.2),
        _run("b", "vanilla", 11.0),  # success only with a limit above 10 s
        _run("c", "centralized", None),  # no baseline: left out of AET
        _run("c", "ipg", 8.0),
        _run("c", "vanilla", None),
    ]
    results = [experiments.CaseResult.from_dict(r) for r in runs]
    ms = ["centralized", "ipg", "vanilla"]
    return {
        "scenario": "narrow_way",
        "cases": "paper",
        "time_limit": 10.0,
        "max_time": 15.0,
        "methods": experiments.table(results, 10.0, ms),
        "by_time_limit": {f"{t:g}": experiments.table(results, t, ms) for t in (10.0, 15.0)},
        "runs": runs,
        "wall_s": 3.0,
    }


def test_extra_times_by_hand(payload):
    ex = report.extra_times(payload)
    assert [c for c, _ in ex["ipg"]] == ["a", "b"]  # c has no centralized success
    assert [round(v, 9) for _, v in ex["ipg"]] == [0.5, 0.2]
    assert ex["vanilla"] == []  # a collides, b is late at 10 s
    late = report.extra_times(payload, time_limit=15.0)
    assert [(c, round(v, 9)) for c, v in late["vanilla"]] == [("b", 4.0)]
    # AET of the table is the mean of these
    assert payload["methods"]["ipg"]["aet_s"] == pytest.approx(0.35)


def test_empty_reasons(payload):
    """Why a method has no extra time to show: by hand from the payload's runs."""
    assert report.empty_reasons(payload)["vanilla"] == "no success"  # at 10 s
    # vanilla succeeds in b at 15 s, and so does centralized there: b is its extra time, but
    # with b's centralized run failing it would have none though it succeeded
    late = dict(
        payload,
        runs=[r for r in payload["runs"] if (r["case"], r["method"]) != ("b", "centralized")],
    )
    assert report.empty_reasons(late, 15.0)["vanilla"] == "no case where both succeed"
    alone = dict(payload, runs=[r for r in payload["runs"] if r["method"] != "centralized"])
    alone["methods"] = {m: v for m, v in payload["methods"].items() if m != "centralized"}
    assert report.empty_reasons(alone) == {
        "ipg": "no centralized runs",
        "vanilla": "no centralized runs",
    }


def test_extra_time_figure_notes(payload, tmp_path, monkeypatch):
    """The figure writes each empty method's note, not a blanket "no success"."""
    notes = []
    real = report.plt.Axes.text

    def spy(self, x, y, s, *a, **k):
        notes.append(s)
        return real(self, x, y, s, *a, **k)

    monkeypatch.setattr(report.plt.Axes, "text", spy)
    alone = dict(payload, runs=[r for r in payload["runs"] if r["method"] != "centralized"])
    alone["methods"] = {m: v for m, v in payload["methods"].items() if m != "centralized"}
    report.write_report(alone, tmp_path / "rep")
    assert notes.count("no centralized runs") == 2 and "no success" not in notes


def test_report_files(payload, tmp_path):
    files = report.write_report(
        payload,
        tmp_path / "rep",
        paper={"ipg": {"success": 20, "deadlock": 0, "collision": 0, "aet_s": 0.395}},
    )
    md = files["report"].read_text()
    assert "| ipg | 3 | 0 | 0 | +0.350 |" in md
    assert "| centralized | 2 | 1 | 0 | (baseline) |" in md  # what AET is measured against
    assert "| vanilla | 0 | 2 | 1 |" in md  # a collides, b (11 s) and c deadlock at 10 s
    assert "20 / 0 / 0, +0.395" in md  # the paper's figures beside ours
    assert "### 15 s" in md and "| a | success 6.0 s | success 6.5 s | **collision** 3.0 s |" in md
    for k in ("outcomes", "extra_time"):
        with Image.open(files[k]) as im:
            assert im.size[0] > 300 and im.size[1] > 200
        assert f"]({files[k].name})" in md


def test_report_names_the_machine_a_bench_ran_on(payload, tmp_path):
    """A payload with an ``environment`` gets a line naming the CPU, its SIMD features and the
    versions; one from before environments were recorded gets none."""
    env = {"cpu": "Test CPU 9000", "cpu_features": "avx2 fma", "jax": "1.2.3", "numpy": "4.5"}
    md = report.write_report({**payload, "environment": env}, tmp_path / "a")["report"]
    line = next(ln for ln in md.read_text().splitlines() if ln.startswith("Run on "))
    assert line.startswith("Run on Test CPU 9000 (avx2 fma); jax 1.2.3, numpy 4.5.")
    plain = report.write_report(payload, tmp_path / "b")["report"].read_text()
    assert "Run on " not in plain


def test_report_says_what_a_policy_row_is(payload, tmp_path):
    """A bench with --policy (or evaluate_policy's result) names the policy, the agent it
    drove and how the others planned; a bench without one says nothing of policies."""
    pol = {"ref": "mine.py:to_goal", "label": "mine", "agent": 1, "others": "vanilla"}
    md = report.write_report({**payload, "policy": pol}, tmp_path / "a")["report"].read_text()
    assert (
        "`mine`: your policy (`mine.py:to_goal`) driving agent 1, the others planning with "
        "`vanilla`." in md.splitlines()
    )
    pol = {"label": "p", "agent": 0, "others": None}  # evaluate_policy's: no reference
    own = {**payload, "policy": pol, "scenario": "3 cases of your own", "cases": "custom"}
    md = report.write_report(own, tmp_path / "b")["report"].read_text()
    assert md.startswith("# ipgsim bench: 3 cases of your own\n")
    assert "`p`: your policy driving agent 0, the others as each case names." in md.splitlines()
    assert "your policy" not in report.write_report(payload, tmp_path / "c")["report"].read_text()
    mixed = {**payload, "methods": {**payload["methods"], "scenario": payload["methods"]["ipg"]}}
    md = report.write_report(mixed, tmp_path / "d")["report"].read_text()
    assert "`scenario`: every agent driven by the planner its scenario names." in md.splitlines()
    mixed = {**mixed, "scenario_planners": ["ipg + vanilla"], "cases": "random", "seed": 3}
    mixed["options"] = {"jitter": 0.1}
    md = report.write_report(mixed, tmp_path / "e")["report"].read_text()
    assert "`scenario`: every agent driven by the planner its scenario names (ipg + vanilla)." in md
    assert md.splitlines()[0].endswith(", random cases (seed 3, jitter 0.1)")


def test_report_says_how_the_games_were_solved(payload, tmp_path):
    """The header names the bench's resolved row order; a payload from before it was
    recorded was vectorised."""
    for rows, says in (("map", "one after another (row_solves map)"), (None, "vectorised")):
        p = {k: v for k, v in payload.items() if k != "row_solves"}
        if rows:
            p["row_solves"] = rows
        md = report.write_report(p, tmp_path / str(rows))["report"].read_text()
        assert f"a step's games solved {says}" in md


def test_per_case_table_shows_a_solver_failure_as_its_run_counted_it(payload, tmp_path):
    """A run that ended in a solver failure at 4.2 s reads as one at 10 s and 15 s, as
    ``CaseResult.status`` counts it, and as a deadlock under a limit before it ended."""
    failed = dict(
        _run("d", "vanilla"),
        status={"10": "solver_failure", "15": "solver_failure"},
        recorded_s=4.2,
    )
    runs = [*payload["runs"], _run("d", "centralized", 6.0), _run("d", "ipg", 6.4), failed]
    res = experiments.CaseResult.from_dict(failed)
    for t in (3.0, 10.0, 15.0):
        assert report._status(failed, t) == res.status(t)
    assert report._status(failed, 3.0) == "deadlock"
    results = [experiments.CaseResult.from_dict(r) for r in runs]
    ms = ["centralized", "ipg", "vanilla"]
    data = dict(
        payload,
        runs=runs,
        methods=experiments.table(results, 10.0, ms),
        by_time_limit={f"{t:g}": experiments.table(results, t, ms) for t in (10.0, 15.0)},
    )
    md = report.write_report(data, tmp_path / "rep")["report"].read_text()
    assert "| d | success 6.0 s | success 6.4 s | **solver failure** 4.2 s |" in md


def test_report_command(payload, tmp_path, monkeypatch, capsys):
    src = tmp_path / "results.json"
    src.write_text(json.dumps(payload))
    out = tmp_path / "rep"
    code, _, err = _main(monkeypatch, capsys, "report", str(src), "--out", str(out))
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["extra_time.png", "outcomes.png", "report.md"]
    assert sorted(cli.REPORT_FILES) == sorted(p.name for p in out.iterdir())
    code, _, err = _main(monkeypatch, capsys, "report", str(src), "--out", str(out))
    assert code == 2 and "--force" in err  # refuses to overwrite


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "not a JSON file"),
        ("[1]", "not an ipgsim bench result"),
        ('{"runs": []}', "missing methods"),
    ],
)
def test_report_refuses_bad_input(tmp_path, monkeypatch, capsys, text, message):
    src = tmp_path / "results.json"
    src.write_text(text)
    out = tmp_path / "rep"
    code, _, err = _main(monkeypatch, capsys, "report", str(src), "--out", str(out))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda p: p["runs"].__setitem__(1, {"case": 1}), "runs[1].case must be a name, not 1"),
        (lambda p: p["runs"][0].pop("method"), "runs[0].method must be a name, not None"),
        (lambda p: p["runs"][2].update(completion_time="x"), "runs[2].completion_time must be"),
        (lambda p: p.update(time_limit="x"), "time_limit must be a number of seconds > 0"),
        (lambda p: p.update(runs={}), "runs must be a list"),
        (lambda p: p["methods"]["ipg"].update(success=-1), "methods.ipg.success must be a count"),
    ],
)
def test_report_refuses_a_bench_result_with_wrong_fields(
    payload, tmp_path, monkeypatch, capsys, change, message
):
    """Not only the keys: the fields the report reads, each named when it is wrong."""
    bad = json.loads(json.dumps(payload))
    change(bad)
    src = tmp_path / "results.json"
    src.write_text(json.dumps(bad))
    out = tmp_path / "rep"
    code, _, err = _main(monkeypatch, capsys, "report", str(src), "--out", str(out))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def _wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval, written out here from its formula."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    return centre - half, centre + half


def test_bench_on_the_published_cases_end_to_end(monkeypatch, capsys, tmp_path):
    """`ipgsim bench narrow_way --cases paper --json F` on the 20 published cases (with the
    cheap `ignore` planner): the printed Table I, the JSON's documented keys, one record per
    case, counts that add up to the records, and Wilson 95% intervals on every rate."""
    out = tmp_path / "r.json"
    code, stdout, _ = _main(
        monkeypatch,
        capsys,
        *("bench", "narrow_way", "--cases", "paper", "--methods", "ignore"),
        *("--max-time", "10", "--json", str(out)),
    )
    assert code == 0
    d = json.loads(out.read_text())
    runs = d["runs"]
    assert d["cases"] == "paper" and d["trials"] == 20 and len(runs) == 20
    assert [r["case"] for r in runs] == [sc.name for sc in paper_cases()]
    row = d["methods"]["ignore"]
    assert {"trials", "success", "deadlock", "collision", "aet_s"} <= set(row)
    status = [experiments.CaseResult.from_dict(r).status(10.0) for r in runs]
    for k in ("success", "deadlock", "collision"):
        assert row[k] == status.count(k)
        lo, hi = _wilson(row[k], 20)
        assert row[f"{k}_ci95"] == pytest.approx([lo, hi], abs=1e-12)
    assert row["trials"] == 20 and row["aet_s"] is None  # no centralized runs to compare with
    env = d["environment"]  # what the outcomes depend on, to the bit
    assert env["jax"] == jax.__version__ and env["numpy"] == np.__version__
    assert env["cpu"] and "xla_cpu_multi_thread_eigen" in env["xla_flags"]
    line = next(ln for ln in stdout.splitlines() if "ignore" in ln)
    assert f"{row['success']}/20" in line and f"{row['collision']}/20" in line


def test_extra_time_legend_when_the_first_method_has_no_success(payload, tmp_path):
    """The legend's entries come from the first method with points: a first row without a
    success (a policy of yours that never arrives) left the figure without one, and
    matplotlib warned on stderr."""
    import warnings

    first_empty = dict(payload)
    first_empty["methods"] = {
        m: payload["methods"][m] for m in ("vanilla", "centralized", "ipg")
    }  # vanilla: no success within 10 s
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report.write_report(first_empty, tmp_path / "rep")


def test_the_printed_table_marks_centralized_as_the_baseline(payload, capsys):
    """In bench's table "-" means no success to measure: centralized is the baseline."""
    cli.tables.print_table(payload["methods"], 10.0, False, "Narrow way")
    out = capsys.readouterr().out
    rows = {ln.split()[1]: ln for ln in out.splitlines() if ln.startswith("│")}
    assert "baseline" in rows["centralized"] and "+0.350" in rows["ipg"]
    assert rows["vanilla"].split("│")[-2].strip() == "-"  # no success at 10 s
    # without centralized there is nothing to measure AET against: "n/a" and a caption
    tab = {m: row for m, row in payload["methods"].items() if m != "centralized"}
    tab = {**tab, "ipg": {**tab["ipg"], "aet_s": None}}
    cli.tables.print_table(tab, 10.0, False, "Narrow way")
    out = capsys.readouterr().out
    rows = {ln.split()[1]: ln for ln in out.splitlines() if ln.startswith("│")}
    assert rows["ipg"].split("│")[-2].strip() == "n/a"
    assert rows["vanilla"].split("│")[-2].strip() == "-"
    assert "AET needs centralized among --methods" in out
