"""The README's Python examples run as written (in a fresh folder), so the documentation
cannot drift from the API without a test failing; its scenario file is a valid one; and it
stays the short front door: the set-up commands, the outcome rules, links into docs/."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text(encoding="utf-8")
BLOCKS = re.findall(r"```python\n(.*?)```", TEXT, re.S)
SCENARIOS = [t for t in re.findall(r"```yaml\n(.*?)```", TEXT, re.S) if "agents:" in t]

INSTALL = "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/ipgsim demo"
TESTS = (
    "python3 -m venv .venv && .venv/bin/pip install -e '.[test]' "
    "&& .venv/bin/python -m pytest -q -n 2"
)


def test_the_readme_has_its_examples():
    assert len(BLOCKS) >= 2  # use, the test bed
    assert len(SCENARIOS) >= 1  # a scenario file


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_a_readme_example_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"README.md python block in {tmp_path}", "exec"), {"__name__": "readme"})
    capsys.readouterr()
    # every file an example says it writes is there
    for name in re.findall(r'"([\w./-]+\.(?:png|gif|mp4))"', code):
        assert (tmp_path / name).is_file(), name
    if "io.write_run" in code:
        assert (tmp_path / "out" / "summary.json").is_file()


@pytest.mark.parametrize("text", SCENARIOS, ids=[f"yaml{i}" for i in range(len(SCENARIOS))])
def test_the_readme_scenario_file_is_valid(text):
    from ipgsim.scenarios import scenario_from_dict

    scenario_from_dict(yaml.safe_load(text))


def test_the_readme_is_the_short_front_door():
    lines = TEXT.splitlines()
    assert len(lines) <= 220, f"README.md has {len(lines)} lines; the rest belongs in docs/"
    # the two set-up commands, verbatim (.ci/run runs the second)
    assert f"```bash\n{INSTALL}\n```" in TEXT
    assert f"```bash\n{TESTS}\n```" in TEXT
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert TESTS.replace("pip install -e", "pip install -q -e") in ci
    # the outcome rules, stated up front, with their numbers
    rules = TEXT[TEXT.index("## Outcome rules") :]
    rules = rules[: rules.index("\n## ", 1)]
    for number in ("1.0 m", "0.15 m", "0.5 m", "10 s"):
        assert number in rules, number
    # the demo figure comes first, before any section
    assert TEXT.index("docs/demo_") < TEXT.index("\n## ")
    # every link into docs/ names a page that exists
    for target in re.findall(r"\]\((docs/[^)#\s]+)", TEXT):
        assert (ROOT / target).is_file(), target
