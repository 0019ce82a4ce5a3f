"""Figures and animations (ipgsim.viz) on a synthetic episode: panels, artists, legend
placement, colours, and frame counts of GIF and MP4 files. No simulator runs here."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest
from matplotlib import colors as mcolors

from ipgsim import viz
from support import HORIZON, N_STEPS, synthetic_episode


def _lines(ax) -> dict[str, object]:
    return {ln.get_gid(): ln for ln in ax.get_lines() if ln.get_gid()}


def _has_data(line) -> bool:
    return len(line.get_xdata()) > 0


def _visible_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def test_snapshot_default_panels_and_titles() -> None:
    ep = synthetic_episode()
    fig = viz.snapshot(ep)
    axes = _visible_axes(fig)
    assert len(axes) == 4
    assert [ax.get_title() for ax in axes[:3]] == ["t = 0.0 s", "t = 0.4 s", "t = 0.8 s"]
    assert axes[3].get_title().startswith("t = 1.2 s (end: ")
    assert len(fig.legends) == 1


def test_snapshot_artists_plans_and_predictions() -> None:
    ep = synthetic_episode()
    fig = viz.snapshot(ep, times=[0.2, 0.4, 1.2])
    a, b, end = _visible_axes(fig)
    la = _lines(a)
    for i in (0, 1):
        for kind in ("path", "plan", "start", "goal"):
            assert f"{kind}:{i}" in la
        assert _has_data(la[f"plan:{i}"])
        # the plan drawn is the recorded one
        assert np.array_equal(la[f"plan:{i}"].get_xdata(), ep.plans[2, i, :, 0])
    assert _has_data(la["pred:0->1"]) and _has_data(la["pred:1->0"])
    assert len(la["pred:0->1"].get_xdata()) == HORIZON + 1
    assert np.array_equal(la["path:0"].get_xdata(), ep.states[:3, 0, 0])
    # at step 4 agent 1 did not see agent 0: no prediction line
    lb = _lines(b)
    assert _has_data(lb["pred:0->1"]) and not _has_data(lb["pred:1->0"])
    # the final state has no plan
    le = _lines(end)
    assert not any(_has_data(le[g]) for g in ("plan:0", "plan:1", "pred:0->1", "pred:1->0"))
    assert len(le["path:1"].get_xdata()) == N_STEPS + 1
    gids = {p.get_gid() for p in a.patches}
    assert {"body:0", "body:1", "safety:0", "safety:1"} <= gids
    safety = next(p for p in a.patches if p.get_gid() == "safety:1")
    assert safety.get_radius() == pytest.approx(ep.scenario.params[1].safety / 2)
    assert safety.get_linestyle() != "-"
    # obstacles: one circle and two polygons (rectangle + triangle), plus the boundary
    unnamed = [p for p in a.patches if not p.get_gid()]
    assert len(unnamed) == 1 + 2 + 1


def test_prediction_colours() -> None:
    ep = synthetic_episode()
    ax = _visible_axes(viz.snapshot(ep, times=[0.1]))[0]
    ln = _lines(ax)
    c0, c1 = viz.agent_color(0), viz.agent_color(1)
    # default: the predicted agent's colour, lighter; own plan darker
    assert mcolors.to_rgb(ln["pred:0->1"].get_color()) == pytest.approx(viz.light(c1))
    assert mcolors.to_rgb(ln["plan:0"].get_color()) == pytest.approx(viz.dark(c0))
    assert ln["pred:0->1"].get_linestyle() == ln["plan:0"].get_linestyle()
    # the paper's figures: the predicting agent's colour
    ax = _visible_axes(viz.snapshot(ep, times=[0.1], prediction_colors="predictor"))[0]
    assert mcolors.to_rgb(_lines(ax)["pred:0->1"].get_color()) == pytest.approx(viz.light(c0))
    # lighter and darker really differ from each other and from the base colour
    assert np.mean(viz.light(c0)) > np.mean(mcolors.to_rgb(c0)) > np.mean(viz.dark(c0))


def test_palette_is_okabe_ito() -> None:
    assert viz.PALETTE[:3] == ("#0072B2", "#D55E00", "#009E73")
    assert viz.agent_color(len(viz.PALETTE)) != viz.PALETTE[0]  # agent 8 has a colour too
    assert viz.agent_color(20) == viz.PALETTE[0]  # from agent 20 on they repeat


def test_ego_view_shows_only_that_planner() -> None:
    ep = synthetic_episode()
    fig = viz.snapshot(ep, times=[0.4], ego=1)
    ln = _lines(_visible_axes(fig)[0])
    assert "plan:1" in ln and "pred:1->0" in ln
    assert "plan:0" not in ln and "pred:0->1" not in ln
    # agent 1 did not see agent 0 at step 4: agent 0 drawn faded
    ax = _visible_axes(fig)[0]
    body0 = next(p for p in ax.patches if p.get_gid() == "body:0")
    body1 = next(p for p in ax.patches if p.get_gid() == "body:1")
    assert body0.get_facecolor()[3] < body1.get_facecolor()[3]
    assert ln["path:0"].get_alpha() == 0.3 and ln["path:1"].get_alpha() == 1.0
    (arrows,) = [c for c in ax.collections if c.get_gid() == "heading"]
    assert arrows.get_facecolors()[:, 3].tolist() == [0.3, 1.0]  # per agent, in order
    assert "agent 1's planner view" in fig.get_suptitle()
    with pytest.raises(ValueError):
        viz.snapshot(ep, ego=2)


def test_legend_does_not_overlap_the_panels() -> None:
    for times in (None, [0.0, 0.5], [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]):
        fig = viz.snapshot(synthetic_episode(), times=times)
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        leg = fig.legends[0].get_window_extent(r)
        fig_box = fig.bbox
        assert leg.x0 >= fig_box.x0 - 1 and leg.x1 <= fig_box.x1 + 1 and leg.y0 >= -1
        for ax in _visible_axes(fig):
            box = ax.get_tightbbox(r)
            assert not leg.overlaps(box), times
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any("plan" in t for t in labels) and any("prediction" in t for t in labels)


def test_snapshot_saves_png(tmp_path: Path) -> None:
    p = tmp_path / "fig.png"
    viz.snapshot(synthetic_episode(), path=p, dpi=60)
    assert iio.imread(p).ndim == 3
    assert [q.name for q in tmp_path.iterdir()] == ["fig.png"]


def test_animate_gif_and_mp4_frame_counts(tmp_path: Path) -> None:
    ep = synthetic_episode()
    calls = []
    gif, mp4 = tmp_path / "a.gif", tmp_path / "a.mp4"
    viz.animate(ep, [gif, mp4], progress=lambda d, t: calls.append((d, t)), dpi=40)
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] == N_STEPS + 1
    assert not np.array_equal(frames[0], frames[-1])
    n, secs = imageio_ffmpeg.count_frames_and_secs(str(mp4))
    assert n == N_STEPS + 1
    assert secs == pytest.approx((N_STEPS + 1) * ep.scenario.ts, abs=0.11)  # 1/Ts fps
    assert calls[-1] == (N_STEPS + 1, N_STEPS + 1) and len(calls) == N_STEPS + 1
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.gif", "a.mp4"]


def test_animation_frame_matches_snapshot_drawing(tmp_path: Path) -> None:
    """One drawing class: the animation's artists are the snapshot's."""
    ep = synthetic_episode()
    fig = viz.snapshot(ep, times=[0.3])
    snap = set(_lines(_visible_axes(fig)[0]))
    seen: list[set[str]] = []
    orig = viz.Panel.update

    def spy(self, k):
        orig(self, k)
        seen.append(set(self.artists()))

    viz.Panel.update = spy
    try:
        viz.animate(ep, tmp_path / "a.gif", dpi=30)
    finally:
        viz.Panel.update = orig
    lines = {g for g in snap if g.split(":")[0] in ("path", "plan", "pred")}
    assert lines <= seen[-1]


def test_animate_compare_side_by_side(tmp_path: Path) -> None:
    short = synthetic_episode(n_steps=6, seed=1)
    long = synthetic_episode()
    p = tmp_path / "cmp.gif"
    viz.animate_compare([short, long], p, titles=["A", "B"], dpi=40)
    frames = iio.imread(p, index=None)
    assert frames.shape[0] == N_STEPS + 1
    single = iio.imread(viz.animate(long, tmp_path / "one.gif", dpi=40)[0], index=None)
    assert frames.shape[2] > single.shape[2]  # two panels side by side are wider
    with pytest.raises(ValueError):
        viz.animate_compare([short, long], p, titles=["only one"])


def test_animate_rejects_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        viz.animate(synthetic_episode(), tmp_path / "a.avi")
    assert list(tmp_path.iterdir()) == []


def test_sweep_figure_overlays_runs() -> None:
    eps = [synthetic_episode(seed=s) for s in range(3)]
    fig = viz.sweep_figure(eps, [10, 40, 160], "D", 0)
    gids = {ln.get_gid() for ln in fig.axes[0].get_lines() if ln.get_gid()}
    assert {f"sweep:{v}:{i}" for v in (10, 40, 160) for i in (0, 1)} <= gids
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert sum(t.startswith("D = ") for t in labels) == 3
    assert not any(t.startswith("D = 10 m") for t in labels)  # a weight has no unit
    fig = viz.sweep_figure(eps, [0.8, 1.6, 2.4], "s", 0)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert sum(t.startswith("s = 1.6 m: ") for t in labels) == 1  # the safety distance's is m


def test_a_recording_in_progress_shows_its_latest_plans_and_no_outcome() -> None:
    """An environment renders the latest state of a run still going: the plans made one step
    before are drawn there, and the title names no outcome (it is not the end)."""
    ep = synthetic_episode()
    ep.info["in_progress"] = True
    end = _visible_axes(viz.snapshot(ep, times=[1.2]))[0]
    le = _lines(end)
    assert end.get_title() == "t = 1.2 s"
    for i in (0, 1):
        assert np.array_equal(le[f"plan:{i}"].get_xdata(), ep.plans[N_STEPS - 1, i, :, 0])
    assert np.array_equal(
        le["pred:0->1"].get_xdata(), ep.predictions[N_STEPS - 1, 0, 1, :, 0], equal_nan=True
    )
    # earlier states keep their own plans
    mid = _lines(_visible_axes(viz.snapshot(ep, times=[0.2]))[0])
    assert np.array_equal(mid["plan:0"].get_xdata(), ep.plans[2, 0, :, 0])


def test_titles_carry_the_decimals_of_the_step_and_crowds_get_distinct_colours() -> None:
    assert viz.time_text(5, 0.05) == "0.25" and viz.time_text(3, 0.1) == "0.3"
    assert viz.time_text(0, 0.1) == "0.0" and viz.time_text(7, 0.025) == "0.175"
    ep = synthetic_episode()
    ep = dataclasses.replace(ep, scenario=dataclasses.replace(ep.scenario, ts=0.05))
    titles = [ax.get_title() for ax in _visible_axes(viz.snapshot(ep, times=[0.2, 0.25, 0.3]))]
    assert titles == ["t = 0.20 s", "t = 0.25 s", "t = 0.30 s"]
    colours = [mcolors.to_hex(viz.agent_color(i)) for i in range(20)]
    assert len(set(colours)) == 20 and colours[:8] == [c.lower() for c in viz.PALETTE]


def test_long_names_are_shortened_in_the_middle_for_frame_titles() -> None:
    name = "a_very_long_scenario_name_" + "x" * 40 + "_end"
    short = viz.short_name(name)
    assert len(short) == 40 and short.startswith("a_very_long_scenario") and short.endswith("_end")
    assert "\u2026" in short and viz.short_name("narrow_way") == "narrow_way"


def test_a_prediction_along_the_predicted_agents_own_plan_stays_visible() -> None:
    """In an imagined game agent 0's prediction of agent 1 nearly equals agent 1's own plan:
    both lines must show (their dots alternate) instead of one hiding the other. Counted in
    rendered pixels, where the two coincide exactly: the pixels that change when either
    line is left out."""
    ep = synthetic_episode()
    preds = ep.predictions.copy()
    preds[:, 0, 1] = ep.plans[:, 1]
    ep = dataclasses.replace(ep, predictions=preds)
    fig = viz.snapshot(ep, times=[0.2], panel_width=6, dpi=150)
    ax = _visible_axes(fig)[0]
    lines = _lines(ax)

    def render():
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float) / 255

    def shown(gid: str) -> int:
        lines[gid].set_visible(False)
        without = render()
        lines[gid].set_visible(True)
        return int((np.abs(render() - without).max(axis=2) > 0.15).sum())

    plan_px, pred_px = shown("plan:1"), shown("pred:0->1")
    assert plan_px > 100 and pred_px > 0.3 * plan_px, (plan_px, pred_px)
    # the axes are in metres
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")


def test_plot_draws_a_recorded_run_again(tmp_path, monkeypatch, capsys) -> None:
    """``ipgsim plot DIR``: panels at chosen times, an agent's planner view and predictor
    colours, or an animation, from a run folder; bad input is one line, exit 2, and leaves
    nothing behind."""
    from matplotlib import image as mimage

    from ipgsim.storage import run_folder
    from support import run_cli as _main

    run = tmp_path / "run"
    ep = synthetic_episode()
    run_folder.write_run(ep, run, method="ipg")
    code, out, _ = _main(monkeypatch, capsys, "plot", str(run))
    assert code == 0 and out.strip() == f"figure written to {run / 'plot.png'}"
    default = mimage.imread(run / "plot.png")
    code, _, err = _main(monkeypatch, capsys, "plot", str(run))  # it exists now
    assert (
        code == 2
        and err
        == f"error: the default output {run / 'plot.png'} exists; pass --force to overwrite it\n"
    )
    fig = tmp_path / "new" / "ego.png"
    args = ["--times", "0.2,0.8", "--agent", "1", "--prediction-colors", "predictor"]
    code, _, err = _main(monkeypatch, capsys, "plot", str(run), "--out", str(fig), *args)
    assert code == 0, err
    img = mimage.imread(fig)
    # the same figure as the library draws with these settings
    viz.snapshot(ep, [0.2, 0.8], 1, tmp_path / "lib.png", prediction_colors="predictor")
    assert np.array_equal(img, mimage.imread(tmp_path / "lib.png"))
    assert img.shape != default.shape  # two panels, not four
    gif = tmp_path / "a.gif"
    code, _, err = _main(monkeypatch, capsys, "plot", str(run), "--out", str(gif), "--agent", "0")
    assert code == 0, err
    assert iio.improps(gif).shape[0] == N_STEPS + 1
    assert min(iio.improps(gif).shape[1:3]) == viz.DEFAULT_SIZE
    big = tmp_path / "big.gif"
    code, _, err = _main(monkeypatch, capsys, "plot", str(run), "--out", str(big), "--size", "1440")
    assert code == 0, err
    assert min(iio.improps(big).shape[1:3]) == 1440  # the short side
    before = sorted(p.name for p in tmp_path.iterdir())
    for extra, line in (
        (["--times", "0.2,9"], "error: --times: 9 s is after the run's end (1.2 s)"),
        (["--times", "x"], "error: --times must be comma-separated numbers, not 'x'"),
        (["--times", "-1"], "error: --times must be finite and non-negative, not '-1'"),
        (["--agent", "2"], "error: --agent must be an agent index in 0..1, not 2"),
        (["--dpi", "0"], "error: --dpi must be between 10 and 1200, not 0"),
        (["--size", "900"], "error: --size sizes an animation (.gif, .mp4); panels take --dpi"),
        (["--out", str(tmp_path / "b.gif"), "--size", "9"], "error: --size must be between 64"),
        (["--out", str(tmp_path / "b.gif"), "--size", "720", "--dpi", "80"], "error: --size and"),
        (["--view", "all"], "error: --view must be one of agents, world, not 'all'"),
        (["--prediction-colors", "mine"], "error: --prediction-colors must be predicted or"),
        (["--out", str(tmp_path / "b.jpg")], "error: --out"),
        (["--out", str(tmp_path / "b.gif"), "--times", "1"], "error: --times chooses panels"),
        (["--out", str(tmp_path / "sub" / "c.png"), "--force", "--agent", "-1"], "error: --agent"),
    ):
        code, _, err = _main(monkeypatch, capsys, "plot", str(run), *extra)
        assert code == 2 and err.startswith(line) and err.count("\n") == 1, (extra, err)
    (run / "plans.npz").unlink()
    code, _, err = _main(monkeypatch, capsys, "plot", str(run), "--out", str(tmp_path / "d.png"))
    assert (
        code == 2
        and err == f"error: {run}: no plans.npz (not a run folder written by ipgsim run?)\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_policys_agent_is_titled_by_what_it_saw_not_by_a_planner():
    """A policy's agent (``external``) has no planner: its view's title says so."""
    from types import SimpleNamespace

    from ipgsim.viz import _view_of

    ep = SimpleNamespace(planner_of=lambda i: "external" if i == 1 else "ipg")
    assert _view_of(ep, 0) == "agent 0's planner view"
    assert _view_of(ep, 1) == "agent 1's view (your policy: what it saw)"


def test_animation_and_frame_sizes(tmp_path: Path) -> None:
    """An animation's frames and :func:`viz.frame` have the short side ``size`` (default
    :data:`viz.DEFAULT_SIZE`, at least 720 px)."""
    ep = synthetic_episode()
    assert viz.DEFAULT_SIZE >= 720
    (gif,) = viz.animate(ep, tmp_path / "a.gif")
    assert min(iio.imread(gif, index=0).shape[:2]) == viz.DEFAULT_SIZE
    (gif,) = viz.animate(ep, tmp_path / "b.gif", size=400)
    assert min(iio.imread(gif, index=0).shape[:2]) == 400
    assert min(viz.frame(ep).shape[:2]) == viz.DEFAULT_SIZE
    img = viz.frame(ep, 3, size=500)
    assert min(img.shape[:2]) == 500 and img.shape[2] == 3 and img.dtype == np.uint8
    with pytest.raises(ValueError, match="size"):
        viz.frame(ep, size=10)
    with pytest.raises(ValueError, match="not both"):
        viz.animate(ep, tmp_path / "c.gif", size=400, dpi=80)


def test_agent_numbers_on_the_bodies_and_a_compact_legend() -> None:
    ep = synthetic_episode()
    fig = viz.snapshot(ep, times=[0.4])
    ax = _visible_axes(fig)[0]
    numbers = {t.get_gid(): t for t in ax.texts if (t.get_gid() or "").startswith("number:")}
    assert sorted(numbers) == ["number:0", "number:1"]
    x = np.asarray(ep.states)[round(0.4 / ep.scenario.ts)]
    for i in range(2):
        assert numbers[f"number:{i}"].get_text() == str(i)
        assert np.allclose(numbers[f"number:{i}"].get_position(), x[i, :2])  # on the body
    labels = [h.get_label() for h in viz.compact_handles(ep)]
    assert len(labels) <= 9 and max(len(s) for s in labels) <= 30


def test_the_zoomed_view_holds_every_path_and_goal_within_the_boundary() -> None:
    ep = synthetic_episode()
    b = ep.scenario.world.boundary
    x0, x1, y0, y1 = viz.view_limits(ep)
    xy = np.concatenate([np.asarray(ep.states)[..., :2].reshape(-1, 2), ep.scenario.goals[:, :2]])
    assert (xy[:, 0] >= x0).all() and (xy[:, 0] <= x1).all()
    assert (xy[:, 1] >= y0).all() and (xy[:, 1] <= y1).all()
    assert b[0] <= x0 < x1 <= b[2] and b[1] <= y0 < y1 <= b[3]
    assert viz.view_limits(ep, "world") == (b[0] - 0.25, b[2] + 0.25, b[1] - 0.25, b[3] + 0.25)
    # a panel shows the view
    fig = viz.snapshot(ep, times=[0.0])
    ax = _visible_axes(fig)[0]
    assert ax.get_xlim() == pytest.approx((x0, x1)) and ax.get_ylim() == pytest.approx((y0, y1))


def test_paths_coloured_by_speed(tmp_path: Path) -> None:
    ep = synthetic_episode()
    fig = viz.snapshot(ep, times=[0.8], speed_colors=True)
    ax = _visible_axes(fig)[0]
    (path,) = [c for c in ax.collections if c.get_gid() == "path:0"]
    k = round(0.8 / ep.scenario.ts)
    assert np.allclose(path.get_array(), np.abs(np.asarray(ep.states)[1 : k + 1, 0, 3]))
    (gif,) = viz.animate(ep, tmp_path / "s.gif", size=300, speed_colors=True)
    assert min(iio.imread(gif, index=0).shape[:2]) == 300
