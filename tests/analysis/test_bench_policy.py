"""Your policy as a row of Table I from the command line, ``ipgsim bench --policy REF``, and
as a dataset, ``ipgsim generate --policy REF``.

A policy is named by reference (``module:name`` or ``file.py:name``) so that every worker
process loads it itself; the checks below compare the CLI's rows with
:func:`ipgsim.analysis.experiments.evaluate_policy` run in this process on the same cases, and the
rows of one worker with those of two."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pyarrow.compute as pc
import pytest

from ipgsim import cli
from ipgsim.analysis import experiments
from ipgsim.analysis.experiments import PolicyError, load_policy, policy_digest
from ipgsim.scenarios.paper import random_narrow_way
from ipgsim.sim.loop import SimConfig
from ipgsim.storage import bench as storage_bench

IPGSIM = Path(sys.executable).with_name("ipgsim")

POLICIES = '''
import functools

import numpy as np
import policy_helpers
from policy_helpers import GAIN  # a module beside this file, as a script would import it


def to_goal(obs):
    """Steer at the goal, at up to 1 m/s, blind to everything else."""
    px, py, th, v, gx, gy = obs[:6]
    err = (np.arctan2(gy - py, gx - px) - th + np.pi) % (2 * np.pi) - np.pi
    speed = min(1.0, float(np.hypot(gx - px, gy - py)))
    return [np.clip(GAIN * (speed - v), -1, 1), np.clip(GAIN * err, -1, 1)]


class Counting:
    made = 0

    def __init__(self):
        Counting.made += 1
        self.calls = 0

    def __call__(self, obs):
        self.calls += 1
        return to_goal(obs)


class Zoo:
    go = staticmethod(to_goal)


alias = policy_helpers.steer  # defined in the neighbour
partial = functools.partial(policy_helpers.steer)  # defined nowhere but functools


NOT_A_POLICY = 3


class NeedsArgs:
    def __init__(self, gain):
        self.gain = gain


def broken(obs):
    if obs[3] > 0.2:  # once it is moving
        raise KeyError("lost\\nmore lines")
    return [1.0, 0.0]


class Flaky:
    """Fails in the second case (narrow_way_s0_0001) once it is moving."""

    def reset(self, scenario):
        self.bad = scenario.name.endswith("0001")

    def __call__(self, obs):
        if self.bad and obs[3] > 0.2:
            raise KeyError("lost\\nmore lines")
        return to_goal(obs)


class BadReset:
    def reset(self, scenario):
        raise RuntimeError("no map of " + scenario.name)

    def __call__(self, obs):
        return [0.0, 0.0]


def strings(obs):
    return ["1", "0"]


def half_bool(obs):
    return [True, 1.0]


class Tensor:  # converts as a tensor with requires_grad does: it refuses
    def __array__(self, *args, **kwargs):
        raise RuntimeError("Can't call numpy() on Tensor that requires grad")

    def __len__(self):
        return 2


def tensor(obs):
    return Tensor()


def wrong_shape(obs):
    return [1.0, 0.0, 0.0]
'''


@pytest.fixture
def policy_dir(tmp_path: Path, monkeypatch) -> Path:
    for name in ("pols", "policy_helpers", "raises_on_import"):  # another test's folder's
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.setattr(sys, "path", list(sys.path))  # whatever a test adds goes again
    d = tmp_path / "mine"
    d.mkdir()
    (d / "policy_helpers.py").write_text("GAIN = 2.0\n\n\ndef steer(obs):\n    return [0.5, 0.0]\n")
    (d / "pols.py").write_text(textwrap.dedent(POLICIES))
    # a message of two lines: the error shows its first
    (d / "raises_on_import.py").write_text("raise RuntimeError('no licence\\nsee the log')\n")
    return d


def test_a_policy_is_found_by_module_or_file_and_a_class_made_afresh(policy_dir, monkeypatch):
    monkeypatch.syspath_prepend(str(policy_dir))  # only so that this process can look inside
    by_file = load_policy("pols.py:to_goal", policy_dir)
    by_module = load_policy("pols:to_goal", policy_dir)
    obs = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
    assert by_file(obs) == pytest.approx(by_module(obs))
    # by hand: 45 degrees to the goal, at rest, goal farther than 1 m: full throttle and turn
    assert by_module(obs) == pytest.approx([1.0, 1.0])
    made = sys.modules["pols"].Counting.made
    a, b = load_policy("pols:Counting", policy_dir), load_policy("pols:Counting", policy_dir)
    assert a is not b and type(a).made == made + 2 and a.calls == 0
    assert load_policy("pols:Zoo.go", policy_dir) is by_module  # a dotted name
    # the file's one module is reused whatever the working folder: not imported twice
    assert load_policy(str(policy_dir / "pols.py") + ":to_goal", "/") is by_file
    digest = policy_digest("pols.py:to_goal", policy_dir)
    assert digest is not None and len(digest) == 64
    assert policy_digest("pols:Counting", policy_dir) == policy_digest("pols:to_goal", policy_dir)


def test_a_policy_edited_during_a_bench_stops_it_and_the_import_path_is_left_alone(
    policy_dir,
):
    """A PolicyRun carries the digest its bench started with: a source changed since (the
    next case would run other code than the rows so far) is a PolicyError, not a row of
    another policy. Loading leaves sys.path as it was (a user's random.py in that folder
    must not shadow the standard library later), and the file's own imports still work."""
    before = list(sys.path)
    sha = policy_digest("pols.py:to_goal", policy_dir)
    assert sys.path == before
    run = experiments.PolicyRun("pols.py:to_goal", str(policy_dir), sha=sha, others="ignore")
    sc = random_narrow_way(1, 0)[0]
    assert run.run(sc, SimConfig(max_time=0.3), (0.3,)).method == "policy"
    pols = policy_dir / "pols.py"
    pols.write_text(pols.read_text() + "\n# edited mid-bench\n")
    with pytest.raises(PolicyError, match=f"changed since the bench started, before {sc.name}"):
        run.run(sc, SimConfig(max_time=0.3), (0.3,))
    assert sys.path == before
    policy = load_policy("pols.py:to_goal", policy_dir)
    with pytest.raises(ValueError, match="label 'scenario' is the name of a method"):
        experiments.evaluate_policy(policy, [sc], label="scenario")


