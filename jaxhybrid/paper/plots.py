"""Figures of the paper's experiments (analogues of Fig. 4, 5, 6) and the optimiser comparison.

Plain matplotlib (Agg); every function takes arrays and a path and writes one PNG.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402


def _save(fig, path):
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path


def trajectories_figure(path, time, demos_x, demos_q, hybrid_x, hybrid_q, base_x, base_q, truth_x, truth_q,
                        evolution_q=None, evolution_x=None, joint_idx=(2, 4, 6), joint_names=None, title=""):
    """Fig. 4 analogue: three Cartesian components (top) and three joints (bottom).

    Demos in grey, the teacher's trajectory for the new goal dashed black, the baseline (theta = 0)
    in red, the hybrid result in blue and its learning evolution light to dark blue.
    """
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    rows = [(demos_x, hybrid_x, base_x, truth_x, evolution_x, range(3), ["x", "y", "z"], "m"),
            (demos_q, hybrid_q, base_q, truth_q, evolution_q, joint_idx,
             [joint_names[j] if joint_names else f"q{j}" for j in joint_idx], "rad")]
    for r, (demo, hyb, base, truth, evo, dims, labels, unit) in enumerate(rows):
        for c, (d, lab) in enumerate(zip(dims, labels)):
            ax = axes[r, c]
            for m in range(demo.shape[0]):
                ax.plot(time, demo[m, :, d], color="0.75", lw=1, label="demos" if m == 0 else None)
            if evo is not None:
                cols = plt.cm.Blues(np.linspace(0.25, 0.8, len(evo)))
                for k, e in enumerate(evo):
                    ax.plot(time, e[:, d], color=cols[k], lw=0.8, label="hybrid, learning" if k == 0 else None)
            ax.plot(time, truth[:, d], "k--", lw=1.5, label="teacher (ground truth)")
            ax.plot(time, base[:, d], color="tab:red", lw=1.5, label="baseline theta=0")
            ax.plot(time, hyb[:, d], color="navy", lw=2, label="hybrid")
            ax.set_ylabel(f"{lab} [{unit}]")
            if r == 1:
                ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, path)


def _ellipse(ax, mean, cov, color):
    vals, vecs = np.linalg.eigh(cov)
    vals = np.maximum(vals, 1e-12)
    angle = np.degrees(np.arctan2(vecs[1, -1], vecs[0, -1]))
    ax.add_patch(Ellipse(mean, 2 * 2 * np.sqrt(vals[-1]), 2 * 2 * np.sqrt(vals[0]), angle=angle,
                         facecolor=color, alpha=0.25, edgecolor=color))


def gmm_figure(path, panels, title=""):
    """Fig. 5 analogue. ``panels``: list of dicts with keys ``data`` (S, 2) samples (s, f_d),
    ``means`` (K, 2), ``covs`` (K, 2, 2) of the GMM marginal on (s, f_d), ``phase`` (N,),
    ``gmr_mean`` (N,), ``gmr_std`` (N,), ``label``."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4))
    axes = np.atleast_1d(axes)
    for ax, p in zip(axes, panels):
        ax.plot(p["data"][:, 0], p["data"][:, 1], ".", ms=1.5, color="0.6", label="{s, f} of the demos")
        for k in range(p["means"].shape[0]):
            _ellipse(ax, p["means"][k], p["covs"][k], "tab:orange")
        ax.plot(p["phase"], p["gmr_mean"], color="navy", lw=2, label="GMR mean")
        ax.fill_between(p["phase"], p["gmr_mean"] - 2 * p["gmr_std"], p["gmr_mean"] + 2 * p["gmr_std"],
                        color="navy", alpha=0.15, label="GMR +-2 std")
        ax.set_xlabel("phase s")
        ax.set_ylabel(p["label"])
        ax.legend(fontsize=7)
    fig.suptitle(title)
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


def comparison_figure(path, curves, title=""):
    """Cost against number of cost evaluations. ``curves``: label -> (evaluations (U,), costs (R, U))."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (evals, c) in curves.items():
        c = np.asarray(c)
        ax.plot(evals, c.mean(0), label=label)
        ax.fill_between(evals, c.min(0), c.max(0), alpha=0.15)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("cost evaluations (rollouts; a gradient step counts as one)")
    ax.set_ylabel("cost J")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)
