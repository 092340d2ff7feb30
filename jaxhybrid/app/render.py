"""Offscreen rendering of executed motions (MuJoCo ``Renderer``) to MP4, GIF and PNG.

Nothing here is jitted: it is host-side NumPy + MuJoCo C, run once after an experiment.

How it works:

* :func:`render_status` says whether offscreen OpenGL works here and why not. MuJoCo picks its GL
  backend (``MUJOCO_GL``: ``egl``, ``osmesa``, ``glfw``) once, when ``mujoco`` is imported, and
  jaxhybrid imports ``mujoco`` at once; so frames are rendered in a short child process that
  starts with ``MUJOCO_GL`` set to a backend that works (``$MUJOCO_GL`` if it is ``egl`` or
  ``osmesa``, else EGL, then OSMesa). A missing or broken GL driver therefore never takes the
  caller's process down: :func:`render_motion` warns and returns a result with
  ``available=False`` and the reason.
* :func:`render_motion` resamples each joint trajectory (N, D) to ``fps`` frames per second of
  motion time, shows several motions overlaid (robot copies in one scene, one colour each) or
  tiled (side by side), marks the Cartesian goal with a sphere, draws each hand's path so far,
  and writes ``<name>.mp4`` (imageio-ffmpeg, H.264), ``<name>.gif`` and ``<name>_frame.png``
  atomically. The renderer is closed explicitly (a ``with`` block) in the child.
* :func:`add_link_capsules` adds visual-only capsules (one from each body to each child body) and
  a sphere at the end-effector to a model that has no visual geometry, through ``mujoco.MjSpec``.
  A model without any visible geometry is also drawn with such capsules on the fly (scene-only
  geoms), so kinematics-only URDFs render without editing.

Examples:
    >>> import numpy as np
    >>> from jaxhybrid.app.render import add_link_capsules, resample_motion
    >>> spec = add_link_capsules('<mujoco><worldbody><body name="a"><joint axis="0 0 1"/>'
    ...     '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/><body name="b" pos="0.5 0 0">'
    ...     '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/><site name="tip"/></body></body>'
    ...     '</worldbody></mujoco>', ee="tip")
    >>> spec.compile().ngeom   # one capsule a -> b and the end-effector sphere
    2
    >>> resample_motion(np.zeros((11, 2)), dt=0.1, fps=30).shape   # 1 s of motion: 31 frames
    (31, 2)
"""

from __future__ import annotations

import functools
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Mapping, NamedTuple

import mujoco
import numpy as np

from jaxhybrid import _validate
from jaxhybrid.errors import InvalidInputError, JaxHybridWarning

logger = logging.getLogger("jaxhybrid.app.render")

BACKENDS = ("egl", "osmesa")
LAYOUTS = ("overlay", "tiled")
#: default motion colours (RGB in [0, 1]): blue, red, green, orange, purple, brown
PALETTE = ((0.12, 0.40, 0.85), (0.85, 0.18, 0.16), (0.15, 0.62, 0.20), (0.95, 0.55, 0.05),
           (0.55, 0.30, 0.75), (0.55, 0.35, 0.20))
GOAL_RGBA = (1.0, 0.80, 0.0, 1.0)


class RenderWarning(JaxHybridWarning):
    """Rendering was asked for but is not available here (no working OpenGL backend)."""


class RenderStatus(NamedTuple):
    """Whether offscreen rendering works in a child process, with which backend, and why not."""

    available: bool
    backend: str | None
    reason: str


