"""Figures and animations: what they draw, not only that they run."""
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib import pyplot as plt  # noqa: E402

from rabbit_hzd.gait import load_gait  # noqa: E402
from rabbit_hzd.plotting import Trace, plot_tracking  # noqa: E402
from rabbit_hzd.walking import WalkConfig, walk  # noqa: E402
from rabbit_lab.plots import AnimatedRun, animate, plot_eigenvalues, plot_phase_portraits, save_animation  # noqa: E402


@pytest.fixture(scope="module")
def runs():
    g = load_gait("nominal")
    nominal = walk(g, WalkConfig(steps=12))
    oracle = walk(g, WalkConfig(steps=12, scale=1.5, controller="oracle"))
    falls = walk(load_gait("rl_trajectory1"), WalkConfig(steps=5, scale=3.0))
    return nominal, oracle, falls


def test_torques_show_the_first_steps_only_and_falls_are_marked(runs):
    nominal, oracle, falls = runs
    assert falls.result.fell and nominal.steps_completed == 12
    fig = plot_tracking({"nominal": nominal, "falls": falls}, steps_shown=4)
    axes = fig.axes
    # short view and torques end at the 4th impact of the longest run, not at the end of 12 steps
    t4 = nominal.result.impact_times[3]
    assert axes[0].get_xlim()[1] == pytest.approx(t4)
    assert axes[1].get_xlim()[1] > nominal.result.impact_times[10]  # the long view: whole run
    # a cross where the falling run stopped, on the ||y|| axes
    crosses = [ln for ln in axes[0].lines if ln.get_marker() == "X"]
    assert len(crosses) == 1 and crosses[0].get_xdata()[0] == pytest.approx(falls.result.t[-1])
    # step boundaries drawn within the short window: 4 impacts of the nominal run
    vlines = [ln for ln in axes[0].lines if ln.get_linestyle() == ":" and
              np.allclose(ln.get_xdata()[0], ln.get_xdata()[-1])]
    assert len(vlines) == 4
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("fell: " + falls.result.stop_reason in s for s in labels)
    assert "impact (step boundary)" in labels and "fall" in labels
    plt.close(fig)
    with pytest.raises(ValueError, match="steps_shown"):
        plot_tracking({"nominal": nominal}, steps_shown=0)


def test_coinciding_traces_are_labelled_and_drawn_distinguishably(runs):
    nominal, oracle, _ = runs
    # the oracle at scale 1.5 is the exactly linearized loop: its ||y|| is the nominal one's
    fig = plot_tracking([Trace.from_report(nominal, "nominal model"),
                         Trace.from_report(oracle, "oracle x1.5")], steps_shown=3)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("coincides with 'nominal model'" in s for s in labels)
    ys = [ln for ln in fig.axes[0].lines if ln.get_label().startswith("oracle")]
    assert ys and ys[0].get_linestyle() == "--"
    plt.close(fig)


def test_eigenvalue_and_phase_plots():
    ev = {"a": np.array([0.5 + 0.2j, 0.5 - 0.2j, 0.01]), "b": np.array([1.2])}
    fig = plot_eigenvalues(ev)
    ax = fig.axes[0]
    circle = ax.lines[0]
    assert np.allclose(np.hypot(circle.get_xdata(), circle.get_ydata()), 1.0)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "a (max |λ| 0.539)" in labels and "b (max |λ| 1.200)" in labels
    plt.close(fig)
    g = load_gait("nominal")
    fig = plot_phase_portraits({"nominal": g.nodes_x})
    th = fig.axes[0].lines[0].get_xdata()
    q = g.nodes_x[:, :7]
    assert np.allclose(th, q[:, 6] + q[:, 2] + 0.5 * q[:, 4])
    plt.close(fig)


def test_animation_is_real_time_follows_the_hip_and_writes_a_gif(runs, tmp_path):
    nominal, _, falls = runs
    anim = animate({"walks": nominal, "falls": falls}, t_max=1.0, fps=10)
    assert anim.n_frames == 11  # 1 s at 10 fps, real time, both ends
    fig = anim._fig
    anim._func(10)  # the frame at t = 1 s
    r = nominal.result
    k = np.searchsorted(r.t, 1.0, side="right") - 1
    hip_x = r.x[k, 0]
    lo, hi = fig.axes[0].get_xlim()
    assert (lo + hi) / 2 == pytest.approx(0.0)  # the window is centred on the hip: the torso starts at x = 0
    assert fig.axes[0].lines[2].get_xdata()[0] == pytest.approx(0.0)
    ground = fig.axes[0].lines[1].get_xdata()  # the ground's ticks move back by the hip's x
    assert np.nanmin(np.abs((ground[::3] + hip_x) / 0.25 - np.round((ground[::3] + hip_x) / 0.25))) < 1e-9
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any(f"x_hip = {hip_x:5.2f} m" in s for s in texts)
    assert any("fell: " + falls.result.stop_reason in s for s in texts)
    assert any(f"step {r.phase[k] + 1}" in s for s in texts)
    plt.close(fig)
    slow = animate(nominal, t_max=1.0, fps=10, speed=0.5)
    assert slow.n_frames == 21
    plt.close(slow._fig)
    for a in (anim, slow):  # inspected, never rendered on purpose (matplotlib warns when such an object is freed)
        a._draw_was_started = True
    gif = tmp_path / "w.gif"
    animate(AnimatedRun.of(nominal, "nominal"), t_max=0.3, fps=10, path=gif)
    from PIL import Image
    with Image.open(gif) as im:
        assert im.n_frames == 4
    with pytest.raises(ValueError, match="speed"):
        animate(nominal, speed=0)
    with pytest.raises(ValueError, match="non-finite"):
        bad = {"t": np.r_[0.0, 0.1], "x": np.full((2, 14), np.nan), "phase": np.r_[0, 0]}
        animate(bad)
    with pytest.raises(ValueError, match=".gif or .mp4"):
        save_animation(slow, tmp_path / "w.avi")
