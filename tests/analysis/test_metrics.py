"""Outcome detection and summary metrics on hand-made trajectories."""

import math

import numpy as np
import pytest

from ipgsim.analysis.metrics import (
    min_clearance,
    min_obstacle_clearance,
    path_length,
    wilson_interval,
)
from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, Polygon, World, polygon_sdf_np
from ipgsim.scenarios.model import AgentSpec, Scenario
from ipgsim.sim.outcome import OutcomeRules, collision_at, outcome


def scenario(goals, world=None):
    world = world or World((-10, -10, 10, 10))
    agents = tuple(AgentSpec(AgentParams(goal=(*g, 0.0, 0.0)), (0.0, 0.0, 0.0, 0.0)) for g in goals)
    return Scenario("hand", world, agents, ts=0.1, time_limit=1.0)


def traj(*paths):
    """States (K+1, N, 4) from per-agent lists of (x, y)."""
    k = len(paths[0])
    s = np.zeros((k, len(paths), 4))
    for i, p in enumerate(paths):
        s[:, i, :2] = p
    return s


def test_success_sum_rule_and_time():
    sc = scenario([(5, 0), (-5, 0)])
    xs = np.linspace(0, 5, 11)
    # agent 0 walks to its goal in 10 steps; agent 1 sits 0.4 m from its goal
    states = traj([(x, 0) for x in xs], [(-4.6, 0)] * 11)
    o = outcome(states, sc, OutcomeRules())
    # sum of distances < 1.0 first when agent 0 is within 0.6: x >= 4.5 -> step 9 (x = 4.5
    # gives 0.5 + 0.4 = 0.9 < 1)
    assert o.status == "success" and math.isclose(o.completion_time, 0.9)
    assert o.arrival_times[1] == 0.1  # within 0.5 m from the first recorded step
    # per-agent rule with 0.3 m: agent 1 never gets there
    o = outcome(states, sc, OutcomeRules(success_rule="each", success_tol=0.3))
    assert o.status == "deadlock"


def test_collision_tolerance_and_kinds():
    w = World((-10, -10, 10, 10), circles=(Circle((0.0, 5.0), 1.0),))
    sc = scenario([(9, 9), (-9, -9)], w)
    radii = np.array([0.4, 0.4])
    # bodies 0.8 m apart touching: overlap 0 -> no collision; 0.7 m -> overlap 0.1 < 0.15;
    # 0.6 m -> 0.2 > 0.15 -> collision
    for d, hit in ((0.8, False), (0.7, False), (0.6, True)):
        s = traj([(0, 0)], [(d, 0)])[0]
        assert (collision_at(s, radii, w, 0.15) is not None) == hit
    # obstacle: centre 1.3 m from the circle's centre: overlap 1 + 0.4 - 1.3 = 0.1 -> within
    # the tolerance; 1.2 m -> 0.2 -> collision
    assert collision_at(traj([(0, 3.7)], [(5, -5)])[0], radii, w, 0.15) is None
    c = collision_at(traj([(0, 3.8)], [(5, -5)])[0], radii, w, 0.15)
    assert c[0] == "obstacle" and c[1] == (0,)
    # boundary: centre 0.2 m from the wall: overlap 0.2
    c = collision_at(traj([(9.8, 0)], [(0, 0)])[0], radii, w, 0.15)
    assert c[0] == "boundary"
    states = traj([(0, 0), (0, 0), (0, 0)], [(2, 0), (1, 0), (0.5, 0)])
    o = outcome(states, sc, OutcomeRules())
    assert o.status == "collision" and o.collision.step == 2 and o.collision.agents == (0, 1)


def test_time_limit_cuts_the_record():
    sc = scenario([(5, 0)])
    states = traj([(x, 0) for x in np.linspace(0, 5, 21)])  # success at step 17 (x = 4.25)
    assert outcome(states, sc, OutcomeRules(), time_limit=1.0).status == "deadlock"
    assert outcome(states, sc, OutcomeRules(), time_limit=2.0).status == "success"


def test_clearance_and_path_length():
    states = traj([(0, 0), (3, 4)], [(2, 0), (2, 0)])
    np.testing.assert_allclose(path_length(states), [5.0, 0.0])
    np.testing.assert_allclose(min_clearance(states, np.array([0.4, 0.5])), [1.1, 1.1])