class RenderResult(NamedTuple):
    """What :func:`render_motion` did.

    Attributes:
        available: False when nothing was rendered (``reason`` says why; ``files`` is empty).
        reason: "" on success, else why rendering was unavailable or failed.
        files: output kind (``"mp4"``, ``"gif"``, ``"png"``) -> written path.
        render_s: seconds spent rendering and encoding in the child (no process start, no model load).
        wall_s: seconds of the whole call (child process start and transfers included).
        num_frames: frames per video; ``fps``: frames per second of motion time.
        width, height: pixel size of a video frame (tiled: ``width`` is the sum of the tiles).
        backend: the OpenGL backend used (``"egl"`` / ``"osmesa"``) or None.
        frames: (num_frames, height, width, 3) uint8 frames when asked for (``return_frames``), else None.
        draw_s, encode_s: the two parts of ``render_s``: drawing the frames, encoding the files.
    """

    available: bool
    reason: str
    files: dict
    render_s: float
    wall_s: float
    num_frames: int
    fps: float
    width: int
    height: int
    backend: str | None
    frames: np.ndarray | None = None
    draw_s: float = 0.0
    encode_s: float = 0.0


@dataclass(frozen=True)
class RenderSettings:
    """Static settings of :func:`render_motion`.

    Attributes:
        width, height: pixels of one view (at least 640 x 480 for the run's media; tests use less).
        fps: frames per second of motion time (the video plays in real time).
        layout: ``"overlay"`` (one scene, one robot copy per motion, each in its colour; the first
            motion opaque, the others translucent) or ``"tiled"`` (one view per motion, side by side).
        backend: ``"egl"``, ``"osmesa"`` or None (``$MUJOCO_GL`` if valid, else the first that works).
        azimuth, elevation: free-camera angles [deg]; distance [m] and lookat (3,) are chosen from
            the hand paths and the goal when None.
        goal_radius: radius [m] of the goal sphere.
        trail: draw each hand's path up to the current frame.
        shadows: shadow maps (about 3x slower with a software OpenGL such as Mesa's llvmpipe).
        link_capsules: ``"auto"`` draws scene-only capsules between body origins when the model has
            no visible geometry on moving bodies; True / False force it on / off.
        outputs: which files to write, a subset of ("mp4", "gif", "png").
        frame_at: fraction of the motion at which the PNG frame is taken (0 = start, 1 = end).
        timeout_s: limit on the child process.
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    layout: str = "overlay"
    backend: str | None = None
    azimuth: float = 125.0
    elevation: float = -15.0
    distance: float | None = None
    lookat: tuple | None = None
    goal_radius: float = 0.02
    trail: bool = True
    shadows: bool = False
    link_capsules: bool | str = "auto"
    outputs: tuple = ("mp4", "gif", "png")
    frame_at: float = 0.6
    timeout_s: float = 600.0

    def __post_init__(self):
        _validate.integer("width", self.width, minimum=16)
        _validate.integer("height", self.height, minimum=16)
        if not (isinstance(self.fps, (int, float)) and np.isfinite(self.fps) and self.fps > 0):
            raise InvalidInputError("fps", f"must be a positive number, got {self.fps!r}")
        if self.layout not in LAYOUTS:
            raise InvalidInputError("layout", f"must be one of {LAYOUTS}, got {self.layout!r}")
        if self.backend is not None and self.backend not in BACKENDS:
            raise InvalidInputError("backend", f"must be one of {BACKENDS} or None, got {self.backend!r}")
        if self.link_capsules not in (True, False, "auto"):
            raise InvalidInputError("link_capsules", f"must be True, False or 'auto', got {self.link_capsules!r}")
        bad = [o for o in self.outputs if o not in ("mp4", "gif", "png")]
        if bad or not isinstance(self.outputs, tuple):
            raise InvalidInputError("outputs", f"must be a tuple drawn from ('mp4', 'gif', 'png'), got {self.outputs!r}")
        if not 0.0 <= float(self.frame_at) <= 1.0:
            raise InvalidInputError("frame_at", f"must lie in [0, 1], got {self.frame_at!r}")


def _positive_scalar(field: str, value) -> float:
    return float(_validate.positive(field, _validate.scalar(field, value)))


# ----------------------------------------------------------------------------------------------
# availability

_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 2"/><geom type="sphere" size="0.3"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
with mujoco.Renderer(m, 24, 32) as r:
    r.update_scene(d)
    img = r.render()
assert img.shape == (24, 32, 3) and img.std() > 0, "blank probe image"
print("ok")
"""


