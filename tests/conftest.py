"""Shared fixtures of the ipgsim core tests.

Importing :mod:`ipgsim` switches JAX to float64, which every numerical check below relies on.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import jax
import numpy as np
import pytest

import ipgsim  # noqa: F401  (enables float64)
from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, World
from ipgsim.runtime.process import worker_setup

_HERE = Path(__file__).resolve().parent
_CASE_FILE = "narrow_way_paper_cases.json"


def _reference_dirs() -> list[Path]:
    dirs = []
    if os.environ.get("IPGSIM_REFERENCE_DIR"):
        dirs.append(Path(os.environ["IPGSIM_REFERENCE_DIR"]))
    dirs += [
        _HERE.parent / "shared" / "reference",
        _HERE.parent.parent / "shared" / "reference",
        _HERE.parent / "src" / "ipgsim" / "data",  # the package's copy
    ]
    return dirs


_CACHE_ENV = "IPGSIM_TEST_CACHE"


def pytest_configure(config: pytest.Config) -> None:
    assert jax.config.jax_enable_x64, "ipgsim must switch JAX to float64"
    # One persistent compilation cache (and stored traces) for the whole test session: this
    # process, the CLI runs in it, the ``ipgsim`` subprocesses of the tests and, under
    # pytest-xdist, every worker (they inherit the variables), so each shape is compiled once
    # per session, not once per process. Made fresh for each session, so a run never depends
    # on (nor writes to) the user's own cache, and removed at its end.
    if not os.environ.get(_CACHE_ENV):
        os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="ipgsim-test-cache-")
        config._ipgsim_owns_cache = True  # type: ignore[attr-defined]
    os.environ["IPGSIM_CACHE"] = os.environ[_CACHE_ENV]
    # the settings every worker and CLI run uses (one XLA thread)
    worker_setup(os.environ[_CACHE_ENV])


def pytest_unconfigure(config: pytest.Config) -> None:
    if getattr(config, "_ipgsim_owns_cache", False):
        shutil.rmtree(os.environ.pop(_CACHE_ENV), ignore_errors=True)


@pytest.fixture(scope="session")
def jax_cache() -> Path:
    """The session's persistent compilation cache, for the ``ipgsim`` subprocesses of the
    tests (the first process to need a shape compiles it, the others load it)."""
    return Path(os.environ[_CACHE_ENV])


@pytest.fixture(scope="session")
def shared_cases() -> list[dict]:
    """The 20 published cases from the shared reference folder itself (beside the checkout, as
    in CI, or ``IPGSIM_REFERENCE_DIR``), never the package's copy. Missing under CI
    (``CI=true``) is a failure; elsewhere the test is skipped with the reason."""
    for d in _reference_dirs()[:-1]:
        f = d / _CASE_FILE
        if f.is_file():
            return json.loads(f.read_text())
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"CI runs beside shared/reference, but no {_CASE_FILE} was found there")
    pytest.skip(f"no shared/reference/{_CASE_FILE} beside this checkout (IPGSIM_REFERENCE_DIR)")


@pytest.fixture(scope="session")
def narrow_cases() -> list[dict]:
    """The 20 published narrow-way cases (reference/narrow_way_paper_cases.json)."""
    for d in _reference_dirs():
        f = d / _CASE_FILE
        if f.is_file():
            return json.loads(f.read_text())
    pytest.skip(f"{_CASE_FILE} not found (set IPGSIM_REFERENCE_DIR)")


def case_problem(case: dict) -> tuple[World, list[AgentParams], np.ndarray]:
    """World, agents and joint initial state ``(N, 4)`` of one published case."""
    world = World(
        tuple(case["boundary"]),
        tuple(Circle(tuple(o["center"]), o["radius"]) for o in case["circle_obstacles"]),
    )
    agents = [
        AgentParams(
            goal=tuple(a["target_state"]),
            radius=a["radius"],
            safety=a["safety_distance"],
            Q=tuple(a["Q"]),
            R=tuple(a["R"]),
            D=a["D"],
            B=a["B"],
            v_bounds=tuple(a["v_bounds"]),
            u_min=tuple(a["u_min"]),
            u_max=tuple(a["u_max"]),
        )
        for a in case["agents"]
    ]
    x0 = np.array([a["initial_state"] for a in case["agents"]], dtype=float)
    return world, agents, x0


@pytest.fixture(scope="session")
def build_case():
    """:func:`case_problem`, as a fixture."""
    return case_problem


@pytest.fixture(scope="session")
def open_world() -> World:
    """A world without obstacles whose boundary is far from every test trajectory."""
    return World((-50.0, -50.0, 50.0, 50.0))
