"""What a ``jaxhybrid run`` on a user's robot leaves in its folder: figures for any robot, a video where
offscreen OpenGL works (else one line saying why), and a folder named after the robot and the task."""

import json
from pathlib import Path

import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid import cli
from jaxhybrid.app import figures, render
from jaxhybrid.errors import InvalidInputError
from tests.test_policy import _planar_demos

REPO = Path(__file__).resolve().parents[1]
METHODS = ["theta0", "joint_prior"]


def _overrides(d: Path, goal) -> list:
    return ["robot=custom", "robot.name=planar3", f"robot.path={d / 'arm.xml'}", "robot.ee=ee", "robot.start=demos",
            "demos=files", f"demos.path={d / 'demos.npz'}", "demos.num_steps=null", "task.tau=null",
            f"task.goals=[{goal}]", f"methods=[{','.join(METHODS)}]", "optimizer.num_updates=2",
            "optimizer.num_rollouts=4", "cost.num_components=2"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One tiny custom-robot run (3-joint planar arm, self-made demos), figures and media on (the defaults)."""
    d = tmp_path_factory.mktemp("user")
    (d / "arm.xml").write_text(jh.kinematics.robot.planar_xml(3))
    demos = _planar_demos(jh.planar_arm(3), num=3)
    jh.save_npz(demos, d / "demos.npz")
    goal = (demos.cartesian[0, -1] + [0.02, 0.0, 0.0]).round(4).tolist()
    cfg = cli.compose_config("run", _overrides(d, goal))
    assert cfg["figures"] is True and cfg["media"] is True  # the defaults
    lines = []
    out = d / "run"
    metrics = cli.adapt_goals(cfg, out, progress=lines.append)
    return out, metrics, lines


def _png_size(path: Path) -> tuple:
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def test_a_custom_robot_run_writes_both_figures(run):
    out, metrics, lines = run
    for name in ("fig_joints.png", "fig_hand_paths.png"):
        path = out / name
        assert path.is_file() and path.stat().st_size > 40_000, name  # drawn, not an empty canvas
        w, h = _png_size(path)
        assert w > 600 and h > 300, (name, w, h)
    assert metrics["figures"]["files"] == ["fig_joints.png", "fig_hand_paths.png"]
    assert metrics["figures"]["failed"] == {}
    assert any(ln.startswith("[figures] fig_joints.png, fig_hand_paths.png written") for ln in lines), lines
    assert not list(out.glob(".*.tmp"))  # written atomically: no temporary file left
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["figures"]["files"] == metrics["figures"]["files"]
    traj = np.load(out / "trajectories.npz")
    assert traj["adapted_path"].shape == (1, traj["time_s"].shape[0], 3)  # the path the figure draws is kept


def test_a_custom_robot_run_writes_the_video_or_says_why_not(run):
    out, metrics, lines = run
    media = metrics["media"]
    said = [ln for ln in lines if ln.startswith("[media]")]
    assert len(said) == 1, lines
    if render.render_status().available:
        assert media["available"] is True, media
        video = out / "motion_goal0.mp4"
        assert video.is_file() and video.stat().st_size > 2_000
        assert (out / "motion_goal0_frame.png").is_file()
        assert 2 <= media["frames"] <= 61 and (media["width"], media["height"]) == (480, 360)  # cheap
        assert "motion_goal0.mp4" in said[0] and "theta0, joint_prior" in said[0]
        assert cli.view_run(out, viewer=False, say=lambda s: None) == video  # `jaxhybrid view` finds it
    else:
        assert media["available"] is False and media["reason"]
        assert said[0] == f"[media] no video: {media['reason']}"
        assert not list(out.glob("*.mp4"))


def test_without_offscreen_gl_the_video_is_skipped_in_one_line(run, monkeypatch):
    out, _, _ = run
    monkeypatch.setattr(render, "render_status", lambda backend=None: render.RenderStatus(False, None, "no GL (test)"))
    with np.load(out / "trajectories.npz") as f:
        arrays = {k: f[k] for k in f.files}
    robot = cli.make_robot({"robot": {"name": "planar3", "path": str(out.parent / "arm.xml"), "ee": "ee"}})
    lines = []
    res = cli.run_video(out / "no_gl", robot, arrays, METHODS, progress=lines.append)
    assert res["available"] is False and res["reason"] == "no GL (test)"
    assert lines == ["[media] no video: no GL (test)"]
    assert not (out / "no_gl").exists() or not list((out / "no_gl").iterdir())


def _run_dir(overrides) -> str:
    from hydra import compose, initialize_config_dir

    cli._register()
    with initialize_config_dir(config_dir=str(REPO / "jaxhybrid" / "configs"), version_base="1.3"):
        return str(compose("run", overrides=overrides, return_hydra_config=True).hydra.run.dir)


def test_the_run_folder_is_named_after_robot_and_task():
    assert _run_dir(["robot=custom", "robot.name=planar3"]).startswith("outputs/planar3_handshake/")
    assert _run_dir([]).startswith("outputs/coman_handshake/")  # the paper's default
    assert _run_dir(["task=striking"]).startswith("outputs/coman_striking/")
    assert _run_dir(["robot=sawyer", "demos=sawyer_pouring", "task=sawyer_pouring"]).startswith("outputs/sawyer_pouring/")
    assert cli.run_folder_name("my arm/v2", "reach") == "my_arm_v2_reach"  # safe as a folder name


def test_figures_refuse_mismatched_arrays_naming_the_argument(tmp_path):
    t = np.linspace(0.0, 1.0, 10)
    with pytest.raises(InvalidInputError, match=r"motions\['a'\].*10 samples"):
        figures.joints_figure(tmp_path / "j.png", t, {"a": np.zeros((1, 9, 3))})
    with pytest.raises(InvalidInputError, match="goals"):
        figures.hand_paths_figure(tmp_path / "h.png", t, {"a": np.zeros((2, 10, 3))}, np.zeros((1, 3)))
    assert not list(tmp_path.iterdir())
