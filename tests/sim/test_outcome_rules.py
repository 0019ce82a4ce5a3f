"""The outcome rules pinned: their default values, and each threshold's side.

The published records counted a run as a **success** when the sum over agents of the distance
to goal fell below 1.0 m, a **collision** when two bodies (or a body and an obstacle or the
boundary) overlapped by more than 0.15 m, and an agent as **arrived** within 0.5 m of its goal
(shared/reference/README.md). Every comparison is strict: a value exactly at a threshold is on
the side that does not count (not a success, not a collision, not arrived). The boundary cases
below take a recorded state, compute its overlap or goal distance as the package does, and set
the threshold exactly to that value and one float to either side of it (a threshold of 0.15
itself is not a float that a difference of positions can land on); the defaults are checked
1e-9 m to either side of their values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, World
from ipgsim.env import ENV_CONFIG
from ipgsim.scenarios.model import AgentSpec, Scenario
from ipgsim.sim.loop import SimConfig
from ipgsim.sim.outcome import OutcomeRules, collision_at, goal_distances, outcome

RADIUS = 0.4


def test_the_default_rules_are_the_published_ones():
    r = OutcomeRules()
    assert (r.success_rule, r.success_tol, r.collision_tol, r.arrive_tol) == ("sum", 1.0, 0.15, 0.5)
    assert SimConfig().rules == r  # what run, bench and generate count with
    # the environments' documented rule: each agent within 0.5 m
    assert ENV_CONFIG.rules == OutcomeRules(success_rule="each", success_tol=0.5)


def _scenario(goals, world=None) -> Scenario:
    world = world or World((-10.0, -10.0, 10.0, 10.0))
    agents = tuple(
        AgentSpec(AgentParams(goal=(*g, 0.0, 0.0), radius=RADIUS), (0.0, 0.0, 0.0, 0.0))
        for g in goals
    )
    return Scenario("rules", world, agents, ts=0.1, time_limit=1.0)


def _states(*positions) -> np.ndarray:
    """Two recorded joint states ``(2, N, 4)``: the start (all at the origin, never checked)
    and one step at ``positions``."""
    s = np.zeros((2, len(positions), 4))
    s[1, :, :2] = positions
    return s


def _up(x: float) -> float:
    return float(np.nextafter(x, np.inf))


def _down(x: float) -> float:
    return float(np.nextafter(x, -np.inf))


def _collides(state_positions, sc: Scenario, tol: float) -> bool:
    o = outcome(_states(*state_positions), sc, OutcomeRules(collision_tol=tol))
    return o.status == "collision"


def _depth(positions, world: World) -> float:
    radii = np.full(len(positions), RADIUS)
    return collision_at(_states(*positions)[1], radii, world, -np.inf)[2]


# --- collision: overlap > collision_tol (0.15 m) --------------------------------------------

WORLD = World((-10.0, -10.0, 10.0, 10.0))
POST = World((-10.0, -10.0, 10.0, 10.0), circles=(Circle((0.0, 0.0), 1.0),))
COLLISIONS = {  # kind: (world, goals, positions with about 0.15 m of overlap)
    "agents": (WORLD, [(5.0, 5.0), (-5.0, -5.0)], [(0.0, 0.0), (0.65, 0.0)]),
    "obstacle": (POST, [(8.0, 8.0)], [(1.25, 0.0)]),
    "boundary": (WORLD, [(0.0, 0.0)], [(9.75, 0.0)]),
}


@pytest.mark.parametrize("kind", list(COLLISIONS))
def test_a_collision_is_an_overlap_strictly_beyond_the_tolerance(kind):
    world, goals, where = COLLISIONS[kind]
    sc = _scenario(goals, world)
    depth = _depth(where, world)
    assert depth == pytest.approx(0.15, abs=1e-12)
    assert not _collides(where, sc, depth)  # overlap == tol: contact, not a collision
    assert not _collides(where, sc, _up(depth))
    assert _collides(where, sc, _down(depth))
    o = outcome(_states(*where), sc, OutcomeRules(collision_tol=_down(depth)))
    assert o.collision.kind == kind and o.collision.depth == depth


@pytest.mark.parametrize("kind", list(COLLISIONS))
def test_the_default_collision_tolerance_is_015_m(kind):
    world, goals, where = COLLISIONS[kind]
    sc = _scenario(goals, world)
    # move the bodies 1e-9 m deeper or shallower along x
    sign = {"agents": -1.0, "obstacle": -1.0, "boundary": 1.0}[kind]

    def at(extra: float):
        moved = [list(q) for q in where]
        moved[-1][0] += sign * extra
        return [tuple(q) for q in moved]

    deeper, shallower = (
        at(0.15 - _depth(where, world) + 1e-9),
        at(0.15 - _depth(where, world) - 1e-9),
    )
    assert 0.15 < _depth(deeper, world) < 0.15 + 2e-9
    assert 0.15 - 2e-9 < _depth(shallower, world) < 0.15
    assert outcome(_states(*deeper), sc, OutcomeRules()).status == "collision"
    assert outcome(_states(*shallower), sc, OutcomeRules()).status != "collision"


# --- success: sum of goal distances < success_tol (1.0 m) -----------------------------------


def test_success_is_a_sum_of_goal_distances_strictly_below_the_tolerance():
    sc = _scenario([(0.0, 0.0), (4.0, 0.0)])
    where = [(0.6, 0.0), (3.6, 0.0)]  # 0.6 m and 0.4 m from the goals
    total = float(goal_distances(_states(*where)[1], sc.goals).sum())
    assert total == pytest.approx(1.0, abs=1e-12)

    def status(tol: float) -> str:
        return outcome(_states(*where), sc, OutcomeRules(success_tol=tol)).status

    assert status(total) == "deadlock"  # sum == tol: not yet
    assert status(_down(total)) == "deadlock"
    assert status(_up(total)) == "success"


def test_the_default_success_rule_is_a_sum_below_1_m():
    sc = _scenario([(0.0, 0.0), (4.0, 0.0)])
    for x1, ok in ((3.6 - 1e-9, False), (3.6 + 1e-9, True)):  # sum 1.0 m +- 1e-9 m
        o = outcome(_states((0.6, 0.0), (x1, 0.0)), sc, OutcomeRules())
        assert (o.status == "success") is ok, x1
    # the sum, not each: one agent 0.9 m away and the other at its goal is a success
    assert outcome(_states((0.9, 0.0), (4.0, 0.0)), sc, OutcomeRules()).status == "success"
    # the sum, not the largest: 0.6 + 0.6 m is no success although each is within 1.0 m
    assert outcome(_states((0.6, 0.0), (3.4, 0.0)), sc, OutcomeRules()).status == "deadlock"


def test_the_each_rule_needs_every_agent_strictly_within_the_tolerance():
    sc = _scenario([(0.0, 0.0), (4.0, 0.0)])

    def status(x0: float, tol: float) -> str:
        rules = OutcomeRules(success_rule="each", success_tol=tol)
        return outcome(_states((x0, 0.0), (4.0, 0.0)), sc, rules).status

    assert status(0.3, 0.3) == "deadlock"
    assert status(0.3, _up(0.3)) == "success"
    assert status(0.3, _down(0.3)) == "deadlock"
    # every agent: the other one 0.3 m away too fails a 0.31 m rule only when it is beyond it
    rules = OutcomeRules(success_rule="each", success_tol=0.31)
    assert outcome(_states((0.3, 0.0), (3.7, 0.0)), sc, rules).status == "success"
    assert outcome(_states((0.3, 0.0), (3.6, 0.0)), sc, rules).status == "deadlock"


# --- arrival: goal distance < arrive_tol (0.5 m) --------------------------------------------


def test_an_agent_arrives_strictly_within_the_tolerance():
    sc = _scenario([(0.0, 0.0), (4.0, 0.0)])
    where = [(0.5, 0.0), (4.0, 3.0)]  # agent 0 exactly 0.5 m from its goal, agent 1 3 m

    def arrivals(tol: float):
        return outcome(_states(*where), sc, OutcomeRules(arrive_tol=tol)).arrival_times

    assert arrivals(0.5)[0] is None
    assert arrivals(_down(0.5))[0] is None
    assert arrivals(_up(0.5)) == (0.1, None)
    default = OutcomeRules()
    for x, arrived in ((0.5 - 1e-9, True), (0.5 + 1e-9, False)):
        o = outcome(_states((x, 0.0), (4.0, 3.0)), sc, default)
        assert (o.arrival_times[0] is not None) is arrived, x


# --- order and time -------------------------------------------------------------------------


def test_a_collision_at_the_step_of_success_is_a_collision():
    """Collision is checked before success: both agents at their goals, overlapping by 0.2 m."""
    sc = _scenario([(0.0, 0.0), (0.6, 0.0)])
    o = outcome(_states((0.0, 0.0), (0.6, 0.0)), sc, OutcomeRules())
    assert o.status == "collision" and o.completion_time is None


def test_success_on_the_last_step_within_the_limit_counts_and_not_after():
    sc = _scenario([(1.0, 0.0)])  # time limit 1.0 s: 10 steps of 0.1 s
    states = np.zeros((12, 1, 4))
    states[:, 0, 0] = np.linspace(-10.0, 1.0, 12)  # within 1.0 m of the goal only at step 11
    o = outcome(states, sc, OutcomeRules(), time_limit=1.1)
    assert o.status == "success" and o.completion_time == 1.1
    o = outcome(states, sc, OutcomeRules(), time_limit=1.0)
    assert o.status == "deadlock" and math.isclose(o.end_time, 1.0)
