"""The cluster path, exercised locally: a multirun through hydra's ``submitit_local`` launcher.

``submitit_slurm`` runs the same job function (docs/sweeps.md), so a multirun that works here -
each job folder with its own log, config, result, or error - is the cluster path minus the queue.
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

pytest.importorskip("hydra_plugins.hydra_submitit_launcher")

REPO = Path(__file__).resolve().parents[1]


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


def test_submitit_local_multirun_works_like_the_default_launcher(tmp_path):
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot, num=3)
    jh.save_npz(demos, tmp_path / "demos.npz")
    goal = (demos.cartesian[0, -1] + [0.02, 0.0, 0.0]).round(4).tolist()
    tiny = ["robot=custom", "robot.name=planar", "robot.start=demos", "demos=files", f"demos.path={tmp_path / 'demos.npz'}",
            "demos.num_steps=null", "task.tau=null", f"task.goals=[{goal}]", "optimizer.num_updates=2",
            "optimizer.num_rollouts=4", "cost.num_components=2", "figures=false", "methods=[hybrid,theta0]"]
    # first the job through the default launcher, alone: it compiles every program of the job into a
    # fresh compilation cache. The launcher's jobs below run at once and JAX's cache has no
    # cross-process lock, so they must only read it: they need no program the single run did not
    # write (the same job; c is a traced argument, and the bad job stops before the search), an entry
    # is never rewritten, and without a size limit a read writes nothing.
    cache = tmp_path / "jit"
    single = tmp_path / "single"
    res = _jaxhybrid(["run", *tiny, "optimizer.c=3", f"hydra.run.dir={single}"], cwd=tmp_path, cache=cache)
    assert res.returncode == 0, res.stderr[-3000:]
    ref = json.loads((single / "metrics.json").read_text())
    written = sorted(p.relative_to(cache) for p in cache.rglob("*"))
    assert written

    sweep_dir = tmp_path / "multirun"
    # two tiny jobs, one of them with a bad setting: the other must finish all the same
    res = _jaxhybrid(["run", "-m", "hydra/launcher=submitit_local", *tiny, "optimizer.c=3,-1",
                      f"hydra.sweep.dir={sweep_dir}"], cwd=tmp_path, cache=cache)
    # the sweep ran to its end, and its exit status says a job failed, naming that job's folder
    assert res.returncode == 1, res.stderr[-3000:]
    assert "1 job(s) of the multirun failed" in res.stderr
    assert "Submitit 'local' sweep" in res.stdout + res.stderr
    jobs = _job_by_c(sweep_dir)
    assert set(jobs) == {"3", "-1"}
    good, bad = jobs["3"], jobs["-1"]
    for job in (good, bad):  # each job folder: its own config and log
        assert (job / ".hydra" / "config.yaml").is_file() and (job / "run.log").is_file()
    metrics = json.loads((good / "metrics.json").read_text())
    assert set(metrics["methods"]) == {"hybrid", "theta0"}
    assert "[hybrid]" in (good / "run.log").read_text()
    assert not (good / "error.txt").exists() and not (bad / "metrics.json").exists()
    assert "method.c" in (bad / "error.txt").read_text() and "method.c" in (bad / "run.log").read_text()
    assert str(bad) in res.stderr and str(good) not in res.stderr
    assert list((sweep_dir / ".submitit").glob("*/*_log.out"))  # submitit's own per-job logs
    assert sorted(p.relative_to(cache) for p in cache.rglob("*")) == written  # the jobs only read the cache

    # the same job through the default launcher gave the same result (CPU: bitwise)
    for name in ("hybrid", "theta0"):
        for k in ("cost", "goal_error_mm", "joint_rms_to_demo_mean_deg"):
            np.testing.assert_array_equal(metrics["methods"][name][k], ref["methods"][name][k], err_msg=f"{name}.{k}")

    # and the summary of that multirun lists the failed job with its error
    assert collect.main([str(sweep_dir), "--against", "optimizer.c", "--out", str(tmp_path / "summary")]) == 0
    md = (tmp_path / "summary" / "summary.md").read_text()
    assert "Failed jobs (1)" in md and "method.c" in md
    rows = (tmp_path / "summary" / "summary.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 and rows[0].startswith("job,optimizer.c,goal,method")
