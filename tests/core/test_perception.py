"""Perception rules against geometry worked out by hand."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import ipgsim  # noqa: F401  (float64)
from ipgsim.core.perception import (
    PerceptionConfig,
    line_of_sight_blocked,
    occluded,
    segment_hits_circles,
    tangent_points,
    visibility,
)
from ipgsim.core.world import Circle, Polygon, World

WALL = World((-10, -10, 10, 10), polygons=(Polygon.rectangle(-0.5, -3, 0.5, 3),))
POST = World((-10, -10, 10, 10), circles=(Circle((0.0, 0.0), 1.0),))


def state(x, y, th=0.0):
    return jnp.array([x, y, th, 0.0])


def test_tangent_points_by_hand():
    # From (0, 0) to a circle of radius 1 at (2, 0): tangent points at angle +-30 deg,
    # distance sqrt(3) from the origin: (1.5, +-sqrt(3)/2).
    t1, t2 = tangent_points(jnp.array([0.0, 0.0]), jnp.array([2.0, 0.0]), jnp.array(1.0))
    got = sorted([tuple(np.round(np.asarray(t), 9)) for t in (t1, t2)])
    want = sorted([(1.5, round(math.sqrt(3) / 2, 9)), (1.5, -round(math.sqrt(3) / 2, 9))])
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_segment_circle_intersection():
    c = jnp.array([[0.0, 0.0, 1.0]])
    assert bool(segment_hits_circles(jnp.array([-2.0, 0.5]), jnp.array([2.0, 0.5]), c))
    assert not bool(segment_hits_circles(jnp.array([-2.0, 1.5]), jnp.array([2.0, 1.5]), c))
    # segment ends before reaching the circle
    assert not bool(segment_hits_circles(jnp.array([-3.0, 0.0]), jnp.array([-1.5, 0.0]), c))


def test_segment_polygon_intersection():
    w = WALL.arrays()
    assert bool(line_of_sight_blocked(jnp.array([-2.0, 0.0]), jnp.array([2.0, 0.0]), w))
    # passes above the wall (wall top at y = 3)
    assert not bool(line_of_sight_blocked(jnp.array([-2.0, 3.5]), jnp.array([2.0, 3.5]), w))
    # diagonal that clips the wall's corner region: from (-2, 2) to (2, 4): at x = -0.5,
    # y = 2.75 < 3 -> inside the wall
    assert bool(line_of_sight_blocked(jnp.array([-2.0, 2.0]), jnp.array([2.0, 4.0]), w))
    # both on the same side
    assert not bool(line_of_sight_blocked(jnp.array([-3.0, 0.0]), jnp.array([-1.0, 1.0]), w))
    # diagonals past a corner, where only the segment's own normal separates it from the
    # wall (both axis ranges overlap the wall's): from (0, 4) to (2, 2), x + y = 4, passes the
    # corner (0.5, 3) 0.35 m away (for x <= 0.5 it has y >= 3.5); the same at (-0.5, -3)
    assert not bool(line_of_sight_blocked(jnp.array([0.0, 4.0]), jnp.array([2.0, 2.0]), w))
    assert not bool(line_of_sight_blocked(jnp.array([-2.0, -2.0]), jnp.array([0.0, -4.0]), w))
    # shifted 0.6 m towards the wall (x + y = 3.4) it cuts the corner: (0.2, 3.2) is outside,
    # (0.45, 2.95) inside
    assert bool(line_of_sight_blocked(jnp.array([0.0, 3.4]), jnp.array([2.0, 1.4]), w))


def test_occlusion_needs_both_tangents_blocked():
    w = POST.arrays()
    # other agent (r = 0.4) directly behind the post: both tangent lines hit it.
    assert bool(occluded(jnp.array([-3.0, 0.0]), jnp.array([3.0, 0.0]), jnp.array(0.4), w))
    # Other at (3, 2): the centre line from (-3, 0) has angle atan2(2, 6) = 0.3217 rad and
    # passes the post's centre at 3 sin(0.3217) = 0.949 < 1 (blocked), but the upper tangent
    # (angle 0.3217 + asin(0.4 / 6.325) = 0.385) passes at 3 sin(0.385) = 1.127 > 1: seen.
    assert not bool(occluded(jnp.array([-3.0, 0.0]), jnp.array([3.0, 2.0]), jnp.array(0.4), w))
    # at (3, 1.2) the upper tangent passes at 3 sin(0.2628) = 0.779 < 1: hidden
    assert bool(occluded(jnp.array([-3.0, 0.0]), jnp.array([3.0, 1.2]), jnp.array(0.4), w))


def test_a_body_seen_through_a_gap_between_two_obstacles_stays_seen():
    """Two posts (r = 0.5 at (3, +-0.6)) leave a slit |y| < 0.1 at x = 3. From (0, 0) to a
    body (r = 0.4) at (6, 0): the tangent lines' angles are +-asin(0.4 / 6) = +-0.0667 rad,
    and each passes its post's centre at |3 sin(0.0667) - 0.6 cos(0.0667)| = 0.399 < 0.5:
    both blocked, each by another post; the centre line passes both at 0.6 > 0.5: clear.
    The body shows through the slit, so it is seen. With the slit closed (posts at
    (3, +-0.45), the centre line passing at 0.45 < 0.5) it is hidden."""

    ego, other, r = jnp.array([0.0, 0.0]), jnp.array([6.0, 0.0]), jnp.array(0.4)
    for y, hidden in ((0.6, False), (0.45, True)):
        w = World(
            (-10, -10, 10, 10), circles=(Circle((3.0, y), 0.5), Circle((3.0, -y), 0.5))
        ).arrays()
        t1, t2 = tangent_points(ego, other, r)
        assert bool(line_of_sight_blocked(ego, t1, w)) and bool(line_of_sight_blocked(ego, t2, w))
        assert bool(line_of_sight_blocked(ego, other, w)) == hidden
        assert bool(occluded(ego, other, r, w)) == hidden, y


def test_behind_and_range_rules():
    w = World((-10, -10, 10, 10)).arrays()
    cfg = PerceptionConfig(sensing_range=1.5)
    r = jnp.array([0.4, 0.4])
    # ego heading +x; other behind at 1.0 m -> seen; at 2.0 m -> unseen; ahead at 8 m -> seen
    for other, seen in (((-1.0, 0.0), True), ((-2.0, 0.0), False), ((8.0, 0.0), True)):
        s = jnp.stack([state(0, 0, 0.0), state(*other, 0.0)])
        vis = np.asarray(visibility(s, r, w, cfg))
        assert vis[0, 1] == seen, other
        assert vis[0, 0] and vis[1, 1]
    # a front range limits agents ahead
    s = jnp.stack([state(0, 0, 0.0), state(8.0, 0.0)])
    assert not np.asarray(visibility(s, r, w, PerceptionConfig(front_range=5.0)))[0, 1]
    # perception switched off: everyone sees everyone, even through walls and behind
    s = jnp.stack([state(-3, 0, math.pi), state(3, 0)])
    assert np.asarray(visibility(s, r, WALL.arrays(), PerceptionConfig(enabled=False))).all()


@pytest.mark.parametrize("occlusion", [True, False])
def test_wall_hides_agent(occlusion):
    s = jnp.stack([state(-3, 0, 0.0), state(3, 0, math.pi)])
    vis = np.asarray(
        visibility(s, jnp.array([0.4, 0.4]), WALL.arrays(), PerceptionConfig(occlusion=occlusion))
    )
    assert vis[0, 1] == (not occlusion) and vis[1, 0] == (not occlusion)


@pytest.mark.parametrize("th", [math.pi / 2, math.pi / 4, -2.0])
def test_behind_rule_at_oblique_headings(th):
    """Behind means a negative projection on the heading (cos th, sin th): worked out for
    headings where both components matter. A sign slip in either shows here."""
    w = World((-10, -10, 10, 10)).arrays()
    cfg = PerceptionConfig(sensing_range=1.5)
    r = jnp.array([0.4, 0.4])
    h = np.array([math.cos(th), math.sin(th)])
    side = np.array([-h[1], h[0]])
    cases = (
        (-1.0 * h, True),  # 1 m straight behind: within the sensing range
        (-2.0 * h, False),  # 2 m behind: beyond it
        (-1.5 * h, True),  # exactly at the range: seen (<=)
        (-0.2 * h + 3.0 * side, False),  # 3 m to the side, slightly behind: hidden
        (0.2 * h + 3.0 * side, True),  # slightly ahead: the front range is unlimited
        (5.0 * h, True),
    )
    for other, seen in cases:
        s = jnp.stack([state(0, 0, th), state(*other, 0.0)])
        assert bool(np.asarray(visibility(s, r, w, cfg))[0, 1]) == seen, (th, other)


def test_a_tangent_line_that_only_grazes_the_obstacle_leaves_the_agent_seen():
    # Ego at (-3, 0), post of radius 1 at the origin, other (r = 0.4) at (3, y). The upper
    # tangent from the ego to the other's body passes the post's centre at distance
    # 3 sin(atan2(y, 6) + asin(0.4 / hypot(6, y))); it clears the post (> 1 m) for y = 1.75
    # (1.023 m) and not for y = 1.65 (0.980 m): the switch lies between, near y = 1.697.
    w = POST.arrays()
    for y, hidden in ((1.75, False), (1.65, True)):
        a = math.atan2(y, 6.0) + math.asin(0.4 / math.hypot(6.0, y))
        assert (3 * math.sin(a) > 1.0) == (not hidden)  # the hand geometry itself
        got = bool(occluded(jnp.array([-3.0, 0.0]), jnp.array([3.0, y]), jnp.array(0.4), w))
        assert got == hidden, y


def test_a_body_half_past_a_polygons_corner_stays_seen():
    """Ego at the origin, a square [1, 3] x [-1, 1]: a ray from the origin at slope m passes
    through the square iff |m| < 1 (it enters the face x = 1 at y = m). Other (r = 0.4) at
    (4, 3.5): its centre line (slope 0.875) is blocked, the lower tangent (angle
    atan2(3.5, 4) - asin(0.4 / hypot(4, 3.5)), slope 0.75) is blocked, the upper (slope
    1.018) clears the corner (1, 1): seen. At (4, 3.0) the upper tangent's slope is 0.883:
    hidden."""
    w = World((-10, -10, 10, 10), polygons=(Polygon.rectangle(1.0, -1.0, 3.0, 1.0),)).arrays()
    o = jnp.array([0.0, 0.0])
    for y, hidden in ((3.5, False), (3.0, True)):
        c, beta = math.atan2(y, 4.0), math.asin(0.4 / math.hypot(4.0, y))
        up, low = math.tan(c + beta), math.tan(c - beta)
        assert low < 1.0 and (up > 1.0) == (not hidden)  # the hand geometry itself
        assert bool(line_of_sight_blocked(o, jnp.array([4.0, y]), w))  # the centre line
        assert bool(occluded(o, jnp.array([4.0, y]), jnp.array(0.4), w)) == hidden, y
    s = jnp.stack([state(0, 0, 0.7), state(4.0, 3.5)])
    assert np.asarray(visibility(s, jnp.array([0.4, 0.4]), w, PerceptionConfig()))[0, 1]


def test_overlapping_bodies_see_each_other_unless_an_obstacle_lies_between_centres():
    """Centres closer than the other's radius (bodies overlapping): there are no tangent
    lines; both 'tangent points' are the other's centre, so the rule falls back to the
    centre line: seen in the open, hidden when a thin wall runs between the two centres."""
    t1, t2 = tangent_points(jnp.array([0.0, 0.0]), jnp.array([0.3, 0.0]), jnp.array(0.4))
    np.testing.assert_allclose([np.asarray(t1), np.asarray(t2)], [[0.3, 0.0], [0.3, 0.0]])
    open_ = World((-10, -10, 10, 10)).arrays()
    assert not bool(occluded(jnp.array([0.0, 0.0]), jnp.array([0.3, 0.0]), jnp.array(0.4), open_))
    thin = World((-10, -10, 10, 10), polygons=(Polygon.rectangle(0.1, -2.0, 0.2, 2.0),)).arrays()
    assert bool(occluded(jnp.array([0.0, 0.0]), jnp.array([0.3, 0.0]), jnp.array(0.4), thin))
