"""The main command end to end at a tiny size: hydra composition, figures, metrics.json."""

import json
from pathlib import Path

import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.paper.experiment import DEFAULTS, merge, run_experiment

REPO = Path(__file__).resolve().parents[1]
TINY = {
    "task": {"num_steps": 120},
    "optimizer": {"num_runs": 2, "num_updates": 6, "num_rollouts": 4, "chunk": 3},
    "gradient": {"num_steps": 6},
    "cmaes": {"population": 4},
    "media": False,  # the video has its own tests (test_render); here write_media is checked with a stand-in
}
# the gradient variant and CMA-ES have their own tests (test_search, test_hybrid); here they only
# add compile time, so the end-to-end run leaves them out and the optimiser figure shows the search
FAST = {**TINY, "gradient": {"enabled": False}, "cmaes": {"enabled": False}}


def test_tiny_experiment_writes_figures_and_metrics(tmp_path, monkeypatch):
    import jax

    from jaxhybrid.methods import hybrid
    from jaxhybrid.paper import experiment

    lines = []
    st = experiment.optimise(experiment.prepare(FAST, tmp_path, progress=lines.append), progress=lines.append)
    metrics = experiment.write(st, experiment.evaluate(st), progress=lines.append)
    # the one compiled evaluation call, sliced into runs / theta = 0 / Fig. 4's evolution, against
    # a rollout per (goal, theta) on its own
    rollout = jax.jit(lambda p, th: hybrid.evaluate_rollout(st.kin, st.model, p, th, st.nspace, st.params, st.hconfig))
    one = lambda p, th: rollout(p, np.asarray(th, np.float32))  # noqa: E731  (one argument type: one compile)
    pick = experiment.evolution_updates(st.num_updates)
    for g in range(st.num_goals):
        prob = jax.tree.map(np.asarray, jax.tree.map(lambda a: a[g], st.problems))
        for r in range(st.num_runs):
            ref = one(prob, st.theta[g, r])
            np.testing.assert_allclose(st.final.cost.total[g, r], ref.cost.total, rtol=1e-4)
            np.testing.assert_allclose(st.final.q[g, r], ref.q, atol=1e-5)
        ref0 = one(prob, np.zeros(st.nspace.num_params, np.float32))
        np.testing.assert_allclose(st.initial.cost.total[g], np.full(st.num_runs, ref0.cost.total), rtol=1e-4)
        ref_evo = one(prob, st.theta_hist[g, 0, pick[-1]])
        np.testing.assert_allclose(st.evolution.q[g, -1], ref_evo.q, atol=1e-5)
        # the parts of J per update: those of the traced mean theta, weighted by gamma into the traced cost
        np.testing.assert_allclose(st.parts_curve[g, 0, pick[-1]], [ref_evo.cost.mismatch, ref_evo.cost.limits,
                                                                    ref_evo.cost.smoothness], rtol=1e-4)
        np.testing.assert_allclose(st.parts_curve[g] @ np.asarray(st.cfg["cost"]["gamma"]), st.cost_curve[g], rtol=1e-5)
    ck = experiment.checkpoint.load(tmp_path / "checkpoint.npz", experiment.config_hash(FAST))
    assert ck.stages["search"]["done"] and ck.stages["search"]["chunk"] == 2
    np.testing.assert_array_equal(ck.arrays["search/theta"], np.asarray(st.theta))
    np.testing.assert_array_equal(ck.arrays["search/trace/cost"], st.cost_curve)
    np.testing.assert_array_equal(ck.arrays["search/trace/parts"], st.parts_curve)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["goals"].keys() == metrics["goals"].keys() == {"goal0", "goal1"}
    # the recommended method runs beside the paper's: its scores are those of the registry method on its own
    from jaxhybrid.methods.registry import MethodContext, MethodSettings, get_method

    ctx = MethodContext(st.kin, st.nspace, st.params, st.hconfig, MethodSettings())
    fusion = jax.jit(lambda p: get_method("fusion")(ctx, st.model, p, jax.random.key(0)))
    for g in range(st.num_goals):
        own = fusion(jax.tree.map(lambda a: a[g], st.problems))
        got = saved["goals"][f"goal{g}"]["fusion"]
        assert got["goal_error_mm"] == pytest.approx(float(own.goal_error) * 1e3, abs=1e-3)
        want = np.degrees(np.sqrt(np.mean((np.asarray(own.q) - st.truth_q[g]) ** 2)))
        assert got["joint_rms_to_teacher_deg"] == pytest.approx(want, rel=1e-4, abs=1e-4)
        assert got["samples_beyond_limits"] == 0
    for g in saved["goals"].values():
        for method in ("hybrid", "baseline"):
            assert method in g
        assert np.isfinite(g["hybrid"]["final_cost"]["mean"])
        parts = g["hybrid"]["cost_parts_per_update"]
        assert len(parts["J_e"]) == len(parts["J_s"]) == st.num_updates
        np.testing.assert_allclose(np.asarray([parts[k] for k in ("J_e", "J_l", "J_s")]).T @ parts["gamma"], parts["cost"],
                                   rtol=1e-5)
        assert g["baseline"]["goal_error_mm"] < 1.0
    assert saved["versions"]["jax"]
    for name in ("fig4_trajectories_goal0.png", "fig5_gmm_gmr.png", "fig6_cost.png", "fig_optimisers_goal1.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert any("[search]" in s for s in lines)
    assert not list(tmp_path.glob("*.tmp*"))
    assert "media" not in saved  # media=False

    # media=True: one call of write_run_media per goal with the hybrid's run 0, theta = 0 and the teacher
    from jaxhybrid.paper import media

    calls = []
    monkeypatch.setattr(media, "write_run_media", lambda folder, robot, motions, goal, dt, **kw: calls.append(
        (folder, motions, goal, dt, kw)) or {"available": False, "reason": "stand-in"})
    got = experiment.write_media(st)
    assert set(got) == {"goal0", "goal1"} and len(calls) == 2
    for g, (folder, motions, goal, dt, kw) in enumerate(calls):
        assert folder == tmp_path / f"media_goal{g}"
        np.testing.assert_array_equal(motions["hybrid"], st.final.q[g, 0])
        np.testing.assert_array_equal(motions["theta0"], st.base.q[g])
        np.testing.assert_array_equal(motions["teacher"], st.truth_q[g])
        np.testing.assert_array_equal(goal, np.asarray(st.goals[g]))
        assert dt == pytest.approx(7.0 / 119)
        assert kw["demos_x"].shape == np.asarray(st.demos.cartesian).shape


def test_hydra_configs_compose_to_the_defaults():
    pytest.importorskip("hydra")
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jaxhybrid import cli

    cli._register()
    with initialize_config_dir(config_dir=str(REPO / "jaxhybrid" / "configs"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("run"), resolve=True)
        striking = OmegaConf.to_container(compose("run", overrides=["task=striking", "optimizer=pibb"]), resolve=True)
    cfg.pop("hydra", None)
    merged = merge(DEFAULTS, cfg)  # every key of the config is known to the experiment
    assert merged["optimizer"]["c"] == 3.0 and merged["optimizer"]["sigma_eps"] == 1e-4
    assert merged["optimizer"]["num_updates"] == 250 and merged["optimizer"]["num_runs"] == 5
    assert merged["cost"]["gamma"] == [0.01, 0.1, 1.0] and merged["task"]["tau"] == 7.0
    assert striking["task"]["name"] == "striking" and striking["optimizer"]["weighting"] == "pibb"


@pytest.mark.parametrize("override,field", [({"optimizer": {"c": 0.0}}, "c"), ({"optimizer": {"num_rollouts": 0}}, "num_rollouts"),
                                            ({"task": {"goals": [[0.1, 0.2]]}}, "task.goals"), ({"optimizer": {"nope": 1}}, "config.optimizer.nope"),
                                            ({"optimizer": {"sigma_eps": -1.0}}, "sigma_eps")])
def test_bad_settings_fail_before_any_work(tmp_path, override, field):
    with pytest.raises(InvalidInputError, match=field):
        run_experiment(merge(merge(DEFAULTS, TINY), override), tmp_path, progress=lambda s: None)


# the same 120 steps as TINY (and test_resume's runs): the teacher's demos and the EM fit are the same
# programs, compiled once for the session (tests/conftest.py's shared compilation cache)
RANDOM_TINY = {"task": {"num_steps": 120}, "optimizer": {"num_updates": 2, "num_rollouts": 4, "chunk": 2}}
#: the end-to-end test runs one baseline and the one searching method whose settings the run rewrites
#: (each method's compile costs ~30-70 s on a loaded CPU; every method is run by test_policy/test_variants,
#: and the default list is checked in test_random_goals_default_methods_and_keys)
RANDOM_METHODS = ("theta0", "hybrid_residual")


def test_random_goals_default_methods_and_keys():
    """The default comparators resolve (the residual variant with the run's update count), and a
    method run in padded batches gives goal g the key ``fold_in(key(seed), g)`` whatever the batching."""
    import jax
    import jax.numpy as jnp

    from jaxhybrid.methods import hybrid
    from jaxhybrid.methods import registry as methods
    from jaxhybrid.methods import variants
    from jaxhybrid.methods.costs import CostParts
    from jaxhybrid.paper import random_goals as rg

    assert rg.METHODS == ("theta0", "joint_prior", "joint_dmp0", "hybrid", "hybrid_residual")
    settings = rg.method_settings(merge(DEFAULTS, RANDOM_TINY))
    assert (settings.num_updates, settings.num_rollouts, settings.c) == (2, 4, 3.0)
    fns = rg.method_functions(rg.METHODS, settings)
    for m in ("theta0", "joint_prior", "joint_dmp0", "hybrid"):
        assert fns[m] is methods.get_method(m)
    assert fns["hybrid_residual"].settings == variants.DEFAULT_SETTINGS.__class__(
        **{**variants.DEFAULT_SETTINGS.__dict__, "num_updates": 2, "num_rollouts": 4})
    with pytest.raises(InvalidInputError, match="methods"):
        rg.run_random_goals(RANDOM_TINY, ".", num_goals=2, methods=("hybrid",))
    with pytest.raises(InvalidInputError, match="goal_batch"):
        rg.run_random_goals(RANDOM_TINY, ".", num_goals=2, goal_batch=-1)

    def fake(ctx, model, problem, key):  # a method that shows its key and its goal
        del ctx, model
        q = jnp.broadcast_to(jax.random.normal(key, (2,)) + jnp.sum(problem.goal), (4, 2))
        z = jnp.zeros(())
        return methods.AdaptResult(q=q, ee=jnp.zeros((4, 3)), path=problem.path, ik_q=q, theta=jnp.zeros(2), goal_error=z,
                                   path_rms=z, limit_violation=z, num_beyond_limits=z, cost=CostParts(z, z, z, z),
                                   initial_cost=z, trace=z[None], min_sigma=z)

    goals = jnp.arange(15.0).reshape(5, 3)
    problems = hybrid.HybridProblem(goal=goals, path=jnp.zeros((5, 4, 3)), q_start=jnp.zeros((5, 2)))
    keys = rg.goal_keys(7, 5)
    for batch in (2, 0):
        out, _, _ = rg.run_batched(fake, None, None, problems, keys, batch, "fake", lambda s: None)
        for g in range(5):
            want = fake(None, None, jax.tree.map(lambda a: a[g], problems), jax.random.fold_in(jax.random.key(7), g)).q
            np.testing.assert_allclose(out["q"][g], want, rtol=1e-6, err_msg=f"batch {batch}, goal {g}")  # a wrong key: O(1)


def test_random_goals_scores_methods_against_the_teacher(tmp_path, monkeypatch):
    """theta0 and hybrid_residual on 3 random goals (batches of 2, the last padded): per-goal scores
    equal a NumPy recomputation against an independent draw of the teacher's motions, theta0 equals
    ``hybrid.baseline`` goal by goal, the summary's medians and win rates follow from the rows, and a
    second run on the folder loads every method from the checkpoint without compiling."""
    import jax

    from jaxhybrid.methods import hybrid
    from jaxhybrid.app import progress as progress_
    from jaxhybrid.paper import experiment
    from jaxhybrid.paper import random_goals as rg

    lines = []
    res = rg.run_random_goals(RANDOM_TINY, tmp_path, num_goals=3, seed=1, progress=lines.append, goal_batch=2,
                                      methods=RANDOM_METHODS)
    saved = json.loads((tmp_path / "random_goals.json").read_text())
    assert saved["methods"] == list(RANDOM_METHODS) and len(saved["goals"]) == 3
    assert saved["method_settings"]["hybrid_residual"]["num_updates"] == 2  # the run's update count
    assert (tmp_path / "fig_random_goals.png").stat().st_size > 10_000
    assert not list(tmp_path.glob("*.tmp*"))
    assert any("hybrid_residual: goals 3/3" in s for s in lines)

    cfg = merge(DEFAULTS, RANDOM_TINY)
    robot, kin, teacher, _, _, model, _, params, hconfig = experiment.setup(cfg)
    goals, truth = experiment.sample_reachable_goals(teacher, 3, 1)
    np.testing.assert_allclose([row["goal"] for row in saved["goals"]], goals)
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    eq = {}
    for m in RANDOM_METHODS:
        q = np.asarray(res["arrays"][m], float)
        assert q.shape == truth.shape
        eq[m] = np.degrees(np.sqrt(np.mean((q - truth) ** 2, axis=(1, 2))))
        rows = [row["methods"][m] for row in saved["goals"]]
        np.testing.assert_allclose([r["E_q_deg"] for r in rows], eq[m], rtol=1e-6, err_msg=m)
        beyond = np.sum(np.any((q < lo - 1e-9) | (q > hi + 1e-9), axis=-1), axis=-1)
        np.testing.assert_array_equal([r["samples_beyond_limits"] for r in rows], beyond, err_msg=m)
        assert max(r["E_g_mm"] for r in rows) < 1.0, m
        stats = saved["summary"]["stats"][m]["E_q_deg"]
        np.testing.assert_allclose([stats["median"], stats["p25"], stats["p75"]],
                                   np.percentile(eq[m], [50, 25, 75]), rtol=1e-9)
    assert saved["summary"]["best_baseline"] == "theta0" and saved["baselines"] == ["theta0"]
    wins = saved["summary"]["win_rate_vs_best_baseline"]
    assert wins["hybrid_residual"] == pytest.approx(np.mean(eq["hybrid_residual"] < eq["theta0"])) and wins["theta0"] == 0

    # theta0 is the IK pass with theta = 0, goal by goal (the padded last batch included)
    one = jax.jit(lambda g: hybrid.baseline(kin, model, hybrid.make_problem(model, g, hconfig), experiment.make_nullspace(
        cfg["nullspace"], robot), params, hconfig).q)
    for g in range(3):
        np.testing.assert_allclose(res["arrays"]["theta0"][g], one(jax.numpy.asarray(goals[g], model.q_start.dtype)),
                                   atol=1e-5, err_msg=f"goal {g}")

    # a second run on the folder: every method from the checkpoint, nothing compiled, same rows
    def no_compile(*a, **k):
        raise AssertionError("compiled again on a resumed folder")

    monkeypatch.setattr(progress_, "compile_call", no_compile)
    lines.clear()
    again = rg.run_random_goals(RANDOM_TINY, tmp_path, num_goals=3, seed=1, progress=lines.append, goal_batch=2,
                                        methods=RANDOM_METHODS)
    assert sum("[resume]" in s for s in lines) == len(RANDOM_METHODS)
    assert again["goals"] == saved["goals"]


def test_random_goals_summary_picks_the_best_baseline_and_counts_wins():
    """summarise() on made-up scores against a NumPy count (ties are not wins)."""
    from jaxhybrid.paper import random_goals as rg

    rng = np.random.default_rng(0)
    eq = {"theta0": rng.uniform(15, 25, 40), "joint_prior": rng.uniform(1, 4, 40), "joint_dmp0": rng.uniform(18, 28, 40)}
    eq["hybrid_residual"] = eq["joint_prior"] - rng.uniform(-0.5, 1.0, 40)
    eq["hybrid_residual"][:5] = eq["joint_prior"][:5]  # ties
    scores = {m: {k: (v if k == "E_q_deg" else np.zeros(40)) for k in rg.SCORES} for m, v in eq.items()}
    s = rg.summarise(scores)
    assert s["best_baseline"] == "joint_prior"
    per_goal = np.min([eq[m] for m in rg.BASELINES], axis=0)
    v = eq["hybrid_residual"]
    assert s["win_rate_vs_best_baseline"]["hybrid_residual"] == pytest.approx(np.mean(v < eq["joint_prior"]))
    assert s["tie_rate_vs_best_baseline"]["hybrid_residual"] == pytest.approx(5 / 40)
    assert s["win_rate_vs_per_goal_best_baseline"]["hybrid_residual"] == pytest.approx(np.mean(v < per_goal))
    assert s["median_gain_vs_best_baseline_deg"]["hybrid_residual"] == pytest.approx(np.median(eq["joint_prior"] - v))
    assert 0 < s["wilcoxon_p_vs_best_baseline"]["hybrid_residual"] < 0.05
    assert s["stats"]["theta0"]["E_q_deg"]["p75"] == pytest.approx(np.percentile(eq["theta0"], 75))


def test_program_key_ignores_the_traced_settings_only():
    """A multirun over c, gamma, d_floor, seed or goals reuses the exported stage programs (those reach
    the programs as arguments); a structural setting (rollouts, steps, null space) is another program."""
    from jaxhybrid.paper.experiment import DEFAULTS, config_hash, merge, program_key

    base = merge(DEFAULTS, TINY)
    key = program_key(base)
    for override in ({"optimizer": {"c": 10.0}}, {"cost": {"gamma": [0.1, 0.1, 1.0], "d_floor": 0.05}},
                     {"seed": 3}, {"task": {"goals": [[0.3, -0.2, 0.2], [0.1, -0.1, 0.1]]}}):
        other = merge(base, override)
        assert program_key(other) == key and config_hash(other) != config_hash(base), override
    for override in ({"optimizer": {"num_rollouts": 8}}, {"task": {"num_steps": 100}}, {"nullspace": {"kind": "rbf"}},
                     {"optimizer": {"sigma_eps": [1e-4] * 10}}):
        assert program_key(merge(base, override)) != key, override
