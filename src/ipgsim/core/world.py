"""Static world geometry: a rectangular boundary, circles and convex polygons.

Everything is in metres. ``World`` is the frozen, validated description; ``WorldArrays`` is the
fixed-shape JAX pytree the solver sees. Signed distance functions are positive outside an
obstacle and negative inside it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

_EPS = 1e-12


def plain(v: Any) -> Any:
    """``v`` with NumPy numbers made Python ones and arrays or lists made tuples (of plain
    numbers), so that a scenario built from NumPy values compares, hashes and writes (YAML,
    JSON) like one built from literals; anything else (text, None, a nested object) is left
    for validation to report."""
    if isinstance(v, np.ndarray) and v.ndim == 0:  # np.array(0.3): a number
        v = v.item()
    if isinstance(v, bool | np.bool_):
        return v
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating | float | int):
        return float(v) if isinstance(v, np.floating) else v
    if isinstance(v, np.ndarray | list | tuple):
        return tuple(plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v))
    return v


def plain_floats(v: Any) -> Any:
    """A plain number as a float (an int too: ``1`` and ``1.0`` are one coordinate)."""
    v = plain(v)
    if isinstance(v, tuple):
        return tuple(plain_floats(x) for x in v)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v


@dataclass(frozen=True)
class Circle:
    """A circular obstacle: centre ``(x, y)`` and radius, metres."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", plain_floats(self.center))
        object.__setattr__(self, "radius", plain_floats(self.radius))


@dataclass(frozen=True)
class Polygon:
    """A convex polygon obstacle given by its vertices ``((x, y), ...)`` in metres.

    The vertex order may be clockwise or counter-clockwise; it is normalised to
    counter-clockwise on construction.
    """

    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ValueError("a polygon needs at least 3 vertices (x, y)")
        if signed_area(v) < 0:
            object.__setattr__(self, "vertices", tuple(map(tuple, v[::-1].tolist())))
        else:
            object.__setattr__(self, "vertices", tuple(map(tuple, v.tolist())))

    @staticmethod
    def rectangle(xmin: float, ymin: float, xmax: float, ymax: float) -> Polygon:
        """An axis-aligned rectangle ``[xmin, ymin, xmax, ymax]``."""
        return Polygon(((xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)))


def signed_area(v: np.ndarray) -> float:
    """Shoelace area of a polygon ``(K, 2)``; positive when counter-clockwise."""
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def is_convex_simple(v: np.ndarray) -> bool:
    """True when the polygon ``(K, 2)`` is simple and strictly convex (no collinear triples).

    A polygon whose consecutive edge turns all have one sign and whose turning angles add up
    to one full turn is convex and simple.
    """
    v = np.asarray(v, dtype=float)
    e = np.roll(v, -1, axis=0) - v
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if np.any(np.abs(cross) < 1e-12) or not (np.all(cross > 0) or np.all(cross < 0)):
        return False
    ang = np.arctan2(cross, np.sum(e * np.roll(e, -1, axis=0), axis=1))
    return bool(abs(abs(ang.sum()) - 2 * np.pi) < 1e-6)


@dataclass(frozen=True)
class World:
    """Rectangular boundary ``[xmin, ymin, xmax, ymax]`` (metres) with static obstacles."""

    boundary: tuple[float, float, float, float]
    circles: tuple[Circle, ...] = field(default_factory=tuple)
    polygons: tuple[Polygon, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "boundary", plain_floats(self.boundary))
        for name in ("circles", "polygons"):
            v = getattr(self, name)
            if isinstance(v, list):
                object.__setattr__(self, name, tuple(v))

    def arrays(self) -> WorldArrays:
        """The fixed-shape pytree used inside jitted code."""
        return world_arrays(self)

    def sdf(self, p: Sequence[float] | np.ndarray) -> float:
        """Distance from point ``p`` (metres) to the nearest obstacle (not the boundary): the
        planners' signed distance, evaluated in NumPy with the same operations (the same
        bits), since host-side checks of single points are slow through JAX's op-by-op
        dispatch (docs/performance.md, "Moved from the docstrings")."""
        w = self._host_arrays
        return float(obstacle_sdf(w, np.asarray(p, dtype=float), xp=np).min(initial=np.inf))

    def boundary_clearance(self, p: Sequence[float] | np.ndarray) -> float:
        """Distance from point ``p`` to the boundary, negative when outside it."""
        b = np.asarray(self.boundary, dtype=float)
        return float(boundary_margin(b, np.asarray(p, dtype=float), xp=np).min())

    @functools.cached_property
    def _host_arrays(self) -> WorldArrays:
        return world_arrays(self, xp=np)


