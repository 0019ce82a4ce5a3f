"""Sampled scenario families: per-case seeds, validity, and the many-agent built-ins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipgsim.scenarios.families import (
    FAMILIES,
    case_seed,
    case_seed_sequence,
    circle_swap,
    corridor,
    family_names,
    get_family,
)
from ipgsim.scenarios.model import ScenarioError
from ipgsim.scenarios.paper import random_narrow_way
from ipgsim.scenarios.schema import builtin_names, geometry_problems, load_scenario


def test_case_seeds_are_spawned_children():
    kids = np.random.SeedSequence(11).spawn(7)
    for k, kid in enumerate(kids):
        assert (case_seed_sequence(11, k).generate_state(4) == kid.generate_state(4)).all()
    seeds = {case_seed(11, k) for k in range(50)}
    assert len(seeds) == 50 and all(0 <= s < 2**63 for s in seeds)


def test_narrow_way_family_is_the_published_sampler():
    fam = get_family("narrow_way")
    assert [fam.case(4, k) for k in range(5)] == random_narrow_way(5, 4)


@pytest.mark.parametrize(
    "name,opts",
    [
        ("circle_swap", {}),
        ("circle_swap", {"agents": 16}),
        ("corridor", {}),
        ("corridor", {"agents": 8}),
    ],
)
def test_sampled_cases_are_valid_and_reproducible(name, opts):
    fam = FAMILIES[name]
    cases = [fam.case(2, k, **opts) for k in range(6)]
    assert cases == [fam.case(2, k, **opts) for k in range(6)]
    assert len({c.agents for c in cases}) == 6  # jittered: every case differs
    for sc in cases:
        assert not geometry_problems(sc)
        assert sc.n_agents == opts.get("agents", 8 if name == "circle_swap" else 6)
        for a in sc.agents:
            # the terminal equality compares headings as numbers: no 2*pi jumps
            assert abs(a.start[2] - a.params.goal[2]) < 0.5
            assert 0.8 <= a.params.safety <= 1.4


def test_builtins_are_the_unjittered_family_members():
    for name, sc in (
        ("circle_swap_8", circle_swap(8)),
        ("circle_swap_16", circle_swap(16)),
        ("corridor_crowd", corridor(6)),
    ):
        b = load_scenario(name)
        assert b.agents == sc.agents and b.world == sc.world and b.time_limit == sc.time_limit
    assert load_scenario("circle_swap_16").n_agents == 16
    assert len(load_scenario("corridor_crowd").world.circles) == 2


def test_circle_swap_goals_are_antipodes():
    sc = circle_swap(16)
    for a in sc.agents:
        assert a.params.goal[:2] == pytest.approx((-a.start[0], -a.start[1]))
        assert math.hypot(*a.start[:2]) == pytest.approx(5.0, abs=1e-3)


def test_builtin_names_are_families_with_jitter():
    assert set(builtin_names()) <= set(family_names())
    fam = get_family("open_area")
    base = load_scenario("open_area")
    a, b = fam.case(0, 0), fam.case(0, 1)
    assert a.agents != b.agents and not geometry_problems(a)
    for x, y in zip(a.agents, base.agents, strict=True):
        assert np.abs(np.subtract(x.start, y.start)).max() <= 0.15 + 1e-12
        assert x.params == y.params
    exact = fam.case(0, 0, jitter=0)
    assert exact.agents == base.agents


def test_unknown_family_and_bad_options():
    with pytest.raises(ScenarioError, match="unknown scenario family"):
        get_family("nope")
    with pytest.raises(ScenarioError, match="even"):
        get_family("corridor").case(0, 0, agents=5)


def test_a_jitter_too_large_is_refused_with_the_case_and_its_problem():
    """Every draw of a 5 m jitter leaves the T-intersection's corridors: the refusal names the
    case, the last draw's first placement problem and the option to change."""
    with pytest.raises(ScenarioError) as e:
        get_family("t_intersection").case(0, 0, jitter=5)
    msg = str(e.value)
    assert msg.startswith("t_intersection_s0_0000: no valid case in 100 draws (the last: agents.")
    assert msg.endswith("; --jitter 5 may be too large for t_intersection") and "\n" not in msg
