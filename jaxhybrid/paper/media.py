"""The run's media: a video of the executed motions and a 3-D figure of the hand paths.

:func:`write_run_media` is what the experiment calls after its figures. Rendering needs a working
offscreen OpenGL (EGL or OSMesa, see :func:`jaxhybrid.app.render.render_status`); without one it
logs a warning (logger ``jaxhybrid.app.render``, so it reaches hydra's ``run.log``), says why in
its result and still writes the 3-D figure (matplotlib only); it raises no Python warning, so a
run (or a test under ``filterwarnings = error``) goes on unaffected.
"""

from __future__ import annotations

import logging
import time
import warnings
from pathlib import Path
from typing import Callable, Mapping

import mujoco
import numpy as np

from jaxhybrid import _validate
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.app.render import RenderSettings, RenderWarning, render_motion

logger = logging.getLogger("jaxhybrid.paper.media")


def hand_paths(robot, q) -> np.ndarray:
    """(N, 3) end-effector positions of the joint trajectory ``q`` (N, D), MuJoCo C forward kinematics."""
    q = _validate.as_finite_array("q", q, ndim=2)
    m, d = robot.model, mujoco.MjData(robot.model)
    out = np.zeros((q.shape[0], 3))
    for k, qk in enumerate(q):
        d.qpos[:] = robot.full_qpos(qk)
        mujoco.mj_kinematics(m, d)
        out[k] = d.site_xpos[robot.ee_id] if robot.ee_kind == "site" else d.xpos[robot.ee_id]
    return out


def write_run_media(out_dir, robot, motions: Mapping[str, np.ndarray], goal, dt: float, *, demos_x=None,
                    progress: Callable[[str], None] | None = None,
                    settings: RenderSettings | None = None) -> dict:
    """Write ``motion.mp4``, ``motion.gif``, ``motion_frame.png`` and ``fig_hand_path_3d.png`` into ``out_dir``.

    Args:
        out_dir: the run folder.
        robot: the :class:`jaxhybrid.kinematics.robot.Robot` that executed the motions.
        motions: label -> (N, D) executed joint trajectory (e.g. ``{"hybrid": ..., "theta0": ...,
            "teacher": ...}``); the first is drawn opaque, the others translucent, one colour each.
        goal: (3,) the Cartesian goal, marked in the video and the figure.
        dt: sample period [s] of the trajectories (the video plays in motion time at 30 fps).
        demos_x: optional (M, N, 3) demonstrated hand paths, drawn in the 3-D figure.
        progress: optional callable receiving one-line status messages.
        settings: :class:`jaxhybrid.app.render.RenderSettings` (default: 640 x 480 overlay at 30 fps).

    Returns:
        A JSON-ready dict. Rendered: ``available`` True, ``files`` (name -> path), ``render_s``
        (rendering + encoding, apart from any optimisation; its parts ``draw_s`` and ``encode_s``), ``wall_s`` (with the render process'
        start), ``frames``, ``fps``, ``width``, ``height``, ``backend``. Not rendered: ``available``
        False and ``reason``; ``files`` then holds the 3-D figure only.
    """
    from jaxhybrid.paper import plots

    say = progress or (lambda msg: logger.info("%s", msg))
    out = Path(out_dir)
    if not isinstance(motions, Mapping) or not motions:
        raise InvalidInputError("motions", "must be a non-empty dict label -> (N, D) joint trajectory")
    goal = _validate.as_finite_array("goal", goal, shape=(3,))
    if demos_x is not None:
        demos_x = _validate.as_finite_array("demos_x", demos_x, shape=(None, None, 3))
    settings = RenderSettings() if settings is None else settings
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with warnings.catch_warnings():  # a run without GL logs a warning (run.log) and goes on
        warnings.simplefilter("ignore", RenderWarning)
        res = render_motion(out, robot, motions, dt, goal, settings=settings, name="motion")
    paths = {label: hand_paths(robot, q) for label, q in motions.items()}
    fig = plots.hand_path_3d_figure(out / "fig_hand_path_3d.png", paths, goal=goal, demos_x=demos_x,
                                    title=f"{robot.name}: hand paths")
    files = {"fig_hand_path_3d.png": str(fig)}
    if not res.available:
        say(f"[media] no video: {res.reason}; wrote {fig.name}")
        return {"available": False, "reason": res.reason, "files": files,
                "wall_s": time.perf_counter() - t0}
    files.update({p.name: str(p) for p in res.files.values()})
    say(f"[media] rendered {res.num_frames} frames ({res.width} x {res.height}, {res.fps:g} fps, {res.backend}) "
        f"in {res.render_s:.1f} s: {', '.join(sorted(files))}")
    return {"available": True, "files": files, "render_s": res.render_s, "draw_s": res.draw_s,
            "encode_s": res.encode_s, "wall_s": time.perf_counter() - t0,
            "frames": res.num_frames, "fps": res.fps, "width": res.width, "height": res.height,
            "backend": res.backend, "layout": settings.layout, "motions": list(motions)}