class WorldArrays(NamedTuple):
    """World as arrays: ``boundary (4,)``, ``circles (M, 3)`` rows ``[cx, cy, r]``,
    ``edges_a, edges_b (P, K, 2)`` polygon edge end points, ``edge_on (P, K)`` 1.0 for a real edge.
    Polygons with fewer than ``K`` edges are padded with switched-off edges."""

    boundary: jax.Array
    circles: jax.Array
    edges_a: jax.Array
    edges_b: jax.Array
    edge_on: jax.Array


def world_arrays(world: World, xp: Any = jnp) -> WorldArrays:
    """The arrays of ``world``: JAX arrays, or NumPy ones with ``xp = numpy``."""
    circles = np.array([[c.center[0], c.center[1], c.radius] for c in world.circles], float)
    circles = circles.reshape(-1, 3)
    k = max([len(p.vertices) for p in world.polygons], default=0)
    n = len(world.polygons)
    ea = np.zeros((n, k, 2))
    eb = np.zeros((n, k, 2))
    on = np.zeros((n, k))
    for i, poly in enumerate(world.polygons):
        v = np.asarray(poly.vertices, float)
        m = len(v)
        ea[i, :m] = v
        eb[i, :m] = np.roll(v, -1, axis=0)
        ea[i, m:] = v[0]
        eb[i, m:] = v[0]
        on[i, :m] = 1.0
    return WorldArrays(
        boundary=xp.asarray(world.boundary, dtype=float),
        circles=xp.asarray(circles),
        edges_a=xp.asarray(ea),
        edges_b=xp.asarray(eb),
        edge_on=xp.asarray(on),
    )


def safe_norm(d: jax.Array, axis: int = -1, xp: Any = jnp) -> jax.Array:
    """Euclidean norm with a finite gradient at zero."""
    return xp.sqrt(xp.sum(d * d, axis=axis) + _EPS)


def circle_sdf(p: jax.Array, circles: jax.Array, xp: Any = jnp) -> jax.Array:
    """Signed distance from ``p (2,)`` to each circle ``(M, 3)``; returns ``(M,)``."""
    return safe_norm(p[None, :] - circles[:, :2], xp=xp) - circles[:, 2]


def polygon_sdf(
    p: jax.Array, ea: jax.Array, eb: jax.Array, on: jax.Array, xp: Any = jnp
) -> jax.Array:
    """Signed distance from ``p (2,)`` to each convex CCW polygon; returns ``(P,)``.

    Outside: distance to the nearest edge segment. Inside: the largest (least negative) signed
    distance to an edge's supporting line, which for a convex polygon is minus the distance to
    the boundary.
    """
    d = eb - ea  # (P, K, 2)
    len2 = xp.sum(d * d, axis=-1) + _EPS
    t = xp.clip(xp.sum((p - ea) * d, axis=-1) / len2, 0.0, 1.0)
    closest = ea + t[..., None] * d
    seg = safe_norm(p - closest, xp=xp)
    seg = xp.where(on > 0, seg, xp.inf)
    normal = xp.stack([d[..., 1], -d[..., 0]], axis=-1) / xp.sqrt(len2)[..., None]
    plane = xp.sum((p - ea) * normal, axis=-1)
    plane = xp.where(on > 0, plane, -xp.inf)
    outside_dist = xp.min(seg, axis=-1)
    inside_val = xp.max(plane, axis=-1)
    return xp.where(inside_val > 0, outside_dist, inside_val)


def _tie_split(vals: jax.Array, best: jax.Array, grads: jax.Array) -> jax.Array:
    """Gradient of a min/max reduction ``best`` of ``vals (..., K)`` with gradients ``grads
    (..., K, 2)``: the mean over the ``K`` entries equal to it, as JAX differentiates it."""
    hit = (vals == best[..., None]).astype(grads.dtype)
    return jnp.sum(hit[..., None] * grads, axis=-2) / jnp.sum(hit, axis=-1)[..., None]


