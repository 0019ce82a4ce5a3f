"""Figures and animations of closed-loop runs, in the paper's style.

What a panel draws at state index ``k`` (time ``k * Ts``):

* the world: boundary (black outline), circle and polygon obstacles (grey);
* per agent, in its colour (:func:`agent_color`): the start (hollow square), the goal (star),
  the past path ``states[:k+1]`` (solid), the body (filled circle of the agent's radius) with
  a heading arrow, and the **safety circle** (dashed) of radius ``s/2``, out of which the
  agent keeps the other *bodies* (:mod:`ipgsim.core.agents`);
* the planners' view at step ``k``: each agent's own plan ``plans[k, i]`` as a **dark dotted**
  line, and its predictions ``predictions[k, i, j]`` as **light dotted** lines, in the
  colour of the agent predicted (``prediction_colors="predicted"``, default) or of the one
  predicting (``"predictor"``, the paper's figures). Unseen agents have no prediction (NaN)
  and no line; the final state (``k = K``) has no plan. A recording still in progress
  (``episode.info["in_progress"]``) shows at its latest state the latest plans, made one
  step earlier, and no outcome in its title.

``ego=i`` shows agent i's planner view only, the agents it did not see drawn faded.
Everything renders with the Agg canvas (no display needed). :func:`snapshot`,
:func:`animate`, :func:`animate_compare` and :func:`sweep_figure` share one panel-drawing
class, :class:`Panel`, so a figure and an animation frame of the same step are identical.
What each mark means, with examples: docs/figures.md.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg", force=False)

import numpy as np  # noqa: E402
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402

from ipgsim.core.world import World
from ipgsim.sim.loop import Episode
from ipgsim.storage.run_folder import atomic_path, method_label

#: Okabe-Ito colours (blue, vermillion, bluish green, reddish purple, orange, sky blue,
#: yellow), then black; agents cycle through these and then ``_MORE``, 20 colours in all
#: (:func:`agent_color`).
PALETTE = (
    "#0072B2",
    "#D55E00",
    "#009E73",
    "#CC79A7",
    "#E69F00",
    "#56B4E9",
    "#F0E442",
    "#000000",
)
OBSTACLE_FACE = "#BDBDBD"
OBSTACLE_EDGE = "#616161"
DEFAULT_FRACTIONS = (0.0, 1 / 3, 2 / 3, 1.0)
#: The short side (pixels) of an animation frame and of an environment's render.
DEFAULT_SIZE = 720
#: What a panel shows: ``"agents"`` zooms to the agents' paths, starts and goals (with a
#: margin, within the boundary; :func:`view_limits`), ``"world"`` the whole boundary.
VIEWS = ("agents", "world")
SPEED_MAP = "viridis"

Progress = Callable[[int, int], None]


# Beyond the eight Okabe-Ito colours (crowds of up to 16 agents are built in), twelve more
# from matplotlib's tab20, skipping those close to the first eight; from agent 20 on they
# repeat.
_MORE = (
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
    "#ff9896",
    "#9467bd",
    "#c5b0d5",
    "#8c564b",
    "#c49c94",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
    "#d62728",
)


# Plans and predictions are dotted alike, the predictions' dots half a period later and drawn
# above: where an agent's predicted path runs along that agent's own plan (in an imagined
# game they nearly coincide) the dots alternate, dark and light, instead of one line hiding
# the other.
PLAN_DOTS = (0.0, (1.0, 1.6))
PREDICTION_DOTS = (1.3, (1.0, 1.6))


def _view_of(episode: Episode, ego: int) -> str:
    """A title for agent ``ego``'s view: a policy's agent (``external``) has no planner, so
    its view is what it saw."""
    if episode.planner_of(ego) == "external":
        return f"agent {ego}'s view (your policy: what it saw)"
    return f"agent {ego}'s planner view"


def agent_color(i: int) -> str:
    """Agent ``i``'s colour: the Okabe-Ito palette for the first eight agents (safe for
    colour-blind readers), twelve further distinct colours after them."""
    every = PALETTE + _MORE
    return every[i % len(every)]


def short_name(name: str, limit: int = 40) -> str:
    """``name`` shortened in the middle to at most ``limit`` characters, so that a frame's
    title (name and time, one line over one panel) is not clipped."""
    if len(name) <= limit:
        return name
    head = (limit - 1) * 2 // 3
    return name[:head] + "\u2026" + name[len(name) - (limit - 1 - head) :]


def time_text(k: int, ts: float) -> str:
    """Time ``k * ts`` (s) with as many decimals as ``ts`` needs (at least one): 0.25, not
    0.2, at ``ts = 0.05``."""
    digits = next((d for d in range(1, 7) if abs(round(ts, d) - ts) < 1e-9), 6)
    return f"{k * ts:.{digits}f}"


def shade(color: str, amount: float) -> tuple[float, float, float]:
    """``amount > 0`` mixes the colour with white (lighter), ``< 0`` with black (darker)."""
    c = np.asarray(mcolors.to_rgb(color))
    target = np.ones(3) if amount > 0 else np.zeros(3)
    return tuple(float(v) for v in c + abs(amount) * (target - c))


def dark(color: str) -> tuple[float, float, float]:
    """The dark shade used for an agent's own plan."""
    return shade(color, -0.35)