def _child_env(backend: str) -> dict:
    env = dict(os.environ)
    env["MUJOCO_GL"] = backend
    env.pop("PYOPENGL_PLATFORM", None)  # mujoco.egl / mujoco.osmesa set it to match the backend
    env["IMAGEIO_FFMPEG_NO_PREVENT_SIGINT"] = "1"  # plain spawn of ffmpeg, no preexec_fn fork hook
    return env


@functools.lru_cache(maxsize=None)
def _probe(backend: str) -> RenderStatus:
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], env=_child_env(backend), capture_output=True,
                             text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return RenderStatus(False, backend, f"MUJOCO_GL={backend}: probe did not run ({exc})")
    if out.returncode == 0 and out.stdout.strip().endswith("ok"):
        return RenderStatus(True, backend, "")
    lines = [ln for ln in (out.stderr or out.stdout).strip().splitlines() if ln.strip()]
    return RenderStatus(False, backend, f"MUJOCO_GL={backend}: {lines[-1] if lines else f'exit code {out.returncode}'}")


def render_status(backend: str | None = None) -> RenderStatus:
    """Whether offscreen rendering works here, with which backend, and why not.

    Each backend is tried once per process, in a child process (a tiny ``mujoco.Renderer`` draws
    a sphere), so a failing GL driver cannot break the caller. Order: ``backend`` if given; else
    ``$MUJOCO_GL`` if it is ``egl`` or ``osmesa``, then EGL, then OSMesa.

    Returns:
        A :class:`RenderStatus`; when unavailable, ``reason`` lists every backend's failure and
        how to get one (``apt-get install libosmesa6`` or ``libegl1``).
    """
    if backend is not None and backend not in BACKENDS:
        raise InvalidInputError("backend", f"must be one of {BACKENDS} or None, got {backend!r}")
    env_gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if env_gl in ("disable", "disabled", "off", "false", "0") and backend is None:
        return RenderStatus(False, None, f"rendering is disabled (MUJOCO_GL={env_gl})")
    order = [backend] if backend else ([env_gl] if env_gl in BACKENDS else []) + [b for b in BACKENDS if b != env_gl]
    reasons = []
    for b in order:
        st = _probe(b)
        if st.available:
            return st
        reasons.append(st.reason)
    hint = ("no OpenGL backend works: " + "; ".join(reasons)
            + ". Install Mesa's OSMesa (Debian: apt-get install libosmesa6) or EGL (libegl1), or a GPU driver.")
    return RenderStatus(False, None, hint)


# ----------------------------------------------------------------------------------------------
# visual geometry for a model without any

