"""``jaxhybrid view RUN_FOLDER``: the viewer where a display exists, the run's video (or a rendered one)
elsewhere, and a clear error for a folder that holds no run. Tests have no display: the viewer is faked."""

import json

import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid import cli
from jaxhybrid.app import render
from jaxhybrid.errors import InvalidInputError


@pytest.fixture
def run_folder(tmp_path):
    """A finished run's folder as ``jaxhybrid run`` leaves it (trajectories.npz, metrics.json, .hydra/),
    started in ``tmp_path/start`` with the robot's model file given relatively."""
    start = tmp_path / "start"
    start.mkdir()
    (start / "arm.xml").write_text(jh.kinematics.robot.planar_xml(3))
    robot = jh.load_robot(start / "arm.xml", ee="ee")
    folder = start / "outputs" / "run"
    (folder / ".hydra").mkdir(parents=True)
    n = 12
    s = np.linspace(0.0, 1.0, n)[:, None]
    q = {"hybrid": np.asarray(robot.q_start) + s * [0.5, -0.3, 0.2], "theta0": np.asarray(robot.q_start) + s * [0.4, -0.2, 0.1]}
    ee = {m: np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in v]) for m, v in q.items()}
    arrays = {"goals": ee["hybrid"][-1][None], "time_s": np.arange(n) * 0.1, "joint_names": np.asarray(robot.joint_names)}
    for m in q:
        arrays[f"{m}/q"], arrays[f"{m}/ee"] = q[m][None], ee[m][None]
    cli.write_trajectories(folder, arrays, list(q))
    settings = {"robot": {"name": "planar", "path": "arm.xml", "ee": "ee", "joints": None, "data_root": None}}
    (folder / "metrics.json").write_text(json.dumps({"settings": settings, "methods": {}}))
    (folder / ".hydra" / "hydra.yaml").write_text(f"hydra:\n  runtime:\n    cwd: {start}\n")
    return folder, q


@pytest.fixture
def headless(monkeypatch, tmp_path):
    monkeypatch.setattr(cli, "_has_display", lambda: False)
    monkeypatch.chdir(tmp_path)  # elsewhere than the run started: the model file is found all the same


def test_headless_names_the_runs_video(run_folder, headless, capsys):
    folder, _ = run_folder
    (folder / "motion.mp4").write_bytes(b"video")
    assert cli.view_main([str(folder)]) == 0
    assert f"the run's video is {folder / 'motion.mp4'}" in capsys.readouterr().out


def test_headless_picks_the_video_of_the_goal(run_folder, headless, capsys):
    folder, _ = run_folder
    for g in (0, 1):
        (folder / f"media_goal{g}").mkdir()
        (folder / f"media_goal{g}" / "motion.mp4").write_bytes(b"video")
    assert cli.view_run(folder, goal=0, say=lambda s: None) == folder / "media_goal0" / "motion.mp4"


def test_headless_without_a_video_nor_opengl_says_why(run_folder, headless, monkeypatch, capsys):
    folder, _ = run_folder
    monkeypatch.setattr(render, "render_status", lambda backend=None: render.RenderStatus(False, None, "no GL here"))
    assert cli.view_main([str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"RUN_FOLDER: no display and no video in {folder}" in err and "no GL here" in err
    assert "trajectories.npz" in err


def test_headless_without_a_video_renders_one(run_folder, headless):
    if not render.render_status().available:
        pytest.skip(f"no offscreen OpenGL here: {render.render_status().reason}")
    folder, _ = run_folder
    said = []
    video = cli.view_run(folder, method="theta0", say=said.append)
    assert video == folder / "view_theta0_goal0.mp4" and video.stat().st_size > 0
    assert "theta0 opaque, hybrid translucent" in said[-1]
    assert cli.view_run(folder, method="theta0", say=said.append) == video  # the second time: the same file


def test_a_folder_without_a_run_is_refused_naming_it(tmp_path, capsys):
    assert cli.view_main([str(tmp_path)]) == 2
    assert f"RUN_FOLDER: {tmp_path} holds no jaxhybrid run" in capsys.readouterr().err
    assert cli.view_main([str(tmp_path / "missing")]) == 2
    assert f"RUN_FOLDER: {tmp_path / 'missing'} is not a folder" in capsys.readouterr().err
    (tmp_path / "checkpoint.npz").write_bytes(b"")
    with pytest.raises(InvalidInputError, match="unfinished run"):
        cli.view_run(tmp_path)


def test_a_parent_folder_names_the_runs_inside(run_folder, capsys):
    folder, _ = run_folder
    assert cli.view_main([str(folder.parent)]) == 2
    assert f"runs inside it: {folder}" in capsys.readouterr().err


def test_unknown_method_or_goal_is_refused(run_folder, headless):
    folder, _ = run_folder
    with pytest.raises(InvalidInputError, match="method: 'nope' is not in this run; it has hybrid, theta0"):
        cli.view_run(folder, method="nope")
    with pytest.raises(InvalidInputError, match=r"goal: must be a goal index in 0..0, got 2"):
        cli.view_run(folder, goal=2)
    with pytest.raises(InvalidInputError, match="viewer: no display"):
        cli.view_run(folder, viewer=True)


def test_with_a_display_the_viewer_replays_the_motion(run_folder, monkeypatch, tmp_path):
    import mujoco
    import mujoco.viewer

    folder, q = run_folder
    shown = []

    class FakeViewer:  # what launch_passive returns, with a window that stays open for two passes
        def __init__(self, m, d):
            self.m, self.d, self.user_scn = m, d, mujoco.MjvScene(m, maxgeom=10)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def lock(self):
            import contextlib

            return contextlib.nullcontext()

        def is_running(self):
            return len(shown) < 2 * len(q["hybrid"])

        def sync(self):
            shown.append(self.d.qpos.copy())

    monkeypatch.setattr(cli, "_has_display", lambda: True)
    monkeypatch.setattr(mujoco.viewer, "launch_passive", FakeViewer)
    monkeypatch.setattr("time.sleep", lambda s: None)
    robot = jh.load_robot(folder.parent.parent / "arm.xml", ee="ee")
    assert cli.view_run(folder, say=lambda s: None) is None
    expected = np.stack([robot.full_qpos(qk) for qk in q["hybrid"]])
    np.testing.assert_allclose(np.stack(shown), np.concatenate([expected, expected]), atol=1e-12)  # it loops
    shown.clear()
    cli.view_run(folder, method="theta0", loop=False, say=lambda s: None)
    assert len(shown) == len(q["theta0"])  # --once
