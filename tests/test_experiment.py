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

    from jaxhybrid import hybrid
    from jaxhybrid.paper import experiment

    lines = []
    st = experiment.optimise(experiment.prepare(FAST, tmp_path, progress=lines.append), progress=lines.append)
    metrics = experiment.write(st, experiment.evaluate(st), progress=lines.append)
    # the one compiled evaluation call, sliced into runs / theta = 0 / Fig. 4's evolution, against
    # a rollout per (goal, theta) on its own
    one = jax.jit(lambda p, th: hybrid.evaluate_rollout(st.kin, st.model, p, th, st.nspace, st.params, st.hconfig))
    pick = experiment.evolution_updates(st.num_updates)
    for g in range(st.num_goals):
        prob = jax.tree.map(lambda a: a[g], st.problems)
        for r in range(st.num_runs):
            ref = one(prob, st.theta[g, r])
            np.testing.assert_allclose(st.final.cost.total[g, r], ref.cost.total, rtol=1e-4)
            np.testing.assert_allclose(st.final.q[g, r], ref.q, atol=1e-5)
        ref0 = one(prob, np.zeros(st.nspace.num_params, np.float32))
        np.testing.assert_allclose(st.initial.cost.total[g], np.full(st.num_runs, ref0.cost.total), rtol=1e-4)
        ref_evo = one(prob, st.theta_hist[g, 0, pick[-1]])
        np.testing.assert_allclose(st.evolution.q[g, -1], ref_evo.q, atol=1e-5)
    ck = experiment.checkpoint.load(tmp_path / "checkpoint.npz", experiment.config_hash(FAST))
    assert ck.stages["search"]["done"] and ck.stages["search"]["chunk"] == 2
    np.testing.assert_array_equal(ck.arrays["search/theta"], np.asarray(st.theta))
    np.testing.assert_array_equal(ck.arrays["search/trace/cost"], st.cost_curve)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["goals"].keys() == metrics["goals"].keys() == {"goal0", "goal1"}
    for g in saved["goals"].values():
        for method in ("hybrid", "baseline"):
            assert method in g
        assert np.isfinite(g["hybrid"]["final_cost"]["mean"])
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
