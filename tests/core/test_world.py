"""World geometry: circle and convex-polygon signed distances, boundary margins and the
polygon checks, against geometry done by hand and a brute-force numpy reference."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ipgsim.core.world import (
    Circle,
    Polygon,
    World,
    boundary_margin,
    circle_sdf,
    is_convex_simple,
    num_obstacles,
    obstacle_sdf,
    signed_area,
    world_arrays,
)

SQ2 = math.sqrt(2.0)
# safe_norm adds 1e-12 under the square root: at most 1e-6 at a zero distance, ~1e-12 elsewhere
TOL = 1e-9

RECT = Polygon.rectangle(0.0, 0.0, 2.0, 1.0)
# right triangle with legs 4 (x) and 3 (y), hypotenuse 3x + 4y = 12, given clockwise
TRI_CW = ((0.0, 0.0), (0.0, 3.0), (4.0, 0.0))


_sdf_many = jax.jit(jax.vmap(obstacle_sdf, in_axes=(None, 0)))  # (P, 2) points -> (P, M)


def poly_sdf(poly: Polygon, p) -> float:
    return World((-100, -100, 100, 100), polygons=(poly,)).sdf(p)


def poly_sdf_many(poly: Polygon, pts) -> np.ndarray:
    w = World((-100, -100, 100, 100), polygons=(poly,)).arrays()
    return np.asarray(_sdf_many(w, jnp.asarray(pts, dtype=float)))[:, 0]


# ---------------------------------------------------------------------------------------------
# independent reference: distance to the boundary segments, sign from a point-in-polygon test


def ref_polygon_sdf(vertices: np.ndarray, p: np.ndarray) -> float:
    v = np.asarray(vertices, float)
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    if area2 < 0:
        v = v[::-1]
    a, b = v, np.roll(v, -1, axis=0)
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    dist = np.min(np.linalg.norm(p - (a + t[:, None] * ab), axis=1))
    cross = ab[:, 0] * (p[1] - a[:, 1]) - ab[:, 1] * (p[0] - a[:, 0])
    inside = np.all(cross >= 0)
    return -dist if inside else dist


# ---------------------------------------------------------------------------------------------
# circles


@pytest.mark.parametrize(
    ("p", "want"),
    [
        ((4.0, 2.0), 3.5),  # 3-4-5 triangle from the centre: 5 - 1.5
        ((2.5, -2.0), 0.0),  # on the circle
        ((1.0, -1.2), -0.7),  # inside: 0.8 from the centre
        ((1.0, -2.0), -1.5),  # the centre
    ],
)
def test_circle_sdf(p, want):
    circles = jnp.array([[1.0, -2.0, 1.5]])
    got = float(circle_sdf(jnp.asarray(p), circles)[0])
    assert got == pytest.approx(want, abs=2e-6 if want == -1.5 else TOL)


def test_circle_sdf_several():
    circles = jnp.array([[0.0, 0.0, 1.0], [3.0, 0.0, 0.5], [0.0, -4.0, 2.0]])
    got = np.asarray(circle_sdf(jnp.array([0.0, 0.0]), circles))
    np.testing.assert_allclose(got, [-1.0, 2.5, 2.0], atol=2e-6)


# ---------------------------------------------------------------------------------------------
# polygons


@pytest.mark.parametrize(
    ("p", "want"),
    [
        ((1.0, 0.5), -0.5),  # centre of the 2 x 1 rectangle
        ((0.2, 0.5), -0.2),  # inside, nearest the left side
        ((1.9, 0.95), -0.05),  # inside, near the corner (2, 1)
        ((1.0, 0.0), 0.0),  # on the bottom edge
        ((2.0, 1.0), 0.0),  # on a vertex
        ((-1.0, 0.5), 1.0),  # edge region, left
        ((1.0, 3.0), 2.0),  # edge region, top
        ((3.0, 2.0), SQ2),  # vertex region of (2, 1)
        ((-3.0, -4.0), 5.0),  # vertex region of (0, 0)
        ((2.0, -0.5), 0.5),  # below the vertex (2, 0): edge/vertex border
    ],
)
def test_rectangle_sdf(p, want):
    assert poly_sdf_many(RECT, [p])[0] == pytest.approx(want, abs=TOL)


def test_rectangle_helper_vertices():
    assert RECT.vertices == ((0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0))


def test_clockwise_polygon_normalised_to_counter_clockwise():
    poly = Polygon(TRI_CW)
    assert signed_area(np.asarray(TRI_CW)) == pytest.approx(-6.0)
    assert signed_area(np.asarray(poly.vertices)) == pytest.approx(6.0)
    assert sorted(poly.vertices) == sorted(TRI_CW)
    # same cycle, reversed
    v = list(poly.vertices)
    i = v.index((0.0, 0.0))
    assert v[i:] + v[:i] == [(0.0, 0.0), (4.0, 0.0), (0.0, 3.0)]


@pytest.mark.parametrize(
    ("p", "want"),
    [
        ((1.0, 1.0), -1.0),  # incentre; inradius (3 + 4 - 5) / 2 = 1
        ((0.5, 1.0), -0.5),  # nearest the leg x = 0
        ((2.0, 0.25), -0.25),  # nearest the leg y = 0
        ((2.0, 1.4), -0.08),  # nearest the hypotenuse: |3*2 + 4*1.4 - 12| / 5
        ((2.0, 1.5), 0.0),  # on the hypotenuse
        ((4.0, 0.0), 0.0),  # on a vertex
        ((4.0, 3.0), 2.4),  # beyond the hypotenuse: |12 + 12 - 12| / 5, foot on the segment
        ((2.0, -1.5), 1.5),  # below the leg y = 0
        ((-2.0, 1.0), 2.0),  # left of the leg x = 0
        ((-1.0, -1.0), SQ2),  # vertex region of (0, 0)
        ((5.0, -1.0), SQ2),  # vertex region of (4, 0): the supporting line is only 1 away
        ((0.0, 5.0), 2.0),  # vertex region of (0, 3)
    ],
)
def test_clockwise_triangle_sdf(p, want):
    assert poly_sdf_many(Polygon(TRI_CW), [p])[0] == pytest.approx(want, abs=TOL)
    assert poly_sdf(Polygon(TRI_CW), p) == pytest.approx(want, abs=TOL)  # World.sdf


def test_clockwise_rectangle_same_as_counter_clockwise():
    cw = Polygon(((0.0, 0.0), (0.0, 1.0), (2.0, 1.0), (2.0, 0.0)))
    pts = [(1.0, 0.5), (3.0, 2.0), (-1.0, 0.5), (1.9, 0.95)]
    np.testing.assert_allclose(poly_sdf_many(cw, pts), poly_sdf_many(RECT, pts), atol=1e-12)


@pytest.mark.parametrize(
    "vertices",
    [
        ((0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)),
        TRI_CW,
        # irregular convex hexagon, clockwise
        ((0.0, 0.0), (-0.5, 1.5), (0.5, 3.0), (2.5, 3.2), (3.5, 1.0), (2.0, -0.8)),
    ],
)
def test_polygon_sdf_matches_brute_force(vertices):
    poly = Polygon(vertices)
    rng = np.random.default_rng(0)
    v = np.asarray(vertices)
    lo, hi = v.min(0) - 2.0, v.max(0) + 2.0
    pts = rng.uniform(lo, hi, size=(1500, 2))
    got = poly_sdf_many(poly, pts)
    want = np.array([ref_polygon_sdf(v, p) for p in pts])
    assert np.any(want < 0) and np.any(want > 0)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_polygon_needs_three_vertices():
    with pytest.raises(ValueError):
        Polygon(((0.0, 0.0), (1.0, 0.0)))


def test_signed_area():
    v = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0], [0.0, 3.0]])
    assert signed_area(v) == pytest.approx(6.0)
    assert signed_area(v[::-1]) == pytest.approx(-6.0)


# ---------------------------------------------------------------------------------------------
# convexity check


def _regular(k: int, step: int = 1) -> np.ndarray:
    ang = 2 * np.pi * step * np.arange(k) / k
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


@pytest.mark.parametrize(
    ("vertices", "want"),
    [
        ([[0, 0], [1, 0], [1, 1], [0, 1]], True),  # square, CCW
        ([[0, 0], [0, 1], [1, 1], [1, 0]], True),  # square, CW
        (TRI_CW, True),
        (_regular(6), True),
        (_regular(6)[::-1], True),
        ([[0, 0], [2, 0], [1, 1], [2, 2], [0, 2]], False),  # notch: non-convex
        ([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], False),  # L shape
        ([[0, 0], [1, 1], [1, 0], [0, 1]], False),  # bow tie: self-intersecting
        (_regular(5, step=2), False),  # pentagram: turns all one way, winds twice
        ([[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]], False),  # collinear vertex: not strictly
    ],
)
def test_is_convex_simple(vertices, want):
    assert is_convex_simple(np.asarray(vertices, float)) is want


# ---------------------------------------------------------------------------------------------
# worlds


def test_world_sdf_is_nearest_obstacle():
    w = World(
        (-10, -10, 10, 10),
        circles=(Circle((4.0, 2.5), 2.0), Circle((4.0, -2.5), 2.0)),
        polygons=(Polygon.rectangle(6.0, -0.25, 7.0, 0.25),),
    )
    got = np.asarray(obstacle_sdf(w.arrays(), jnp.array([4.0, 0.0])))
    np.testing.assert_allclose(got, [0.5, 0.5, 2.0], atol=TOL)  # circles first, then polygons
    assert w.sdf([4.0, 0.0]) == pytest.approx(0.5, abs=TOL)
    assert w.sdf([6.5, 0.1]) == pytest.approx(-0.15, abs=TOL)
    assert w.sdf([4.0, 3.0]) == pytest.approx(-1.5, abs=TOL)
    assert num_obstacles(w.arrays()) == 3


def test_host_distances_are_the_planners_to_the_bit():
    """``World.sdf`` and ``boundary_clearance`` run in NumPy (for the samplers' rejection
    tests) and give exactly what the planners' JAX functions give, so that a sampled case is
    the same whichever computes it."""
    w = World(
        (-2.0, -3.0, 10.0, 3.0),
        circles=(Circle((4.0, 2.5), 2.0), Circle((4.0, -2.5), 2.0)),
        polygons=(Polygon.rectangle(6.0, -0.25, 7.0, 0.25), Polygon(((0, 0), (1, 0), (0, 1)))),
    )
    rng = np.random.default_rng(5)
    for p in np.round(rng.uniform([-3, -4], [11, 4], size=(300, 2)), 2):
        want = float(obstacle_sdf(w.arrays(), jnp.asarray(p)).min())
        assert w.sdf(p) == want
        bound = float(boundary_margin(jnp.asarray(w.boundary), jnp.asarray(p)).min())
        assert w.boundary_clearance(p) == bound


def test_world_without_obstacles():
    w = World((-1.0, -1.0, 1.0, 1.0))
    assert obstacle_sdf(w.arrays(), jnp.zeros(2)).shape == (0,)
    assert w.sdf([0.0, 0.0]) == math.inf
    assert num_obstacles(w.arrays()) == 0


def test_boundary_margin_and_clearance():
    b = jnp.array([-2.0, -3.0, 10.0, 3.0])
    np.testing.assert_allclose(boundary_margin(b, jnp.array([0.0, 0.0])), [2, 3, 10, 3])
    np.testing.assert_allclose(boundary_margin(b, jnp.array([11.0, -1.0])), [13, 2, -1, 4])
    w = World((-2.0, -3.0, 10.0, 3.0))
    assert w.boundary_clearance([0.0, 0.0]) == pytest.approx(2.0)
    assert w.boundary_clearance([9.5, 2.9]) == pytest.approx(0.1)
    assert w.boundary_clearance([11.0, 0.0]) == pytest.approx(-1.0)


def test_polygons_of_different_sizes_are_padded():
    tri = Polygon(TRI_CW)
    rect = Polygon.rectangle(-5.0, -5.0, -3.0, -4.0)
    pent = Polygon(tuple(map(tuple, (_regular(5) + [8.0, 8.0]).tolist())))
    w = World((-20, -20, 20, 20), polygons=(tri, rect, pent))
    arr = world_arrays(w)
    assert arr.edges_a.shape == (3, 5, 2)
    np.testing.assert_array_equal(arr.edge_on.sum(1), [3, 4, 5])
    pts = np.random.default_rng(3).uniform(-8, 10, size=(200, 2))
    got = np.asarray(_sdf_many(arr, jnp.asarray(pts)))
    want = np.stack([poly_sdf_many(q, pts) for q in (tri, rect, pent)], axis=1)
    np.testing.assert_allclose(got, want, atol=1e-12)