def test_the_digest_covers_the_named_file_and_the_defining_one(policy_dir, monkeypatch):
    """An edit to the file a reference names changes the digest, whatever defines the
    object (a neighbour's function, a functools.partial); an edit to the neighbour that
    defines it too."""
    monkeypatch.syspath_prepend(str(policy_dir))
    refs = ("pols.py:alias", "pols.py:partial", "pols:alias")
    before = {r: policy_digest(r, policy_dir) for r in refs}
    assert None not in before.values()
    pols = policy_dir / "pols.py"
    pols.write_text(pols.read_text() + "\n# edited\n")
    after = {r: policy_digest(r, policy_dir) for r in refs}
    assert all(after[r] != before[r] for r in refs)
    helpers = policy_dir / "policy_helpers.py"
    helpers.write_text(helpers.read_text() + "\n# edited\n")
    again = {r: policy_digest(r, policy_dir) for r in refs}
    assert again["pols.py:alias"] != after["pols.py:alias"]
    assert again["pols:alias"] != after["pols:alias"]


@pytest.mark.parametrize(
    ("ref", "says"),
    [
        ("pols", "policy 'pols' is not 'module:name' or 'file.py:name'"),
        (":to_goal", "is not 'module:name'"),
        ("no_such_module:f", "cannot import policy module 'no_such_module': no module"),
        ("nofile.py:f", "policy file nofile.py does not exist"),
        ("pols:nothing", "pols has no 'nothing' (policy 'pols:nothing')"),
        ("pols:NOT_A_POLICY", "'pols:NOT_A_POLICY' is of type int, not a policy"),
        ("pols:NeedsArgs", "making a policy from class NeedsArgs"),
        ("raises_on_import:f", "module 'raises_on_import' failed: RuntimeError: no licence"),
        ("raises_on_import.py:f", "file raises_on_import.py failed: RuntimeError: no licence"),
    ],
)
def test_a_wrong_reference_is_one_line(policy_dir, ref, says):
    with pytest.raises(PolicyError) as e:
        load_policy(ref, policy_dir)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_a_policy_that_fails_during_a_run_is_named_with_case_and_time(policy_dir):
    sc = random_narrow_way(1, 0)[0]
    config = SimConfig(max_time=2.0)
    with pytest.raises(PolicyError, match=r"^policy 'mine' raised KeyError: 'lost\\nmore") as e:
        experiments.run_policy_case(
            sc, load_policy("pols.py:broken", policy_dir), config=config, label="mine"
        )
    assert f"s of case {sc.name}" in str(e.value) and isinstance(e.value.__cause__, KeyError)
    with pytest.raises(PolicyError, match=r"must be 2 numbers \[accel, yaw_rate\], not an array"):
        experiments.run_policy_case(
            sc, load_policy("pols.py:wrong_shape", policy_dir), config=config
        )
    with pytest.raises(PolicyError, match=r"must be 2 numbers, not \['1', '0'\] at t = 0.0 s"):
        experiments.run_policy_case(sc, load_policy("pols.py:strings", policy_dir), config=config)
    with pytest.raises(PolicyError, match=r"must be 2 numbers, not \[1.0, 1.0\]"):
        experiments.run_policy_case(sc, load_policy("pols.py:half_bool", policy_dir), config=config)
    with pytest.raises(PolicyError, match="its control: RuntimeError: Can't call numpy"):
        experiments.run_policy_case(sc, load_policy("pols.py:tensor", policy_dir), config=config)
    with pytest.raises(PolicyError, match=f"reset raised RuntimeError: no map of {sc.name} before"):
        experiments.run_policy_case(sc, load_policy("pols.py:BadReset", policy_dir), config=config)


