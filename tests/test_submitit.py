"""``jaxhybrid run`` on a user's robot and demonstration files, and the cluster path exercised locally: a
multirun of the same job through hydra's ``submitit_local`` launcher.

``submitit_slurm`` runs the same job function (docs/sweeps.md), so a multirun that works here -
each job folder with its own log, config, result, or error - is the cluster path minus the queue.
One default-launcher run is both the subject of the user-run test and the submitit jobs' reference
(a command-line run is a fresh process that compiles its programs again).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import jaxhybrid as jh
from jaxhybrid.app import collect
from tests.test_policy import _planar_demos

REPO = Path(__file__).resolve().parents[1]
METHODS = ("hybrid", "theta0", "joint_prior")


def _jaxhybrid(args, cwd, cache):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO), JAXHYBRID_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-m", "jaxhybrid.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)


def _job_by_c(folder: Path) -> dict:
    jobs = {}
    for job in folder.iterdir():
        if (job / ".hydra" / "overrides.yaml").is_file():
            over = dict(o.split("=", 1) for o in yaml.safe_load((job / ".hydra" / "overrides.yaml").read_text()))
            jobs[over["optimizer.c"]] = job
    return jobs


@pytest.fixture(scope="module")
def user_run(tmp_path_factory):
    """A tiny ``jaxhybrid run`` through the default launcher on a user's robot file and demonstration
    file, run from their folder into a fresh compilation cache: (folder, job arguments, demos, the run's
    folder, its process result, its cache folder)."""
    d = tmp_path_factory.mktemp("user")
    robot = jh.planar_arm(3)
    (d / "arm.xml").write_text(jh.kinematics.robot.planar_xml(3))
    demos = _planar_demos(robot, num=3)
    jh.save_npz(demos, d / "demos.npz")
    goal = (demos.cartesian[0, -1] + [0.02, 0.0, 0.0]).round(4).tolist()
    job = ["robot=custom", "robot.name=planar", "robot.start=demos", f"robot.path={d / 'arm.xml'}", "robot.ee=ee",
           "demos=files", f"demos.path={d / 'demos.npz'}", "demos.num_steps=null", "task.tau=null",
           f"task.goals=[{goal}]", "optimizer.num_updates=2", "optimizer.num_rollouts=4", "cost.num_components=2",
           "figures=false", f"methods=[{','.join(METHODS)}]"]
    out, cache = d / "run", d / "jit"
    res = _jaxhybrid(["run", *job, f"hydra.run.dir={out}"], cwd=d, cache=cache)
    return d, job, demos, out, res, cache


def test_run_on_a_users_robot_and_demos_from_another_folder(user_run):
    _, _, demos, out, res, _ = user_run
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["methods"]) == set(METHODS)
    for name, v in m["methods"].items():
        assert max(v["goal_error_mm"]) < 1.0, name
    assert m["policy"]["tau"] == pytest.approx(2.0)
    assert (out / "policy.npz").is_file() and (out / ".hydra" / "config.yaml").is_file()
    log = (out / "run.log").read_text()
    assert "[hybrid]" in log  # the run's story is in hydra's log
    assert "results (median over goals):" in log and "| joint_prior |" in log  # it ends with a table
    loaded = jh.HybridPolicy.load(out / "policy.npz")
    assert loaded.num_dofs == 3
    traj = np.load(out / "trajectories.npz")
    for name in METHODS:  # every method's executed motion is kept
        assert traj[f"{name}/q"].shape == (1, traj["time_s"].shape[0], 3)
        csv = np.loadtxt(out / "trajectories" / f"{name}_goal0.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(csv[:, 1:4], traj[f"{name}/q"][0], rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(csv[-1, 4:7], m["goals"][0], atol=1e-3)  # the hand ends at the goal


def test_submitit_local_multirun_works_like_the_default_launcher(user_run):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    d, job, _, single, res, cache = user_run
    assert res.returncode == 0, res.stderr[-3000:]
    ref = json.loads((single / "metrics.json").read_text())
    # the default-launcher run, alone, compiled every program of the job into its fresh cache. The
    # launcher's jobs below run at once and JAX's cache has no cross-process lock, so they must only
    # read it: they need no program the single run did not write (the same job; c is a traced argument,
    # and the bad job stops before the search), an entry is never rewritten, and without a size limit a
    # read writes nothing.
    written = sorted(p.relative_to(cache) for p in cache.rglob("*"))
    assert written

    sweep_dir = d / "multirun"
    # two tiny jobs, one of them with a bad setting: the other must finish all the same
    res = _jaxhybrid(["run", "-m", "hydra/launcher=submitit_local", *job, "optimizer.c=3,-1",
                      f"hydra.sweep.dir={sweep_dir}"], cwd=d, cache=cache)
    # the sweep ran to its end, and its exit status says a job failed, naming that job's folder
    assert res.returncode == 1, res.stderr[-3000:]
    assert "1 job(s) of the multirun failed" in res.stderr
    assert "Submitit 'local' sweep" in res.stdout + res.stderr
    jobs = _job_by_c(sweep_dir)
    assert set(jobs) == {"3", "-1"}
    good, bad = jobs["3"], jobs["-1"]
    for folder in (good, bad):  # each job folder: its own config and log
        assert (folder / ".hydra" / "config.yaml").is_file() and (folder / "run.log").is_file()
    metrics = json.loads((good / "metrics.json").read_text())
    assert set(metrics["methods"]) == set(METHODS)
    assert "[hybrid]" in (good / "run.log").read_text()
    assert not (good / "error.txt").exists() and not (bad / "metrics.json").exists()
    assert "method.c" in (bad / "error.txt").read_text() and "method.c" in (bad / "run.log").read_text()
    assert str(bad) in res.stderr and str(good) not in res.stderr
    assert list((sweep_dir / ".submitit").glob("*/*_log.out"))  # submitit's own per-job logs
    assert sorted(p.relative_to(cache) for p in cache.rglob("*")) == written  # the jobs only read the cache

    # the same job through the default launcher (c = 3, its default) gave the same result (CPU: bitwise)
    assert ref["settings"]["optimizer"]["c"] == 3
    for name in METHODS:
        for k in ("cost", "goal_error_mm", "joint_rms_to_demo_mean_deg"):
            np.testing.assert_array_equal(metrics["methods"][name][k], ref["methods"][name][k], err_msg=f"{name}.{k}")

    # and the summary of that multirun lists the failed job with its error
    assert collect.main([str(sweep_dir), "--against", "optimizer.c", "--out", str(d / "summary")]) == 0
    md = (d / "summary" / "summary.md").read_text()
    assert "Failed jobs (1)" in md and "method.c" in md
    rows = (d / "summary" / "summary.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 and rows[0].startswith("job,optimizer.c,goal,method")