def add_link_capsules(spec_or_xml, *, radius: float = 0.02, ee: str | None = None, ee_radius: float | None = None,
                      rgba=(0.7, 0.72, 0.76, 1.0), ee_rgba=(0.9, 0.75, 0.3, 1.0), group: int = 2) -> mujoco.MjSpec:
    """Add visual-only capsules along the links (and a sphere at the end-effector) with ``MjSpec``.

    For every body and each of its child bodies whose origin is not at the body's own origin, a
    capsule runs, in the body's frame, from the body's origin to the child's origin (``fromto``).
    The end-effector gets a sphere: at the site ``ee`` (in its body) or at the origin of the body
    ``ee``; when ``ee`` is None, every leaf body gets one at its origin. The added geoms are named
    ``jh_visual_<body>_<i>`` and are visual only: ``contype = conaffinity = 0`` (no contacts),
    ``density = 0`` (no mass or inertia, so a body's inertia is what it was), ``group`` 2. Joints,
    frames, forward kinematics and Jacobians are unchanged.

    Args:
        spec_or_xml: a ``mujoco.MjSpec`` (edited in place and returned), an MJCF string (starting
            with ``<``) or the path of an MJCF/URDF file.
        radius: capsule radius [m]; ee_radius: end-effector sphere radius (default 1.5 x radius).
        ee: end-effector site or body name, or None.
        rgba, ee_rgba: (4,) colours of the capsules and of the sphere.
        group: geom group (MuJoCo shows groups 0-2 by default).

    Returns:
        The edited ``mujoco.MjSpec`` (``.compile()`` gives the model, ``.to_xml()`` its MJCF).

    Raises:
        InvalidInputError: bad radius or colour, unknown ``ee``, or a source that does not parse.
    """
    radius = _positive_scalar("radius", radius)
    ee_radius = 1.5 * radius if ee_radius is None else _positive_scalar("ee_radius", ee_radius)
    rgba = _validate.as_finite_array("rgba", rgba, shape=(4,))
    ee_rgba = _validate.as_finite_array("ee_rgba", ee_rgba, shape=(4,))
    if isinstance(spec_or_xml, mujoco.MjSpec):
        spec = spec_or_xml
    else:
        try:
            text = str(spec_or_xml)
            spec = mujoco.MjSpec.from_string(text) if text.lstrip().startswith("<") else mujoco.MjSpec.from_file(text)
        except Exception as exc:  # mujoco raises ValueError with its parser's message
            raise InvalidInputError("spec_or_xml", f"cannot be parsed by MuJoCo: {exc}") from exc

    def visual(body, name, **kw):
        g = body.add_geom(**kw)
        g.name = name
        g.contype, g.conaffinity, g.density, g.group = 0, 0, 0.0, int(group)
        return g

    bodies = [b for b in spec.bodies if b.name != "world"]
    for body in [spec.worldbody] + bodies:
        children = list(body.bodies)
        for i, child in enumerate(children):
            pos = np.asarray(child.pos, float)
            if np.linalg.norm(pos) < 1e-9:
                continue
            visual(body, f"jh_visual_{body.name or 'world'}_{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=np.concatenate([np.zeros(3), pos]), size=[radius, 0, 0], rgba=rgba)
    if ee is None:
        for body in bodies:
            if not list(body.bodies):
                visual(body, f"jh_visual_{body.name}_ee", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                       size=[ee_radius, 0, 0], rgba=ee_rgba)
    else:
        site = next((s for s in spec.sites if s.name == ee), None)
        if site is not None:
            visual(site.parent, f"jh_visual_{ee}_ee", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                   pos=np.asarray(site.pos, float), size=[ee_radius, 0, 0], rgba=ee_rgba)
        else:
            body = next((b for b in bodies if b.name == ee), None)
            if body is None:
                names = [s.name for s in spec.sites] + [b.name for b in bodies]
                raise InvalidInputError("ee", f"no site or body named {ee!r}; the model has: {', '.join(names)}")
            visual(body, f"jh_visual_{ee}_ee", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[ee_radius, 0, 0], rgba=ee_rgba)
    return spec


# ----------------------------------------------------------------------------------------------
# motions

def resample_motion(q, dt: float, fps: float = 30.0, num_frames: int | None = None) -> np.ndarray:
    """Resample a trajectory sampled every ``dt`` seconds to ``fps`` frames per second (linear).

    Frame k shows time ``k / fps``; by default there are ``floor(T * fps) + 1`` frames for a
    motion of duration ``T = (N - 1) dt``. With ``num_frames`` larger than that, the last posture
    is held (motions of different durations in one video).

    Args:
        q: (N, D) positions at times ``0, dt, ..., (N - 1) dt``.
        dt: sample period [s]; fps: frames per second of motion time.

    Returns:
        (num_frames, D) positions at the frame times.
    """
    q = _validate.as_finite_array("q", q, ndim=2)
    if q.shape[0] < 1:
        raise InvalidInputError("q", "needs at least one sample")
    dt = _positive_scalar("dt", dt)
    fps = _positive_scalar("fps", fps)
    t = np.arange(q.shape[0]) * dt
    own = int(np.floor(t[-1] * fps + 1e-9)) + 1
    n = own if num_frames is None else max(int(num_frames), 1)
    tf = np.arange(n) / fps
    return np.stack([np.interp(tf, t, q[:, j]) for j in range(q.shape[1])], axis=-1)


def num_motion_frames(num_samples: int, dt: float, fps: float = 30.0) -> int:
    """Frames of a motion of ``num_samples`` samples ``dt`` apart at ``fps`` (see :func:`resample_motion`)."""
    return int(np.floor((num_samples - 1) * dt * fps + 1e-9)) + 1


def _colour(i: int, colours) -> tuple:
    if colours is not None and i < len(colours):
        c = tuple(float(v) for v in colours[i])
        return c[:3]
    return PALETTE[i % len(PALETTE)]


def render_motion(out_dir, robot, motions: Mapping[str, np.ndarray], dt: float, goal=None, *,
                  settings: RenderSettings = RenderSettings(), name: str = "motion", colours=None,
                  return_frames: bool = False) -> RenderResult:
    """Render executed motions of ``robot`` into ``out_dir/<name>.mp4``, ``.gif`` and ``_frame.png``.

    Args:
        out_dir: output folder (created).
        robot: a :class:`jaxhybrid.kinematics.robot.Robot` (its compiled model is rendered as it is; held
            joints keep their held values).
        motions: label -> (N_i, D) joint trajectories of the chain joints (``robot.joint_names``
            order), sampled every ``dt``; the first is drawn opaque in overlay mode.
        dt: sample period [s] of the trajectories.
        goal: (3,) Cartesian goal in the model's world frame (marked with a sphere), or None.
        settings: :class:`RenderSettings`.
        name: file stem.
        colours: optional list of RGB(A) colours, one per motion (default :data:`PALETTE`).
        return_frames: also return the frames (keep clips short).

    Returns:
        :class:`RenderResult`. Without a working GL backend: a :class:`RenderWarning` and
        ``available=False`` with the reason (nothing is raised).

    Raises:
        InvalidInputError: bad motions (wrong D, non-finite, empty), dt, goal or name.
    """
    t_wall = time.perf_counter()
    if not isinstance(motions, Mapping) or not motions:
        raise InvalidInputError("motions", "must be a non-empty dict label -> (N, D) joint trajectory")
    qs = {}
    for label, q in motions.items():
        q = _validate.as_finite_array(f"motions[{label!r}]", q, ndim=2)
        if q.shape[1] != robot.num_dofs or q.shape[0] < 1:
            raise InvalidInputError(f"motions[{label!r}]", f"expected shape (N, {robot.num_dofs}), got {q.shape}")
        qs[str(label)] = q
    dt = _positive_scalar("dt", dt)
    goal = None if goal is None else _validate.as_finite_array("goal", goal, shape=(3,))
    if not name or "/" in name or name.startswith("."):
        raise InvalidInputError("name", f"must be a plain file stem, got {name!r}")
    out = Path(out_dir)
    nframes = max(num_motion_frames(q.shape[0], dt, settings.fps) for q in qs.values())
    width = settings.width * (len(qs) if settings.layout == "tiled" else 1)

    def unavailable(reason):
        warnings.warn(f"rendering skipped: {reason}", RenderWarning, stacklevel=3)
        logger.warning("rendering skipped: %s", reason)
        return RenderResult(False, reason, {}, 0.0, time.perf_counter() - t_wall, 0, float(settings.fps),
                            width, settings.height, None, None)

    status = render_status(settings.backend)
    if not status.available:
        return unavailable(status.reason)
    out.mkdir(parents=True, exist_ok=True)
    qpos = {label: np.stack([robot.full_qpos(qk) for qk in resample_motion(q, dt, settings.fps, nframes)])
            for label, q in qs.items()}
    buf = np.zeros(mujoco.mj_sizeModel(robot.model), np.uint8)
    mujoco.mj_saveModel(robot.model, None, buf)
    job = {"settings": asdict(settings), "labels": list(qpos), "colours": [_colour(i, colours) for i in range(len(qpos))],
           "goal": None if goal is None else goal.tolist(), "ee_kind": robot.ee_kind, "ee_id": int(robot.ee_id),
           "files": {k: str(out / (f"{name}_frame.png" if k == "png" else f"{name}.{k}")) for k in settings.outputs},
           "return_frames": bool(return_frames)}
    with tempfile.TemporaryDirectory(prefix="jaxhybrid_render_") as tmp:
        job_path = Path(tmp) / "job.npz"
        np.savez(job_path, model=buf, job=np.array(json.dumps(job)),
                 **{f"qpos_{i}": v for i, v in enumerate(qpos.values())})
        logger.info("rendering %d frames of %s (%s, %d x %d, %s)", nframes, ", ".join(qpos), settings.layout,
                    width, settings.height, status.backend)
        cmd = [sys.executable, "-c", "import sys; from jaxhybrid.app.render import _child_main; _child_main(sys.argv[1])",
               str(job_path)]
        try:
            proc = subprocess.run(cmd, env=_child_env(status.backend), capture_output=True, text=True,
                                  timeout=settings.timeout_s)
        except subprocess.TimeoutExpired:
            return unavailable(f"the render process ran past {settings.timeout_s} s")
        res_path = Path(tmp) / "result.json"
        if proc.returncode != 0 or not res_path.exists():
            lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
            return unavailable(f"the render process failed ({lines[-1] if lines else f'exit code {proc.returncode}'})")
        res = json.loads(res_path.read_text())
        frames = np.load(Path(tmp) / "frames.npy") if return_frames else None
    logger.info("rendered %d frames in %.2f s (%.1f frames/s): %s", res["num_frames"], res["render_s"],
                res["num_frames"] / max(res["render_s"], 1e-9), ", ".join(res["files"].values()))
    return RenderResult(True, "", {k: Path(v) for k, v in res["files"].items()}, float(res["render_s"]),
                        time.perf_counter() - t_wall, int(res["num_frames"]), float(settings.fps),
                        int(res["width"]), int(res["height"]), status.backend, frames, float(res["draw_s"]),
                        float(res["encode_s"]))


# ----------------------------------------------------------------------------------------------
# the child process (MUJOCO_GL already set in its environment)

def _moving_geoms(m: mujoco.MjModel) -> np.ndarray:
    """(ngeom,) True for geoms on bodies that move (not welded to the world)."""
    return m.body_weldid[m.geom_bodyid] != 0


def _visible_moving(m: mujoco.MjModel, opt: mujoco.MjvOption) -> bool:
    groups = np.clip(m.geom_group, 0, len(opt.geomgroup) - 1)
    shown = np.asarray(opt.geomgroup, bool)[groups] & (m.geom_rgba[:, 3] > 0)
    return bool(np.any(shown & _moving_geoms(m)))


def _ee_point(m, d, kind, idx) -> np.ndarray:
    return np.array(d.site_xpos[idx] if kind == "site" else d.xpos[idx])


def _add_geom(scene, gtype, size, pos, rgba, mat=None):
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float),
                        (np.eye(3) if mat is None else mat).reshape(-1), np.asarray(rgba, np.float32))
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return g


