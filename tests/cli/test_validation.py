"""Bad input: every malformed scenario is refused with its field path and what is wrong,
exit code 2, no traceback and no output files. Validation never runs the simulator."""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from ipgsim import cli, scenarios
from ipgsim.scenarios.model import ScenarioError
from ipgsim.scenarios.schema import load_scenario, scenario_problems
from ipgsim.storage import bench as storage_bench
from ipgsim.storage.sweep import value_folder
from support import run_cli

ROOT = Path(__file__).resolve().parents[2]
IPGSIM = Path(sys.executable).with_name("ipgsim")
BASE = yaml.safe_load(scenarios.builtin_path("narrow_way").read_text())


def _set(*path_value):
    """A patch setting ``path`` (dotted, list indices as numbers) to ``value``."""

    def patch(d):
        for path, value in zip(path_value[::2], path_value[1::2], strict=True):
            *parents, last = path.split(".")
            node = d
            for p in parents:
                node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
            if isinstance(node, list):
                node[int(last)] = value
            else:
                node[last] = value

    return patch


# (id, patch of the narrow_way data, expected substring). Each line of the table is one
# distinct way to get a scenario wrong; the substring is the field path and the message.
CASES = [
    ("unknown-key", _set("bogus", 1), "bogus: unknown key; valid keys: name,"),
    (
        "key-that-is-not-text",  # YAML reads `true:` as a boolean, `~:` as null
        lambda d: d.update({True: 1}),
        "true: a key must be text, got boolean true (quote it to mean the text)",
    ),
    ("null-key", lambda d: d.update({None: 1}), "null: a key must be text, got null"),
    (
        "exponent-read-as-text",  # PyYAML (YAML 1.1) reads 1e9 as text, 1.0e+9 as a number
        _set("time_limit", "1e9"),
        "time_limit: expected a number, got text '1e9' (YAML reads 1e9 as text; write 1.0e+9)",
    ),
    ("name-too-long", _set("name", "x" * 300), "name: must be at most 200 characters, got 300"),
    (
        "misspelt-agent-key",
        _set("agents.0.radious", 0.4),
        "agents.0.radious: unknown key (did you mean 'radius'?)",
    ),
    (
        "unknown-planner",
        _set("agents.1.planner", "magic"),
        "agents.1.planner: unknown planner 'magic'; valid: ipg, centralized, vanilla, brake, "
        "ignore",
    ),
    (
        "unknown-default-planner",
        _set("agent_defaults.planner", "nash"),
        "agent_defaults.planner: unknown planner 'nash'; valid: ipg,",
    ),
    (
        "start-three-numbers",
        _set("agents.1.start", [8.07, 2.28, -2.28]),
        "agents.1.start: expected 4 numbers [px, py, theta, v], got 3",
    ),
    (
        "goal-five-numbers",
        _set("agents.0.goal", [8.6, 1.67, 1.6, 0.0, 1.0]),
        "agents.0.goal: expected 4 numbers [px, py, theta, v], got 5",
    ),
    (
        "start-not-a-list",
        _set("agents.0.start", "0.6 -1.2 0 0"),
        "agents.0.start: expected a list of 4 numbers [px, py, theta, v], got text",
    ),
    (
        "radius-text",
        _set("agents.0.radius", "big"),
        "agents.0.radius: expected a number, got text 'big'",
    ),
    (
        "radius-boolean",
        _set("agent_defaults.radius", True),
        "agent_defaults.radius: expected a number, got boolean true",
    ),
    (
        "horizon-fraction",
        _set("horizon", 2.5),
        "horizon: expected a whole number, got number 2.5",
    ),
    (
        "horizon-float-40",  # shown as written: 40.0 is not the whole number 40
        _set("horizon", 40.0),
        "horizon: expected a whole number, got number 40.0",
    ),
    (
        "safety-nan",
        _set("agents.0.safety", math.nan),
        "agents.0.safety: must be a finite number, not .nan",
    ),
    (
        "goal-inf",
        _set("agents.1.goal.0", math.inf),
        "agents.1.goal.0: must be a finite number, not .inf",
    ),
    ("ts-inf", _set("ts", -math.inf), "ts: must be a finite number, not -.inf"),
    (
        "front-range-nan",
        _set("perception.front_range", math.nan),
        "perception.front_range: must be a number or .inf, not .nan",
    ),
    (
        "negative-radius",
        _set("agent_defaults.radius", -0.4),
        "agent_defaults.radius: must be > 0, got -0.4",
    ),
    ("zero-ts", _set("ts", 0), "ts: must be > 0, got 0"),
    ("zero-horizon", _set("horizon", 0), "horizon: must be >= 1, got 0"),
    (
        "circle-radius-zero",
        _set("world.circles.1.radius", 0.0),
        "world.circles.1.radius: must be > 0, got 0",
    ),
    (
        "time-limit-below-ts",
        _set("time_limit", 0.05),
        "time_limit: 0.05 s is shorter than one step (ts = 0.1 s)",
    ),
    (
        "inverted-v-bounds",
        _set("agents.0.v_bounds", [5.0, -5.0]),
        "agents.0.v_bounds: v_min 5 > v_max -5",
    ),
    (
        "inverted-u-bounds",
        _set("agent_defaults.u_min", [3.0, -1.0]),
        "agent_defaults.u_min/u_max: lower input bound exceeds the upper one: accel 3 > 2",
    ),
    (
        "start-speed-outside-v-bounds",
        _set("agents.0.start.3", 7.0),
        "agents.0.start: speed 7 outside v_bounds [-5, 5]",
    ),
    (
        "inverted-boundary",
        _set("world.boundary", [10.0, -3.0, -2.0, 3.0]),
        "world.boundary: inverted bounds: expected [xmin, ymin, xmax, ymax] with xmin < xmax",
    ),
    (
        "inverted-rectangle",
        _set("world.rectangles", [[1.0, 1.0, 0.0, 2.0]]),
        "world.rectangles.0: inverted bounds",
    ),
    (
        "goal-outside-boundary",
        _set("agents.0.goal", [12.0, 0.0, 0.0, 0.0]),
        "agents.0.goal: body (radius 0.4 m) at (12, 0) is not inside the boundary [-2, -3, 10, 3]",
    ),
    (
        "start-inside-circle",
        _set("agents.1.start", [4.0, 2.0, 0.0, 0.0]),
        "agents.1.start: body (radius 0.4 m) at (4, 2) overlaps an obstacle (world.circles.0)",
    ),
    (
        "goal-inside-polygon",
        _set("world.polygons", [{"vertices": [[8.0, 1.0], [9.5, 1.0], [9.0, 2.5]]}]),
        "agents.0.goal: body (radius 0.4 m) at (8.6, 1.67) overlaps an obstacle (world.polygons.0)",
    ),
    (
        "start-inside-rectangle",
        _set("world.rectangles", [[0.0, -2.0, 1.0, -1.0]]),
        "agents.0.start: body (radius 0.4 m) at (0.6, -1.2) overlaps an obstacle "
        "(world.rectangles.0)",
    ),
    (
        "overlapping-starts",
        _set("agents.1.start", [1.0, -1.0, 0.0, 0.0]),
        "agents.1.start: body overlaps agents.0's at the start (0.447 m apart, radii add up to",
    ),
    (
        "overlapping-starts-beside-a-bad-planner",  # a planner name is not geometry
        _set("agents.1.start", [1.0, -1.0, 0.0, 0.0], "agents.1.planner", "magic"),
        "agents.1.start: body overlaps agents.0's at the start (0.447 m apart, radii add up to",
    ),
    ("no-agents", _set("agents", []), "agents: at least one agent is required, got none"),
    (
        "non-convex-polygon",
        _set("world.polygons", [{"vertices": [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]}]),
        "world.polygons.0.vertices: polygon must be convex and simple",
    ),
    (
        "self-intersecting-polygon",
        _set("world.polygons", [{"vertices": [[0, 1], [1, 2], [1, 1], [0, 2]]}]),
        "world.polygons.0.vertices: polygon must be convex and simple",
    ),
    (
        "two-vertex-polygon",
        _set("world.polygons", [{"vertices": [[0, 0], [1, 1]]}]),
        "world.polygons.0.vertices: a polygon needs at least 3 vertices, got 2",
    ),
    ("world-missing", lambda d: d.pop("world"), "world: required, but missing"),
    (
        "agent-not-a-mapping",
        _set("agents.1", [8.07, 2.28, -2.28, 0.0]),
        "agents.1: expected a mapping (key: value, ...), got a list",
    ),
    (
        "name-with-slash",
        _set("name", "../../etc"),
        "name: '../../etc' cannot be used in file names",
    ),
]
RAW_CASES = [  # files that are not scenario data at all
    ("not-a-mapping", "- 1\n- 2\n", "a scenario must be a mapping (key: value, ...), got a list"),
    ("empty-file", "", "a scenario must be a mapping (key: value, ...), got null"),
    ("yaml-syntax", "name: x\nworld: {boundary: [0, 0\nagents: 3\n", "not valid YAML: expected"),
    ("duplicate-key", "name: a\nname: b\n", "not valid YAML: found duplicate key 'name' at line 2"),
    (
        "duplicate-beside-merge",  # a merge key is fine (next test); a key twice is not
        "a: &d {x: 1}\nb: {<<: *d, y: 2, y: 3}\n",
        "not valid YAML: found duplicate key 'y' at line 2",
    ),
    ("python-tag", "name: !!python/object:os.system x\n", "not valid YAML"),
    (
        "nested-too-deeply",  # PyYAML parses recursively: Python's recursion limit
        "agents: " + "[" * 5000 + "]" * 5000 + "\n",
        "not a scenario: its lists or mappings are nested too deeply",
    ),
]