def _bench(cwd: Path, json_out: Path, *extra: str, cache: Path) -> tuple[int, str]:
    p = subprocess.run(
        [
            str(IPGSIM),
            *("bench", "--cases", "random", "--trials", "2", "--seed", "3"),
            *("--methods", "centralized", "--time-limit", "3", "--max-time", "3"),
            *("--policy", "pols.py:Counting", "--policy-label", "mine", "--json", str(json_out)),
            *extra,
        ],
        cwd=cwd,
        env={**os.environ, "IPGSIM_CACHE": str(cache)},
        capture_output=True,
        text=True,
        timeout=900,
    )
    return p.returncode, p.stderr


def _runs(path: Path) -> list[dict]:
    runs = json.loads(path.read_text())["runs"]
    for r in runs:
        r.pop("wall_s")
    return runs


def test_bench_policy_row_is_evaluate_policys_on_any_number_of_workers(
    policy_dir, tmp_path, jax_cache, monkeypatch
):
    """The CLI's policy row (run from the policy's folder, by a relative file reference) is
    the one evaluate_policy gives in this process, run for run, with one worker process or
    two (each loading the policy itself); the JSON says which policy it was."""
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    code, err = _bench(policy_dir, one, cache=jax_cache)
    assert code == 0, err
    code, err = _bench(policy_dir, two, "--jobs", "2", cache=jax_cache)
    assert code == 0, err
    assert _runs(one) == _runs(two)
    d = json.loads(one.read_text())
    sha = policy_digest("pols.py:Counting", policy_dir)
    assert d["policy"] == {
        **{"ref": "pols.py:Counting", "label": "mine", "agent": 0, "others": "ipg"},
        "source_sha256": sha,
    }
    assert list(d["methods"]) == ["centralized", "mine"]

    monkeypatch.syspath_prepend(str(policy_dir))
    cases = random_narrow_way(2, 3)
    want = experiments.evaluate_policy(
        load_policy("pols:Counting", policy_dir), cases, time_limit=3.0, label="mine"
    )
    for r in want["runs"]:
        r.pop("wall_s")
    order = {(r["case"], r["method"]): r for r in want["runs"]}
    assert _runs(one) == [order[(r["case"], r["method"])] for r in _runs(one)]
    for k in ("success", "deadlock", "collision", "aet_s"):
        assert d["methods"]["mine"][k] == want["methods"]["mine"][k]


