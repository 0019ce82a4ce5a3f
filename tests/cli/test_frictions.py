"""What a new user trips over (#39): a re-run of ``run`` replaces its own folder and refuses a
foreign one, ``generate`` ends with a tally per method, names get suggestions and are taken
in any case, ``--version`` is a plain flag."""

from __future__ import annotations

import dataclasses
import re

import yaml

from ipgsim import cli
from ipgsim.scenarios import load_scenario, schema
from support import run_cli


def _tiny(tmp_path):
    sc = dataclasses.replace(load_scenario("narrow_way"), name="tiny", time_limit=0.3)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(schema.scenario_to_dict(sc)))
    return path


def test_run_again_replaces_its_own_folder_and_refuses_a_foreign_one(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    path = _tiny(tmp_path)
    args = ("run", str(path), "--no-animation", "--method", "IPG")  # any case
    code, out, err = run_cli(monkeypatch, capsys, *args)
    assert code == 0, err
    folder = tmp_path / "ipgsim-run" / "tiny-ipg"
    assert (folder / cli.common.RUN_MARKER).is_file()
    assert re.search(r"tiny \(ipg\): \w+ .*\(\d+ steps; simulation [\d.]+ s, total [\d.]+ s\)", out)
    assert "stopped at t = 0.3 s: the time limit" in out
    code, _, err = run_cli(monkeypatch, capsys, *args)  # the same command again: replaced
    assert code == 0, err
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    code, _, err = run_cli(monkeypatch, capsys, *args, "--out", str(foreign))
    assert code == 2
    assert (
        err
        == f"error: --out {foreign} exists and is not empty; pass --force to overwrite its files\n"
    )


def test_generate_ends_with_a_tally_per_method(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # a short --out: the first line does not wrap
    args = ["generate", "narrow_way", "--out", "ds", "--batch", "1", "--count", "2"]
    args += ["--time-limit", "0.5"]
    code, stdout, err = run_cli(monkeypatch, capsys, *args, "--methods", "IPG,Brake")
    assert code == 0, err
    lines = stdout.splitlines()
    assert lines[0].startswith("4 episodes in 4 shards written to")
    assert lines[1].split() == [
        "method",
        "episodes",
        "success",
        "deadlock",
        "collision",
        "mean",
        "completion",
        "(s)",
    ]
    # half a second is too short for anyone to arrive: every episode a deadlock
    assert lines[2].split() == ["ipg", "2", "0", "2", "0", "-"]
    assert lines[3].split() == ["brake", "2", "0", "2", "0", "-"]
    # a resume with more cases tallies every episode of the dataset, kept ones too
    code, stdout, err = run_cli(
        monkeypatch,
        capsys,
        *args[:6],
        "--count",
        "3",
        "--time-limit",
        "0.5",
        "--methods",
        "ipg,brake",
        "--resume",
    )
    assert code == 0, err
    lines = stdout.splitlines()
    assert "2 computed now, 4 kept from before" in lines[0]
    assert lines[2].split()[:2] == ["ipg", "3"] and lines[3].split()[:2] == ["brake", "3"]


def test_suggestions_for_wrong_names(monkeypatch, capsys):
    code, _, err = run_cli(monkeypatch, capsys, "run", "narow_way")
    assert code == 2 and err.startswith(
        "error: narow_way: no such file or built-in scenario (built-ins: "
    )
    assert err.endswith("; did you mean 'narrow_way'?\n")
    code, _, err = run_cli(monkeypatch, capsys, "run", "narrow_way", "--method", "ipgg")
    assert code == 2
    valid = "ipg, centralized, vanilla, brake, ignore"
    assert err == f"error: unknown method 'ipgg'; valid: {valid}; did you mean 'ipg'?\n"
    code, _, err = run_cli(monkeypatch, capsys, "bench", "--methods", "IPG,vanila")
    assert code == 2 and err.startswith("error: unknown method 'vanila'; valid: ")
    assert err.endswith("; did you mean 'vanilla'?\n")
    code, _, err = run_cli(monkeypatch, capsys, "bench", "--methods", "ipg,IPG")
    assert code == 2 and err == "error: --methods lists a method twice\n"
    code, _, err = run_cli(monkeypatch, capsys, "run", "narrow_way", "--method", "nash")
    assert err == "error: unknown method 'nash'; valid: ipg, centralized, vanilla, brake, ignore\n"


def test_generate_suggests_a_family(tmp_path, monkeypatch, capsys):
    code, _, err = run_cli(
        monkeypatch, capsys, "generate", "circle_swp", "--out", str(tmp_path / "g")
    )
    assert code == 2 and err.startswith("error: unknown scenario family 'circle_swp'; valid: ")
    assert err.endswith("; did you mean 'circle_swap'?\n")


def test_scenario_files_take_planner_names_in_any_case_and_suggest_one():
    d = schema.scenario_to_dict(load_scenario("narrow_way"))
    d["agents"][0]["planner"] = "Vanilla"
    assert schema.scenario_from_dict(d).agents[0].planner == "vanilla"
    d["agents"][0]["planner"] = "vanila"
    problems = schema.scenario_problems(d)
    assert any(p.message.endswith("; did you mean 'vanilla'?") for p in problems), problems


def test_version_is_a_flag_in_the_help(monkeypatch, capsys):
    code, out, _ = run_cli(monkeypatch, capsys, "--help")
    line = next(x for x in out.splitlines() if "--version" in x)
    assert "<bool>" not in line and "Print the version and exit." in line
    code, out, _ = run_cli(monkeypatch, capsys, "--version")
    assert code == 0 and re.fullmatch(r"ipgsim \S+\n", out)


def test_run_sizes_its_animation_and_refuses_a_size_out_of_range(tmp_path, monkeypatch, capsys):
    from PIL import Image

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli.common, "setup", lambda: None)
    path = _tiny(tmp_path)
    code, _, err = run_cli(monkeypatch, capsys, "run", str(path), "--size", "10")
    assert code == 2 and err == "error: --size must be between 64 and 4096 pixels, not 10\n"
    assert not (tmp_path / "ipgsim-run").exists()  # nothing written
    code, _, err = run_cli(monkeypatch, capsys, "run", str(path), "--size", "300", "--out", "r")
    assert code == 0, err
    with Image.open(tmp_path / "r" / "animation.gif") as gif:
        assert min(gif.size) == 300


def test_the_cli_imports_no_jax_until_a_command_needs_it_and_ipgsim_still_means_float64():
    """``ipgsim --version`` (and every command's parsing) loads no JAX; ``import ipgsim``
    still switches JAX to float64, whether JAX is imported after it or before."""
    import subprocess
    import sys

    code = (
        "import sys, ipgsim.cli; assert 'jax' not in sys.modules, 'jax imported'; "
        "import jax.numpy as jnp; assert jnp.zeros(1).dtype == 'float64'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    code = "import jax, ipgsim, jax.numpy as jnp; assert jnp.zeros(1).dtype == 'float64'"
    subprocess.run([sys.executable, "-c", code], check=True)
    out = subprocess.run(
        [sys.executable, "-m", "ipgsim", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.startswith("ipgsim ")
