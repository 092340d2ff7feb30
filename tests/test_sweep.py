"""``jaxhybrid sweep``: every combination in one vmapped call equals its own single-setting run."""

import copy
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid import cli
from jaxhybrid.methods import hybrid
from jaxhybrid.app import sweep
from jaxhybrid.app.config import defaults
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.search import SearchConfig, make_search_params, run_search
from tests.test_policy import _planar_demos

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def planar_cfg(tmp_path_factory):
    """The config of a tiny planar-arm problem on demonstration files (as the command line builds it)."""
    d = tmp_path_factory.mktemp("sweep")
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot, num=3)
    jh.save_npz(demos, d / "demos.npz")
    cfg = defaults()
    cfg["robot"].update(name="planar", start="demos")
    cfg["demos"].update(kind="files", name="files", path=str(d / "demos.npz"), num_steps=None)
    goal = (np.asarray(demos.cartesian[0, -1]) + [0.02, 0.0, 0.0]).round(4).tolist()
    cfg["task"].update(tau=None, goals=[goal])
    cfg["optimizer"].update(num_updates=3, num_rollouts=4)
    cfg["cost"].update(num_components=2)
    cfg["figures"] = False
    return cfg, d


def _reference_runs(cfg, axes):
    """Each combination run alone: its own policy fit (with its gamma and d_floor), its own
    SearchParams from make_search_params, run_search with jax.random.key(seed), no vmap."""
    robot = cli.make_robot(cfg)
    demos = cli.make_demos(cfg, robot)

    policies, out, single = {}, [], None
    for combo in sweep.combinations(axes):
        pkey = (tuple(combo["gamma"]), combo["d_floor"])
        if pkey not in policies:
            c2 = copy.deepcopy(cfg)
            c2["cost"].update(gamma=combo["gamma"], d_floor=combo["d_floor"])
            policies[pkey] = cli.make_policy(c2, robot, demos)
        pol = policies[pkey]
        if single is None:  # kinematics, null space and static settings are the same for every policy

            @jax.jit
            def single(key, model, goal, sparams, hparams, _p=pol):
                problem = hybrid.make_problem(model, goal, _p.config)
                cost = lambda th: hybrid.batch_cost(_p.kin, model, problem, th, _p.nullspace, hparams,  # noqa: E731
                                                    _p.config)
                theta, trace = run_search(key, cost, jnp.zeros(_p.nullspace.num_params), sparams,
                                          SearchConfig(int(cfg["optimizer"]["num_rollouts"]),
                                                       int(cfg["optimizer"]["num_updates"])))
                res = hybrid.evaluate_rollout(_p.kin, model, problem, theta, _p.nullspace, hparams, _p.config)
                return theta, res.cost.total, res.goal_error, trace.ess[-1], res.q, jnp.stack(
                    [res.cost.mismatch, res.cost.limits, res.cost.smoothness])

        sp = make_search_params(pol.nullspace.num_params, c=combo["c"], sigma_eps=combo["sigma_eps"])
        sp = jax.tree.map(lambda a: jnp.asarray(a, float), sp)  # as the hybrid method does
        out.append(jax.device_get(single(jax.random.key(combo["seeds"]), pol.model, jnp.asarray(combo["goals"], float),
                                         sp, pol.params)))
    return out, policies


def test_every_combination_equals_its_single_setting_run(planar_cfg):
    """In float64, where the comparison is not blurred by float32 rounding (the D floor 1e-4 makes
    precisions of ~1e8, so a float32 cost differs in its 6th digit between two compiled programs)."""
    with jax.enable_x64(True):
        _check_every_combination(planar_cfg)