def test_bench_policy_options_are_checked_before_any_run(policy_dir, monkeypatch, capsys):
    monkeypatch.chdir(policy_dir)
    monkeypatch.setenv("IPGSIM_CACHE", "")
    monkeypatch.setattr(cli.entry, "_exit_now", sys.exit)
    base = [
        "bench",
        "--cases",
        "random",
        "--trials",
        "1",
        "--methods",
        "ignore",
        "--json",
        "r.json",
    ]
    for extra, says in [
        (["--policy-agent", "1"], "error: --policy-agent needs --policy"),
        (["--policy", "pols:nothing"], "error: pols has no 'nothing'"),
        (["--policy", "pols:to_goal", "--policy-agent", "2"], "--policy-agent 2 is not an agent"),
        (["--policy", "pols:to_goal", "--policy-label", "ipg"], "'ipg' is the name of a method"),
        (["--policy", "pols:to_goal", "--policy-label", "a,b"], "--policy-label must be a name"),
        (["--policy", "pols:to_goal", "--policy-label", "a|b"], "--policy-label must be a name"),
        (["--policy", "pols:to_goal", "--policy-others", "x"], "unknown --policy-others 'x'"),
    ]:
        monkeypatch.setattr(sys, "argv", ["ipgsim", *base, *extra])
        with pytest.raises(SystemExit) as e:
            cli.main()
        err = capsys.readouterr().err
        assert e.value.code == 2 and says in err and len(err.strip().splitlines()) == 1, err
        assert not Path("r.json").exists() and not Path("r.json.runs.jsonl").exists()


def test_a_failing_policy_stops_the_bench_with_one_line_and_keeps_its_runs(
    policy_dir, monkeypatch, capsys
):
    """The policy's own error is the user's, not ipgsim's: one line naming the case and the
    time, exit 1, and the runs finished before it kept for --resume. Once the policy's file
    is fixed, --resume runs the policy's runs again (they were another policy's) and keeps
    the baselines'; the JSON records which source the rows came from."""
    monkeypatch.chdir(policy_dir)
    monkeypatch.setenv("IPGSIM_CACHE", "")
    monkeypatch.setattr(cli.entry, "_exit_now", sys.exit)
    argv = [
        *("bench", "--cases", "random", "--trials", "2", "--methods", "ignore"),
        *("--time-limit", "2", "--max-time", "2", "--policy", "pols.py:Flaky"),
        *("--policy-others", "ignore", "--json", "r.json"),
    ]
    monkeypatch.setattr(sys, "argv", ["ipgsim", *argv])
    with pytest.raises(SystemExit) as e:
        cli.main()
    err = capsys.readouterr().err
    assert e.value.code == 1, err
    last = err.strip().splitlines()[-1]  # after the progress bar's last state
    assert last.startswith("error: policy 'policy' raised KeyError: 'lost")
    assert "of case narrow_way_s0_0001; finished runs are kept in" in last
    assert "Traceback" not in err
    log = Path("r.json.runs.jsonl").read_text().splitlines()
    assert json.loads(log[0])["bench_settings"]["policy"]["ref"] == "pols.py:Flaky"
    assert [json.loads(x)["method"] for x in log[1:]] == ["ignore", "policy", "ignore"]
    assert not Path("r.json").exists()

    # On a copy of the log: once resumed with another policy, the log is that policy's (its
    # header names it, the stale runs are gone), so a second resume keeps what the first ran.
    copy = Path("copy.jsonl")
    copy.write_text(Path("r.json.runs.jsonl").read_text())
    settings = json.loads(copy.read_text().splitlines()[0])["bench_settings"]
    settings.pop("ipgsim")
    settings["policy"] = {**settings["policy"], "source_sha256": "another"}
    first = storage_bench.bench_log(copy, settings, True, cli.common.print_error)
    assert sorted(m for _, m in first) == ["ignore", "ignore"]
    assert "recorded 1 run of policy with its source files changed" in capsys.readouterr().err
    lines = copy.read_text().splitlines()
    assert json.loads(lines[0])["bench_settings"]["policy"]["source_sha256"] == "another"
    assert [json.loads(x)["method"] for x in lines[1:]] == ["ignore", "ignore"]
    assert (
        storage_bench.bench_log(copy, settings, True, cli.common.print_error).keys() == first.keys()
    )
    assert capsys.readouterr().err == ""
    # a policy row under another label: the old label's runs leave the log too
    relabel = copy.with_name("relabel.jsonl")
    relabel.write_text(Path("r.json.runs.jsonl").read_text())
    renamed = {**settings, "policy": {**settings["policy"], "label": "mine"}}
    assert sorted(
        m for _, m in storage_bench.bench_log(relabel, renamed, True, cli.common.print_error)
    ) == ["ignore", "ignore"]
    assert "recorded 1 run of policy with another policy" in capsys.readouterr().err
    assert [json.loads(x)["method"] for x in relabel.read_text().splitlines()[1:]] == [
        "ignore",
        "ignore",
    ]

    text = Path("pols.py").read_text()
    fixed = text.replace("self.bad = scenario", "self.bad = False and scenario")
    Path("pols.py").write_text(fixed)
    monkeypatch.setattr(sys, "argv", ["ipgsim", *argv, "--resume"])
    with pytest.raises(SystemExit) as e:
        cli.main()
        sys.exit(0)
    err = capsys.readouterr().err
    assert e.value.code == 0, err
    assert (
        "note: --resume: r.json.runs.jsonl recorded 1 run of policy with its source files "
        "changed; they run again, the other 2 runs are kept"
    ) in err
    d = json.loads(Path("r.json").read_text())
    assert [(r["case"][-4:], r["method"]) for r in d["runs"]] == [
        ("0000", "ignore"),
        ("0000", "policy"),
        ("0001", "ignore"),
        ("0001", "policy"),
    ]
    assert d["policy"]["source_sha256"] == policy_digest("pols.py:Flaky", policy_dir)