def _write(tmp_path: Path, name: str, patch) -> Path:
    d = copy.deepcopy(BASE)
    patch(d)
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def _main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    return run_cli(monkeypatch, capsys, *args)


def test_the_table_is_long_and_distinct():
    assert len(CASES) + len(RAW_CASES) >= 15
    ids = [c[0] for c in CASES + RAW_CASES]
    assert len(set(ids)) == len(ids)
    assert len({c[2] for c in CASES + RAW_CASES}) >= 30  # distinct messages


def test_base_is_valid(monkeypatch, capsys, tmp_path):
    p = _write(tmp_path, "ok", lambda d: None)
    code, out, err = _main(monkeypatch, capsys, "validate", str(p))
    assert code == 0 and out == f"{p}: valid, 2 agents\n" and err == ""


def test_validate_notes_what_is_valid_but_likely_not_meant(monkeypatch, capsys, tmp_path):
    """Goals 0.3 m apart for bodies of 0.4 m (they overlap by 0.5 m there) and a start
    0.2 m from its goal are valid, with a note each, by validate and by run (exit 0)."""
    p = _write(
        tmp_path,
        "notes",
        _set("agents.1.goal", [1.3, -0.8, 0.0, 0.0], "agents.0.goal", [1.0, -1.0, 0.0, 0.0]),
    )
    d = yaml.safe_load(p.read_text())
    d["agents"][0]["start"] = [0.8, -1.0, 0.0, 0.0]  # 0.2 m from its goal
    d["agents"][1]["start"] = [8.0, 1.0, 3.14, 0.0]
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    code, out, err = _main(monkeypatch, capsys, "validate", str(p))
    gap = math.dist((1.3, -0.8), (1.0, -1.0))
    assert code == 0 and err == "", err
    assert out.splitlines() == [
        f"{p}: valid, 2 agents",
        f"{p}: note: agents.0.goal: 0.2 m from its start, within 0.5 m: it has arrived before "
        "it moves",
        f"{p}: note: agents.1.goal: body at its goal overlaps agents.0's at theirs "
        f"({gap:.3g} m apart, radii add up to 0.8 m): both cannot arrive",
    ]
    assert scenarios.scenario_notes(load_scenario("narrow_way")) == []


@pytest.mark.parametrize("name, patch, message", CASES, ids=[c[0] for c in CASES])
def test_malformed_scenario(monkeypatch, capsys, tmp_path, name, patch, message):
    p = _write(tmp_path, name, patch)
    code, out, err = _main(monkeypatch, capsys, "validate", str(p))
    assert code == 2
    assert any(line.startswith(f"{p}: {message}") for line in out.splitlines()), out
    assert err.startswith(f"error: {p}: not a valid scenario (") and err.count("\n") == 1
    assert "Traceback" not in out + err
    # the library loader refuses it with the same problem
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert message in str(e.value)


@pytest.mark.parametrize("name, text, message", RAW_CASES, ids=[c[0] for c in RAW_CASES])
def test_malformed_file(monkeypatch, capsys, tmp_path, name, text, message):
    p = tmp_path / f"{name}.yaml"
    p.write_text(text)
    code, out, err = _main(monkeypatch, capsys, "validate", str(p))
    assert code == 2 and out.startswith(f"{p}: {message}"), out
    assert err.startswith(f"error: {p}: not a valid scenario (1 problem)")
    with pytest.raises(ScenarioError, match="not valid YAML|must be a mapping|nested too deeply"):
        load_scenario(p)