def light(color: str) -> tuple[float, float, float]:
    """The light shade used for predictions."""
    return shade(color, 0.55)


# ---------------------------------------------------------------------------------------------
# One panel


def draw_world(
    ax: Axes,
    world: World,
    margin: float = 0.25,
    limits: tuple[float, float, float, float] | None = None,
    fontsize: float = 7,
) -> None:
    """Boundary, obstacles, equal aspect and limits: ``limits`` ``(x0, x1, y0, y1)`` (m), or
    ``margin`` metres around the boundary."""
    b = world.boundary
    ax.add_patch(
        Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False, ec="black", lw=1.2, zorder=1)
    )
    for c in world.circles:
        ax.add_patch(
            CirclePatch(c.center, c.radius, fc=OBSTACLE_FACE, ec=OBSTACLE_EDGE, lw=0.8, zorder=1)
        )
    for p in world.polygons:
        ax.add_patch(
            PolygonPatch(
                np.asarray(p.vertices),
                closed=True,
                fc=OBSTACLE_FACE,
                ec=OBSTACLE_EDGE,
                lw=0.8,
                zorder=1,
            )
        )
    if limits is None:
        limits = (b[0] - margin, b[2] + margin, b[1] - margin, b[3] + margin)
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal")
    ax.tick_params(labelsize=fontsize, length=2)
    ax.set_xlabel("x (m)", fontsize=fontsize, labelpad=1)
    spec = ax.get_subplotspec()
    if spec is None or spec.is_first_col():  # one y label per row of panels
        ax.set_ylabel("y (m)", fontsize=fontsize, labelpad=1)


def view_limits(
    episodes: Episode | Sequence[Episode], view: str = "agents", margin: float | None = None
) -> tuple[float, float, float, float]:
    """The view ``(x0, x1, y0, y1)`` (m) of a panel. ``"world"``: the boundary and 0.25 m
    around it. ``"agents"``: the box around every recorded position, start and goal of the
    episodes, ``margin`` metres wider (default: the largest safety circle's radius plus
    0.5 m), its short side widened to at least 40% of its long side, all within the world's
    boundary."""
    eps = [episodes] if isinstance(episodes, Episode) else list(episodes)
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
    b = np.asarray(eps[0].scenario.world.boundary, float)
    if view == "world":
        return (b[0] - 0.25, b[2] + 0.25, b[1] - 0.25, b[3] + 0.25)
    pts = []
    for ep in eps:
        sc = ep.scenario
        pts += [np.asarray(ep.states)[..., :2].reshape(-1, 2), sc.starts[:, :2], sc.goals[:, :2]]
    xy = np.concatenate(pts)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if margin is None:
        margin = 0.5 + max(p.safety / 2 for ep in eps for p in ep.scenario.params)
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    span = hi - lo
    need = 0.4 * span.max() - span  # widen the short side, about the middle
    grow = np.maximum(need, 0) / 2
    lo, hi = lo - grow, hi + grow
    for d in range(2):  # within the boundary: shift back inside, then clip
        room = (b[d], b[d + 2])
        if lo[d] < room[0]:
            hi[d] += room[0] - lo[d]
            lo[d] = room[0]
        if hi[d] > room[1]:
            lo[d] -= hi[d] - room[1]
            hi[d] = room[1]
        lo[d], hi[d] = max(lo[d], room[0]), min(hi[d], room[1])
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