# ---------------------------------------------------------------------------------------------
# ipgsim generate --policy: your policy's episodes as a dataset


def _generate(argv: list[str], monkeypatch, capsys) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["ipgsim", "generate", "narrow_way", *argv])
    with pytest.raises(SystemExit) as e:
        cli.main()
        sys.exit(0)
    return e.value.code, capsys.readouterr().err


def _shas(out: Path) -> dict[str, str]:
    m = json.loads((out / "manifest.json").read_text())
    return {e["name"]: e["episodes"]["sha256"] + e["trajectories"]["sha256"] for e in m["shards"]}


def test_generate_policy_episodes_are_run_policy_cases_on_any_number_of_workers(
    policy_dir, tmp_path, monkeypatch, capsys, jax_cache
):
    """A dataset with --policy holds the policy's episodes as a method of their own: each
    episode is the run_policy_case of the dataset's case (the policy on agent 1, the other
    agent planning as --policy-others says), the trajectories name the policy's agent
    ``external``, load_episode gives it back as such, and two worker processes write the same
    bytes as one."""
    from ipgsim.storage.dataset import DatasetSpec, load_dataset, load_episode

    monkeypatch.chdir(policy_dir)
    monkeypatch.setattr(cli.entry, "_exit_now", sys.exit)
    argv = [
        *("--count", "2", "--batch", "1", "--time-limit", "2", "--methods", "ignore"),
        *("--policy", "pols.py:to_goal", "--policy-agent", "1", "--policy-others", "ignore"),
        *("--policy-label", "mine"),
    ]
    code, err = _generate([*argv, "--out", "one"], monkeypatch, capsys)
    assert code == 0, err
    m = json.loads(Path("one/manifest.json").read_text())
    sha = policy_digest("pols.py:to_goal", policy_dir)
    assert m["methods"] == ["ignore", "mine"] and m["definition"]["methods"] == ["ignore"]
    assert m["policy"] == {
        **{"ref": "pols.py:to_goal", "label": "mine", "agent": 1, "others": "ignore"},
        "source_sha256": sha,
    }
    assert sorted(e["name"] for e in m["shards"]) == [
        f"narrow_way-{k}-s0-0000{i}-0000{i}" for k in ("ignore", "mine") for i in (0, 1)
    ]
    episodes, trajectories = load_dataset("one")
    rows = {(r["case_id"], r["method"]): r for r in episodes.to_pylist()}
    spec = DatasetSpec("narrow_way", 2, time_limit=2.0)
    policy = load_policy("pols.py:to_goal", policy_dir)
    for k in (0, 1):
        _, want = experiments.run_policy_case(
            spec.case(k), policy, 1, "ignore", SimConfig(record_plans=False), (2.0,), "mine"
        )
        row = rows[(k, "mine")]
        assert row["status"] == want.outcome().status and row["n_steps"] == want.n_steps
        # the solver figures are the planning agent's (0): the policy's agent has no solver
        assert row["solver_iterations_mean"] == pytest.approx(want.iterations[:, 0].mean())
        assert row["converged_fraction"] == pytest.approx(want.converged[:, 0].mean())
        got = load_episode("one", k, "mine")
        assert got.info["external"] == [1] and got.planner_of(1) == "external"
        assert (got.states == want.states).all() and (got.controls == want.controls).all()
    mine = trajectories.filter(pc.equal(trajectories.column("method"), "mine"))
    pairs = zip(mine.column("agent").to_pylist(), mine.column("planner").to_pylist(), strict=True)
    assert set(pairs) == {(0, "ignore"), (1, "external")}
    assert load_episode("one", 0, "ignore").info.get("external") is None

    p = subprocess.run(
        [str(IPGSIM), "generate", "narrow_way", *argv, "--out", "two", "--jobs", "2"],
        cwd=policy_dir,
        env={**os.environ, "IPGSIM_CACHE": str(jax_cache)},
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert p.returncode == 0, p.stderr
    assert _shas(Path("two")) == _shas(Path("one"))


def test_generate_policy_failure_is_one_line_and_an_edited_policy_is_run_again(
    policy_dir, monkeypatch, capsys
):
    """A policy that raises stops generate with one line naming the case (exit 1) and keeps
    the finished shards; once its file is fixed, --resume computes the policy's shards again
    (they were another source's) and keeps the other methods'. Bad --policy options are one
    line and exit 2 before any output."""
    monkeypatch.chdir(policy_dir)
    monkeypatch.setenv("IPGSIM_CACHE", "")
    monkeypatch.setattr(cli.entry, "_exit_now", sys.exit)
    argv = [
        *("--count", "2", "--batch", "1", "--time-limit", "2", "--methods", "ignore"),
        *("--policy", "pols.py:Flaky", "--policy-others", "ignore", "--out", "ds"),
    ]
    code, err = _generate(argv, monkeypatch, capsys)
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("error: policy 'policy' raised KeyError: 'lost")
    assert "of case narrow_way_s0_0001; finished shards are kept in ds" in last
    assert "Traceback" not in err
    before = _shas(Path("ds"))
    assert "narrow_way-policy-s0-00000-00000" in before
    assert "narrow_way-policy-s0-00001-00001" not in before

    text = Path("pols.py").read_text()
    Path("pols.py").write_text(text.replace("self.bad = scenario", "self.bad = False and scenario"))
    code, err = _generate([*argv, "--resume"], monkeypatch, capsys)
    assert code == 0, err
    assert (
        "note: --resume: the source of policy 'policy' changed since ds was started; its "
        "shards are computed again, the other methods' are kept"
    ) in err
    after = _shas(Path("ds"))
    assert len(after) == 4 and len(list(Path("ds").glob("*.parquet"))) == 8
    for name, sha in before.items():
        if "-ignore-" in name:
            assert after[name] == sha  # kept as they were
    m = json.loads(Path("ds/manifest.json").read_text())
    assert m["policy"]["source_sha256"] == policy_digest("pols.py:Flaky", policy_dir)
    assert m["complete"]
    # without the policy, the dataset is another one
    code, err = _generate([*argv[:8], "--out", "ds", "--resume"], monkeypatch, capsys)
    assert code == 2 and "ds holds a different dataset (policy: 'Flaky' as 'policy'" in err
    # another policy, or a policy added to a dataset of baselines: the baselines stand
    swapped = [a.replace("pols.py:Flaky", "pols.py:to_goal") for a in argv]
    code, err = _generate([*swapped, "--resume"], monkeypatch, capsys)
    assert code == 0 and "ds was started with another policy; its shards are computed" in err
    assert {n: v for n, v in _shas(Path("ds")).items() if "-ignore-" in n} == {
        n: v for n, v in before.items() if "-ignore-" in n
    }
    base = [*argv[:8], "--out", "base"]
    assert _generate(base, monkeypatch, capsys)[0] == 0
    kept = _shas(Path("base"))
    code, err = _generate([*swapped[:12], "--out", "base", "--resume"], monkeypatch, capsys)
    assert code == 0 and "note: --resume: base had no policy yet; its shards are computed" in err
    assert {n: v for n, v in _shas(Path("base")).items() if "-ignore-" in n} == kept
    assert len(_shas(Path("base"))) == 4

    for extra, says in [
        (["--policy-agent", "1"], "error: --policy-agent needs --policy"),
        (["--policy", "pols:nothing"], "error: pols has no 'nothing'"),
        (["--policy", "pols:to_goal", "--policy-agent", "2"], "--policy-agent 2 is not an agent"),
        (["--policy", "pols:to_goal", "--policy-label", "ipg"], "'ipg' is the name of a method"),
        (["--policy", "pols:to_goal", "--policy-others", "x"], "unknown --policy-others 'x'"),
    ]:
        code, err = _generate(["--count", "1", "--out", "bad", *extra], monkeypatch, capsys)
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
        assert not Path("bad").exists()