def test_polygon_sdf_np():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    assert math.isclose(polygon_sdf_np(sq, np.array([1.0, 1.0])), -1.0)
    assert math.isclose(polygon_sdf_np(sq, np.array([3.0, 1.0])), 1.0)
    assert math.isclose(polygon_sdf_np(sq, np.array([3.0, 3.0])), math.sqrt(2))


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and math.isclose(lo, 0.8389, abs_tol=1e-4)
    lo, hi = wilson_interval(13, 20)
    assert math.isclose(lo, 0.4329, abs_tol=1e-3) and math.isclose(hi, 0.8188, abs_tol=1e-3)


def test_wilson_interval_ends_exactly_at_0_and_1_for_none_and_all():
    """With no (or every) trial a success the interval starts at 0 (ends at 1) exactly, not
    ~1e-17 off it (rounding of centre - half, which a JSON reader would see)."""
    for n in (1, 2, 3, 7, 20, 200):
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
        assert wilson_interval(0, n)[1] == pytest.approx(1 - wilson_interval(n, n)[0])


def test_min_obstacle_clearance_by_hand():
    """Each agent (radius 0.4 m) passes closest to a different thing: a circle, a rectangle's
    side, a triangle's apex, the boundary (overlapping it by 0.1 m)."""
    world = World(
        (-10, -10, 10, 10),
        circles=(Circle((0.0, 0.0), 1.0),),
        polygons=(Polygon.rectangle(4, -1, 6, 1), Polygon(((-6, 3), (-4, 3), (-5, 5)))),
    )
    sc = scenario([(0, 5), (8, 5), (-5, 8), (9, 5)], world)
    states = traj(
        [(0.0, 1.7), (1.0, 2.0)],  # circle: 1.7 - 1 = 0.7 m, then sqrt(5) - 1
        [(7.0, 0.0), (8.0, 0.0)],  # the rectangle's side x = 6: 1.0 m, then 2.0 m
        [(-5.0, 5.5), (-5.0, 6.0)],  # the apex (-5, 5): 0.5 m, then 1.0 m
        [(9.7, 0.0), (9.0, 0.0)],  # the boundary x = 10: 0.3 m, then 1.0 m
    )
    np.testing.assert_allclose(min_obstacle_clearance(states, sc), [0.3, 0.6, 0.1, -0.1], atol=1e-9)


def test_path_jerk_by_hand():
    """Third differences are exact on a cubic: p(t) = c t^3 / 6 has jerk c everywhere; a
    straight line at constant speed, and a standing agent, have none."""
    from ipgsim.analysis.metrics import path_jerk

    ts, c = 0.1, np.array([0.6, -0.8])  # |c| = 1 m/s^3
    t = np.arange(12)[:, None] * ts
    states = np.zeros((12, 3, 4))
    states[:, 0, :2] = c * t**3 / 6
    states[:, 1, :2] = np.array([1.0, 2.0]) * t + 5.0
    jerk = path_jerk(states, ts)
    assert jerk[0] == pytest.approx(1.0, rel=1e-9)
    assert jerk[1] == pytest.approx(0.0, abs=1e-9) and jerk[2] == 0.0
    assert list(path_jerk(states[:3], ts)) == [0.0, 0.0, 0.0]  # too short to say


def test_personal_space_time_by_hand():
    """Agents 0 and 1 (radius 0.2 m) close in from a 1.0 m gap between their edges to 0.2 m,
    0.1 m per step; agent 2 stays far away. The gaps under 0.45 m are 0.4, 0.3 and 0.2 m:
    3 steps of 0.1 s for both, none for agent 2."""
    from ipgsim.analysis.metrics import PERSONAL_SPACE, personal_space_time

    assert PERSONAL_SPACE == 0.45
    states = np.zeros((9, 3, 4))
    states[:, 1, 0] = 1.4 - 0.1 * np.arange(9)  # centres 1.4 m apart, then 1.3, ... 0.6 m
    states[:, 2, :2] = [10.0, 10.0]
    radii = np.array([0.2, 0.2, 0.2])
    assert personal_space_time(states, radii, 0.1) == pytest.approx([0.3, 0.3, 0.0])
    assert personal_space_time(states, radii, 0.1, distance=0.0)[0] == 0.0