class Panel:
    """Every artist of one episode in one axes; :meth:`update` moves them to step ``k``.

    Artists carry a ``gid`` naming what they are: ``path:i``, ``body:i``, ``safety:i``,
    ``number:i`` (the agent's index, a text on its body), ``heading``, ``start:i``,
    ``goal:i``, ``plan:i`` and ``pred:i->j``. ``limits``: the view (default
    :func:`view_limits` of ``ep``); ``speed_colors``: each past path coloured by the
    agent's speed (:data:`SPEED_MAP`, 0 to the episode's top speed) instead of
    the agent's colour; ``text_scale`` multiplies the font sizes.
    """

    def __init__(
        self,
        ax: Axes,
        ep: Episode,
        ego: int | None = None,
        prediction_colors: str = "predicted",
        title: str | None = None,
        *,
        limits: tuple[float, float, float, float] | None = None,
        speed_colors: bool = False,
        text_scale: float = 1.0,
    ) -> None:
        if prediction_colors not in ("predictor", "predicted"):
            raise ValueError("prediction_colors must be 'predictor' or 'predicted'")
        sc = ep.scenario
        n = sc.n_agents
        if ego is not None and not 0 <= ego < n:
            raise ValueError(f"ego must be an agent index in [0, {n}), not {ego}")
        self.ax, self.ep, self.ego, self.title = ax, ep, ego, title
        self.n = n
        self.text_scale = text_scale
        draw_world(ax, sc.world, limits=limits or view_limits(ep), fontsize=7 * text_scale)
        states = np.asarray(ep.states)
        self.speed_colors = speed_colors
        self.speed_norm = mcolors.Normalize(0.0, max(float(np.nanmax(np.abs(states[..., 3]))), 0.1))
        self.paths: list = []
        self.numbers: list = []
        self.bodies: list[CirclePatch] = []
        self.safety: list[CirclePatch] = []
        self.plans: dict[int, Line2D] = {}
        self.preds: dict[tuple[int, int], Line2D] = {}
        planners = [i for i in range(n) if ego is None or i == ego]
        self._dynamic: list = []
        for i, a in enumerate(sc.agents):
            c = agent_color(i)
            s0 = states[0, i]
            self._dynamic += ax.plot(
                *sc.starts[i, :2],
                marker="s",
                ms=5,
                mfc="white",
                mec=c,
                mew=1.3,
                ls="none",
                zorder=2,
                gid=f"start:{i}",
            )
            self._dynamic += ax.plot(
                *sc.goals[i, :2],
                marker="*",
                ms=11,
                mfc=c,
                mec="black",
                mew=0.6,
                ls="none",
                zorder=9,
                gid=f"goal:{i}",
            )
            if speed_colors:
                line = LineCollection(
                    [], cmap=SPEED_MAP, norm=self.speed_norm, lw=2.2, capstyle="round", zorder=3
                )
                ax.add_collection(line)
            else:
                (line,) = ax.plot([], [], color=c, lw=1.6, solid_capstyle="round", zorder=3)
            line.set_gid(f"path:{i}")
            self.paths.append(line)
            number = ax.text(
                *s0[:2],
                str(i),
                ha="center",
                va="center",
                fontsize=8 * text_scale,
                fontweight="bold",
                color="black",
                zorder=8.5,
                gid=f"number:{i}",
                path_effects=[patheffects.withStroke(linewidth=2, foreground="white")],
            )
            self.numbers.append(number)
            body = CirclePatch(
                s0[:2], a.params.radius, fc=mcolors.to_rgba(c, 0.55), ec=c, lw=1.2, zorder=7
            )
            body.set_gid(f"body:{i}")
            self.bodies.append(ax.add_patch(body))
            ring = CirclePatch(
                s0[:2], a.params.safety / 2, fill=False, ec=c, lw=0.9, ls=(0, (4, 3)), zorder=6
            )
            ring.set_gid(f"safety:{i}")
            self.safety.append(ax.add_patch(ring))
        for i in planners:
            c = agent_color(i)
            (pl,) = ax.plot([], [], color=dark(c), lw=1.8, ls=PLAN_DOTS, zorder=5)
            pl.set_gid(f"plan:{i}")
            self.plans[i] = pl
            for j in range(n):
                if j == i:
                    continue
                pc = light(c if prediction_colors == "predictor" else agent_color(j))
                (pr,) = ax.plot([], [], color=pc, lw=1.8, ls=PREDICTION_DOTS, zorder=5.5)
                pr.set_gid(f"pred:{i}->{j}")
                self.preds[(i, j)] = pr
        r = np.array([p.radius for p in sc.params])
        self._radius = r
        self.heading = ax.quiver(
            states[0, :, 0],
            states[0, :, 1],
            r * np.cos(states[0, :, 2]),
            r * np.sin(states[0, :, 2]),
            angles="xy",
            scale_units="xy",
            scale=1,
            color="black",
            width=0.006,
            headwidth=3.5,
            headlength=3.5,
            headaxislength=3.2,
            zorder=8,
        )
        self.heading.set_gid("heading")
        self.title_artist = ax.set_title("", fontsize=9 * text_scale)
        self._dynamic += [
            *self.paths,
            *self.numbers,
            *self.bodies,
            *self.safety,
            *self.plans.values(),
            *self.preds.values(),
            self.heading,
            self.title_artist,
        ]
        self._dynamic.sort(key=lambda a: a.get_zorder())

    def fit_numbers(self) -> None:
        """Size the agents' numbers to their bodies (about a body's diameter high, 5 to 16
        points times ``text_scale``), by the axes' current scale: call it once the layout is
        done."""
        fig = self.ax.figure
        px = abs(
            self.ax.transData.transform((1.0, 0.0))[0] - self.ax.transData.transform((0.0, 0.0))[0]
        )
        for t, r in zip(self.numbers, self._radius, strict=True):
            pt = 1.1 * r * px * 72.0 / fig.dpi
            t.set_fontsize(float(np.clip(pt, 5.0 * self.text_scale, 16.0 * self.text_scale)))

    def set_animated(self, flag: bool) -> None:
        """Mark the moving artists animated: a full draw then leaves them out (blitting)."""
        for a in self._dynamic:
            a.set_animated(flag)

    def draw_dynamic(self) -> None:
        """Draw the moving artists over a restored background, in z-order."""
        for a in self._dynamic:
            self.ax.draw_artist(a)

    @property
    def n_frames(self) -> int:
        return len(self.ep.states)

    def update(self, k: int) -> None:
        """Show state index ``k`` (clamped to the episode's last state)."""
        ep = self.ep
        states = np.asarray(ep.states)
        last = len(states) - 1
        k = int(min(max(k, 0), last))
        x = states[k]
        for i in range(self.n):
            if self.speed_colors:
                xy = states[: k + 1, i, :2]
                self.paths[i].set_segments(np.stack([xy[:-1], xy[1:]], axis=1))
                self.paths[i].set_array(np.abs(states[1 : k + 1, i, 3]))
            else:
                self.paths[i].set_data(states[: k + 1, i, 0], states[: k + 1, i, 1])
            self.numbers[i].set_position((x[i, 0], x[i, 1]))
            self.bodies[i].center = (x[i, 0], x[i, 1])
            self.safety[i].center = (x[i, 0], x[i, 1])
        self.heading.set_offsets(x[:, :2])
        self.heading.set_UVC(self._radius * np.cos(x[:, 2]), self._radius * np.sin(x[:, 2]))
        # A recording still in progress (an environment's) has no plan yet at its latest
        # state: show there the latest plans, made one step earlier.
        live = bool(ep.info.get("in_progress"))
        kp = k if k < ep.n_steps else (k - 1 if live and ep.n_steps else None)
        for i, line in self.plans.items():
            p = ep.plans[kp, i] if kp is not None and ep.plans is not None else None
            _set_path(line, p)
        for (i, j), line in self.preds.items():
            p = ep.predictions[kp, i, j] if kp is not None and ep.predictions is not None else None
            _set_path(line, p)
        if self.ego is not None and ep.n_steps:
            seen = np.asarray(ep.visible)[min(k, ep.n_steps - 1), self.ego]
            alpha = np.where(seen | (np.arange(self.n) == self.ego), 1.0, 0.3)
            # the heading arrow sits on the body: it fades with it
            self.heading.set_color([(0.0, 0.0, 0.0, a) for a in alpha])
            for j in range(self.n):
                a = float(alpha[j])
                c = agent_color(j)
                self.bodies[j].set_facecolor(mcolors.to_rgba(c, 0.55 * a))
                self.bodies[j].set_edgecolor(mcolors.to_rgba(c, a))
                self.safety[j].set_edgecolor(mcolors.to_rgba(c, a))
                self.paths[j].set_alpha(a)
                self.numbers[j].set_alpha(a)
        t = f"t = {time_text(k, ep.scenario.ts)} s"
        if k == last and last > 0 and not live:
            t += f" (end: {ep.outcome().status})"
        self.title_artist.set_text(f"{self.title}: {t}" if self.title else t)

    def artists(self) -> dict[str, object]:
        """Every updatable artist by its gid."""
        out: dict[str, object] = {
            a.get_gid(): a for a in self.paths + self.bodies + self.safety + self.numbers
        }
        out.update({a.get_gid(): a for a in [*self.plans.values(), *self.preds.values()]})
        out["heading"] = self.heading
        return out


