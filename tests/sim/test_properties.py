"""Property tests (hypothesis).

* Random valid scenarios never crash the closed loop and never produce a non-finite state.
  Every array shape compiles the solvers anew (tens of seconds), so the shapes are fixed: two
  IPG agents, horizon 40, two circles (the narrow way's shapes, which other tests compile
  too); only values vary.
* Collision, success and outcome detection (:mod:`ipgsim.sim.outcome`) agree with a brute-force
  check written here from the definitions, on random states (no simulator).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from ipgsim.analysis.metrics import min_clearance
from ipgsim.core.agents import AgentParams
from ipgsim.core.world import Circle, Polygon, World
from ipgsim.scenarios.model import AgentSpec, Scenario
from ipgsim.scenarios.schema import scenario_from_dict, scenario_problems
from ipgsim.sim.loop import run
from ipgsim.sim.outcome import OutcomeRules, collision_at, first_collision, is_success, outcome

# ---------------------------------------------------------------------------------------------
# Random valid scenarios through the simulator


def _unit(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def scenarios(draw) -> dict:
    """Scenario data: a box world with two circles in its middle third, agent 0 crossing it
    from the left, agent 1 from the right. Always valid."""
    w, h = draw(_unit(8.0, 12.0)), draw(_unit(4.0, 7.0))
    circles = [
        {
            "center": [draw(_unit(0.4 * w, 0.6 * w)), draw(_unit(0.0, h))],
            "radius": draw(_unit(0.3, 1.2)),
        }
        for _ in range(2)
    ]

    def point(left: bool) -> list[float]:
        x = draw(_unit(0.5, 0.4 * w - 1.7)) if left else draw(_unit(0.6 * w + 1.7, w - 0.5))
        return [x, draw(_unit(0.5, h - 0.5))]

    agents = []
    for k in range(2):
        start, goal = point(k == 0), point(k == 1)
        agents.append(
            {
                "start": [*start, draw(_unit(-math.pi, math.pi)), draw(_unit(0.0, 1.0))],
                "goal": [*goal, draw(_unit(-math.pi, math.pi)), 0.0],
                "radius": draw(_unit(0.2, 0.5)),
                "safety": draw(_unit(0.8, 2.3)),
                "D": draw(_unit(5.0, 80.0)),
            }
        )
    return {
        "name": "random",
        "ts": 0.1,
        "horizon": 40,
        "time_limit": draw(st.sampled_from([0.3, 0.4, 0.5])),
        "world": {"boundary": [0.0, 0.0, w, h], "circles": circles},
        "agents": agents,
    }


@settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(scenarios())
def test_random_scenarios_never_crash_nor_go_non_finite(data):
    assert scenario_problems(data) == []
    sc = scenario_from_dict(data, "random")
    ep = run(sc)
    n_steps = round(sc.time_limit / sc.ts)
    assert 1 <= ep.n_steps <= n_steps
    assert ep.states.shape == (ep.n_steps + 1, 2, 4)
    assert np.isfinite(ep.states).all() and np.isfinite(ep.controls).all()
    lo = np.array([a.u_min for a in sc.params])
    hi = np.array([a.u_max for a in sc.params])
    assert (ep.controls >= lo - 1e-12).all() and (ep.controls <= hi + 1e-12).all()
    assert ep.outcome().status in ("success", "collision", "deadlock", "solver_failure")


# ---------------------------------------------------------------------------------------------
# Metrics against brute force


def _segment_distance(q, a, b) -> float:
    ab, aq = b - a, q - a
    t = min(1.0, max(0.0, float(ab @ aq) / float(ab @ ab)))
    return float(np.hypot(*(aq - t * ab)))


def _inside(q, v) -> bool:
    """Ray casting (even-odd rule): independent of the library's half-plane test."""
    inside = False
    for k in range(len(v)):
        (x1, y1), (x2, y2) = v[k], v[(k + 1) % len(v)]
        if (y1 > q[1]) != (y2 > q[1]):
            x = x1 + (q[1] - y1) * (x2 - x1) / (y2 - y1)
            if x > q[0]:
                inside = not inside
    return inside


