"""Visual geometry, offscreen rendering and the run's media (issue 11, item 7).

References: MuJoCo C (``mj_kinematics`` / ``mj_jacSite``) on the COMAN model with its visual geoms
removed through ``MjSpec``; closed-form linear interpolation for the resampling; the rendered
files read back with imageio. Rendering tests skip, with the reason, only when no OpenGL backend
works here (see ``jaxhybrid.app.render.render_status``).
"""

from __future__ import annotations

import json
import logging
import re
import subprocess

import imageio.v3 as iio3
import imageio_ffmpeg
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.paper.coman import coman
from jaxhybrid.app import render
from jaxhybrid.kinematics.robot import load_robot

_TINY_XML = """<mujoco model="tiny"><compiler angle="radian" autolimits="true"/><worldbody>
<body name="base"><joint name="j0" axis="0 0 1" range="-2 2"/><inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
 <body name="l1" pos="0 0 0.3"><joint name="j1" axis="0 1 0" range="-2 2"/><inertial pos="0 0 0.1" mass="0.5" diaginertia="0.01 0.01 0.01"/>
  <body name="l2" pos="0.25 0 0"><joint name="j2" axis="0 1 0" range="-2 2"/><inertial pos="0.1 0 0" mass="0.3" diaginertia="0.01 0.01 0.01"/>
   <site name="tip" pos="0.2 0 0"/></body></body></body></worldbody></mujoco>"""


def _kinematics(m, site, qposes):
    d = mujoco.MjData(m)
    out = []
    for qp in qposes:
        d.qpos[:] = qp
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        out.append((d.site_xpos[site].copy(), d.site_xmat[site].copy(), jacp, jacr, d.xpos.copy(), d.xmat.copy()))
    return out


def _without_visuals(xml_path_or_text):
    spec = mujoco.MjSpec.from_string(xml_path_or_text)
    for g in list(spec.geoms):
        if g.classname.name == "visual":
            spec.delete(g)
    for light in list(spec.lights):
        spec.delete(light)
    return spec.compile()