def polygon_sdf_grad(p: jax.Array, ea: jax.Array, eb: jax.Array, on: jax.Array) -> jax.Array:
    """Gradients ``(P, 2)`` of :func:`polygon_sdf` at ``p (2,)``, the derivative JAX takes of
    it (ties of the nearest edge, and of ``clip`` at a segment end, are split evenly)."""
    d = eb - ea
    len2 = jnp.sum(d * d, axis=-1) + _EPS
    t_raw = jnp.sum((p - ea) * d, axis=-1) / len2
    t = jnp.clip(t_raw, 0.0, 1.0)
    dt = jnp.where((t_raw > 0.0) & (t_raw < 1.0), 1.0, 0.0)
    dt = jnp.where((t_raw == 0.0) | (t_raw == 1.0), 0.5, dt)
    w = p - (ea + t[..., None] * d)
    seg = safe_norm(w)
    # d seg / dp = (I - (dt / len2) d d^T) w / seg
    g_seg = (w - (dt / len2 * jnp.sum(d * w, axis=-1))[..., None] * d) / seg[..., None]
    seg = jnp.where(on > 0, seg, jnp.inf)
    normal = jnp.stack([d[..., 1], -d[..., 0]], axis=-1) / jnp.sqrt(len2)[..., None]
    plane = jnp.where(on > 0, jnp.sum((p - ea) * normal, axis=-1), -jnp.inf)
    outside, inside = jnp.min(seg, axis=-1), jnp.max(plane, axis=-1)
    g_out = _tie_split(seg, outside, g_seg)
    g_in = _tie_split(plane, inside, normal)
    return jnp.where((inside > 0)[:, None], g_out, g_in)


def obstacle_sdf_grad(w: WorldArrays, p: jax.Array) -> jax.Array:
    """Gradients ``(M, 2)`` of :func:`obstacle_sdf` with respect to ``p (2,)``."""
    parts = []
    if w.circles.shape[0]:
        delta = p[None, :] - w.circles[:, :2]
        parts.append(delta / safe_norm(delta)[:, None])
    if w.edges_a.shape[0]:
        parts.append(polygon_sdf_grad(p, w.edges_a, w.edges_b, w.edge_on))
    if not parts:
        return jnp.zeros((0, 2), dtype=p.dtype)
    return jnp.concatenate(parts)


def obstacle_sdf(w: WorldArrays, p: jax.Array, xp: Any = jnp) -> jax.Array:
    """Signed distances from ``p (2,)`` to every obstacle: circles first, then polygons
    (``xp``: the array module, ``jax.numpy`` or ``numpy`` for host arrays)."""
    parts = []
    if w.circles.shape[0]:
        parts.append(circle_sdf(p, w.circles, xp=xp))
    if w.edges_a.shape[0]:
        parts.append(polygon_sdf(p, w.edges_a, w.edges_b, w.edge_on, xp=xp))
    if not parts:
        return xp.zeros((0,), dtype=p.dtype)
    return xp.concatenate(parts)


def num_obstacles(w: WorldArrays) -> int:
    return int(w.circles.shape[0] + w.edges_a.shape[0])


def boundary_margin(boundary: jax.Array, p: jax.Array, xp: Any = jnp) -> jax.Array:
    """Distances ``(4,)`` from ``p (2,)`` to the four sides, positive inside the boundary."""
    return xp.stack(
        [p[0] - boundary[0], p[1] - boundary[1], boundary[2] - p[0], boundary[3] - p[1]]
    )


def obstacle_distances_np(world: World, q: np.ndarray) -> np.ndarray:
    """Signed distances from point ``q`` to every obstacle, in numpy (kept independent of the
    JAX signed distance functions the planners use)."""
    out = [math.dist(q, c.center) - c.radius for c in world.circles]
    out += [polygon_sdf_np(np.asarray(pg.vertices), q) for pg in world.polygons]
    return np.asarray(out, float)


def polygon_sdf_np(v: np.ndarray, q: np.ndarray) -> float:
    """Signed distance from ``q`` to the convex polygon ``v (K, 2)`` (any orientation)."""
    a, b = v, np.roll(v, -1, axis=0)
    d = b - a
    t = np.clip(np.sum((q - a) * d, axis=1) / np.sum(d * d, axis=1), 0, 1)
    seg = np.linalg.norm(q - (a + t[:, None] * d), axis=1).min()
    cross = d[:, 0] * (q[1] - a[:, 1]) - d[:, 1] * (q[0] - a[:, 0])
    inside = np.all(cross >= 0) or np.all(cross <= 0)
    return -seg if inside else seg


def is_number(v: object) -> bool:
    """A real number (NumPy's too), not a boolean and not text that looks like one."""
    v = plain(v)
    return not isinstance(v, bool | np.bool_) and isinstance(v, int | float)
