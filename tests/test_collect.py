"""``jaxhybrid collect``: multirun folders (both metrics.json shapes), sweep folders, failed jobs."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from jaxhybrid.app import collect


def _job(root: Path, name: str, overrides: list[str], metrics=None, error=None, traceback=None, num=None):
    job = root / name
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (job / ".hydra" / "config.yaml").write_text("seed: 0\n")
    if num is not None:
        (job / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"job": {"num": num}}}))
    if metrics is not None:
        (job / "metrics.json").write_text(json.dumps(metrics))
    if error is not None:
        (job / "error.txt").write_text(error)
    if traceback is not None:
        (job / "traceback.txt").write_text(traceback)
    return job


def _stats(values):
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()), "max": float(v.max())}


def _paper_metrics(rng, wall):
    """The paper experiment's metrics.json shape (jaxhybrid.paper.experiment.evaluate), random values."""
    goals = {}
    for g, goal in enumerate(([0.35, -0.2, 0.2], [0.15, -0.15, 0.1])):
        hyb = rng.uniform(1, 2, 5)
        goals[f"goal{g}"] = {
            "goal": goal,
            "baseline": {"cost": float(rng.uniform(3, 4)), "goal_error_mm": 0.01, "joint_rms_to_teacher_rad": 0.3},
            "hybrid": {"initial_cost": _stats(hyb * 2), "final_cost": _stats(hyb), "goal_error_mm": _stats(hyb / 10),
                       "joint_rms_to_teacher_rad": _stats(hyb / 20)},
            "cmaes": {"final_cost": 1.5, "goal_error_mm": 0.2, "joint_rms_to_teacher_rad": 0.1},
        }
    return {"goals": goals, "total_wall_s": wall, "timing": {}}


def test_paper_multirun_table_and_figure(tmp_path):
    rng = np.random.default_rng(0)
    root = tmp_path / "multirun"
    metrics = {}
    for num, (c, seed) in enumerate([(c, s) for c in ("1", "3", "10") for s in ("0", "1")]):
        m = _paper_metrics(rng, 10.0 + num)
        metrics[(c, seed)] = m
        _job(root, f"hash{5 - num}", ["figures=false", f"optimizer.c={c}", f"seed={seed}"], m, num=num)
    _job(root, "hash_failed", ["figures=false", "optimizer.c=30", "seed=0"], error="InvalidInputError: robot.path: gone\n",
         num=6)
    _job(root, "hash_crashed", ["figures=false", "optimizer.c=30", "seed=1"],
         traceback="Traceback (most recent call last):\n  ...\nRuntimeError: boom\n", num=7)
    _job(root, "hash_killed", ["figures=false", "optimizer.c=100", "seed=1"], num=8)  # no metrics, no error
    (root / "multirun.yaml").write_text("hydra: {}\n")
    out = tmp_path / "summary"
    assert collect.main([str(root), "--metric", "joint_rms_deg", "--against", "optimizer.c", "--out", str(out)]) == 0
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:5] == ["job", "optimizer.c", "seed", "goal", "method"]  # figures=false does not vary
    assert len(rows) == 6 * 2 * 3  # jobs x goals x methods
    assert [r["job"] for r in rows[::6]] == [f"hash{5 - n}" for n in range(6)]  # in hydra's job order
    for r in rows:
        m = metrics[(r["optimizer.c"], r["seed"])]
        g = "goal0" if r["goal"] == "[0.35, -0.2, 0.2]" else "goal1"
        mm = m["goals"][g][r["method"]]
        cost = mm.get("final_cost", mm.get("cost"))
        cost = cost["mean"] if isinstance(cost, dict) else cost
        rms = mm["joint_rms_to_teacher_rad"]
        rms = rms["mean"] if isinstance(rms, dict) else rms
        assert float(r["final_cost"]) == pytest.approx(cost)
        assert float(r["joint_rms_deg"]) == pytest.approx(math.degrees(rms))
        assert float(r["wall_s"]) == pytest.approx(m["total_wall_s"]) and r["reference"] == "teacher"
    md = (out / "summary.md").read_text()
    assert "Failed jobs (3)" in md and "robot.path: gone" in md and "RuntimeError: boom" in md and "no metrics.json" in md
    assert md.count("\n| hash") == len(rows)
    with open(out / "failed.csv") as fh:
        failed = list(csv.DictReader(fh))
    assert [f["job"] for f in failed] == ["hash_failed", "hash_crashed", "hash_killed"]
    png = out / "summary_joint_rms_deg_vs_optimizer.c.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_general_pipeline_metrics(tmp_path):
    root = tmp_path / "mr"
    for num, method_set in enumerate((["hybrid", "theta0"], ["hybrid", "theta0"])):
        m = {"goals": [[0.5, 0.0, 0.3], [0.4, 0.1, 0.3]], "methods": {
            name: {"cost": [1.0 + num, 2.0 + num], "goal_error_mm": [0.1, 0.2], "joint_rms_to_demo_mean_deg": [3.0, 4.0 + k],
                   "wall_s_with_compile": 5.0 + k} for k, name in enumerate(method_set)}}
        _job(root, str(num), ["robot=sawyer", f"kinematics={['chain', 'mjx'][num]}"], m)
    rows, settings, failed = collect.collect(root)
    assert settings == ["kinematics"] and not failed
    assert len(rows) == 2 * 2 * 2
    r = next(r for r in rows if r["kinematics"] == "mjx" and r["method"] == "theta0" and r["goal"] == "[0.4, 0.1, 0.3]")
    assert r["final_cost"] == 3.0 and r["joint_rms_deg"] == 5.0 and r["wall_s"] == 6.0 and r["reference"] == "demo_mean"
    # a non-numeric setting gives a categorical axis
    assert collect.main([str(root), "--metric", "final_cost"]) == 0
    assert (root / "summary_final_cost_vs_kinematics.png").is_file()