def test_an_empty_scenario_argument_is_not_the_current_folder(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    code, out, err = _main(monkeypatch, capsys, "validate", "")
    assert code == 2 and out == (
        "a built-in scenario name or a scenario file is needed, not an empty value\n"
    )
    assert err == "error: '': not a valid scenario (1 problem)\n"
    code, out, err = _main(monkeypatch, capsys, "run", "")
    assert code == 2 and err == (
        "error: a built-in scenario name or a scenario file is needed, not an empty value\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_missing_file_and_folder(monkeypatch, capsys, tmp_path):
    code, out, _ = _main(monkeypatch, capsys, "validate", str(tmp_path / "nope.yaml"))
    assert code == 2 and "nope.yaml: no such file or built-in scenario (built-ins:" in out
    code, out, _ = _main(monkeypatch, capsys, "validate", str(tmp_path))
    assert code == 2 and f"{tmp_path}: is a folder, not a scenario file" in out


def test_a_fifo_is_refused_without_blocking(monkeypatch, capsys, tmp_path):
    """Reading a named pipe would wait for a writer forever; it is refused up front."""
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    code, out, _ = _main(monkeypatch, capsys, "validate", str(fifo))
    assert code == 2 and f"{fifo}: not a regular file" in out
    code, _, err = _main(monkeypatch, capsys, "run", str(fifo), "--out", str(tmp_path / "o"))
    assert code == 2 and err == f"error: {fifo}: not a regular file\n"
    code, _, err = _main(monkeypatch, capsys, "report", str(fifo), "--out", str(tmp_path / "r"))
    assert code == 2 and err == f"error: {fifo}: not a regular file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.yaml"]


def test_every_problem_is_reported_at_once(monkeypatch, capsys, tmp_path):
    """Field problems and placement problems of the valid parts come together."""
    p = _write(
        tmp_path,
        "many",
        _set(
            "ts",
            -1.0,
            "agents.1.radius",
            "big",
            "agents.0.start",
            [4.0, 2.0, 0.0, 0.0],
            "world.circles.1.radius",
            math.nan,
            "agent_defaults.bogus",
            3,
        ),
    )
    code, out, err = _main(monkeypatch, capsys, "validate", str(p))
    assert code == 2
    lines = out.splitlines()
    assert len(lines) == 5, out
    for expected in (
        "ts: must be > 0, got -1",
        "world.circles.1.radius: must be a finite number, not .nan",
        "agent_defaults.bogus: unknown key",
        "agents.1.radius: expected a number, got text 'big'",
        "agents.0.start: body (radius 0.4 m) at (4, 2) overlaps an obstacle (world.circles.0)",
    ):
        assert any(line.startswith(f"{p}: {expected}") for line in lines), expected
    assert err == f"error: {p}: not a valid scenario (5 problems)\n"
    # the same problems from the library, in the same order
    d = yaml.safe_load(p.read_text())
    assert [f"{p}: {q}" for q in scenario_problems(d)] == lines


def test_an_agent_with_an_invalid_field_still_gets_its_other_checks():
    """An agent whose start is malformed still has its inverted input bounds reported, and one
    whose Q is malformed its start speed outside v_bounds and its goal inside an obstacle;
    checks that would need an invalid field (here the radius) are left out, not made up."""
    d = copy.deepcopy(BASE)
    _set(
        "agents.0.start",
        [0.0, 1.0, 0.0],
        "agents.0.u_min",
        [2.0, 2.0],
        "agents.0.u_max",
        [-2.0, -2.0],
        "agents.1.Q",
        "high",
        "agents.1.start",
        [8.0, -1.0, 3.14, 9.0],
        "agents.1.goal",
        [4.0, 2.0, 3.14, 0.0],
    )(d)
    assert scenario_problems(d) == [
        scenarios.ScenarioProblem("agents.0.start", "expected 4 numbers [px, py, theta, v], got 3"),
        scenarios.ScenarioProblem(
            "agents.1.Q", "expected a list of 4 numbers [q_px, q_py, q_theta, q_v], got text 'high'"
        ),
        scenarios.ScenarioProblem(
            "agents.0.u_min/u_max",
            "lower input bound exceeds the upper one: accel 2 > -2, yaw_rate 2 > -2",
        ),
        scenarios.ScenarioProblem("agents.1.start", "speed 9 outside v_bounds [-5, 5]"),
        scenarios.ScenarioProblem(
            "agents.1.goal",
            "body (radius 0.4 m) at (4, 2) overlaps an obstacle (world.circles.0)",
        ),
    ]
    _set("agents.1.radius", -1.0)(d)  # now agent 1's bodies cannot be placed: speed only
    assert [str(q) for q in scenario_problems(d)][3:] == [
        "agents.0.u_min/u_max: lower input bound exceeds the upper one: accel 2 > -2, "
        "yaw_rate 2 > -2",
        "agents.1.start: speed 9 outside v_bounds [-5, 5]",
    ]


def test_builtins_validate(monkeypatch, capsys):
    names = scenarios.builtin_names()
    code, out, err = _main(monkeypatch, capsys, "validate", *names)
    assert code == 0 and err == ""
    assert out.splitlines() == [f"{n}: valid, {load_scenario(n).n_agents} agents" for n in names]


def test_several_files(monkeypatch, capsys, tmp_path):
    bad = _write(tmp_path, "bad", _set("horizon", 0))
    code, out, err = _main(monkeypatch, capsys, "validate", "narrow_way", str(bad))
    assert code == 2
    assert out.splitlines() == [
        "narrow_way: valid, 2 agents",
        f"{bad}: horizon: must be >= 1, got 0",
    ]
    assert err == "error: 1 of 2 scenarios not valid (1 problem)\n"


def test_published_schema_is_current():
    """docs/scenario.schema.json is what `ipgsim schema` prints (regenerate it with
    `ipgsim schema --out docs/scenario.schema.json --force`)."""
    committed = (ROOT / "docs" / "scenario.schema.json").read_text()
    assert committed == cli.schema_text()

    def not_json(name: str):  # Python's json reads NaN and Infinity; JSON parsers do not
        raise AssertionError(f"the schema holds {name}, which is not JSON")

    s = json.loads(committed, parse_constant=not_json)
    assert "default" not in s["$defs"]["PerceptionModel"]["properties"]["front_range"]
    assert s["properties"]["perception"]["default"]["sensing_range"] == 1.5
    assert s["$schema"].startswith("https://json-schema.org/")
    assert s["additionalProperties"] is False and set(s["required"]) == {"world", "agents"}
    agent = s["$defs"]["AgentModel"]
    assert agent["properties"]["start"]["minItems"] == agent["properties"]["start"]["maxItems"]
    planner = json.dumps(agent["properties"]["planner"])
    assert all(m in planner for m in scenarios.PLANNER_NAMES)


def test_schema_command(monkeypatch, capsys, tmp_path):
    code, out, err = _main(monkeypatch, capsys, "schema")
    assert code == 0 and out == cli.schema_text() and err == ""
    code, _, _ = _main(monkeypatch, capsys, "schema", "--out", str(tmp_path / "s.json"))
    assert code == 0 and (tmp_path / "s.json").read_text() == cli.schema_text()
    # the same schema again: nothing to lose, so no --force needed
    code, _, _ = _main(monkeypatch, capsys, "schema", "--out", str(tmp_path / "s.json"))
    assert code == 0


def test_schema_out_keeps_a_file_that_holds_something_else(monkeypatch, capsys, tmp_path):
    """A mistyped --out (a scenario file) is refused in one line and left as it was; --force
    replaces it."""
    f = tmp_path / "mine.yaml"
    f.write_text("world: {}\n")
    code, out, err = _main(monkeypatch, capsys, "schema", "--out", str(f))
    assert code == 2 and out == ""
    assert err == f"error: --out {f} exists; pass --force to overwrite it\n"
    assert f.read_text() == "world: {}\n"
    code, _, _ = _main(monkeypatch, capsys, "schema", "--out", str(f), "--force")
    assert code == 0 and f.read_text() == cli.schema_text()


def test_internal_errors_have_a_traceback_only_with_debug(monkeypatch, capsys, tmp_path):
    def boom(name):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(scenarios, "validate_file", boom)
    code, out, err = _main(monkeypatch, capsys, "validate", "narrow_way")
    assert code == 1
    assert err == "internal error: RuntimeError: boom (rerun with --debug for the traceback)\n"
    assert "Traceback" not in err
    monkeypatch.setattr(sys, "argv", ["ipgsim", "--debug", "validate", "narrow_way"])
    with pytest.raises(RuntimeError, match="boom"):  # the traceback is Python's own
        cli.main()


def test_long_error_lines_are_not_wrapped(monkeypatch, capsys, tmp_path):
    p = _write(tmp_path, "x" * 150, _set("ts", 0))
    code, _, err = _main(monkeypatch, capsys, "run", str(p), "--out", str(tmp_path / "o"))
    assert code == 2
    assert err == f"error: {p}: ts: must be > 0, got 0\n"


def test_staged_output_is_all_or_nothing(tmp_path):
    out = tmp_path / "a" / "b" / "out"
    with pytest.raises(RuntimeError), cli.common.staged(out) as stage:
        (stage / "half.txt").write_text("x")
        raise RuntimeError("fails half way")
    assert not (tmp_path / "a").exists()  # nor the parents it created
    with cli.common.staged(out) as stage:
        (stage / "f.txt").write_text("1")
        (stage / "sub").mkdir()
        (stage / "sub" / "g.txt").write_text("1")
    assert sorted(p.name for p in out.iterdir()) == ["f.txt", "sub"]
    (out / "keep.txt").write_text("mine")
    with cli.common.staged(out) as stage:  # --force: same names replaced, others kept
        (stage / "f.txt").write_text("2")
        (stage / "sub").mkdir()
    assert (out / "f.txt").read_text() == "2" and (out / "keep.txt").exists()
    assert not (out / "sub" / "g.txt").exists()
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]  # no staging folder left
    (out / "old=1").mkdir()
    with cli.common.staged(out, ("f.txt", "sub", "old=*")) as stage:  # what this command writes
        (stage / "f.txt").write_text("3")
    # an earlier run's files that this one did not write are gone; the user's are kept
    assert sorted(p.name for p in out.iterdir()) == ["f.txt", "keep.txt"]


