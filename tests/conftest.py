"""Shared fixtures of the ipgsim core tests.

Importing :mod:`ipgsim` switches JAX to float64, which every numerical check below relies on.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import numpy as np
import pytest

import ipgsim  # noqa: F401  (enables float64)
from ipgsim.agents import AgentParams
from ipgsim.executors import worker_setup
from ipgsim.world import Circle, World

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


def pytest_configure(config: pytest.Config) -> None:
    assert jax.config.jax_enable_x64, "ipgsim must switch JAX to float64"
    # the settings every worker and CLI run uses (one XLA thread), no persistent cache
    worker_setup("")


@pytest.fixture(scope="session")
def jax_cache(tmp_path_factory) -> Path:
    """One persistent compilation cache for every ``ipgsim`` subprocess of this test session
    (the first to need a shape compiles it, the others load it)."""
    p = tmp_path_factory.getbasetemp() / "ipgsim-jax-cache"
    p.mkdir(exist_ok=True)
    return p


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