def _polygon_sdf(q, v) -> float:
    v = np.asarray(v, float)
    d = min(_segment_distance(q, v[k], v[(k + 1) % len(v)]) for k in range(len(v)))
    return -d if _inside(q, v) else d


def _overlaps(state, radii, world) -> list[tuple[float, str, tuple[int, ...]]]:
    """Every overlap depth (m; negative: a gap) of one joint state, with its kind and the
    agents involved, from the definitions."""
    out = []
    n = len(state)
    for i in range(n):
        q = state[i, :2]
        for j in range(i + 1, n):
            out.append((radii[i] + radii[j] - math.dist(q, state[j, :2]), "agents", (i, j)))
        for c in world.circles:
            out.append((radii[i] - (math.dist(q, c.center) - c.radius), "obstacle", (i,)))
        for p in world.polygons:
            out.append((radii[i] - _polygon_sdf(q, p.vertices), "obstacle", (i,)))
        b = world.boundary
        margin = min(q[0] - b[0], q[1] - b[1], b[2] - q[0], b[3] - q[1])
        out.append((radii[i] - margin, "boundary", (i,)))
    return out


def _deepest(state, radii, world) -> float:
    return max(d for d, _, _ in _overlaps(state, radii, world))


@st.composite
def worlds(draw, most: int = 3, size: float = 2.0) -> World:
    """The box [-5, 5]^2 with up to ``most`` circles and ``most`` convex polygons."""
    circles = tuple(
        Circle((draw(_unit(-4, 4)), draw(_unit(-4, 4))), draw(_unit(0.1, size)))
        for _ in range(draw(st.integers(0, most)))
    )
    polygons = []
    for _ in range(draw(st.integers(0, most))):
        k = draw(st.integers(3, 6))
        gaps = np.array(draw(st.lists(_unit(0.3, 1.0), min_size=k, max_size=k)))
        angles = np.cumsum(gaps / gaps.sum() * 2 * math.pi)  # a convex polygon on a circle
        c, r = np.array([draw(_unit(-4, 4)), draw(_unit(-4, 4))]), draw(_unit(0.2, size))
        v = c + r * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        if draw(st.booleans()):
            v = v[::-1]  # either orientation
        polygons.append(Polygon(tuple(map(tuple, v.tolist()))))
    return World((-5.0, -5.0, 5.0, 5.0), circles, tuple(polygons))


