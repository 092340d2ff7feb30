"""Figures of the paper's experiments (analogues of Fig. 4, 5, 6) and the optimiser comparison.

Plain matplotlib (Agg); every function takes arrays and a path and writes one PNG (atomically).

Readability choices: joint panels are titled with the joint's name; in Fig. 5
the GMM components are outlined orange ellipses (2 std) with their centres marked, the GMR band
a blue fill, and the phase axis is drawn so that time runs left to right (the DMP phase s falls
from 1 as time runs, so its axis is inverted; a time axis is added on top when the panel gives
the time); the optimiser comparison counts evaluations of J per method and says how a gradient
step is counted.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Ellipse, Patch  # noqa: E402

from jaxhybrid._files import atomic_write  # noqa: E402

#: motion colours shared with the video (jaxhybrid.app.render.PALETTE order): blue, red, green, ...
MOTION_COLOURS = ("#1f66d9", "#d92e29", "#269e33", "#f28c0d", "#8c4dbf", "#8c5933")


def _save(fig, path):
    path = Path(path)
    try:
        with atomic_write(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def trajectories_figure(path, time, demos_x, demos_q, hybrid_x, hybrid_q, base_x, base_q, truth_x, truth_q,
                        evolution_q=None, evolution_x=None, joint_idx=(2, 4, 6), joint_names=None, title="",
                        *, fontsize=11):
    """Fig. 4 analogue: three Cartesian components (top) and three joints (bottom).

    Demos in grey, the teacher's trajectory for the new goal dashed black, the baseline (theta = 0)
    in red, the hybrid result in blue and its learning evolution light to dark blue. Each panel is
    titled with what it shows (``hand x`` ... , ``joint <name>``) at ``fontsize``; one legend below
    the panels.
    """
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    rows = [(demos_x, hybrid_x, base_x, truth_x, evolution_x, range(3), [f"hand {c}" for c in "xyz"], "position [m]"),
            (demos_q, hybrid_q, base_q, truth_q, evolution_q, joint_idx,
             [f"joint {joint_names[j]}" if joint_names else f"joint q{j}" for j in joint_idx], "angle [rad]")]
    for r, (demo, hyb, base, truth, evo, dims, labels, unit) in enumerate(rows):
        for c, (d, lab) in enumerate(zip(dims, labels)):
            ax = axes[r, c]
            for m in range(demo.shape[0]):
                ax.plot(time, demo[m, :, d], color="0.7", lw=1, label="demonstrations" if m == 0 else None)
            if evo is not None:
                cols = plt.cm.Blues(np.linspace(0.25, 0.8, len(evo)))
                for k, e in enumerate(evo):
                    ax.plot(time, e[:, d], color=cols[k], lw=0.8, label="hybrid, during learning" if k == 0 else None)
            ax.plot(time, truth[:, d], "k--", lw=1.5, label="teacher (ground truth)")
            ax.plot(time, base[:, d], color="tab:red", lw=1.5, label="baseline theta = 0")
            ax.plot(time, hyb[:, d], color="navy", lw=2, label="hybrid (final)")
            ax.set_title(lab, fontsize=fontsize + 1, fontweight="bold")
            ax.set_ylabel(unit, fontsize=fontsize)
            ax.tick_params(labelsize=fontsize - 1)
            ax.grid(alpha=0.3)
            if r == 1:
                ax.set_xlabel("time t [s]", fontsize=fontsize)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=fontsize - 1, frameon=False,
               bbox_to_anchor=(0.5, -0.01))
    fig.suptitle(title, fontsize=fontsize + 2)
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    return _save(fig, path)


def _ellipse(ax, mean, cov, color, num_std=2.0):
    vals, vecs = np.linalg.eigh(cov)
    vals = np.maximum(vals, 1e-12)
    angle = np.degrees(np.arctan2(vecs[1, -1], vecs[0, -1]))
    ax.add_patch(Ellipse(mean, 2 * num_std * np.sqrt(vals[-1]), 2 * num_std * np.sqrt(vals[0]), angle=angle,
                         facecolor=color, alpha=0.18, edgecolor="none", zorder=2))
    ax.add_patch(Ellipse(mean, 2 * num_std * np.sqrt(vals[-1]), 2 * num_std * np.sqrt(vals[0]), angle=angle,
                         fill=False, edgecolor=color, lw=1.8, zorder=4))
    ax.plot(*mean, marker="x", color=color, ms=7, mew=2, zorder=5)


GMM_COLOUR, GMR_COLOUR, BAND_COLOUR = "#e66100", "#1a3a8f", "#5fa8e8"


def gmm_figure(path, panels, title="", *, fontsize=11):
    """Fig. 5 analogue. ``panels``: list of dicts with keys ``data`` (S, 2) samples (s, f_d),
    ``means`` (K, 2), ``covs`` (K, 2, 2) of the GMM marginal on (s, f_d), ``phase`` (N,),
    ``gmr_mean`` (N,), ``gmr_std`` (N,), ``label``; optional ``time`` (N,) [s], the time of each
    phase value.

    GMM: orange outlined ellipses (2 std) with their centres marked x; GMR: a dark blue mean over a
    light blue +-2 std band; data: grey dots. The phase s of a DMP falls from 1 as time runs, so a
    decreasing ``phase`` gets an inverted s axis (time runs left to right); with ``time`` a time
    axis is drawn on top.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.6))
    axes = np.atleast_1d(axes)
    for ax, p in zip(axes, panels):
        phase = np.asarray(p["phase"])
        ax.plot(p["data"][:, 0], p["data"][:, 1], ".", ms=2, color="0.55", zorder=1)
        for k in range(p["means"].shape[0]):
            _ellipse(ax, p["means"][k], p["covs"][k], GMM_COLOUR)
        ax.fill_between(phase, p["gmr_mean"] - 2 * p["gmr_std"], p["gmr_mean"] + 2 * p["gmr_std"],
                        color=BAND_COLOUR, alpha=0.45, lw=0, zorder=3)
        ax.plot(phase, p["gmr_mean"], color=GMR_COLOUR, lw=2.2, zorder=6)
        decreasing = phase.size > 1 and phase[0] > phase[-1]
        if decreasing:
            ax.set_xlim(max(1.0, phase.max()), min(phase.min(), 0.0) if phase.min() < 0.05 else phase.min())
            ax.set_xlabel("phase s (axis reversed: s falls from 1 as time runs left to right)", fontsize=fontsize)
        else:
            ax.set_xlabel("phase s", fontsize=fontsize)
        if "time" in p and decreasing:
            t = np.asarray(p["time"], float)
            top = ax.twiny()  # ticks at the phase of whole seconds (or tenths for short motions)
            top.set_xlim(ax.get_xlim())
            step = 1.0 if t[-1] - t[0] >= 3 else 0.1
            ticks = np.arange(np.ceil(t[0] / step), np.floor(t[-1] / step) + 1) * step
            top.set_xticks(np.interp(ticks, t, phase), [f"{v:g}" for v in ticks])
            top.set_xlabel("time t [s]", fontsize=fontsize)
            top.tick_params(labelsize=fontsize - 2)
        ax.set_ylabel(p["label"], fontsize=fontsize)
        ax.tick_params(labelsize=fontsize - 1)
        ax.grid(alpha=0.3)
        handles = [Line2D([], [], ls="", marker=".", color="0.55", label="{s, f} of the demos"),
                   Patch(facecolor=GMM_COLOUR, alpha=0.35, edgecolor=GMM_COLOUR, label="GMM components (2 std)"),
                   Line2D([], [], color=GMR_COLOUR, lw=2.2, label="GMR mean"),
                   Patch(facecolor=BAND_COLOUR, alpha=0.45, label="GMR +-2 std")]
        ax.legend(handles=handles, fontsize=fontsize - 2, loc="best", framealpha=0.85)
    fig.suptitle(title, fontsize=fontsize + 2)
    fig.tight_layout()
    return _save(fig, path)