# ---------------------------------------------------------------------------------------------
# The real console script, in subprocesses: bad input creates nothing


def _ipgsim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "IPGSIM_CACHE": ""}
    return subprocess.run(
        [str(IPGSIM), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def test_console_script_refuses_bad_input_and_creates_nothing(tmp_path):
    bad = _write(tmp_path, "bad", _set("agents.1.start", [1, 2, 3], "ts", math.nan))
    work = tmp_path / "work"
    work.mkdir()
    r = _ipgsim("validate", str(bad), cwd=work)
    assert r.returncode == 2, r.stderr
    assert r.stdout.splitlines() == [
        f"{bad}: ts: must be a finite number, not .nan (NaN and infinities are not allowed)",
        f"{bad}: agents.1.start: expected 4 numbers [px, py, theta, v], got 3",
    ]
    assert r.stderr == f"error: {bad}: not a valid scenario (2 problems)\n"
    r = _ipgsim("run", str(bad), "--out", str(work / "out"), cwd=work)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr == (  # one line: the first problem; validate lists them all
        f"error: {bad}: ts: must be a finite number, not .nan (NaN and infinities are not "
        f"allowed) (and 1 more problem; 'ipgsim validate {bad}' lists them all)\n"
    )
    r = _ipgsim("run", str(bad), cwd=work)  # into the default output folder
    assert r.returncode == 2 and "(and 1 more problem;" in r.stderr
    assert list(work.iterdir()) == []


def test_bad_options_create_nothing(monkeypatch, capsys, tmp_path):
    bad = _write(tmp_path, "bad", _set("horizon", -1))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for args, message in (
        (["sweep", str(bad), "--out", "sw"], f"error: {bad}: horizon: must be >= 1, got -1\n"),
        (["run", "narrow_way", "--time-limit", "nan"], "error: --time-limit must be a positive"),
        (["run", "narrow_way", "--time-limit", "0.01"], "error: --time-limit 0.01 is shorter"),
        (["run", "narrow_way", "--method", "nash"], "error: unknown method 'nash'; valid: ipg,"),
        (
            ["bench", "--methods", "ipg,magic", "--json", "b.json"],
            "error: unknown method 'magic'; valid: ipg, centralized, vanilla, brake, ignore",
        ),
        (
            ["bench", "--methods", "ipg,ipg", "--json", "b.json"],
            "error: --methods lists a method twice",
        ),
        (["bench", "--time-limit", "-1", "--json", "b.json"], "error: --time-limit must be"),
        (
            ["bench", "--time-limit", "3", "--max-time", "1", "--json", "b.json"],
            "error: --max-time 1 is shorter than --time-limit 3",
        ),
        (["bench", "--cases", "some", "--json", "b.json"], "error: --cases must be 'paper'"),
        (["bench", "--row-solves", "loop", "--json", "b.json"], "error: --row-solves must be"),
        (["generate", "narrow_way", "--row-solves", "x", "--out", "g"], "error: --row-solves"),
        (["run", "narrow_way", "--obstacle-agents", "-2"], "error: --obstacle-agents must be"),
        (
            ["generate", "narrow_way", "--obstacle-agents", "some", "--out", "g"],
            "error: --obstacle-agents must be a whole number >= 0 or 'all', not 'some'",
        ),
        (["run", "narrow_way", "--neighbors", "0"], "error: --neighbors must be a whole number"),
        (["sweep", "narrow_way", "--values", "", "--out", "sw"], "error: --values must be comma"),
        (["run", "narrow_way", "--neighbors", "2_0"], "error: --neighbors must be a whole"),
        (["run", "narrow_way", "--obstacle-agents", "+2"], "error: --obstacle-agents must be"),
        (
            ["generate", "narrow_way", "--neighbors", "1.5", "--out", "g"],
            "error: --neighbors must be a whole number >= 1 or 'all', not '1.5'",
        ),
        (
            ["bench", "--cases", "random", "--trials", "1", "--seed", "-1", "--json", "b.json"],
            "error: --seed must be a whole number in 0..9223372036854775807, not -1",
        ),
        (["generate", "narrow_way", "--seed", "-3", "--out", "g"], "error: --seed must be"),
        (["run", "narrow_way", "--seed", "-1"], "error: --seed must be a whole number in 0.."),
        # the files' seed columns are 64-bit integers
        (["run", "narrow_way", "--seed", str(2**63)], "error: --seed must be a whole number in"),
        (
            ["generate", "narrow_way", "--seed", str(2**63), "--out", "g"],
            f"error: --seed must be a whole number in 0..{2**63 - 1}, not {2**63}",
        ),
        (
            ["bench", "--cases", "random", "--trials", "1", "--seed", str(2**64), "--json", "b"],
            "error: --seed must be a whole number in",
        ),
        (
            ["generate", "narrow_way", "--time-limit", "0.01", "--out", "g"],
            "error: --time-limit 0.01 s is shorter than one step (0.1 s) of 'narrow_way'",
        ),
        (
            ["generate", "t_intersection", "--jitter", "nan", "--out", "g"],
            "error: --jitter must be a finite number >= 0 (m and rad), not nan",
        ),
        (["generate", "t_intersection", "--jitter", "-1", "--out", "g"], "error: --jitter must"),
        (
            ["generate", "narrow_way", "--dask", "foo", "--out", "g"],
            "error: cannot reach --dask foo: ",
        ),
        (
            ["generate", "narrow_way", "--dask", "tcp://127.0.0.1:1", "--dask-timeout", "nan"]
            + ["--out", "g"],
            "error: --dask-timeout must be a number of seconds > 0, not nan",
        ),
        (
            ["generate", "narrow_way", "--dask", "", "--out", "g"],
            "error: --dask needs 'local' or a scheduler address tcp://host:port",
        ),
        (["bench", "--jobs", "0", "--json", "b.json"], "error: --jobs must be at least 1"),
        (
            ["bench", "--methods", "ipg,,vanilla", "--json", "b.json"],
            "error: --methods has an empty item: 'ipg,,vanilla'",
        ),
        (["bench", "--methods", " , ", "--json", "b.json"], "error: --methods names no method"),
        (["bench", "--resume"], "error: --resume needs --json"),
        (["run", "narrow_way", "--out", ""], "error: --out needs a path, not an empty value"),
        (["bench", "--json="], "error: --json needs a path, not an empty value"),
        (
            ["bench", "--json", "newdir/"],
            "error: --json newdir/: names a file, but ends with '/' as a folder does",
        ),
        (["schema", "--out=newdir/"], "error: --out newdir/: names a file, but ends with '/'"),
        (
            ["generate", "narrow_way", "--methods", "ipg,", "--out", "g"],
            "error: --methods has an empty item: 'ipg,'",
        ),
        (
            ["bench", "--cases", "random", "--trials", "1000000000", "--json", "b.json"],
            "error: --trials must be at most 10000, not 1000000000",
        ),
        (
            ["generate", "narrow_way", "--count", "1000000000", "--out", "g"],
            "error: --count must be at most 10000000, not 1000000000",
        ),
        (
            ["generate", "circle_swap", "--agents", "100000", "--out", "g"],
            "error: circle_swap needs a whole number of agents in 2..256, not 100000",
        ),
        (["generate", "narrow_way", "--jobs", "0", "--out", "g"], "error: --jobs must be"),
        # tens of thousands of JAX processes would exhaust the memory before any result
        (["bench", "--jobs", "100000", "--json", "b.json"], "error: --jobs 100000 is more than"),
        (["generate", "narrow_way", "--jobs", "100000", "--out", "g"], "error: --jobs 100000 is"),
        (
            ["generate", "narrow_way", "--dask", "local", "--jobs", "100000", "--out", "g"],
            "error: --jobs 100000 is more than",
        ),
        (
            ["run", "narrow_way", "--out", "x" * 300],
            "error: --out: the name xxxxxxxxxxxxxxxxxxxx... is too long (300 characters; at most",
        ),
        (["run", "narrow_way", "--out", f"a/{'x' * 300}/b"], "error: --out: the name xxx"),
        (["bench", "--json", "x" * 300 + ".json"], "error: --json: the name xxx"),
        (["generate", "narrow_way", "--out", "x" * 300], "error: --out: the name xxx"),
        (["schema", "--out", "x" * 300], "error: --out: the name xxx"),
        (["report", ".", "--out", "rep"], "error: .: is a folder, not a JSON file"),
        (
            ["generate", "narrow_way", "--engine", "fast", "--out", "g"],
            "error: --engine must be one of auto, loop, lockstep, not 'fast'",
        ),
    ):
        code, out, err = _main(monkeypatch, capsys, *args)
        assert code == 2 and err.startswith(message), (args, err)
        assert "Traceback" not in err
    assert list(work.iterdir()) == []


def test_a_scheduler_nobody_answers_at_is_refused_after_the_dask_timeout(
    monkeypatch, capsys, tmp_path
):
    import socket

    with socket.socket() as sock:  # a port that was free a moment ago: nobody listens there
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    monkeypatch.chdir(tmp_path)
    address = f"tcp://127.0.0.1:{port}"
    t0 = time.perf_counter()
    code, out, err = _main(
        monkeypatch, capsys, "generate", "narrow_way", "--dask", address, "--dask-timeout", "1",
        "--out", "g",
    )  # fmt: skip
    assert code == 2 and err.startswith(f"error: cannot reach --dask {address}: "), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert time.perf_counter() - t0 < 15  # Dask's own connect timeout is 30 s
    assert list(tmp_path.iterdir()) == []


def test_outputs_that_cannot_be_written_are_refused_before_any_work(monkeypatch, capsys, tmp_path):
    (tmp_path / "afile").write_text("")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    under = tmp_path / "afile" / "x"
    cases = [
        (["run", "narrow_way", "--out", str(under / "y")], "--out", under / "y"),
        (["bench", "--json", str(under / "r.json")], "--json", under / "r.json"),
        (["bench", "--report", str(under)], "--report", under),
        (["generate", "narrow_way", "--out", str(under)], "--out", under),
        (["schema", "--out", str(under / "s.json")], "--out", under / "s.json"),
    ]
    for args, option, path in cases:
        code, out, err = _main(monkeypatch, capsys, *args)
        assert code == 2, (args, err)
        assert err == f"error: {option} {path}: {tmp_path / 'afile'} is a file, not a folder\n"
    if Path("/proc/self").is_dir():  # a folder nobody can create entries in, even root
        code, out, err = _main(monkeypatch, capsys, "demo", "--out", "/proc/ipgsim-demo")
        assert code == 2
        assert err.startswith("error: --out /proc/ipgsim-demo: cannot write in /proc (")
    assert list(work.iterdir()) == [] and (tmp_path / "afile").read_text() == ""


def test_sigterm_leaves_no_partial_output(tmp_path, jax_cache):
    """A ``kill`` while the outputs are being written (an animation takes seconds) removes the
    staging folder, as Ctrl-C does; exit status 143."""
    import signal
    import time

    env = {**os.environ, "IPGSIM_CACHE": str(jax_cache)}
    p = subprocess.Popen(
        [str(IPGSIM), "run", "narrow_way", "--time-limit", "3", "--out", "r"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not any(tmp_path.glob(".r.*.tmp/*")) and time.monotonic() < deadline:
            assert p.poll() is None, p.stderr.read()
            time.sleep(0.02)
        p.send_signal(signal.SIGTERM)
        _, stderr = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 143, stderr
    assert stderr.splitlines()[-1] == "terminated" and "Traceback" not in stderr
    assert list(tmp_path.iterdir()) == []


def test_usage_errors_are_one_line_with_the_command_to_ask(monkeypatch, capsys, tmp_path):
    """Unknown options and commands, values of the wrong type, a missing argument: the errors
    of the command-line parser itself are usage errors (exit 2), not internal errors."""
    monkeypatch.chdir(tmp_path)
    for args, line in (
        (["run", "narrow_way", "--bogus"], "error: No such option: --bogus"),
        (["bogus"], "error: No such command 'bogus'."),
        (["run", "narrow_way", "--time-limit", "abc"], "error: Invalid value for '--time-limit'"),
        (["generate", "narrow_way", "--count", "x", "--out", "g"], "error: Invalid value for"),
        (["run"], "error: Missing argument 'scenario'."),
    ):
        code, out, err = _main(monkeypatch, capsys, *args)
        assert code == 2, (args, err)
        assert err.startswith(line) and err.count("\n") == 1, (args, err)
        assert "internal error" not in err and "Traceback" not in err
        assert err.rstrip().endswith("--help')"), err
    assert list(tmp_path.iterdir()) == []
    r = _ipgsim("run", "narrow_way", "--bogus", cwd=tmp_path)  # the real console script
    assert r.returncode == 2
    assert r.stderr.startswith("error: No such option: --bogus") and r.stderr.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_version(monkeypatch, capsys):
    import ipgsim

    code, out, err = _main(monkeypatch, capsys, "--version")
    assert (code, out, err) == (0, f"ipgsim {ipgsim.__version__}\n", "")


def test_existing_outputs_are_not_overwritten_without_force(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("keep me")
    for cmd in (["run", "narrow_way"], ["sweep", "narrow_way"], ["demo"]):
        code, _, err = _main(monkeypatch, capsys, *cmd, "--out", str(out))
        assert code == 2, (cmd, err)
        assert err == (
            f"error: --out {out} exists and is not empty; pass --force to overwrite its files\n"
        )
    (tmp_path / "file").write_text("")
    code, _, err = _main(monkeypatch, capsys, "run", "narrow_way", "--out", "file")
    assert code == 2 and err == "error: --out file exists and is not a folder\n"
    (tmp_path / "r.json").write_text("{}")
    code, _, err = _main(monkeypatch, capsys, "bench", "--json", "r.json")
    assert code == 2 and err == "error: --json r.json exists; pass --force to overwrite it\n"
    assert (out / "old.txt").read_text() == "keep me" and (tmp_path / "r.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "out", "r.json"]
    # without --out, the message names the default folder as the default, not as an --out
    for cmd, default in (
        (["run", "narrow_way", "--method", "ipg"], Path("ipgsim-run") / "narrow_way-ipg"),
        (["sweep", "narrow_way"], Path("ipgsim-sweep") / "narrow_way-D"),
    ):
        (tmp_path / default).mkdir(parents=True)
        (tmp_path / default / "old.txt").write_text("keep me")
        code, _, err = _main(monkeypatch, capsys, *cmd)
        assert code == 2 and err == (
            f"error: the default output folder {default} exists and is not empty; pass --force "
            "to overwrite its files, or --out to write elsewhere\n"
        )


def test_a_signal_that_python_would_discard_comes_again():
    """An exception raised in a garbage-collector callback (JAX has one) or a finaliser is
    discarded by Python: a Ctrl-C or SIGTERM landing there was lost and the run went on (a
    review saw ``generate`` exit 0 after SIGINT 2 times in 20). The handler then sends the
    signal again shortly instead; elsewhere it raises at once."""
    import gc
    import signal
    import sys
    import time

    frames = []

    def callback(phase, info):
        frames.append(sys._getframe())

    class Finaliser:
        def __del__(self):
            frames.append(sys._getframe())

    Finaliser()
    assert cli.entry._discarding(frames[-1])
    got = []
    old = signal.signal(signal.SIGUSR1, lambda s, f: got.append(s))
    gc.callbacks.append(callback)
    try:
        gc.collect()
        in_gc = frames[-1]
        assert cli.entry._discarding(in_gc) and not cli.entry._discarding(sys._getframe())
        assert cli.entry._on_signal(signal.SIGUSR1, in_gc) is None  # deferred, not raised
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        gc.callbacks.remove(callback)
        signal.signal(signal.SIGUSR1, old)
    assert got == [signal.SIGUSR1]
    with pytest.raises(KeyboardInterrupt):
        cli.entry._on_signal(signal.SIGINT, sys._getframe())
    with pytest.raises(cli.entry._Terminated):
        cli.entry._on_signal(signal.SIGTERM, sys._getframe())
    # a finaliser that never returns: after a second of re-sends the signal raises anyway
    got.clear()
    old = signal.signal(signal.SIGUSR1, lambda s, f: got.append(s))
    gc.callbacks.append(callback)
    try:
        for _ in range(cli.entry._MAX_DEFERRED):
            assert cli.entry._on_signal(signal.SIGUSR1, in_gc) is None
        with pytest.raises(cli.entry._Terminated):
            cli.entry._on_signal(signal.SIGUSR1, in_gc)
        assert cli.entry._on_signal(signal.SIGUSR1, in_gc) is None  # the count starts again
        deadline = time.monotonic() + 5
        while len(got) < cli.entry._MAX_DEFERRED + 1 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        gc.callbacks.remove(callback)
        signal.signal(signal.SIGUSR1, old)
        cli.entry._DEFERRED["count"] = 0


def test_a_signal_the_caller_ignores_stays_ignored():
    """A shell starts a background job with SIGINT ignored (``cmd &``, ``trap '' INT``):
    the CLI installs its handler only over the default handling."""
    import signal

    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        cli.entry._install_signal_handlers()
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        cli.entry._install_signal_handlers()
        assert signal.getsignal(signal.SIGINT) is cli.entry._on_signal
        assert signal.getsignal(signal.SIGTERM) is cli.entry._on_signal
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])


def test_yaml_merge_keys_work_and_a_written_key_overrides_the_merged_one(tmp_path):
    text = """name: merged
world: {boundary: [-10, -10, 10, 10]}
agents:
  - &first {start: [0, 0, 0, 0], goal: [5, 0, 0, 0], safety: 1.2, planner: vanilla}
  - <<: *first
    start: [0, 3, 0, 0]
    goal: [5, 3, 0, 0]
"""
    p = tmp_path / "merged.yaml"
    p.write_text(text)
    sc = scenarios.load_scenario(p)
    assert [a.start[:2] for a in sc.agents] == [(0.0, 0.0), (0.0, 3.0)]
    assert [a.params.safety for a in sc.agents] == [1.2, 1.2]
    assert sc.planners == ("vanilla", "vanilla")


def test_a_malformed_default_is_not_replaced_by_the_built_in_one(tmp_path):
    """agent_defaults with a bad radius and v_bounds: an agent that takes them gets no check
    that needs them (no "speed 6 outside v_bounds [-5, 5]", values that are not in the
    file); an agent that sets its own still gets its checks."""
    data = copy.deepcopy(BASE)
    data["agent_defaults"] = {**data.get("agent_defaults", {}), "radius": -0.2, "v_bounds": [1, 0]}
    data["agents"][0]["start"] = [0.6, -1.2, 0.0, 6.0]
    data["agents"][1].update(radius=0.4, v_bounds=[-1.0, 1.0])
    data["agents"][1]["start"] = [*data["agents"][1]["start"][:3], 2.0]
    problems = [str(p) for p in scenarios.scenario_problems(data)]
    assert problems == [
        "agent_defaults.radius: must be > 0, got -0.2",
        "agent_defaults.v_bounds: v_min 1 > v_max 0",
        "agents.1.start: speed 2 outside v_bounds [-1, 1]",
    ], problems
    # a bad radius leaves the speed check, which needs only v_bounds (its own here)
    data["agent_defaults"]["v_bounds"] = [-5.0, 5.0]
    del data["agents"][1]["radius"]
    data["agents"][1]["start"] = [0.6, 1.2, 0.0, 2.0]  # on top of agent 0: not checked
    data["agents"][0]["start"] = [0.6, 1.2, 0.0, 0.0]
    problems = [str(p) for p in scenarios.scenario_problems(data)]
    assert problems == [
        "agent_defaults.radius: must be > 0, got -0.2",
        "agents.1.start: speed 2 outside v_bounds [-1, 1]",
    ], problems


def test_a_bare_ipgsim_prints_the_help_alone(tmp_path):
    r = _ipgsim(cwd=tmp_path)
    assert r.returncode == 0 and "Usage" in r.stdout and r.stderr == ""


def test_sweep_refuses_a_value_twice_and_keeps_every_digit_in_folder_names(monkeypatch, capsys):
    code, _, err = _main(monkeypatch, capsys, "sweep", "narrow_way", "--values", "10,10.0")
    assert code == 2 and err == "error: --values lists 10 twice\n"
    assert value_folder("D", 40.0) == "D=40"
    assert value_folder("D", 40.0000001) == "D=40.0000001" != value_folder("D", 40.0)
    assert value_folder("D", 40.00000000000001) == "D=40.00000000000001"
    assert value_folder("s", 0.1) == "s=0.1" and value_folder("Q", 1e-7) == "Q=1e-07"


def test_dask_info_logs_stay_out_of_the_cli_output_after_dask_is_imported():
    """The CLI sets up logging before ``--dask`` imports distributed, whose import sets its
    loggers to INFO again: its INFO records still stay out, its warnings do not."""
    code = (
        "import logging; from ipgsim.cli import common; common.configure_logging(); "
        "import distributed; "
        "logging.getLogger('distributed.scheduler').info('noise'); "
        "logging.getLogger('distributed.nanny').warning('real trouble'); "
        "logging.getLogger('ipgsim.sim').info('ours, below warning')"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "WARNING distributed.nanny: real trouble\n"


def test_dask_info_logs_stay_out_of_the_cli_output():
    import logging

    import distributed  # noqa: F401 - sets its loggers to INFO on import

    saved = {n: logging.getLogger(n).level for n in ("distributed", "dask")}
    try:
        logging.getLogger("distributed").setLevel(logging.INFO)
        cli.common.configure_logging()
        assert not logging.getLogger("distributed.scheduler").isEnabledFor(logging.INFO)
        assert logging.getLogger("distributed.scheduler").isEnabledFor(logging.WARNING)
    finally:
        for n, level in saved.items():
            logging.getLogger(n).setLevel(level)


def test_demo_run_again_replaces_its_own_earlier_output(monkeypatch, capsys, tmp_path):
    """The README's set-up runs the demo and its "Use" runs it again: a folder holding only
    an earlier demo's files is replaced without --force; one with anything else is not."""
    monkeypatch.chdir(tmp_path)
    demo = tmp_path / "ipgsim-demo"
    demo.mkdir()
    info = {"method": "ipg", "seed": None, "command": "demo"}
    summary = {"run": {"scenario": "narrow_way", "info": info}}
    (demo / "summary.json").write_text(json.dumps(summary))
    (demo / "snapshot.png").write_text("old")
    assert cli.runs._an_earlier_demo(demo)
    (demo / "plot.png").write_text("old")  # `ipgsim plot ipgsim-demo`'s default output
    (demo / "plot.gif").write_text("old")
    assert cli.runs._an_earlier_demo(demo)
    del info["command"]  # an `ipgsim run narrow_way --out ipgsim-demo` of the user's
    (demo / "summary.json").write_text(json.dumps(summary))
    assert not cli.runs._an_earlier_demo(demo)
    info["command"] = "demo"
    (demo / "summary.json").write_text(json.dumps(summary))
    (demo / "notes.txt").write_text("mine")
    assert not cli.runs._an_earlier_demo(demo)  # something of the user's: --force needed
    (demo / "notes.txt").unlink()
    summary["run"]["scenario"] = "t_intersection"  # an `ipgsim run` of another scenario
    (demo / "summary.json").write_text(json.dumps(summary))
    assert not cli.runs._an_earlier_demo(demo)
    (demo / "summary.json").write_text("{not json")
    assert not cli.runs._an_earlier_demo(demo)
    code, _, err = _main(monkeypatch, capsys, "demo")
    assert code == 2 and err.startswith(
        "error: the default output folder ipgsim-demo exists and is not empty; pass --force"
    )
    code, _, err = _main(monkeypatch, capsys, "demo", "--out", "ipgsim-demo")
    assert code == 2 and err.startswith("error: --out ipgsim-demo exists and is not empty")


def test_demo_twice_and_a_one_shard_dataset_end_to_end(monkeypatch, capsys, tmp_path):
    """The demo (cut to 0.3 s) run twice into its default folder: the second replaces the
    first without --force; a dataset of one episode says so in the singular."""
    import dataclasses

    from ipgsim import scenarios

    builtin = scenarios.load_scenario
    short = dataclasses.replace(builtin("narrow_way"), time_limit=0.3)
    monkeypatch.setattr(scenarios, "load_scenario", lambda name: short)
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        code, out, err = _main(monkeypatch, capsys, "demo")
        assert code == 0, err
        assert "narrow_way (ipg): deadlock" in out
    summary = json.loads((tmp_path / "ipgsim-demo" / "summary.json").read_text())
    assert summary["run"]["info"]["command"] == "demo"
    monkeypatch.setattr(scenarios, "load_scenario", builtin)
    argv = ["generate", "narrow_way", "--count", "1", "--time-limit", "0.3", "--out", "ds"]
    code, out, err = _main(monkeypatch, capsys, *argv)
    assert code == 0, err
    assert out.startswith("1 episode in 1 shard written to ds/")


def test_a_resumed_generate_says_what_it_kept_and_what_it_computed(monkeypatch, capsys, tmp_path):
    """A resume of a complete dataset computes nothing and says so (not "written"); a shard
    whose file was damaged is named in a note, computed again, and counted apart from the
    kept ones."""
    monkeypatch.chdir(tmp_path)
    argv = ["generate", "narrow_way", "--count", "2", "--batch", "1", "--methods", "ignore"]
    argv += ["--time-limit", "0.3", "--out", "ds"]
    code, out, err = _main(monkeypatch, capsys, *argv)
    assert code == 0 and out.startswith("2 episodes in 2 shards written to ds/"), err
    code, out, err = _main(monkeypatch, capsys, *argv, "--resume")
    assert code == 0, err
    assert out.splitlines()[0] == "ds/ already holds all 2 episodes in 2 shards; nothing to compute"
    shard = sorted(Path("ds").glob("episodes-*-00001-00001.parquet"))[0]
    before = shard.read_bytes()
    shard.write_bytes(b"damaged")
    code, out, err = _main(monkeypatch, capsys, *argv, "--resume")
    assert code == 0, err
    assert (
        "note: --resume: shard narrow_way-ignore-s0-00001-00001 is missing or does not match "
        "its sha256; computed again"
    ) in err
    assert out.startswith("2 episodes in 2 shards in ds/: 1 computed now, 1 kept from before")
    assert shard.read_bytes() == before


def test_an_interrupted_generate_says_how_to_complete_it(monkeypatch, capsys, tmp_path):
    """Ctrl-C (or a kill) during ``generate`` ends with where the finished shards are and
    that --resume completes them, as bench says of its runs; before the first shard, that
    none was finished (and none is kept)."""
    from ipgsim.storage import dataset

    def interrupted_after(shards: int):
        def generate(*args, on_start, on_shard, **kwargs):
            on_start(4, 0)
            for k in range(shards):
                on_shard({}, k + 1, 4)
            raise KeyboardInterrupt

        return generate

    out = tmp_path / "ds"
    for shards, hint in (
        (0, "aborted; no shard was finished yet"),
        (1, f"aborted; finished shards are kept in {out}; the same command with --resume "
         "completes it"),
    ):  # fmt: skip
        monkeypatch.setitem(cli.common.ON_ABORT, "hint", None)
        monkeypatch.setattr(dataset, "generate", interrupted_after(shards))
        code, _, err = _main(monkeypatch, capsys, "generate", "narrow_way", "--out", str(out))
        assert code == 130
        assert err.splitlines()[-1] == hint


def test_an_interrupted_bench_says_whether_it_kept_any_run(monkeypatch, capsys, tmp_path):
    """Ctrl-C before bench's first run is written: no run is kept (the runs log holds only
    its settings); after one: where they are and that --resume continues."""
    from ipgsim.analysis import experiments

    real = experiments.run_case

    def interrupted_after(runs: int):
        calls = []

        def run_case(*args, **kwargs):
            calls.append(1)
            if len(calls) > runs:
                raise KeyboardInterrupt
            return real(*args, **kwargs)

        return run_case

    for runs, hint in ((0, "aborted; no run was finished yet"), (1, "aborted; finished runs")):
        monkeypatch.setattr(experiments, "run_case", interrupted_after(runs))
        out = tmp_path / f"b{runs}.json"
        argv = ["bench", "--cases", "random", "--trials", "2", "--methods", "ignore"]
        argv += ["--time-limit", "0.2", "--max-time", "0.2", "--json", str(out)]
        code, _, err = _main(monkeypatch, capsys, *argv)
        assert code == 130 and err.splitlines()[-1].startswith(hint), err


def test_planner_options_that_no_agent_of_the_run_reads_get_a_note(capsys):
    """``--neighbors`` / ``--obstacle-agents`` shape only IPG agents' games: set for a run
    without one, they get a one-line note on stderr (the run goes on)."""
    from ipgsim.planning.planners import PlannerConfig

    cli.common.note_ipg_only(PlannerConfig(max_neighbors=2), ["vanilla", "vanilla"])
    err = capsys.readouterr().err
    assert err == (
        "note: --neighbors only shapes the games of ipg agents, and this run has none "
        "(vanilla): no effect\n"
    )
    cli.common.note_ipg_only(PlannerConfig(max_neighbors=None, max_obstacle_agents=1), ["brake"])
    assert capsys.readouterr().err.startswith("note: --neighbors and --obstacle-agents only shape")
    for planner, methods in (
        (PlannerConfig(max_neighbors=2), ["vanilla", "ipg"]),  # an IPG agent reads it
        (PlannerConfig(), ["vanilla"]),  # the defaults: nothing was asked for
        (PlannerConfig(row_solves="map"), ["brake"]),  # every planner reads --row-solves
    ):
        cli.common.note_ipg_only(planner, methods)
        assert capsys.readouterr().err == ""


def test_bench_notes_random_case_options_given_for_the_published_cases(monkeypatch, capsys):
    argv = ["bench", "--seed", "3", "--methods", "ignore", "--time-limit", "0.1"]
    code, out, err = _main(monkeypatch, capsys, *argv, "--max-time", "0.1")
    assert code == 0, err
    assert err.splitlines()[0] == (
        "note: --seed only shapes --cases random; the 20 published cases run"
    )
    assert "│ ignore │    0/20 │    20/20 │" in out  # the 20 published cases ran


def test_bench_records_15_s_or_the_longer_time_limit_when_max_time_is_not_given(
    monkeypatch, capsys, tmp_path
):
    """Without --max-time runs are recorded for 15 s, or to --time-limit where that is longer;
    a --max-time shorter than --time-limit is refused (the table above), never raised."""
    import json

    monkeypatch.chdir(tmp_path)
    base = ["bench", "--cases", "random", "--trials", "1", "--methods", "ignore"]
    for limit, want in (("0.2", 15.0), ("16", 16.0)):
        out = f"b{limit}.json"
        code, _, err = _main(monkeypatch, capsys, *base, "--time-limit", limit, "--json", out)
        assert code == 0, err
        data = json.loads(Path(out).read_text())
        assert data["max_time"] == want and data["time_limit"] == float(limit)
        assert max(float(t) for t in data["by_time_limit"]) == want


def test_resume_with_nothing_to_resume_says_so_and_starts(monkeypatch, capsys, tmp_path):
    """``--resume`` where there is nothing to continue (a first run, or a mistyped path) runs
    as a fresh start, with a note saying so."""
    monkeypatch.chdir(tmp_path)
    argv = ["bench", "--cases", "random", "--trials", "1", "--methods", "ignore"]
    argv += ["--time-limit", "0.2", "--max-time", "0.2", "--json", "r.json", "--resume"]
    code, _, err = _main(monkeypatch, capsys, *argv)
    assert code == 0, err
    assert err.splitlines()[0] == (
        "note: --resume: there is no runs log r.json.runs.jsonl; starting afresh"
    )
    assert Path("r.json").is_file()
    argv = ["generate", "narrow_way", "--count", "1", "--methods", "ignore", "--time-limit"]
    code, _, err = _main(monkeypatch, capsys, *argv, "0.2", "--out", "ds", "--resume")
    assert code == 0, err
    assert err.splitlines()[0] == "note: --resume: ds holds no dataset yet; starting one there"
    assert Path("ds/manifest.json").is_file()
    code, _, err = _main(monkeypatch, capsys, *argv, "0.2", "--out", "ds", "--resume")
    assert code == 0 and "note: --resume" not in err  # now there is one: no note


def test_the_signal_handlers_are_given_back_when_the_command_is_done(monkeypatch, capsys):
    """A SIGTERM in the interpreter's exit, after the command's work, must act as without
    ipgsim (end the process, 143), not raise in an atexit callback, where Python prints a
    traceback and exits 0: main() leaves the handlers as it found them."""
    import signal

    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        code, out, _ = _main(monkeypatch, capsys, "--version")
        assert code == 0 and out.strip()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])


def test_bench_on_another_family_draws_generates_cases_and_keeps_the_scenarios_planners(
    monkeypatch, capsys, tmp_path
):
    """``bench hetero_vanilla`` runs --trials cases drawn as ``generate`` draws them (the
    same names and agents as ``DatasetSpec.case``), counted at the scenario's own time limit
    unless --time-limit is given; ``--methods scenario`` keeps each agent's planner (IPG +
    vanilla), run for run what ``sim.run`` gives on the case as it is. The published cases
    and the options of other families are refused with one line."""
    import json

    from ipgsim.analysis import experiments
    from ipgsim.sim.loop import SimConfig, run
    from ipgsim.storage.dataset import DatasetSpec

    monkeypatch.chdir(tmp_path)
    argv = ["bench", "hetero_vanilla", "--trials", "2", "--seed", "4", "--jitter", "0.1"]
    argv += ["--methods", "scenario,ignore", "--max-time", "1.5", "--json", "h.json"]
    code, out, err = _main(monkeypatch, capsys, *argv)
    assert code == 2, err  # --max-time 1.5 is shorter than the scenario's 15 s limit
    assert "error: --max-time 1.5 is shorter than the scenario's time limit 15 s" in err
    code, out, err = _main(monkeypatch, capsys, *argv, "--time-limit", "1.5")
    assert code == 0, err
    assert "hetero_vanilla (time limit 1.5 s)" in out
    d = json.loads(Path("h.json").read_text())
    spec = DatasetSpec(
        "hetero_vanilla", count=2, seed=4, methods=("scenario",), options=(("jitter", 0.1),)
    )
    cases = [spec.case(k) for k in range(2)]
    assert d["cases"] == "random" and d["time_limit"] == 1.5 and list(d["by_time_limit"]) == ["1.5"]
    assert [(r["case"], r["method"]) for r in d["runs"]] == [
        (sc.name, m) for sc in cases for m in ("scenario", "ignore")
    ]
    assert list(cases[0].planners) == ["ipg", "vanilla"]
    assert d["options"] == {"jitter": 0.1} and d["scenario_planners"] == ["ipg + vanilla"]
    want = experiments.summarize_episode(
        run(cases[1], SimConfig(max_time=1.5)), "scenario", (1.5,)
    ).to_dict()
    got = next(r for r in d["runs"] if r["case"] == cases[1].name and r["method"] == "scenario")
    assert {k: v for k, v in got.items() if k != "wall_s"} == {
        k: v for k, v in want.items() if k != "wall_s"
    }
    for extra, says in [
        (["circle_swap", "--time-limit", "0.05", "--json", "t.json"], "error: --time-limit 0.05"),
        (["circle_swap", "--max-time", "5"], "shorter than the scenario's time limit 22 s"),
        (["narrow_way", "--agents", "3"], "error: --agents does not apply to the published"),
        (["t_intersection", "--cases", "paper"], "error: --cases paper: the published cases are"),
        (["narrow_way", "--cases", "random", "--agents", "3"], "error: option 'agents' does not"),
        (["circle_swap", "--jitter", "0.1"], "error: option 'jitter' does not apply to"),
        (["nowhere"], "error: unknown scenario family 'nowhere'"),
    ]:
        code, _, err = _main(monkeypatch, capsys, "bench", *extra, "--methods", "ignore")
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    assert not Path("t.json").exists() and not Path("t.json.runs.jsonl").exists()


def test_resume_names_other_cases_and_a_scenario_files_perception_counts(tmp_path):
    """A runs log of other cases is refused in words, not digests; a scenario file whose
    perception changed draws other cases (the log's digest keeps it), while the default
    perception leaves the digest of the logs written before it counted (the narrow way's)."""
    import dataclasses

    from ipgsim.core.perception import PerceptionConfig
    from ipgsim.scenarios.paper import paper_cases
    from ipgsim.scenarios.schema import load_scenario

    log = tmp_path / "r.json.runs.jsonl"
    settings = {"scenario": "t_intersection", "case_digest": "a"}
    assert storage_bench.bench_log(log, settings, False, cli.common.print_error) == {}
    with pytest.raises(storage_bench.BenchError) as e:
        storage_bench.bench_log(log, {**settings, "case_digest": "b"}, True, cli.common.print_error)
    assert f"recorded with other settings ({storage_bench.CASES_DIFFER})" in str(e.value)
    sc = load_scenario("t_intersection")
    blind = dataclasses.replace(sc, perception=PerceptionConfig(sensing_range=0.5))
    assert storage_bench.case_digest([sc]) != storage_bench.case_digest([blind])
    old_key = repr([(c.name, c.agents, c.world, c.ts, c.horizon) for c in paper_cases()])
    import hashlib

    assert (
        storage_bench.case_digest(paper_cases())
        == hashlib.sha256(old_key.encode()).hexdigest()[:16]
    )


def test_a_full_disk_names_the_output_being_written(monkeypatch, capsys, tmp_path):
    """A write to an open file fails with no file name: the line names the output instead
    (exit 1, the environment's fault, not "internal error")."""
    import errno

    from ipgsim.storage import run_folder

    def full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(run_folder, "write_text", full)
    code, out, err = _main(monkeypatch, capsys, "schema", "--out", "s.json")
    assert code == 1 and err == "error: No space left on device (writing s.json)\n", err
    assert list(tmp_path.iterdir()) == []