def _states(draw, k1: int, n: int, step: float | None = None) -> np.ndarray:
    """Random joint states ``(k1, n, 4)``: independent positions in (and a little beyond) the
    box, or random walks with steps up to ``step`` m."""
    m = k1 * n * 2
    x = np.zeros((k1, n, 4))
    if step is None:
        x[..., :2] = np.reshape(
            draw(st.lists(_unit(-5.5, 5.5), min_size=m, max_size=m)), (k1, n, 2)
        )
    else:
        moves = np.reshape(draw(st.lists(_unit(-step, step), min_size=m, max_size=m)), (k1, n, 2))
        moves[0] = np.reshape(
            draw(st.lists(_unit(-4.5, 4.5), min_size=2 * n, max_size=2 * n)), (n, 2)
        )
        x[..., :2] = np.cumsum(moves, axis=0)
    return x


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_collision_detection_agrees_with_brute_force(data):
    world = data.draw(worlds())
    n = data.draw(st.integers(1, 4))
    radii = np.array(data.draw(st.lists(_unit(0.1, 0.8), min_size=n, max_size=n)))
    tol = data.draw(st.sampled_from([0.0, 0.15, 0.3]))
    state = _states(data.draw, 1, n)[0]
    overlaps = _overlaps(state, radii, world)
    depth = max(d for d, _, _ in overlaps)
    assume(abs(depth - tol) > 1e-9)  # no verdicts decided by rounding
    got = collision_at(state, radii, world, tol)
    event("collision" if depth > tol else "clear")
    if depth > tol:
        assert got is not None
        kind, agents, got_depth = got
        assert math.isclose(got_depth, depth, rel_tol=1e-9, abs_tol=1e-9)
        # the deepest overlap is reported (any of them when several tie)
        assert any(
            k == kind and a == agents and math.isclose(d, depth, abs_tol=1e-9)
            for d, k, a in overlaps
        )
    else:
        assert got is None


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_outcomes_agree_with_brute_force(data):
    world = data.draw(worlds(most=1, size=1.0))
    n = data.draw(st.integers(1, 3))
    k1 = data.draw(st.integers(2, 8))
    radii = np.array(data.draw(st.lists(_unit(0.1, 0.3), min_size=n, max_size=n)))
    states = _states(data.draw, k1, n, step=0.4)
    goals = np.zeros((n, 4))
    goals[:, :2] = states[data.draw(st.integers(0, k1 - 1)), :, :2] + np.reshape(
        data.draw(st.lists(_unit(-1.5, 1.5), min_size=2 * n, max_size=2 * n)), (n, 2)
    )
    rules = OutcomeRules(success_rule=data.draw(st.sampled_from(["sum", "each"])))
    # success, brute force
    d = np.array([[math.dist(states[k, i, :2], goals[i, :2]) for i in range(n)] for k in range(k1)])
    margin = d.sum(1) - rules.success_tol if rules.success_rule == "sum" else None
    if margin is None:
        margin = d.max(1) - rules.success_tol
    assume(np.abs(margin).min() > 1e-9)
    np.testing.assert_array_equal(is_success(states, goals, rules), margin < 0)
    # first collision, brute force
    depths = [_deepest(states[k], radii, world) for k in range(k1)]
    assume(min(abs(x - rules.collision_tol) for x in depths) > 1e-9)
    col = next((k for k in range(1, k1) if depths[k] > rules.collision_tol), None)
    got = first_collision(states, radii, world, rules.collision_tol)
    assert (got.step if got else None) == col
    # the outcome, from both: checks from the second state on, collision before success
    succ = next((k for k in range(1, k1) if margin[k] < 0), None)
    agents = tuple(
        AgentSpec(AgentParams(goal=tuple(goals[i]), radius=float(radii[i])), (0.0, 0.0, 0.0, 0.0))
        for i in range(n)
    )
    ts = 0.1
    sc = Scenario("metrics", world, agents, ts=ts, time_limit=(k1 - 1) * ts)
    o = outcome(states, sc, rules)
    if col is not None and (succ is None or col <= succ):
        assert o.status == "collision" and math.isclose(o.end_time, col * ts)
    elif succ is not None:
        assert o.status == "success" and math.isclose(o.completion_time, succ * ts)
    else:
        assert o.status == "deadlock" and o.completion_time is None
    event(o.status)
    # arrivals, brute force: each agent's first state within arrive_tol of its goal, from
    # the second state up to the one that ends the run (later ones do not count)
    end = round(o.end_time / ts)
    assume(np.abs(d[1 : end + 1] - rules.arrive_tol).min() > 1e-9)
    expect = [
        next((k * ts for k in range(1, end + 1) if d[k, i] < rules.arrive_tol), None)
        for i in range(n)
    ]
    assert len(o.arrival_times) == n
    for got_t, want in zip(o.arrival_times, expect, strict=True):
        assert (got_t is None) == (want is None) and (want is None or math.isclose(got_t, want))
    # minimum clearance, brute force
    if n > 1:
        want = [
            min(
                math.dist(states[k, i, :2], states[k, j, :2]) - radii[i] - radii[j]
                for k in range(k1)
                for j in range(n)
                if j != i
            )
            for i in range(n)
        ]
        np.testing.assert_allclose(min_clearance(states, radii), want, rtol=0, atol=1e-12)
