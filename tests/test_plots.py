"""Figures a reader can read (issue 11, item 8): what each figure draws, checked on its artists.

Each figure function is called as ``jaxhybrid.paper.experiment._figures`` calls it (positional
arguments unchanged); ``plots._save`` is wrapped to look at the figure before it is written.
"""

from __future__ import annotations

import imageio.v3 as iio3
import matplotlib.colors as mcolors
import numpy as np
import pytest

from jaxhybrid.paper import plots


@pytest.fixture
def captured(monkeypatch):
    figs = []
    save = plots._save

    def spy(fig, path):
        figs.append(fig)
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    return figs


def _png(path):
    img = iio3.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    return img


def test_trajectories_figure_labels_joints(tmp_path, captured):
    rng = np.random.default_rng(0)
    n, d = 30, 10
    t = np.linspace(0, 7, n)
    demos_x, demos_q = rng.normal(size=(3, n, 3)), rng.normal(size=(3, n, d))
    x, q = rng.normal(size=(n, 3)), rng.normal(size=(n, d))
    names = [f"J{i}name" for i in range(d)]
    path = plots.trajectories_figure(tmp_path / "f4.png", t, demos_x, demos_q, x, q, x + 1, q + 1, x - 1, q - 1,
                                     evolution_q=np.stack([q, q]), evolution_x=np.stack([x, x]),
                                     joint_idx=(2, 4, 6), joint_names=names, title="t")
    _png(path)
    fig = captured[0]
    axes = np.array(fig.axes).reshape(2, 3)
    assert [a.get_title() for a in axes[1]] == ["joint J2name", "joint J4name", "joint J6name"]
    assert [a.get_title() for a in axes[0]] == ["hand x", "hand y", "hand z"]
    for a in axes.ravel():
        assert a.title.get_fontsize() >= 11 and a.yaxis.label.get_fontsize() >= 10
    np.testing.assert_allclose(axes[1, 1].lines[-1].get_ydata(), q[:, 4])  # the hybrid, joint 4
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"demonstrations", "teacher (ground truth)", "baseline theta = 0", "hybrid (final)"} <= set(labels)


def _panel(phase, rng, with_time=False):
    data = np.stack([np.repeat(phase, 2), rng.normal(size=2 * phase.size)], -1)
    p = {"data": data, "means": np.array([[0.8, 0.0], [0.3, 1.0]]),
         "covs": np.array([[[0.01, 0.0], [0.0, 0.2]], [[0.02, 0.005], [0.005, 0.1]]]),
         "phase": phase, "gmr_mean": np.sin(3 * phase), "gmr_std": 0.1 + 0.0 * phase, "label": "f_z"}
    if with_time:
        p["time"] = np.linspace(0, 7, phase.size)
    return p


def test_gmm_figure_distinguishes_gmm_and_gmr_and_runs_with_time(tmp_path, captured):
    rng = np.random.default_rng(1)
    falling = np.exp(-4 * np.linspace(0, 1, 40))  # DMP phase: 1 -> e^-4 as time runs
    path = plots.gmm_figure(tmp_path / "f5.png", [_panel(falling, rng, True), _panel(falling[::-1], rng)], title="g")
    _png(path)
    ax0, ax1 = [a for a in captured[0].axes if a.get_ylabel() == "f_z"]
    assert ax0.xaxis_inverted() and not ax1.xaxis_inverted()  # time runs left to right in both
    assert "reversed" in ax0.get_xlabel() and ax1.get_xlabel() == "phase s"
    lo, hi = ax0.get_xlim()
    assert lo == pytest.approx(1.0) and hi <= falling.min() + 1e-12
    top = [a for a in captured[0].axes if a.get_xlabel() == "time t [s]"]  # the time axis on top
    assert len(top) == 1 and top[0].get_xlim() == ax0.get_xlim()
    labels = [float(tk.get_text()) for tk in top[0].get_xticklabels()]
    assert labels == list(np.arange(0.0, 8.0)[:len(labels)]) and len(labels) == 8  # 0 .. 7 s
    np.testing.assert_allclose(top[0].get_xticks(), np.interp(labels, np.linspace(0, 7, 40), falling))
    assert np.all(np.diff(top[0].get_xticks()) < 0)  # later times at smaller phase: further right
    ellipses = [p for p in ax0.patches if type(p).__name__ == "Ellipse"]
    assert len(ellipses) == 4  # a fill and an outline per component
    edges = {mcolors.to_hex(e.get_edgecolor()[:3]) for e in ellipses if e.get_fill() is False}
    band = ax0.collections[0]
    band_rgb = mcolors.to_hex(band.get_facecolor()[0][:3])
    mean_rgb = mcolors.to_hex(ax0.lines[-1].get_color())
    assert edges == {plots.GMM_COLOUR} and len({plots.GMM_COLOUR, band_rgb, mean_rgb}) == 3
    np.testing.assert_allclose(ax0.lines[-1].get_ydata(), np.sin(3 * falling))
    texts = [t.get_text() for t in ax0.get_legend().get_texts()]
    assert any("GMM" in s for s in texts) and "GMR mean" in texts and any("std" in s and "GMR" in s for s in texts)