def _set_path(line: Line2D, p: np.ndarray | None) -> None:
    if p is None:
        line.set_data([], [])
        return
    xy = np.asarray(p)[:, :2]
    ok = np.all(np.isfinite(xy), axis=1)
    if not ok.any():
        line.set_data([], [])
    else:
        line.set_data(xy[ok, 0], xy[ok, 1])


# ---------------------------------------------------------------------------------------------
# Figure layout and legend


def _panel_size(ep: Episode, width: float, limits=None) -> tuple[float, float]:
    b = ep.scenario.world.boundary
    aspect = (b[3] - b[1] + 0.5) / (b[2] - b[0] + 0.5)
    if limits is not None:
        aspect = (limits[3] - limits[2]) / (limits[1] - limits[0])
    return width, max(1.2, min(width * aspect, 2.2 * width))


def legend_handles(ep: Episode, with_planner: bool = True, ego: int | None = None) -> list:
    """Legend entries: one per agent (its colour), then the line styles in grey."""
    hs: list = []
    for i, a in enumerate(ep.scenario.agents):
        label = f"agent {i}"
        if with_planner:
            label += f" ({ep.planner_of(i)}, s = {a.params.safety:g} m)"
        else:
            label += f" (s = {a.params.safety:g} m)"
        hs.append(Patch(fc=mcolors.to_rgba(agent_color(i), 0.55), ec=agent_color(i), label=label))
    return hs + _style_handles(ep, ego, short=False)


def _style_handles(ep: Episode, ego: int | None, short: bool) -> list:
    """The legend's line-style entries, in grey (``short``: the labels of a frame's legend)."""
    g = "#555555"

    def name(full: str, brief: str) -> str:
        return brief if short else full

    hs: list = [Line2D([], [], color=g, lw=1.6, label=name("past path", "path"))]
    if ep.plans is not None:  # a dataset's episode, or a run without plans, has none to show
        label = name("own plan (dark dotted)", "own plan")
        hs.append(Line2D([], [], color=dark(g), lw=1.8, ls=PLAN_DOTS, label=label))
    if ep.predictions is not None:
        label = name("predictions (light dotted)", "predictions")
        hs.append(Line2D([], [], color=light(g), lw=1.8, ls=PREDICTION_DOTS, label=label))
    circle = name("safety circle (radius s/2)", "safety circle (s/2)")
    hs += [
        Line2D([], [], color=g, lw=0.9, ls=(0, (4, 3)), label=circle),
        Line2D([], [], marker="s", ms=5, mfc="white", mec=g, ls="none", label="start"),
        Line2D([], [], marker="*", ms=10, mfc=g, mec="black", mew=0.6, ls="none", label="goal"),
    ]
    if ego is not None:
        label = name(f"faded: not seen by agent {ego}", "faded: unseen")
        hs.append(Patch(fc=mcolors.to_rgba(g, 0.15), ec=mcolors.to_rgba(g, 0.3), label=label))
    return hs