def _check_every_combination(planar_cfg):
    cfg, _ = planar_cfg
    cfg = copy.deepcopy(cfg)
    goal = cfg["task"]["goals"][0]
    cfg["sweep"] = {"c": [1.0, 10.0], "sigma_eps": [1e-4, 4e-4], "gamma": [[0.01, 0.1, 1.0], [0.1, 0.0, 1.0]],
                    "d_floor": [1e-4, 1e-2], "seeds": [0, 3], "goals": [goal, [goal[0] - 0.03, goal[1], goal[2]]],
                    "batch_size": 24}  # 64 combinations in 3 calls (the last padded)
    axes = sweep.sweep_axes(cfg)
    robot = cli.make_robot(cfg)
    policy = cli.make_policy(cfg, robot, cli.make_demos(cfg, robot))
    grid = sweep.make_grid(axes, policy.nullspace.num_params)
    traces = []
    one = sweep.make_sweep_fn(policy.kin, policy.model, policy.nullspace, policy.params, policy.config,
                              SearchConfig(4, 3), jnp.asarray(np.broadcast_to(policy.model.q_demo_mean, (2, *policy.model.q_demo_mean.shape))),
                              sweep.floor_precisions(policy.model, axes["d_floor"]))

    def counted(combo):
        traces.append(1)
        return one(combo)

    outcome, timing = sweep.run_sweep(counted, grid, batch=24, progress=lambda s: None)
    assert len(traces) == 1 and timing.num_batches == 3 and timing.num_combinations == 64  # one compile
    refs, policies = _reference_runs(cfg, axes)
    assert len(policies) == 4
    for i, (theta, cost, goal_error, ess, q, parts) in enumerate(refs):
        assert outcome.theta.dtype == np.float64
        np.testing.assert_allclose(outcome.theta[i], theta, rtol=1e-9, atol=1e-12, err_msg=f"combination {i}")
        np.testing.assert_allclose(outcome.final_cost[i], cost, rtol=1e-9, err_msg=f"combination {i}")
        np.testing.assert_allclose(outcome.goal_error[i], goal_error, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(outcome.ess_last[i], ess, rtol=1e-9)
        rms = np.sqrt(np.mean((q - np.asarray(policy.model.q_demo_mean)) ** 2))
        np.testing.assert_allclose(outcome.joint_rms[i], rms, rtol=1e-9)
        np.testing.assert_allclose(outcome.final_parts[i], parts, rtol=1e-9, err_msg=f"combination {i}")
    np.testing.assert_allclose(np.sum(outcome.final_parts * np.asarray(grid.gamma), axis=-1), outcome.final_cost, rtol=1e-9)
    # the axes really change the result (no axis silently ignored)
    costs = outcome.final_cost.reshape(2, 2, 2, 2, 2, 2)
    for axis in range(6):
        assert np.ptp(costs, axis=axis).max() > 0, sweep.AXES[axis]


def test_sweep_command_writes_one_row_per_combination(planar_cfg, tmp_path):
    cfg, _ = planar_cfg
    cfg = copy.deepcopy(cfg)
    cfg["sweep"] = {"c": [1, 3, 10], "seeds": [0, 1], "d_floor": [], "batch_size": 0}
    res = cli.sweep_command(cfg, str(tmp_path), progress=lambda s: None)
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["format"] == "jaxhybrid-sweep" and data["reference"] == "demo_mean"
    rows = data["rows"]
    assert [(r["c"], r["seed"]) for r in rows] == [(c, s) for c in (1.0, 3.0, 10.0) for s in (0, 1)]
    assert all(r["d_floor"] == cfg["cost"]["d_floor"] and r["sigma_eps"] == cfg["optimizer"]["sigma_eps"] for r in rows)
    assert data["timing"]["combinations"] == 6 and data["timing"]["rollouts"] == 6 * 5 * 3
    assert data["timing"]["compile_s"] > 0 and data["versions"]["jax"] == jax.__version__
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(lines) == 7 and lines[0].startswith("combination,c,sigma_eps") and lines[0].endswith("final_J_e,final_J_l,final_J_s")
    assert res["rows"] == rows
    summary = json.loads((tmp_path / "metrics.json").read_text())  # marks the job finished
    assert summary["combinations"] == 6 and summary["lowest_final_cost"]["final_cost"] == min(r["final_cost"] for r in rows)
    gamma = np.asarray(cfg["cost"]["gamma"])
    for r in rows:
        assert r["goal_error_mm"] < 1.0 and r["final_cost"] <= r["initial_cost"] * 1.5
        np.testing.assert_allclose(gamma @ [r["final_J_e"], r["final_J_l"], r["final_J_s"]], r["final_cost"], rtol=1e-5)
        assert 1.0 <= r["ess_last"] <= 4.0


@pytest.mark.parametrize("section, field", [
    ({"c": ["abc"]}, "sweep.c"), ({"c": 3.0}, "sweep.c"), ({"c": [-1.0]}, "sweep.c"), ({"c": [True]}, "sweep.c"),
    ({"sigma_eps": [0.0]}, "sweep.sigma_eps"), ({"gamma": [[1.0, 2.0]]}, "sweep.gamma"),
    ({"gamma": [1.0, 2.0, 3.0]}, "sweep.gamma"), ({"d_floor": [float("nan")]}, "sweep.d_floor"),
    ({"seeds": [1.5]}, "sweep.seeds"), ({"seeds": [-1]}, "sweep.seeds"), ({"goals": [[0.1, 0.2]]}, "sweep.goals"),
    ({"batch_size": -2}, "sweep.batch_size"), ({"typo": [1]}, "sweep.typo"), ({"goals": []}, "sweep.goals"),
])
def test_bad_sweep_values_name_the_setting_before_anything_is_built(planar_cfg, monkeypatch, tmp_path, section, field):
    cfg, _ = planar_cfg
    cfg = copy.deepcopy(cfg)
    cfg["sweep"] = section
    if field == "sweep.goals" and section == {"goals": []}:
        cfg["task"]["goals"] = []  # empty where not allowed: no goal at all

    def built(*a, **k):
        raise AssertionError("built before validating")

    monkeypatch.setattr(cli, "make_robot", built)
    monkeypatch.setattr(sweep, "run_sweep", built)
    with pytest.raises(InvalidInputError) as err:
        cli.sweep_command(cfg, str(tmp_path), progress=lambda s: None)
    assert err.value.field == field


# the run's shared compilation cache (conftest.py: locked, so every process may use it), not ~/.cache
_CACHE = os.environ.get("JAXHYBRID_TEST_CACHE") or tempfile.mkdtemp(prefix="jaxhybrid_sweep_cache_")


def _jaxhybrid(args, cwd):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO), JAXHYBRID_CACHE_DIR=_CACHE)
    return subprocess.run([sys.executable, "-m", "jaxhybrid.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def test_sweep_from_the_command_line(planar_cfg):
    cfg, d = planar_cfg
    goal = cfg["task"]["goals"][0]
    common = ["robot=custom", "robot.name=planar", "robot.start=demos", "demos=files", f"demos.path={d / 'demos.npz'}",
              "demos.num_steps=null", "task.tau=null", f"task.goals=[{goal}]", "optimizer.num_updates=2",
              "optimizer.num_rollouts=4", "cost.num_components=2"]
    bad = _jaxhybrid(["sweep", *common, "sweep.c=[abc]"], cwd=d)
    assert bad.returncode != 0 and "sweep.c" in bad.stderr
    out = d / "cli_sweep"
    res = _jaxhybrid(["sweep", *common, "sweep.c=[1,3]", "sweep.d_floor=[1e-4,1e-2]", f"hydra.run.dir={out}"], cwd=d)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [(r["c"], r["d_floor"]) for r in rows] == [(1.0, 1e-4), (1.0, 1e-2), (3.0, 1e-4), (3.0, 1e-2)]
    assert (out / ".hydra" / "config.yaml").is_file() and "[sweep] compiled" in (out / "sweep.log").read_text()
