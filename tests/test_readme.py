"""The README's Python examples run as written (in a fresh folder), so the documentation
cannot drift from the API without a test failing."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


def test_the_readme_has_its_examples():
    assert len(BLOCKS) >= 3  # use, the test bed, the figures and files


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
