"""The house's rules, checked: the layer contract of pyproject.toml (import-linter, every
import, also those inside functions) and no import of another module's private names."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "ipgsim"


def test_imports_go_only_downward_through_the_layers():
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run(
        [str(lint), "--config", str(PKG.parents[1] / "pyproject.toml")],
        capture_output=True,
        text=True,
        cwd=PKG.parents[1],
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "1 kept, 0 broken" in done.stdout


def test_no_module_imports_another_modules_private_names():
    bad = []
    for f in sorted(PKG.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ipgsim"):
                bad += [
                    f"{f.relative_to(PKG)}: {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and a.name != "__version__"
                ]
    assert not bad, bad


def test_no_module_reaches_into_another_modules_private_names():
    """``module._name`` on an imported ipgsim module, in the package's own code."""
    bad = []
    for f in sorted(PKG.rglob("*.py")):
        tree = ast.parse(f.read_text())
        mods = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ipgsim"):
                mods |= {a.asname or a.name for a in node.names}
            elif isinstance(node, ast.Import):
                mods |= {a.asname or a.name for a in node.names if a.name.startswith("ipgsim")}
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name)
                and node.value.id in mods
            ):
                bad.append(f"{f.relative_to(PKG)}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not bad, bad


def test_every_layer_is_a_package_with_a_docstring():
    for layer in (
        "runtime",
        "core",
        "solver",
        "game",
        "scenarios",
        "planning",
        "sim",
        "analysis",
        "storage",
    ):
        init = PKG / layer / "__init__.py"
        assert init.is_file(), layer
        assert ast.get_docstring(ast.parse(init.read_text())), layer


def test_the_tests_mirror_the_package():
    """Each folder of tests/ is a subpackage of ipgsim; tests of the top-level modules
    (env, viz, report) and of the house itself sit in tests/ directly."""
    tests = Path(__file__).resolve().parent
    for d in sorted(p for p in tests.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
        assert (PKG / d.name / "__init__.py").is_file(), f"tests/{d.name} mirrors no subpackage"
        assert any(d.glob("test_*.py")), f"tests/{d.name} holds no test"