def _add_segment(scene, gtype, width, a, b, rgba):
    if scene.ngeom >= scene.maxgeom or np.linalg.norm(np.asarray(b) - np.asarray(a)) < 1e-9:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, gtype, np.zeros(3), np.zeros(3), np.eye(3).reshape(-1), np.asarray(rgba, np.float32))
    mujoco.mjv_connector(g, gtype, width, np.asarray(a, float), np.asarray(b, float))
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1


def _link_capsules(m, d, scene, rgba, radius=0.02):
    """Scene-only capsules from each body's parent origin to its origin (a model without visuals)."""
    for b in range(1, m.nbody):
        p = m.body_parentid[b]
        _add_segment(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, d.xpos[p], d.xpos[b], rgba)


@functools.lru_cache(maxsize=4)
def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def _label(img: np.ndarray, entries, scale: int) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    font = _font(max(10, 14 * scale))
    y = 6
    for text, rgb in entries:
        col = tuple(int(255 * c) for c in rgb)
        draw.rectangle([8, y + 3, 8 + 12 * scale, y + 3 + 10 * scale], fill=col)
        draw.text((14 + 12 * scale, y), text, fill=(20, 20, 20), font=font)
        y += 18 * scale
    return np.asarray(im)



def _ffmpeg_write(path, frames: np.ndarray, fps: float, **options) -> None:
    """Encode (T, H, W, 3) uint8 frames to ``path`` with imageio-ffmpeg's bundled binary."""
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(str(path), (frames.shape[2], frames.shape[1]), fps=fps,
                                         ffmpeg_log_level="error", **options)
    writer.send(None)
    try:
        for f in frames:
            writer.send(np.ascontiguousarray(f))
    finally:
        writer.close()