def _sweep_results(c_values, seeds):
    rows = []
    for i, (c, s) in enumerate([(c, s) for c in c_values for s in seeds]):
        rows.append({"combination": i, "c": c, "sigma_eps": 1e-4, "gamma": [0.01, 0.1, 1.0], "d_floor": 0.01, "seed": s,
                     "goal": [0.35, -0.2, 0.2], "final_cost": 10.0 / c + s, "initial_cost": 20.0, "goal_error_mm": 0.01,
                     "joint_rms_deg": 7.0 + c, "samples_beyond_limits": 0, "limit_violation_rad": 0.0, "ess_last": 1.0})
    return {"format": "jaxhybrid-sweep", "reference": "teacher", "rows": rows,
            "axes": {"c": list(c_values), "sigma_eps": [1e-4], "gamma": [[0.01, 0.1, 1.0]], "d_floor": [0.01],
                     "seeds": list(seeds), "goals": [[0.35, -0.2, 0.2]]},
            "timing": {"compile_s": 3.0, "run_s": 1.0, "combinations": len(rows)}}


def test_sweep_folder_and_a_multirun_of_sweeps(tmp_path):
    folder = tmp_path / "sweep"
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps(_sweep_results([1.0, 3.0, 10.0], [0, 1])))
    rows, settings, failed = collect.collect(folder)
    assert settings == ["c", "seed"] and len(rows) == 6 and not failed
    assert [r["final_cost"] for r in rows] == [10.0, 11.0, 10 / 3, 10 / 3 + 1, 1.0, 2.0]
    assert all(r["wall_s"] == pytest.approx(4.0 / 6) for r in rows)
    assert collect.main([str(folder), "--metric", "final_cost", "--against", "c"]) == 0
    assert (folder / "summary_final_cost_vs_c.png").is_file()
    (folder / "summary_final_cost_vs_c.png").unlink()
    # the command line's full key names the sweep's axis too (the README's form)
    assert collect.main([str(folder), "--metric", "final_cost", "--against", "optimizer.c"]) == 0
    assert (folder / "summary_final_cost_vs_c.png").is_file()
    assert (folder / "summary.md").read_text().count("\n| sweep |") == 6
    # hydra multirun over a structural setting, each job a sweep
    root = tmp_path / "mr"
    for num, task in enumerate(("handshake", "striking")):
        job = _job(root, str(num), [f"task={task}"])
        (job / "results.json").write_text(json.dumps(_sweep_results([1.0, 3.0], [0])))
    rows, settings, failed = collect.collect(root)
    assert settings == ["task", "c"] and len(rows) == 4 and {r["task"] for r in rows} == {"handshake", "striking"}


def test_bad_folders_and_settings_are_refused(tmp_path, capsys):
    assert collect.main([str(tmp_path / "absent")]) == 2
    assert "folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert collect.main([str(tmp_path / "empty")]) == 2
    assert "neither a sweep" in capsys.readouterr().err
    folder = tmp_path / "sweep"
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps(_sweep_results([1.0, 3.0], [0])))
    assert collect.main([str(folder), "--against", "optimizer.typo"]) == 2
    assert "optimizer.typo" in capsys.readouterr().err and not (folder / "summary.csv").exists()
    with pytest.raises(SystemExit):
        collect.main([str(folder), "--metric", "nope"])
