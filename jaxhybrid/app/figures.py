"""Figures of a run on any robot: every joint over time, and the hand paths in 3-D and per axis.

Plain matplotlib (Agg); each function takes arrays and a path and writes one PNG atomically
(``jaxhybrid._files.atomic_write``). Nothing here knows the paper's robot or teacher; the
methods' colours are the video's (``jaxhybrid.app.render.PALETTE``), so a method has one colour
in every picture of a run.

Conventions shared by both figures:

* ``motions`` maps a method's name to its (G, N, ·) executed trajectories, one per goal; a method
  keeps its colour, a goal its line style (solid, dashed, dotted, dash-dot, then again).
* Time runs left to right on ``time`` (N,) in seconds.

Examples:
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from jaxhybrid.app.figures import joints_figure
    >>> t = np.linspace(0, 1, 20); q = np.stack([np.sin(t), np.cos(t)], -1)[None]   # one goal, 2 joints
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     out = joints_figure(pathlib.Path(tmp) / "fig_joints.png", t, {"theta0": q},
    ...                         demos_q=np.stack([q[0], q[0] + 0.1]))
    ...     out.stat().st_size > 10_000
    True
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from jaxhybrid import _validate  # noqa: E402
from jaxhybrid._files import atomic_write  # noqa: E402
from jaxhybrid.app.render import GOAL_RGBA, PALETTE  # noqa: E402
from jaxhybrid.errors import InvalidInputError  # noqa: E402

#: one line style per goal (cycled)
GOAL_STYLES = ("-", "--", ":", "-.")
DEMO_COLOUR = "0.55"
ADAPTED_COLOUR = "k"


def _colour(i: int):
    return PALETTE[i % len(PALETTE)]


def _save(fig, path) -> Path:
    path = Path(path)
    try:
        with atomic_write(path) as tmp:
            fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def _motions(name: str, motions, num_steps: int, width: int | None) -> dict:
    """``motions`` checked: label -> (G, N, width) float arrays, all with the same G."""
    if not isinstance(motions, Mapping) or not motions:
        raise InvalidInputError(name, "must be a non-empty dict method -> (G, N, D) trajectories, one per goal")
    out = {}
    for label, arr in motions.items():
        arr = _validate.as_finite_array(f"{name}[{label!r}]", arr, ndim=3)
        if arr.shape[1] != num_steps or (width is not None and arr.shape[2] != width):
            want = f"(G, {num_steps}, {width if width is not None else 'D'})"
            raise InvalidInputError(f"{name}[{label!r}]", f"expected shape {want} (time has {num_steps} samples), "
                                                          f"got {arr.shape}")
        out[str(label)] = arr
    goals = {a.shape[0] for a in out.values()}
    if len(goals) != 1:
        raise InvalidInputError(name, f"every method needs the same number of goals, got {sorted(goals)}")
    return out


def _legend(fig, method_labels: Sequence[str], num_goals: int, extra: Sequence[tuple] = ()) -> None:
    """One legend under the panels: a colour per method, a line style per goal, then ``extra`` handles."""
    handles = [Line2D([], [], color=_colour(i), lw=2, label=lab) for i, lab in enumerate(method_labels)]
    if num_goals > 1:
        handles += [Line2D([], [], color="0.3", lw=1.5, ls=GOAL_STYLES[g % len(GOAL_STYLES)], label=f"goal {g}")
                    for g in range(min(num_goals, len(GOAL_STYLES)))]
    handles += [h for h, _ in extra]
    fig.legend(handles=handles, labels=[h.get_label() for h in handles], loc="lower center",
               ncol=min(len(handles), 6), frameon=False, fontsize=9, bbox_to_anchor=(0.5, 0.0))


def joints_figure(path, time, motions: Mapping[str, np.ndarray], *, demos_q=None, demo_mean=None, demo_std=None,
                  joint_names: Sequence[str] | None = None, lower=None, upper=None, title: str = "",
                  max_goals: int = 8) -> Path:
    """Every joint over time: each method's executed trajectory per goal, the demonstrations as a band.

    One panel per joint (three per row, titled with its name). The demonstrations' mean is a grey dashed line and their
    spread a grey band (mean ± one standard deviation at every sample); beyond a joint limit the
    panel is shaded red (only where the limit falls inside the drawn range).

    Args:
        path: output PNG.
        time: (N,) sample times [s].
        motions: method -> (G, N, D) executed joint trajectories [rad], one per goal.
        demos_q: optional (M, N, D) demonstrations on the same time grid (their mean and spread are
            drawn); or give ``demo_mean`` (N, D) and optionally ``demo_std`` (N, D) yourself.
        joint_names: (D,) panel titles (default ``q0``, ``q1``, ...).
        lower, upper: optional (D,) joint limits (``-inf``/``inf`` where a joint has none).
        title: figure title.
        max_goals: draw at most this many goals (the first ones), so a long goal list stays readable.

    Returns:
        ``path``.

    Raises:
        InvalidInputError: arrays of mismatched or wrong shapes, or non-finite values.
    """
    time = _validate.as_finite_array("time", time, ndim=1)
    n = time.shape[0]
    motions = _motions("motions", motions, n, None)
    d = next(iter(motions.values())).shape[2]
    motions = _motions("motions", motions, n, d)
    if demos_q is not None:
        demos_q = _validate.as_finite_array("demos_q", demos_q, shape=(None, n, d))
        demo_mean = demos_q.mean(0) if demo_mean is None else demo_mean
        demo_std = demos_q.std(0) if demo_std is None else demo_std
    if demo_mean is not None:
        demo_mean = _validate.as_finite_array("demo_mean", demo_mean, shape=(n, d))
    if demo_std is not None:
        demo_std = _validate.as_finite_array("demo_std", demo_std, shape=(n, d))
    names = list(joint_names) if joint_names is not None else [f"q{j}" for j in range(d)]
    if len(names) != d:
        raise InvalidInputError("joint_names", f"expected {d} names, got {len(names)}")
    lim = [np.full(d, -np.inf) if lower is None else np.asarray(lower, float).reshape(d),
           np.full(d, np.inf) if upper is None else np.asarray(upper, float).reshape(d)]
    num_goals = next(iter(motions.values())).shape[0]
    shown = min(num_goals, int(max_goals))

    shaded = False  # some panel shows a joint limit
    ncols = min(d, 3)
    nrows = math.ceil(d / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 2.9 * nrows + 0.8), sharex=True, squeeze=False)
    for j in range(nrows * ncols):
        ax = axes.flat[j]
        if j >= d:
            ax.set_visible(False)
            continue
        values = [m[:shown, :, j].ravel() for m in motions.values()]
        if demo_mean is not None:
            if demo_std is not None:
                lo, hi = demo_mean[:, j] - demo_std[:, j], demo_mean[:, j] + demo_std[:, j]
                ax.fill_between(time, lo, hi, color=DEMO_COLOUR, alpha=0.25, lw=0)
                values += [lo, hi]
            ax.plot(time, demo_mean[:, j], color=DEMO_COLOUR, ls="--", lw=1.3)
            values.append(demo_mean[:, j])
        for i, arr in enumerate(motions.values()):
            lw = max(3.0 - 0.9 * i, 1.1)  # earlier methods wider: a trajectory another retraces stays visible
            for g in range(shown):
                ax.plot(time, arr[g, :, j], color=_colour(i), lw=lw, ls=GOAL_STYLES[g % len(GOAL_STYLES)])
        allv = np.concatenate(values)
        vmin, vmax = float(allv.min()), float(allv.max())
        pad = max(0.08 * (vmax - vmin), 1e-3)
        ylo, yhi = vmin - pad, vmax + pad
        if np.isfinite(lim[0][j]) and lim[0][j] > ylo - pad:
            ax.axhspan(ylo - 10 * pad, lim[0][j], color="tab:red", alpha=0.12, lw=0)
            ylo, shaded = min(ylo, lim[0][j] - pad), True
        if np.isfinite(lim[1][j]) and lim[1][j] < yhi + pad:
            ax.axhspan(lim[1][j], yhi + 10 * pad, color="tab:red", alpha=0.12, lw=0)
            yhi, shaded = max(yhi, lim[1][j] + pad), True
        ax.set_ylim(ylo, yhi)
        ax.set_xlim(time[0], time[-1])
        ax.set_title(names[j], fontsize=11, fontweight="bold")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=9)
        if j % ncols == 0:
            ax.set_ylabel("angle [rad]", fontsize=10)
        if j >= d - ncols:
            ax.set_xlabel("time t [s]", fontsize=10)
            ax.xaxis.set_tick_params(labelbottom=True)
    extra = []
    if demo_mean is not None:
        extra.append((Line2D([], [], color=DEMO_COLOUR, ls="--", lw=1.3,
                             label="demos: mean" + (" ± 1 std" if demo_std is not None else "")), None))
    if shaded:
        extra.append((Patch(color="tab:red", alpha=0.25, label="beyond a joint limit"), None))
    _legend(fig, list(motions), shown, extra)
    more = f" (first {shown} of {num_goals} goals)" if shown < num_goals else ""
    fig.suptitle((title or "executed joint trajectories") + more, fontsize=12)
    fig.tight_layout(rect=(0, 0.45 / (2.9 * nrows + 0.8), 1, 0.97))
    return _save(fig, path)


def hand_paths_figure(path, time, motions: Mapping[str, np.ndarray], goals, *, adapted=None, demos_x=None,
                      title: str = "", max_goals: int = 8) -> Path:
    """The hand paths of every method: a 3-D view (left) and x, y, z over time (right).

    Each method's executed hand path per goal is drawn in its colour (a circle at the start, a
    square at the end in the 3-D view), the adapted Cartesian path each method was asked to follow
    dashed black, the demonstrated hand paths thin grey, the goals as gold stars (3-D) and dots at
    the final time (per axis).

    Args:
        path: output PNG.
        time: (N,) sample times [s] of ``motions`` and ``adapted``.
        motions: method -> (G, N, 3) executed hand paths [m], one per goal.
        goals: (G, 3) Cartesian goals [m].
        adapted: optional (G, N, 3) adapted Cartesian paths (the Cartesian DMP towards each goal).
        demos_x: optional (M, K, 3) demonstrated hand paths (own length K; drawn over the same time span).
        title: figure title.
        max_goals: draw at most this many goals (the first ones).

    Returns:
        ``path``.

    Raises:
        InvalidInputError: arrays of mismatched or wrong shapes, or non-finite values.
    """
    time = _validate.as_finite_array("time", time, ndim=1)
    n = time.shape[0]
    motions = _motions("motions", motions, n, 3)
    num_goals = next(iter(motions.values())).shape[0]
    goals = _validate.as_finite_array("goals", goals, shape=(num_goals, 3))
    if adapted is not None:
        adapted = _validate.as_finite_array("adapted", adapted, shape=(num_goals, n, 3))
    if demos_x is not None:
        demos_x = _validate.as_finite_array("demos_x", demos_x, shape=(None, None, 3))
    shown = min(num_goals, int(max_goals))

    fig = plt.figure(figsize=(13, 6.8))
    grid = fig.add_gridspec(3, 2, width_ratios=(1.2, 1), hspace=0.12, wspace=0.4)
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    axes = [fig.add_subplot(grid[k, 1]) for k in range(3)]
    for k in (0, 1):
        axes[k].sharex(axes[2])
        axes[k].tick_params(labelbottom=False)
    pts = [goals[:shown]]
    if demos_x is not None:
        t_demo = np.linspace(time[0], time[-1], demos_x.shape[1])
        for d in demos_x:
            ax3.plot(d[:, 0], d[:, 1], d[:, 2], color=DEMO_COLOUR, lw=0.9)
            for k in range(3):
                axes[k].plot(t_demo, d[:, k], color=DEMO_COLOUR, lw=0.9)
            pts.append(d)
    for g in range(shown):
        ls = GOAL_STYLES[g % len(GOAL_STYLES)]
        for i, arr in enumerate(motions.values()):
            p = arr[g]
            lw = max(3.6 - 1.1 * i, 1.1)  # earlier methods wider: a path another retraces stays visible
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=_colour(i), lw=lw, ls=ls)
            ax3.scatter(*p[0], color=_colour(i), marker="o", s=18)
            ax3.scatter(*p[-1], color=_colour(i), marker="s", s=18)
            for k in range(3):
                axes[k].plot(time, p[:, k], color=_colour(i), lw=lw, ls=ls)
            pts.append(p)
        if adapted is not None:  # on top: executed paths that follow it exactly would hide it
            a = adapted[g]
            ax3.plot(a[:, 0], a[:, 1], a[:, 2], color=ADAPTED_COLOUR, lw=1.0, ls="--", zorder=5)
            for k in range(3):
                axes[k].plot(time, a[:, k], color=ADAPTED_COLOUR, lw=1.0, ls="--", zorder=5)
            pts.append(a)
        ax3.scatter(*goals[g], color=GOAL_RGBA[:3], edgecolor="k", marker="*", s=200, zorder=10)
        for k in range(3):
            axes[k].scatter([time[-1]], [goals[g, k]], color=GOAL_RGBA[:3], edgecolor="k", marker="*", s=90, zorder=10)
    allp = np.concatenate([np.asarray(p).reshape(-1, 3) for p in pts])
    span = np.maximum(allp.max(0) - allp.min(0), 1e-3)
    ax3.set_box_aspect(np.maximum(span, 0.25 * span.max()))  # metres look like metres, no axis squashed flat
    for setter, lab in ((ax3.set_xlabel, "x [m]"), (ax3.set_ylabel, "y [m]"), (ax3.set_zlabel, "z [m]")):
        setter(lab, fontsize=10)
    ax3.tick_params(labelsize=8)
    ax3.set_title("hand paths (o start, square end)", fontsize=11)
    for k, c in enumerate("xyz"):
        axes[k].set_ylabel(f"hand {c} [m]", fontsize=10)
        axes[k].grid(alpha=0.3)
        axes[k].tick_params(labelsize=9)
    axes[2].set_xlabel("time t [s]", fontsize=10)
    axes[2].set_xlim(time[0], time[-1] + 0.03 * (time[-1] - time[0]))  # room for the goals
    extra = []
    if adapted is not None:
        extra.append((Line2D([], [], color=ADAPTED_COLOUR, ls="--", lw=1.0, label="adapted Cartesian path"), None))
    if demos_x is not None:
        extra.append((Line2D([], [], color=DEMO_COLOUR, lw=0.9, label="demonstrations"), None))
    extra.append((Line2D([], [], color=GOAL_RGBA[:3], marker="*", ls="", markeredgecolor="k", markersize=12,
                         label="goal"), None))
    _legend(fig, list(motions), shown, extra)
    more = f" (first {shown} of {num_goals} goals)" if shown < num_goals else ""
    fig.suptitle((title or "hand paths") + more, fontsize=12)
    fig.subplots_adjust(bottom=0.15, top=0.92)
    return _save(fig, path)