def _figure(
    episodes: Sequence[Episode],
    n_panels: int,
    panel_width: float,
    ncols: int,
    dpi: float,
    with_planner: bool,
    ego: int | None = None,
    limits: tuple[float, float, float, float] | None = None,
) -> tuple[Figure, list[Axes]]:
    w, h = _panel_size(episodes[0], panel_width, limits)
    nrows = math.ceil(n_panels / ncols)
    handles = legend_handles(episodes[0], with_planner, ego)
    n_entries = len(handles)
    # Columns as wide as the longest label (7.5 pt text is about 0.052 in a character).
    col_w = 0.45 + 0.052 * max(len(h.get_label()) for h in handles)
    legend_cols = max(1, min(n_entries, int(ncols * w / col_w)))
    legend_h = 0.2 * math.ceil(n_entries / legend_cols) + 0.15
    fig = Figure(figsize=(ncols * w, nrows * (h + 0.35) + legend_h), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncol=legend_cols,
        fontsize=7.5,
        frameon=False,
        handlelength=2.4,
        columnspacing=1.4,
    )
    return fig, axes[:n_panels]


def compact_handles(ep: Episode, with_planner: bool = True, ego: int | None = None) -> list:
    """The legend of an animation frame or a render, short: the agents (numbered on their
    bodies) in one entry where they share a planner and ``s``, else one short entry each;
    then the line styles."""
    sc = ep.scenario
    g = "#555555"
    what = [
        (ep.planner_of(i) if with_planner else None, a.params.safety)
        for i, a in enumerate(sc.agents)
    ]
    hs: list = []
    if len(set(what)) == 1 and sc.n_agents > 1:
        planner, s = what[0]
        label = f"agents 0-{sc.n_agents - 1}" + (f": {planner}" if planner else "")
        label += f", s = {s:g} m"
        hs.append(Patch(fc=mcolors.to_rgba(g, 0.35), ec=g, label=label))
    else:
        for i, (planner, s) in enumerate(what):
            label = f"{i}: {planner}, s = {s:g} m" if planner else f"{i}: s = {s:g} m"
            c = agent_color(i)
            hs.append(Patch(fc=mcolors.to_rgba(c, 0.55), ec=c, label=label))
    return hs + _style_handles(ep, ego, short=True)


def check_size(size: int) -> int:
    """A frame's short side in pixels: an integer from 64 to 4096."""
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or not 64 <= size <= 4096:
        raise ValueError(f"size must be a whole number of pixels from 64 to 4096, not {size!r}")
    return int(size)


def _frame_figure(
    episodes: Sequence[Episode],
    limits: tuple[float, float, float, float],
    size: int | None,
    dpi: float | None,
    with_planner: bool,
    ego: int | None,
    speed_colors: bool,
) -> tuple[Figure, list[Axes], float]:
    """The figure of an animation frame or a render: the panels side by side, a compact
    legend at the right (a tall view) or below (a wide one), room for a speed colour bar
    where the paths are coloured by speed. ``size``: the short side in pixels (default
    :data:`DEFAULT_SIZE`), or ``dpi`` at the layout's own size. Returns the figure, its
    axes and the text scale."""
    n = len(episodes)
    aspect = (limits[3] - limits[2]) / (limits[1] - limits[0])
    pw = 4.8 if n == 1 else 3.6  # inches a panel at the layout's own size
    ph = min(max(pw * aspect, 0.45 * pw), 1.6 * pw)
    handles = compact_handles(episodes[0], with_planner, ego)
    right = aspect >= 0.8 and n == 1
    longest = max(len(h.get_label()) for h in handles)
    if right:
        legend_w = 0.45 + 0.058 * longest
        w, h = pw + legend_w, ph + 0.45
        cols = 1
    else:
        w = n * pw
        cols = max(1, min(len(handles), int(w / (0.45 + 0.058 * longest))))
        h = ph + 0.45 + 0.2 * math.ceil(len(handles) / cols) + 0.15
    if speed_colors:
        h += 0.5
    if dpi is None:
        dpi = check_size(DEFAULT_SIZE if size is None else size) / min(w, h)
    fig = Figure(figsize=(w, h), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(1, n, squeeze=False).ravel())
    fig.legend(
        handles=handles,
        loc="outside right upper" if right else "outside lower center",
        ncol=cols,
        fontsize=8,
        frameon=False,
        handlelength=2.2,
        columnspacing=1.2,
    )
    return fig, axes, 1.15


def _frame_panels(
    episodes: Sequence[Episode],
    titles: Sequence[str],
    *,
    size: int | None,
    dpi: float | None,
    ego: int | None,
    prediction_colors: str,
    view: str,
    speed_colors: bool,
    with_planner: bool,
) -> tuple[Figure, list[Panel]]:
    """The figure and panels of an animation or a render (one view for all panels)."""
    limits = view_limits(episodes, view)
    fig, axes, scale = _frame_figure(episodes, limits, size, dpi, with_planner, ego, speed_colors)
    panels = [
        Panel(
            ax,
            ep,
            ego,
            prediction_colors,
            title=t,
            limits=limits,
            speed_colors=speed_colors,
            text_scale=scale,
        )
        for ax, ep, t in zip(axes, episodes, titles, strict=True)
    ]
    if speed_colors:  # one scale for every panel
        top = max(p.speed_norm.vmax for p in panels)
        for p in panels:
            p.speed_norm.vmax = top
        sm = matplotlib.cm.ScalarMappable(mcolors.Normalize(0.0, top), SPEED_MAP)
        bar = fig.colorbar(sm, ax=axes, location="bottom", shrink=0.6, aspect=40, pad=0.02)
        bar.ax.tick_params(labelsize=7)
        bar.set_label("speed (m/s)", fontsize=7)
    return fig, panels