def cost_figure(path, curves, title="", ylabel="cost J"):
    """Fig. 6 analogue. ``curves``: dict label -> (R, U) costs of R runs; mean +- std against update."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, c in curves.items():
        c = np.asarray(c)
        mean, std = c.mean(0), c.std(0)
        u = np.arange(c.shape[1])
        ax.plot(u, mean, label=label)
        ax.fill_between(u, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("update")
    ax.set_ylabel(ylabel)
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


#: how each method of the experiment's comparison is counted (matched by a word of the label)
EVALUATION_NOTES = {
    "gradient": "1 per Adam step = 1 forward + 1 backward pass of J",
    "adam": "1 per Adam step = 1 forward + 1 backward pass of J",
    "cma": "population + 1 (the mean) rollouts per generation",
    "search": "H + 1 (the mean) rollouts per update",
}


def _note(label, notes):
    if notes is not None:
        return notes.get(label)
    low = label.lower()
    return next((v for k, v in EVALUATION_NOTES.items() if k in low), None)


def comparison_figure(path, curves, title="", *, notes=None, fontsize=11):
    """Cost against number of cost evaluations, both axes logarithmic.

    ``curves``: label -> (evaluations (U,), costs (R, U)): ``evaluations[u]`` is the number of
    evaluations of J spent by the time ``costs[:, u]`` is known (one rollout of J = 1). The
    legend says how each method is counted: ``notes`` (label -> text); by default the
    :data:`EVALUATION_NOTES` entry whose key occurs in the label (e.g. a gradient step counts 1:
    one forward and one backward pass through the IK pass). Lines: mean over runs; band: min-max.
    """
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for i, (label, (evals, c)) in enumerate(curves.items()):
        c = np.atleast_2d(np.asarray(c))
        evals = np.asarray(evals)
        note = _note(label, notes)
        colour = MOTION_COLOURS[i % len(MOTION_COLOURS)]
        ax.plot(evals, c.mean(0), color=colour, lw=1.8, label=f"{label}: {note}" if note else label)
        if c.shape[0] > 1:
            ax.fill_between(evals, c.min(0), c.max(0), color=colour, alpha=0.15)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("evaluations of the cost J (log scale; counting per method in the legend)", fontsize=fontsize)
    ax.set_ylabel("cost J of the current mean (log scale)", fontsize=fontsize)
    ax.tick_params(labelsize=fontsize - 1)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=fontsize - 2)
    ax.set_title(title, fontsize=fontsize + 1)
    return _save(fig, path)


def hand_path_3d_figure(path, paths, goal=None, demos_x=None, title="", *, colours=None, fontsize=11):
    """3-D figure of hand paths: each motion's path, the demonstrations and the goal.

    Args:
        path: output PNG.
        paths: label -> (N, 3) hand path [m] (e.g. hybrid, theta0, teacher); a circle marks the
            start, a square the end; each path is drawn thinner than the one before, so a path
            that another retraces (same IK path, other null-space motion) stays visible.
        goal: (3,) Cartesian goal [m] (a gold star), or None.
        demos_x: optional (M, N, 3) demonstrated hand paths (thin grey).
        colours: optional list of colours, one per path (default: the video's colours).
    """
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    pts = []
    if demos_x is not None:
        for m, d in enumerate(np.asarray(demos_x)):
            ax.plot(d[:, 0], d[:, 1], d[:, 2], color="0.6", lw=1, label="demonstrations" if m == 0 else None)
            pts.append(d)
    for i, (label, p) in enumerate(paths.items()):
        p = np.asarray(p)
        colour = colours[i] if colours is not None else MOTION_COLOURS[i % len(MOTION_COLOURS)]
        lw = max(3.6 - 0.9 * i, 1.2)  # earlier paths wider: a path another one retraces stays visible
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=lw, label=label)
        ax.scatter(*p[0], color=colour, marker="o", s=25)
        ax.scatter(*p[-1], color=colour, marker="s", s=25)
        pts.append(p)
    if goal is not None:
        g = np.asarray(goal)
        ax.scatter(*g, color="#ffcc00", edgecolor="k", marker="*", s=220, label="goal", zorder=10)
        pts.append(g[None])
    allp = np.concatenate(pts)
    span = np.maximum(allp.max(0) - allp.min(0), 1e-3)
    ax.set_box_aspect(span)  # metres look like metres on every axis
    for setter, lab in ((ax.set_xlabel, "x [m]"), (ax.set_ylabel, "y [m]"), (ax.set_zlabel, "z [m]")):
        setter(lab, fontsize=fontsize)
    ax.tick_params(labelsize=fontsize - 3)
    ax.legend(fontsize=fontsize - 2, loc="upper left")
    ax.set_title(title + ("\n" if title else "") + "o start, square end", fontsize=fontsize)
    return _save(fig, path)


def random_goals_figure(path, scores, *, pairs=(), baselines=(), title="", ylabel="joint RMS to the teacher [deg]",
                        fontsize=11):
    """Every method's per-goal score (box + jittered dots), then one paired panel per ``(x, y)``.

    Args:
        path: output PNG.
        scores: method -> (G,) per-goal score (lower is better), in the order drawn.
        pairs: ``(x_method, y_method)`` pairs: one scatter each, a dot per goal, the diagonal
            dashed; the title gives the fraction of goals where ``y`` is strictly lower.
        baselines: methods drawn in grey (the rest in the motion colours).
    """
    names = list(scores)
    vals = [np.asarray(scores[m], float) for m in names]
    fig, axes = plt.subplots(1, 1 + len(pairs), figsize=(1.3 * len(names) + 2.5 + 4.2 * len(pairs), 4.6),
                             squeeze=False, gridspec_kw={"width_ratios": [max(len(names), 2) * 0.45] + [1.0] * len(pairs)})
    axes = axes[0]
    ax = axes[0]
    colours, k = {}, 0
    for m in names:
        if m in baselines:
            colours[m] = "0.45"
        else:
            colours[m] = MOTION_COLOURS[k % len(MOTION_COLOURS)]
            k += 1
    ax.boxplot(vals, positions=range(len(names)), widths=0.55, showfliers=False,
               medianprops={"color": "k", "lw": 2})
    rng = np.random.default_rng(0)
    for i, (m, v) in enumerate(zip(names, vals)):
        ax.scatter(i + rng.uniform(-0.18, 0.18, v.shape), v, s=9, alpha=0.6, color=colours[m], zorder=3)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=25, ha="right", fontsize=fontsize - 1)
    ax.set_ylabel(ylabel, fontsize=fontsize)
    ax.grid(alpha=0.3, axis="y")
    ax.set_title(f"{vals[0].size} goals per method (box: quartiles)", fontsize=fontsize)
    for ax, (xm, ym) in zip(axes[1:], pairs):
        x, y = np.asarray(scores[xm], float), np.asarray(scores[ym], float)
        ax.scatter(x, y, s=12, color=colours[ym], alpha=0.8)
        hi = max(x.max(), y.max()) * 1.05
        lo = min(x.min(), y.min(), 0.0)
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        ax.set_xlim(lo, hi), ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{xm} [deg]", fontsize=fontsize)
        ax.set_ylabel(f"{ym} [deg]", fontsize=fontsize)
        ax.grid(alpha=0.3)
        ax.set_title(f"{ym} below {xm} on {np.mean(y < x) * 100:.0f} % of goals", fontsize=fontsize)
    fig.suptitle(title, fontsize=fontsize + 1)
    fig.tight_layout()
    return _save(fig, path)
