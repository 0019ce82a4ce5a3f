"""The documentation site's examples run as written, and the site builds without a warning.

Every ```python block of docs/*.md runs in a fresh folder, as tests/test_readme.py runs the
README's, except a block whose info string says ``python norun`` (a snippet that needs a file
of the user's own); every ```yaml block that is a scenario (it has ``agents:``) is checked as
a scenario file is; and ``mkdocs build --strict`` (every page in the nav, every link and anchor
between pages resolving) passes.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.M | re.S)


def _blocks(lang: str) -> list[tuple[str, str, str]]:
    """``(id, info string, code)`` of every fenced block of docs/*.md whose info string starts
    with ``lang``; the id is ``page:line``."""
    found = []
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            info = m.group(1).strip()
            if info.split(" ")[0] == lang:
                line = text.count("\n", 0, m.start()) + 1
                found.append((f"{page.name}:{line}", info, m.group(2)))
    return found


PYTHON = _blocks("python")
RUNNABLE = [b for b in PYTHON if "norun" not in b[1].split()]
SCENARIOS = [b for b in _blocks("yaml") if re.search(r"^agents:", b[2], re.M)]


def test_the_docs_have_their_examples():
    assert len(RUNNABLE) >= 5, [b[0] for b in RUNNABLE]
    assert len(SCENARIOS) >= 2, [b[0] for b in SCENARIOS]
    # "norun" is for snippets that need a user's own file, and used sparingly
    assert len(PYTHON) - len(RUNNABLE) <= 2


@pytest.mark.parametrize("code", [b[2] for b in RUNNABLE], ids=[b[0] for b in RUNNABLE])
def test_a_docs_example_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"docs python block in {tmp_path}", "exec"), {"__name__": "docs"})
    capsys.readouterr()
    # every figure or animation an example says it writes is there
    for name in re.findall(r'"([\w./-]+\.(?:png|gif|mp4))"', code):
        assert (tmp_path / name).is_file(), name
    for folder in re.findall(r'write_run\([^,]+, "([\w./-]+)"', code):
        assert (tmp_path / folder / "summary.json").is_file(), folder


@pytest.mark.parametrize("text", [b[2] for b in SCENARIOS], ids=[b[0] for b in SCENARIOS])
def test_a_docs_scenario_file_is_valid(text):
    from ipgsim.scenarios import scenario_from_dict

    sc = scenario_from_dict(yaml.safe_load(text))
    assert sc.n_agents == len(yaml.safe_load(text)["agents"])


def test_the_site_builds_strictly(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "index.html").is_file()
    assert (tmp_path / "glossary" / "index.html").is_file()