def frame(
    episode: Episode,
    k: int | None = None,
    *,
    size: int = DEFAULT_SIZE,
    ego: int | None = None,
    prediction_colors: str = "predicted",
    view: str = "agents",
    speed_colors: bool = False,
) -> np.ndarray:
    """State index ``k`` (default the last) drawn as an animation frame is: RGB ``(H, W,
    3)`` uint8, the short side ``size`` pixels. What :class:`ipgsim.env.NavEnv` renders."""
    title = short_name(episode.scenario.name)
    fig, (panel,) = _frame_panels(
        [episode],
        [title],
        size=check_size(size),
        dpi=None,
        ego=ego,
        prediction_colors=prediction_colors,
        view=view,
        speed_colors=speed_colors,
        with_planner=True,
    )
    panel.update(len(episode.states) - 1 if k is None else k)
    fig.canvas.draw()
    panel.fit_numbers()
    fig.canvas.draw()
    out = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    fig.clear()
    return out


def _time_indices(ep: Episode, times: Sequence[float] | None) -> list[int]:
    last = len(ep.states) - 1
    if times is None:
        return [int(round(f * last)) for f in DEFAULT_FRACTIONS]
    if len(times) == 0:
        raise ValueError("times must name at least one time (s)")
    out = []
    for t in times:
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"times must be finite and non-negative, not {t}")
        out.append(min(last, int(round(t / ep.scenario.ts))))
    return out


def snapshot(
    episode: Episode,
    times: Sequence[float] | None = None,
    ego: int | None = None,
    path: str | Path | None = None,
    *,
    prediction_colors: str = "predicted",
    panel_width: float = 3.4,
    ncols: int | None = None,
    dpi: float = 150,
    view: str = "agents",
    speed_colors: bool = False,
) -> Figure:
    """Panels at ``times`` (s; default start, 1/3, 2/3 and end of the run), each titled with
    its time; one legend below them. Saved to ``path`` (PNG, PDF, SVG by suffix) atomically
    when given. See the module docstring for what is drawn; ``view`` and ``speed_colors`` as
    in :func:`animate`."""
    idx = _time_indices(episode, times)
    limits = view_limits(episode, view)
    ncols = ncols or min(len(idx), 4)
    fig, axes = _figure([episode], len(idx), panel_width, ncols, dpi, True, ego, limits)
    panels = []
    for ax, k in zip(axes, idx, strict=True):
        panel = Panel(ax, episode, ego, prediction_colors, limits=limits, speed_colors=speed_colors)
        panel.update(k)
        panels.append(panel)
    fig.draw_without_rendering()  # the layout, by which the numbers fit the bodies
    for panel in panels:
        panel.fit_numbers()
    fig.set_layout_engine("none")  # kept: a plan leaving the view does not move the panels
    if ego is not None:
        fig.suptitle(f"{episode.scenario.name}: {_view_of(episode, ego)}", fontsize=10)
    else:
        fig.suptitle(episode.scenario.name, fontsize=10)
    if path is not None:
        save(fig, path)
    return fig