def test_comparison_figure_counts_evaluations_and_labels_log_axes(tmp_path, captured):
    rng = np.random.default_rng(2)
    u, h, pop = 20, 8, 6
    search = rng.uniform(1, 2, (3, u)) * np.linspace(10, 1, u)
    comp = {"policy search (eq. 15)": (np.arange(1, u + 1) * (h + 1), search),
            "gradient (Adam)": (np.arange(1, u + 1), np.linspace(9, 2, u)[None]),
            "CMA-ES (evosax)": (np.arange(1, u + 1) * (pop + 1), np.linspace(9, 3, u)[None])}
    _png(plots.comparison_figure(tmp_path / "cmp.png", comp, title="goal 0"))
    ax = captured[0].axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "evaluations" in ax.get_xlabel() and "log" in ax.get_xlabel() and "log" in ax.get_ylabel()
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(s.startswith("gradient") and "1 forward + 1 backward" in s for s in texts)
    assert any(s.startswith("CMA-ES") and "population + 1" in s for s in texts)
    assert any(s.startswith("policy search") and "H + 1" in s for s in texts)
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), np.arange(1, u + 1) * (h + 1))
    np.testing.assert_allclose(ax.lines[0].get_ydata(), search.mean(0))
    # the caller's own counting notes replace the defaults
    plots.comparison_figure(tmp_path / "cmp2.png", {"a": comp["gradient (Adam)"]}, notes={"a": "2 per step"})
    assert captured[1].axes[0].get_legend().get_texts()[0].get_text() == "a: 2 per step"


def test_hand_path_3d_figure(tmp_path, captured):
    t = np.linspace(0, 1, 25)[:, None]
    paths = {"hybrid": np.hstack([t, 0 * t, t ** 2]), "theta0": np.hstack([t, 0.1 * t, t])}
    demos = np.stack([paths["theta0"] + 0.01, paths["theta0"] - 0.01])
    goal = np.array([1.0, 0.05, 1.0])
    _png(plots.hand_path_3d_figure(tmp_path / "h.png", paths, goal=goal, demos_x=demos, title="x"))
    ax = captured[0].axes[0]
    assert ax.name == "3d"
    lines = {ln.get_label(): ln for ln in ax.lines}
    assert {"hybrid", "theta0", "demonstrations"} <= set(lines)
    xs, ys, zs = lines["hybrid"].get_data_3d()
    np.testing.assert_allclose(np.stack([xs, ys, zs], -1), paths["hybrid"])
    assert any(c.get_label() == "goal" for c in ax.collections)
    assert [ax.xaxis.label.get_text(), ax.yaxis.label.get_text(), ax.zaxis.label.get_text()] == ["x [m]", "y [m]", "z [m]"]


def test_cost_figure_unchanged_signature(tmp_path):
    path = plots.cost_figure(tmp_path / "c.png", {"goal 0": np.linspace(3, 1, 12)[None].repeat(2, 0)}, title="c")
    _png(path)
    assert not list(tmp_path.glob(".*tmp"))  # written atomically, no temporary left
