"""Who sees whom: the one place where the rules of observation live.

Agent ``j`` is *unseen* by ego ``i`` when

* **occluded**: obstacles block both tangent lines of sight from the ego's centre to ``j``'s
  body circle (so part of ``j``'s body showing past an obstacle's edge still counts as seen)
  and the centre line too (so does a body showing through a gap between two obstacles);
* **behind and far**: ``j`` is behind the ego (negative projection of ``p_j - p_i`` on the
  ego's heading) and farther than ``sensing_range`` (default 1.5 m, centre to centre);
* **ahead and beyond the front range**: not behind and farther than ``front_range``
  (default unlimited).

With ``enabled = False`` every agent sees every other agent. The boundary walls never occlude
(agents are inside them). Unseen agents are left out of the ego's game and predictions.
Everything is a pure ``jax.numpy`` function of the joint state, so it can be jitted and
batched with the rest of a step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from ipgsim.core.world import WorldArrays

_EPS = 1e-12


@dataclass(frozen=True)
class PerceptionConfig:
    """Observation limits.

    Attributes:
        enabled: False turns every limit off (everyone sees everyone).
        sensing_range: metres; agents behind the ego are seen only this close.
        front_range: metres; agents ahead are seen only this close (``inf``: unlimited).
        occlusion: whether obstacles block the line of sight.
    """

    enabled: bool = True
    sensing_range: float = 1.5
    front_range: float = math.inf
    occlusion: bool = True


def segment_hits_circles(a: jax.Array, b: jax.Array, circles: jax.Array) -> jax.Array:
    """Whether segment ``a -> b`` (points ``(2,)``) passes through any circle ``(M, 3)``.

    Touching (distance equal to the radius) does not count as blocking.
    """
    if circles.shape[0] == 0:
        return jnp.array(False)
    d = b - a
    c = circles[:, :2]
    t = jnp.clip(jnp.sum((c - a) * d, axis=-1) / (jnp.sum(d * d) + _EPS), 0.0, 1.0)
    closest = a + t[:, None] * d
    dist2 = jnp.sum((c - closest) ** 2, axis=-1)
    return jnp.any(dist2 < circles[:, 2] ** 2)


def segment_hits_polygons(a: jax.Array, b: jax.Array, w: WorldArrays) -> jax.Array:
    """Whether segment ``a -> b`` intersects the interior of any convex polygon.

    Separating-axis test: segment and polygon are disjoint iff some edge normal or the
    segment's normal separates them.
    """
    if w.edges_a.shape[0] == 0:
        return jnp.array(False)
    ea, eb, on = w.edges_a, w.edges_b, w.edge_on  # (P, K, 2), (P, K)
    verts = ea  # each real edge starts at a vertex; padded edges repeat vertex 0

    def separated_on(axis):  # axis (P, K', 2) -> (P, K') separated?
        pv = jnp.einsum("pkd,pjd->pkj", axis, verts)  # projections of vertices
        big = 1e30
        pmin = jnp.min(jnp.where(on[:, None, :] > 0, pv, big), axis=-1)
        pmax = jnp.max(jnp.where(on[:, None, :] > 0, pv, -big), axis=-1)
        sa = jnp.sum(axis * a, axis=-1)
        sb = jnp.sum(axis * b, axis=-1)
        smin, smax = jnp.minimum(sa, sb), jnp.maximum(sa, sb)
        return (smax <= pmin + 1e-12) | (smin >= pmax - 1e-12)

    d = eb - ea
    normals = jnp.stack([d[..., 1], -d[..., 0]], axis=-1)
    sep_edges = separated_on(normals) & (on > 0)  # padded edges never separate
    seg = b - a
    seg_n = jnp.broadcast_to(jnp.array([seg[1], -seg[0]]), (ea.shape[0], 1, 2))
    sep_seg = separated_on(seg_n)[:, 0] & (jnp.sum(seg * seg) > _EPS)
    separated = jnp.any(sep_edges, axis=-1) | sep_seg
    return jnp.any(~separated)


def line_of_sight_blocked(a: jax.Array, b: jax.Array, w: WorldArrays) -> jax.Array:
    """Whether an obstacle blocks the segment ``a -> b``."""
    return segment_hits_circles(a, b, w.circles) | segment_hits_polygons(a, b, w)


def tangent_points(p: jax.Array, c: jax.Array, r: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The two points where tangent lines from ``p`` touch the circle ``(c, r)``.

    If ``p`` is inside the circle both points are the circle's centre.
    """
    v = c - p
    d2 = jnp.sum(v * v)
    d = jnp.sqrt(d2 + _EPS)
    inside = d <= r
    beta = jnp.arcsin(jnp.clip(r / d, 0.0, 1.0))
    length = jnp.sqrt(jnp.maximum(d2 - r * r, 0.0))
    phi = jnp.arctan2(v[1], v[0])
    t1 = p + length * jnp.array([jnp.cos(phi + beta), jnp.sin(phi + beta)])
    t2 = p + length * jnp.array([jnp.cos(phi - beta), jnp.sin(phi - beta)])
    return jnp.where(inside, c, t1), jnp.where(inside, c, t2)


def occluded(p_ego: jax.Array, p_other: jax.Array, r_other: jax.Array, w: WorldArrays) -> jax.Array:
    """Both tangent lines of sight from the ego's centre to the other's body are blocked,
    and so is the centre line. The centre line matters where the two tangents are blocked
    by two different obstacles with a gap between them (the narrow way's two circles seen
    at a slant): the body shows through the gap, so it stays seen, as it would by the
    paper's centre-line rule."""
    t1, t2 = tangent_points(p_ego, p_other, r_other)
    return (
        line_of_sight_blocked(p_ego, t1, w)
        & line_of_sight_blocked(p_ego, t2, w)
        & line_of_sight_blocked(p_ego, p_other, w)
    )


def sees(
    ego_state: jax.Array,
    other_state: jax.Array,
    other_radius: jax.Array,
    w: WorldArrays,
    cfg: PerceptionConfig,
) -> jax.Array:
    """Whether the ego (state ``(4,)``) sees the other agent (state ``(4,)``, radius m)."""
    if not cfg.enabled:
        return jnp.array(True)
    p, q = ego_state[:2], other_state[:2]
    rel = q - p
    dist = jnp.sqrt(jnp.sum(rel * rel))
    heading = jnp.array([jnp.cos(ego_state[2]), jnp.sin(ego_state[2])])
    behind = jnp.sum(rel * heading) < 0
    in_range = jnp.where(behind, dist <= cfg.sensing_range, dist <= cfg.front_range)
    blocked = occluded(p, q, other_radius, w) if cfg.occlusion else jnp.array(False)
    return in_range & ~blocked


@functools.partial(jax.jit, static_argnums=3)
def visibility(
    states: jax.Array, radii: jax.Array, w: WorldArrays, cfg: PerceptionConfig
) -> jax.Array:
    """``(N, N)`` boolean matrix: entry ``[i, j]`` is True when agent i sees agent j.

    The diagonal is True (an agent knows its own state). ``states (N, 4)``, ``radii (N,)``.
    """
    n = states.shape[0]
    pair = jax.vmap(lambda e: jax.vmap(lambda o, r: sees(e, o, r, w, cfg))(states, radii))(states)
    return pair | jnp.eye(n, dtype=bool)