def save(fig: Figure, path: str | Path, **kw) -> Path:
    """Save a figure atomically (format from the suffix)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kw)
    return path


# ---------------------------------------------------------------------------------------------
# Animations


class _GifWriter:
    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps, self.frames = path, fps, []

    def append(self, frame: np.ndarray) -> None:
        from PIL import Image

        self.frames.append(Image.fromarray(frame).quantize(256, method=Image.Quantize.FASTOCTREE))

    def close(self) -> None:
        self.frames[0].save(
            self.path,
            format="GIF",
            save_all=True,
            append_images=self.frames[1:],
            duration=round(1000 / self.fps),
            loop=0,
            optimize=False,
            disposal=1,
        )


class _Mp4Writer:
    def __init__(self, path: Path, fps: float, size: tuple[int, int]) -> None:
        import imageio_ffmpeg

        self.gen = imageio_ffmpeg.write_frames(
            str(path),
            size,
            fps=fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            macro_block_size=2,
            quality=7,
            ffmpeg_log_level="error",
        )
        with warnings.catch_warnings():
            # the ffmpeg child is fork+exec'd at once, which is safe next to JAX's threads
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            self.gen.send(None)

    def append(self, frame: np.ndarray) -> None:
        self.gen.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        self.gen.close()


def _render(
    fig: Figure,
    panels: Sequence[Panel],
    n_frames: int,
    paths: Sequence[Path],
    fps: float,
    progress: Progress | None,
) -> list[Path]:
    for p in paths:
        if p.suffix.lower() not in (".gif", ".mp4"):
            raise ValueError(f"animation path must end in .gif or .mp4, not {p.name!r}")
    canvas = fig.canvas
    for panel in panels:
        panel.update(0)
    canvas.draw()
    for panel in panels:
        panel.fit_numbers()
    fig.set_layout_engine("none")  # freeze the layout of the first frame: every frame alike
    # Blitting: draw the static parts (world, axes, legend) once, then per frame only the
    # moving artists of each panel over that background.
    for panel in panels:
        panel.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    with contextlib.ExitStack() as stack:
        writers = []
        for p in paths:
            tmp = stack.enter_context(atomic_path(p))
            writers.append((p.suffix.lower(), tmp))
        opened = []
        for k in range(n_frames):
            canvas.restore_region(background)
            for panel in panels:
                panel.update(k)
                panel.draw_dynamic()
            frame = np.asarray(canvas.buffer_rgba())[..., :3]
            h, w = frame.shape[:2]
            frame = frame[: h - h % 2, : w - w % 2]
            if not opened:
                size = (frame.shape[1], frame.shape[0])
                for kind, tmp in writers:
                    gif = kind == ".gif"
                    opened.append(_GifWriter(tmp, fps) if gif else _Mp4Writer(tmp, fps, size))
            for wr in opened:
                wr.append(frame)
            if progress is not None:
                progress(k + 1, n_frames)
        for wr in opened:
            wr.close()
    for panel in panels:
        panel.set_animated(False)
    return list(paths)


def _paths(path: str | Path | Sequence[str | Path]) -> list[Path]:
    if isinstance(path, str | Path):
        return [Path(path)]
    return [Path(p) for p in path]


def _fps(fps: float | None, ts: float) -> float:
    """Frames per second: ``fps``, or real time (one recorded step per ``ts`` seconds)."""
    if fps is None:
        return 1.0 / ts
    if isinstance(fps, bool) or not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, not {fps}")
    return float(fps)


def animate(
    episode: Episode,
    path: str | Path | Sequence[str | Path],
    fps: float | None = None,
    ego: int | None = None,
    *,
    progress: Progress | None = None,
    prediction_colors: str = "predicted",
    size: int | None = None,
    dpi: float | None = None,
    view: str = "agents",
    speed_colors: bool = False,
) -> list[Path]:
    """Animate the run: one frame per recorded state (``K+1`` frames) at ``fps`` (default
    ``1/Ts``, real time), drawn by the same :class:`Panel` as :func:`snapshot`. ``path`` is a
    ``.gif`` or ``.mp4`` file, or several: the frames are rendered once and written to each.
    ``progress(done, total)`` is called after each frame. ``size``: the frames' short side
    in pixels (default :data:`DEFAULT_SIZE`; an odd size is cut to even, as video needs), or
    ``dpi`` instead: the layout's own size (about 5 by 3 inches) at that resolution. ``view``
    (:data:`VIEWS`): zoomed to the agents or the whole world; ``speed_colors``: the paths
    coloured by speed."""
    fps = _fps(fps, episode.scenario.ts)
    if size is not None and dpi is not None:
        raise ValueError("give an animation's size or its dpi, not both")
    title = short_name(episode.scenario.name)
    if ego is not None:
        title += f", {_view_of(episode, ego)}"
    fig, (panel,) = _frame_panels(
        [episode],
        [title],
        size=size,
        dpi=dpi,
        ego=ego,
        prediction_colors=prediction_colors,
        view=view,
        speed_colors=speed_colors,
        with_planner=True,
    )
    return _render(fig, [panel], panel.n_frames, _paths(path), fps, progress)


def animate_compare(
    episodes: Sequence[Episode],
    path: str | Path | Sequence[str | Path],
    titles: Sequence[str] | None = None,
    fps: float | None = None,
    ego: int | None = None,
    *,
    progress: Progress | None = None,
    prediction_colors: str = "predicted",
    size: int | None = None,
    dpi: float | None = None,
    view: str = "agents",
    speed_colors: bool = False,
) -> list[Path]:
    """Several runs of one case side by side (e.g. one per method), one frame per step of the
    longest run; a run that ended holds its last state. ``titles`` default to each run's
    method label; ``size``, ``dpi``, ``view`` and ``speed_colors`` as in :func:`animate`
    (one view for all panels)."""

    if not episodes:
        raise ValueError("animate_compare needs at least one episode")
    ts = {ep.scenario.ts for ep in episodes}
    if len(ts) != 1:
        raise ValueError("episodes to compare must share one sampling time Ts")
    if titles is None:
        titles = [(ep.info or {}).get("method") or method_label(ep.scenario) for ep in episodes]
    if len(titles) != len(episodes):
        raise ValueError("need one title per episode")
    fps = _fps(fps, ts.pop())
    if size is not None and dpi is not None:
        raise ValueError("give an animation's size or its dpi, not both")
    fig, panels = _frame_panels(
        episodes,
        titles,
        size=size,
        dpi=dpi,
        ego=ego,
        prediction_colors=prediction_colors,
        view=view,
        speed_colors=speed_colors,
        with_planner=False,
    )
    fig.suptitle(episodes[0].scenario.name, fontsize=10)
    n_frames = max(p.n_frames for p in panels)
    return _render(fig, panels, n_frames, _paths(path), fps, progress)


# ---------------------------------------------------------------------------------------------
# Parameter sweeps


def sweep_colors(n: int) -> list[tuple[float, float, float]]:
    """``n`` colours of a perceptually uniform, colour-blind-safe sequential map (viridis)."""
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(v)[:3] for v in np.linspace(0.05, 0.85, max(n, 1))][:n]


def sweep_figure(
    episodes: Sequence[Episode],
    values: Sequence[float],
    param: str,
    agent: int,
    path: str | Path | None = None,
    *,
    width: float = 6.0,
    dpi: float = 150,
) -> Figure:
    """The paper's parameter-effect figure: the paths of every run of a sweep overlaid, one
    colour per value of ``param`` (of agent ``agent``); the swept agent's path solid, the other
    agents' dashed; each run's final bodies as outlines; starts and goals in the agents'
    colours."""
    if len(episodes) != len(values):
        raise ValueError("need one value per episode")
    ep0 = episodes[0]
    sc = ep0.scenario
    w, h = _panel_size(ep0, width)
    fig = Figure(figsize=(w, h + 1.2), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    draw_world(ax, sc.world)
    for i in range(sc.n_agents):
        c = agent_color(i)
        ax.plot(*sc.starts[i, :2], marker="s", ms=5, mfc="white", mec=c, mew=1.3, zorder=9)
        ax.plot(*sc.goals[i, :2], marker="*", ms=11, mfc=c, mec="black", mew=0.6, zorder=9)
    handles = []
    for ep, v, c in zip(episodes, values, sweep_colors(len(values)), strict=True):
        st = np.asarray(ep.states)
        for i in range(sc.n_agents):
            ax.plot(
                st[:, i, 0],
                st[:, i, 1],
                color=c,
                lw=1.8 if i == agent else 1.1,
                ls="-" if i == agent else (0, (4, 2)),
                zorder=4 if i == agent else 3,
                gid=f"sweep:{v:g}:{i}",
            )
            ax.add_patch(
                CirclePatch(st[-1, i, :2], ep.scenario.params[i].radius, fill=False, ec=c, lw=0.8)
            )
        o = ep.outcome()
        what = o.status + (f" in {o.completion_time:.1f} s" if o.completion_time else "")
        unit = " m" if param == "s" else ""  # the safety distance; Q, R, D, B are weights
        handles.append(Line2D([], [], color=c, lw=1.8, label=f"{param} = {v:g}{unit}: {what}"))
    handles += [
        Line2D([], [], color="#555555", lw=1.8, label=f"agent {agent} (swept)"),
        Line2D([], [], color="#555555", lw=1.1, ls=(0, (4, 2)), label="other agents"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=7.5, frameon=False)
    label = {"Q": "Q scale", "D": "D", "s": "s"}.get(param, param)
    ax.set_title(f"{sc.name}: agent {agent}'s {label} varied", fontsize=9)
    if path is not None:
        save(fig, path)
    return fig


# ---------------------------------------------------------------------------------------------
# A recorded run drawn again (ipgsim plot)

ANIMATIONS = (".gif", ".mp4")


def draw_episode(
    ep: Episode,
    out: str | Path,
    times: Sequence[float] | None = None,
    agent: int | None = None,
    *,
    prediction_colors: str = "predicted",
    dpi: float | None = None,
    size: int | None = None,
    view: str = "agents",
    speed_colors: bool = False,
    progress: Progress | None = None,
) -> Path:
    """``ep`` drawn to ``out``: panels at ``times`` (:func:`snapshot`; ``.png``, ``.pdf``,
    ``.svg``, at ``dpi``, default 150) or an animation (:func:`animate`; ``.gif``, ``.mp4``,
    ``size`` or ``dpi``), ``agent``'s planner view where given. The folders ``out`` needs
    are made, and removed again (those still empty) where drawing fails."""
    out = Path(out)
    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    try:  # written atomically, into folders made for it
        if out.suffix.lower() in ANIMATIONS:
            animate(
                ep,
                out,
                ego=agent,
                prediction_colors=prediction_colors,
                progress=progress,
                size=size,
                dpi=dpi,
                view=view,
                speed_colors=speed_colors,
            )
        else:
            fig = snapshot(
                ep,
                times,
                agent,
                out,
                prediction_colors=prediction_colors,
                dpi=dpi or 150,
                view=view,
                speed_colors=speed_colors,
            )
            fig.clear()
    except BaseException:
        for p in created:  # deepest first; a folder something else wrote into stays
            try:
                p.rmdir()
            except OSError:
                break
        raise
    return out


def plot_run(folder: str | Path, out: str | Path, times=None, agent=None, **options) -> Path:
    """The run folder ``folder`` (:func:`ipgsim.storage.run_folder.load_run`) drawn to ``out``
    by :func:`draw_episode` (``options``: its keyword arguments)."""
    from ipgsim.storage import run_folder

    return draw_episode(run_folder.load_run(folder), out, times, agent, **options)


def plot_dataset_episode(
    folder: str | Path,
    episode: int | str,
    out: str | Path,
    method: str | None = None,
    times=None,
    agent=None,
    **options,
) -> Path:
    """A dataset's episode (:func:`ipgsim.storage.dataset.load_episode`: a case id or name)
    drawn to ``out`` by :func:`draw_episode`."""
    from ipgsim.storage import dataset

    return draw_episode(dataset.load_episode(folder, episode, method), out, times, agent, **options)