def test_coman_visuals_leave_kinematics_and_mass_unchanged():
    robot = coman()
    m = robot.model
    from importlib import resources

    bare = _without_visuals(resources.files("jaxhybrid.paper.models").joinpath("coman_right_arm.xml").read_text())
    assert bare.ngeom == 0 and m.ngeom >= 15  # capsules along the links, a hand, a torso
    vis = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    assert {"v_upper_arm", "v_forearm_a", "v_palm", "v_torso"} <= set(vis)
    np.testing.assert_array_equal(m.geom_contype, 0)
    np.testing.assert_array_equal(m.geom_conaffinity, 0)
    for attr in ("body_mass", "body_inertia", "body_ipos", "body_pos", "body_quat", "jnt_axis", "jnt_range", "site_pos"):
        np.testing.assert_array_equal(getattr(m, attr), getattr(bare, attr), err_msg=attr)
    site = robot.ee_id
    rng = np.random.default_rng(3)
    qs = robot.random_q(rng, 6)
    qposes = [robot.full_qpos(q) for q in qs]
    for a, b in zip(_kinematics(m, site, qposes), _kinematics(bare, site, qposes)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    # the pure-JAX chain backend of the edited model against MuJoCo C on the bare one
    kin = robot.chain()
    fk = jax.jit(jax.vmap(kin.fk))(jnp.asarray(qs, jnp.float32))
    ref = np.stack([a[0] for a in _kinematics(bare, site, qposes)])
    np.testing.assert_allclose(np.asarray(fk), ref, atol=5e-5)
    # the documented start of the hand (README "Frames": (0.300, -0.230, 0.031) from q_start) holds
    np.testing.assert_allclose(robot.reference_fk_and_jacobian(robot.q_start)[0], [0.300, -0.230, 0.031], atol=1e-3)
    pos, jac = robot.reference_fk_and_jacobian(qs[0])
    np.testing.assert_allclose(jac, _kinematics(bare, site, qposes[:1])[0][2][:, list(robot.dof_adr)], atol=1e-12)


def test_add_link_capsules_is_visual_only_and_follows_the_links():
    spec = render.add_link_capsules(_TINY_XML, radius=0.01, ee="tip")
    m, bare = spec.compile(), mujoco.MjModel.from_xml_string(_TINY_XML)
    # base -> l1 (0.3 m), l1 -> l2 (0.25 m) and the end-effector sphere; the world -> base offset is 0
    assert m.ngeom == 3
    np.testing.assert_array_equal(m.geom_contype, 0)
    np.testing.assert_array_equal(m.geom_conaffinity, 0)
    for attr in ("body_mass", "body_inertia", "body_ipos", "body_pos"):
        np.testing.assert_array_equal(getattr(m, attr), getattr(bare, attr), err_msg=attr)
    qposes = np.random.default_rng(0).uniform(-1.5, 1.5, (4, 3))
    for a, b in zip(_kinematics(m, 0, qposes), _kinematics(bare, 0, qposes)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    d = mujoco.MjData(m)
    d.qpos[:] = qposes[1]
    mujoco.mj_kinematics(m, d)
    caps = [i for i in range(m.ngeom) if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    pairs = {tuple(sorted((m.geom_bodyid[i], m.body(m.geom_bodyid[i]).id))) for i in caps}
    assert len(caps) == 2 and len(pairs) == 2
    for i in caps:
        parent = m.geom_bodyid[i]
        child = [b for b in range(m.nbody) if m.body_parentid[b] == parent and b != parent][0]
        a, b = d.xpos[parent], d.xpos[child]
        np.testing.assert_allclose(d.geom_xpos[i], 0.5 * (a + b), atol=1e-12)  # centred on the link
        np.testing.assert_allclose(m.geom_size[i, 1], 0.5 * np.linalg.norm(b - a), atol=1e-12)
        np.testing.assert_allclose(m.geom_size[i, 0], 0.01)
    sphere = [i for i in range(m.ngeom) if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_SPHERE]
    np.testing.assert_allclose(d.geom_xpos[sphere[0]], d.site_xpos[0], atol=1e-12)
    # a spec is edited in place; leaves get spheres without ee; an unknown ee is named
    spec2 = mujoco.MjSpec.from_string(_TINY_XML)
    assert render.add_link_capsules(spec2) is spec2 and spec2.compile().ngeom == 3
    with pytest.raises(InvalidInputError, match="ee"):
        render.add_link_capsules(_TINY_XML, ee="nope")
    with pytest.raises(InvalidInputError, match="radius"):
        render.add_link_capsules(_TINY_XML, radius=-1.0)


def test_resample_motion_matches_linear_interpolation():
    t = np.arange(50) * 0.07  # 3.43 s
    q = np.stack([0.3 + 2.0 * t, -1.0 * t], axis=-1)  # linear in time: interpolation is exact
    out = render.resample_motion(q, dt=0.07, fps=30)
    n = int(np.floor(3.43 * 30 + 1e-9)) + 1
    assert out.shape == (n, 2) == (render.num_motion_frames(50, 0.07, 30), 2)
    tf = np.arange(n) / 30
    np.testing.assert_allclose(out, np.stack([0.3 + 2.0 * tf, -1.0 * tf], -1), atol=1e-12)
    held = render.resample_motion(q, dt=0.07, fps=30, num_frames=n + 5)
    np.testing.assert_allclose(held[n:], np.repeat(q[-1:], 5, axis=0))
    with pytest.raises(InvalidInputError, match="dt"):
        render.resample_motion(q, dt=0.0)
    with pytest.raises(InvalidInputError, match="q"):
        render.resample_motion(q[:, :, None], dt=0.1)


def test_settings_and_motions_are_validated():
    with pytest.raises(InvalidInputError, match="layout"):
        render.RenderSettings(layout="grid")
    with pytest.raises(InvalidInputError, match="width"):
        render.RenderSettings(width=2.5)
    robot = load_robot(_TINY_XML, ee="tip")
    with pytest.raises(InvalidInputError, match="motions"):
        render.render_motion("/nonexistent", robot, {}, 0.1)
    with pytest.raises(InvalidInputError, match=r"motions\['a'\]"):
        render.render_motion("/nonexistent", robot, {"a": np.zeros((5, 2))}, 0.1)


def test_without_gl_warns_and_says_why(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(render, "render_status", lambda backend=None: render.RenderStatus(False, None, "no GL (test)"))
    robot = load_robot(_TINY_XML, ee="tip")
    with pytest.warns(render.RenderWarning, match="no GL"):
        res = render.render_motion(tmp_path, robot, {"a": np.zeros((5, 3))}, 0.1, [0.2, 0.0, 0.4])
    assert not res.available and res.reason == "no GL (test)" and res.files == {}
    assert list(tmp_path.iterdir()) == []

    from jaxhybrid.paper import media

    with caplog.at_level(logging.WARNING, logger="jaxhybrid"):
        out = media.write_run_media(tmp_path, robot, {"a": np.zeros((5, 3))}, [0.2, 0.0, 0.4], 0.1)
    assert out["available"] is False and out["reason"] == "no GL (test)"  # no Python warning (errors here)
    assert any("no GL (test)" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)
    assert (tmp_path / "fig_hand_path_3d.png").stat().st_size > 0  # matplotlib only


def test_a_failing_backend_is_reported_with_its_error():
    # a real failure in the probe's child process: MuJoCo refuses an unknown MUJOCO_GL value
    st = render._probe.__wrapped__("no-such-gl")
    assert not st.available and st.backend == "no-such-gl"
    assert st.reason.startswith("MUJOCO_GL=no-such-gl:") and "MUJOCO_GL" in st.reason[len("MUJOCO_GL=no-such-gl:"):]
    with pytest.raises(InvalidInputError, match="backend"):
        render.render_status("glx")


def _status_or_skip():
    st = render.render_status()
    if not st.available:
        pytest.skip(f"no OpenGL backend works here: {st.reason}")
    return st


def _check_not_blank(frames):
    frames = np.asarray(frames, np.int32)[..., :3]
    assert frames.ndim == 4 and frames.shape[0] >= 3
    corner = frames[:, :6, -6:]  # sky in the top-right corner: the background
    background = np.median(corner.reshape(-1, 3), axis=0)
    robot = np.abs(frames - background).sum(-1) > 60  # pixels unlike the background
    assert (robot.mean(axis=(1, 2)) > 0.02).all()  # the robot covers a part of every frame
    moved = np.abs(frames[-1] - frames[0]).sum(-1) > 30
    assert moved.mean() > 0.002  # the arm moved between the first and the last frame
    assert (np.abs(np.diff(frames, axis=0)).sum(axis=(1, 2, 3)) > 0).sum() >= frames.shape[0] // 2


def test_short_clip_renders_moving_robot(tmp_path):
    st = _status_or_skip()

    robot = coman()
    q0 = robot.q_start
    q1 = q0.copy()
    q1[robot.joint_names.index("RShSag")] -= 0.9
    q1[robot.joint_names.index("RElbj")] -= 0.6
    u = np.linspace(0, 1, 11)[:, None]
    motion = q0 + u * (q1 - q0)  # 11 samples 0.02 s apart: 0.2 s, 7 frames at 30 fps
    goal = np.array([0.3, -0.25, 0.2])
    settings = render.RenderSettings(width=160, height=120)
    res = render.render_motion(tmp_path, robot, {"a": motion, "b": motion[::-1]}, 0.02, goal, settings=settings,
                               name="clip", return_frames=True)
    assert res.available and res.backend == st.backend and res.reason == ""
    assert res.num_frames == 7 and res.fps == 30.0 and res.render_s > 0 and res.wall_s >= res.render_s
    assert res.frames.shape == (7, 120, 160, 3)
    _check_not_blank(res.frames)
    gif = iio3.imread(res.files["gif"], index=None)
    assert gif.shape[:3] == (7, 120, 160)
    _check_not_blank(gif)
    dec = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "info", "-i", str(res.files["mp4"]), "-f", "rawvideo",
                          "-pix_fmt", "rgb24", "-"], capture_output=True, timeout=60, check=True)
    mp4 = np.frombuffer(dec.stdout, np.uint8).reshape(-1, 120, 160, 3)
    fps = float(re.search(r"([0-9.]+) fps", dec.stderr.decode()).group(1))
    assert b"h264" in dec.stderr
    assert fps == pytest.approx(30.0) and mp4.shape[1:3] == (120, 160) and mp4.shape[0] == 7
    _check_not_blank(mp4)
    png = iio3.imread(res.files["png"])
    assert png.shape == (120, 160, 3)
    # the two copies are different colours: the first motion's tint (blue) is on screen
    blue = (res.frames[..., 2].astype(int) - res.frames[..., 0] > 60).mean()
    assert blue > 0.005
    # tiled: one view per motion side by side; a model without visuals gets capsules on the fly
    tiny = load_robot(_TINY_XML, ee="tip")
    m = np.linspace([0, 0, 0], [1.0, -0.5, 0.8], 11)
    res2 = render.render_motion(tmp_path, tiny, {"x": m, "y": m[::-1]}, 0.02, [0.2, 0.1, 0.5], name="tiled",
                                settings=render.RenderSettings(width=96, height=72, layout="tiled",
                                                               outputs=("png",)), return_frames=True)
    assert res2.available and res2.frames.shape == (7, 72, 192, 3) and set(res2.files) == {"png"}
    _check_not_blank(res2.frames[:, :, :96])
    _check_not_blank(res2.frames[:, :, 96:])


def test_write_run_media(tmp_path):
    _status_or_skip()
    from jaxhybrid.paper import media

    robot = coman()
    q0 = robot.q_start
    q1 = q0 + np.linspace(-0.3, 0.3, robot.num_dofs)
    motion = np.linspace(q0, q1, 6)
    demos_x = np.stack([[robot.reference_fk_and_jacobian(q)[0] for q in motion]] * 2)
    seen = []
    out = media.write_run_media(tmp_path, robot, {"hybrid": motion, "theta0": motion[::-1]}, [0.3, -0.2, 0.2], 0.05,
                                demos_x=demos_x, progress=seen.append,
                                settings=render.RenderSettings(width=128, height=96))
    assert out["available"] is True and out["frames"] == 8 and out["fps"] == 30.0 and out["render_s"] > 0
    for key in ("motion.mp4", "motion.gif", "motion_frame.png", "fig_hand_path_3d.png"):
        assert (tmp_path / key).stat().st_size > 0
        assert key in {p.name for p in map(__import__("pathlib").Path, out["files"].values())}
    assert seen and any("render" in s for s in seen)
    json.dumps(out)  # JSON-ready for metrics.json
