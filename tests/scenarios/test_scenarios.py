"""Scenario files, the published cases and the random sampler."""

import hashlib
import json
import math

import numpy as np
import pytest
import yaml

from ipgsim import scenarios
from ipgsim.scenarios.model import ScenarioError
from ipgsim.scenarios.paper import NarrowWaySampler, paper_cases, random_narrow_way
from ipgsim.scenarios.schema import builtin_names, load_scenario, scenario_from_dict


def test_builtins_load():
    names = builtin_names()
    for required in (
        "narrow_way",
        "t_intersection",
        "open_area",
        "hetero_vanilla",
        "hetero_ignore",
    ):
        assert required in names
    for n in names:
        sc = load_scenario(n)
        assert sc.n_agents >= 1 and sc.name == n


# sha256 of the published reference/narrow_way_paper_cases.json, taken from the shared
# reference folder (a clean clone, as in CI, has no such folder beside it)
PUBLISHED_SHA256 = "3a51f44bb1033fd4af2fd45f92bc5f003d95dbc7396c5cfd7aae0536791fb88c"


def test_paper_cases_match_the_published_file(narrow_cases, build_case):
    """Every field of the packaged cases against the published file (the shared reference
    where present, else the package's copy), parsed independently (conftest.case_problem);
    the package's copy is byte for byte the published file (its checksum)."""
    cases = paper_cases()
    assert len(cases) == 20
    packaged = (scenarios.DATA / "narrow_way_paper_cases.json").read_bytes()
    assert hashlib.sha256(packaged).hexdigest() == PUBLISHED_SHA256
    assert json.loads(packaged) == narrow_cases  # the package's copy is the published file
    for sc, c in zip(cases, narrow_cases, strict=True):
        assert sc.name == c["name"] and sc.horizon == 40 and sc.ts == 0.1
        world, params, x0 = build_case(c)
        assert sc.world == world
        assert list(sc.params) == params  # goal, radius, s, Q, R, D, B and every bound
        np.testing.assert_array_equal(sc.starts, x0)


def test_paper_cases_are_the_shared_reference_numbers(shared_cases, build_case):
    """The cases ipgsim runs (built from the packaged JSON) carry, number for number, what the
    shared reference file publishes: the world, every agent's start, goal, radius, safety
    parameter, weights and bounds, horizon and sampling time, parsed from the reference
    independently (conftest.case_problem). Not a checksum of the package's own copy."""
    packaged = json.loads((scenarios.DATA / "narrow_way_paper_cases.json").read_text())
    assert packaged == shared_cases
    cases = paper_cases()
    assert [sc.name for sc in cases] == [c["name"] for c in shared_cases]
    for sc, c in zip(cases, shared_cases, strict=True):
        assert (sc.horizon, sc.ts) == (c["horizon"], c["sampling_time"])
        world, params, x0 = build_case(c)
        assert sc.world == world
        assert list(sc.params) == params
        np.testing.assert_array_equal(sc.starts, x0)
        for spec, a in zip(sc.agents, c["agents"], strict=True):
            assert list(spec.params.goal) == a["target_state"]
            assert spec.params.safety == a["safety_distance"]
            assert (a["D"], a["B"]) == (spec.params.D, spec.params.B)


def test_sampler_rules():
    same_side = 0
    for sc in random_narrow_way(30, seed=3):
        (a, b) = sc.agents
        same_side += (a.start[0] < 4) == (b.start[0] < 4)
        for ag in sc.agents:
            assert (ag.start[0] < 4) != (ag.params.goal[0] < 4)
            bearing = math.atan2(ag.params.goal[1] - ag.start[1], ag.params.goal[0] - ag.start[0])
            for th in (ag.start[2], ag.params.goal[2]):
                d = (th - bearing + math.pi) % (2 * math.pi) - math.pi
                assert abs(d) <= math.pi / 2 + 1e-9
            assert 0.8 <= ag.params.safety <= 2.3
            for p in (ag.start[:2], ag.params.goal[:2]):
                assert sc.world.sdf(p) >= ag.params.radius
                assert sc.world.boundary_clearance(p) >= ag.params.radius
        assert math.dist(a.start[:2], b.start[:2]) >= NarrowWaySampler().min_separation == 0.8
        assert math.dist(a.params.goal[:2], b.params.goal[:2]) >= 0.8
    # each start's side is drawn on its own: head-on and same-way cases, as published (7/20)
    assert 8 <= same_side <= 22, same_side


def test_sampler_is_split_invariant():
    a = random_narrow_way(10, seed=7)
    b = random_narrow_way(4, seed=7)
    assert [s.agents for s in a[:4]] == [s.agents for s in b]
    assert random_narrow_way(3, seed=8)[0].agents != a[0].agents


def test_yaml_round_trip(tmp_path):
    data = yaml.safe_load(scenarios.builtin_path("narrow_way").read_text())
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    assert load_scenario(p) == load_scenario("narrow_way")


@pytest.mark.parametrize(
    "patch, message",
    [
        (lambda d: d.update(bogus=1), "bogus: unknown key"),
        (lambda d: d["agents"][0].update(planner="magic"), "unknown planner 'magic'"),
        (lambda d: d["agents"][0].update(start=[0.0, 0.0, 0.0, 0.0]), "overlaps an obstacle"),
        (lambda d: d["agents"].clear(), "agents"),
        (lambda d: d["agents"][0].update(safety=float("nan")), "finite"),
    ],
)
def test_invalid_scenarios_are_refused(patch, message):
    d = yaml.safe_load(scenarios.builtin_path("narrow_way").read_text())
    d["world"]["circles"].append({"center": [0.0, 0.0], "radius": 0.5})
    if "overlaps" not in message:
        d["world"]["circles"].pop()
    patch(d)
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(d, "x.yaml")
    assert message in str(e.value)


def test_with_method():
    sc = load_scenario("hetero_vanilla").with_method("brake")
    assert sc.planners == ("brake", "brake")
    with pytest.raises(ScenarioError):
        sc.with_method("nope")
    assert np.allclose(sc.starts, load_scenario("hetero_vanilla").starts)