def _child_main(job_path: str) -> None:
    """Entry point of the render process: read the job, render, encode, write ``result.json``."""
    from jaxhybrid._files import atomic_write

    job_path = Path(job_path)
    with np.load(job_path) as z:
        model_bytes = z["model"].tobytes()
        job = json.loads(str(z["job"]))
        qpos = [z[f"qpos_{i}"] for i in range(len(job["labels"]))]
    s = job["settings"]
    with tempfile.TemporaryDirectory() as tmp:
        mjb = Path(tmp) / "model.mjb"
        mjb.write_bytes(model_bytes)
        m = mujoco.MjModel.from_binary_path(str(mjb))
    w, h = int(s["width"]), int(s["height"])
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), w)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), h)
    labels, colours = job["labels"], [tuple(c) for c in job["colours"]]
    goal = None if job["goal"] is None else np.asarray(job["goal"], float)
    datas = [mujoco.MjData(m) for _ in qpos]
    nframes = qpos[0].shape[0]
    opt = mujoco.MjvOption()
    capsules = (not _visible_moving(m, opt)) if s["link_capsules"] == "auto" else bool(s["link_capsules"])
    moving = _moving_geoms(m)

    # hand paths (for the trail and the camera)
    paths = np.zeros((len(qpos), nframes, 3))
    for i, qp in enumerate(qpos):
        for k in range(nframes):
            datas[i].qpos[:] = qp[k]
            mujoco.mj_kinematics(m, datas[i])
            paths[i, k] = _ee_point(m, datas[i], job["ee_kind"], job["ee_id"])
    base = np.array(datas[0].xpos[min(1, m.nbody - 1)])
    pts = np.concatenate([paths.reshape(-1, 3), base[None]] + ([goal[None]] if goal is not None else []))
    lookat = np.asarray(s["lookat"], float) if s["lookat"] is not None else 0.5 * (pts.min(0) + pts.max(0))
    extent = float(np.max(pts.max(0) - pts.min(0)))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance = float(s["distance"]) if s["distance"] is not None else max(1.0, 2.6 * extent)
    cam.azimuth, cam.elevation = float(s["azimuth"]), float(s["elevation"])
    pert = mujoco.MjvPerturb()
    scale = max(1, h // 480)

    def prepare(scene):
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(bool(s["shadows"]))

    def decorate(scene, which, k):
        if goal is not None:
            _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [s["goal_radius"]] * 3, goal, GOAL_RGBA)
        for i in which:
            if capsules:
                _link_capsules(m, datas[i], scene, (*colours[i], 1.0 if i == which[0] else 0.55))
            if s["trail"] and k > 0:
                step = max(1, -(-k // 40))  # at most 40 segments per path
                idx = list(range(0, k + 1, step)) + ([k] if k % step else [])
                for a, b in zip(idx[:-1], idx[1:]):
                    _add_segment(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.003, paths[i, a], paths[i, b], (*colours[i], 1.0))

    def tint(scene, start, i, alpha):
        for j in range(start, scene.ngeom):
            g = scene.geoms[j]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and 0 <= g.objid < m.ngeom:
                if moving[g.objid]:
                    rgb = 0.35 * np.asarray(g.rgba[:3]) + 0.65 * np.asarray(colours[i])
                    g.rgba[:] = (*rgb, alpha)
                elif i > 0:
                    g.rgba[3] = 0.0  # the static parts are drawn once, by the first copy

    t0 = time.perf_counter()
    frames = []
    k_png = int(round(float(s["frame_at"]) * (nframes - 1)))
    png_only = set(job["files"]) <= {"png"} and not job["return_frames"]  # one frame is enough
    with mujoco.Renderer(m, h, w) as renderer:
        scene = renderer.scene
        for k in ([k_png] if png_only else range(nframes)):
            for i, qp in enumerate(qpos):
                datas[i].qpos[:] = qp[k]
                mujoco.mj_kinematics(m, datas[i])
            if s["layout"] == "overlay":
                renderer.update_scene(datas[0], cam, opt)
                prepare(scene)
                tint(scene, 0, 0, 1.0)
                for i in range(1, len(qpos)):
                    start = scene.ngeom
                    mujoco.mjv_addGeoms(m, datas[i], opt, pert, mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
                    tint(scene, start, i, 0.4)
                decorate(scene, list(range(len(qpos))), k)
                img = renderer.render()
                img = _label(img, [(lab, colours[i]) for i, lab in enumerate(labels)]
                             + ([("goal", GOAL_RGBA[:3])] if goal is not None else []), scale)
            else:
                tiles = []
                for i in range(len(qpos)):
                    renderer.update_scene(datas[i], cam, opt)
                    prepare(scene)
                    tint(scene, 0, i, 1.0) if capsules else None
                    decorate(scene, [i], k)
                    tiles.append(_label(renderer.render(), [(labels[i], colours[i])]
                                        + ([("goal", GOAL_RGBA[:3])] if goal is not None else []), scale))
                img = np.concatenate(tiles, axis=1)
            frames.append(img)
    frames = np.stack(frames)
    draw_s = time.perf_counter() - t0
    files = {}
    fps = float(s["fps"])
    if "mp4" in job["files"]:
        path = Path(job["files"]["mp4"])
        with atomic_write(path) as tmp:  # H.264 in an MP4 container; "-f mp4" since tmp has no .mp4 suffix
            _ffmpeg_write(tmp, frames, fps, codec="libx264", quality=7, macro_block_size=8, output_params=["-f", "mp4"])
        files["mp4"] = str(path)
    if "gif" in job["files"]:
        path = Path(job["files"]["gif"])
        with atomic_write(path) as tmp:  # ffmpeg's GIF encoder with one palette made for the clip
            _ffmpeg_write(tmp, frames, fps, codec="gif", pix_fmt_out="pal8", macro_block_size=1,
                          output_params=["-f", "gif", "-loop", "0", "-filter_complex",
                                         "split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse=dither=bayer"])
        files["gif"] = str(path)
    if "png" in job["files"]:
        import imageio.v3 as iio3

        path = Path(job["files"]["png"])
        with atomic_write(path) as tmp:
            iio3.imwrite(tmp, frames[0 if png_only else k_png], extension=".png")
        files["png"] = str(path)
    render_s = time.perf_counter() - t0
    if job["return_frames"]:
        np.save(job_path.parent / "frames.npy", frames)
    (job_path.parent / "result.json").write_text(json.dumps({
        "files": files, "render_s": render_s, "draw_s": draw_s, "encode_s": render_s - draw_s, "num_frames": int(nframes), "width": int(frames.shape[2]),
        "height": int(frames.shape[1])}))
