"""Every example of ``examples/`` runs in its quick mode, without ``../shared``, and writes what it says."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested_and_listed():
    files = {p.name for p in EXAMPLES.iterdir() if p.suffix in (".py", ".sh")}
    assert files == {"own_arm.py", "sawyer_leave_one_out.py", "sweep_and_collect.sh"}
    listed = (EXAMPLES / "README.md").read_text()
    assert all(f"`{name}`" in listed for name in files)


def test_own_arm_with_self_made_demos(tmp_path):
    result = _example("own_arm").main(["--quick", "--out", str(tmp_path)])
    assert result["robot"] == "panda_like" and set(result["methods"]) == {"hybrid", "theta0"}
    for name, scores in result["methods"].items():
        assert scores["goal_error_mm"] < 1.0 and scores["samples_beyond_limits"] == 0, name
        assert 0.0 < scores["joint_rms_to_truth_deg"] < 45.0, name
    assert json.loads((tmp_path / "scores.json").read_text()) == result
    assert (tmp_path / "demos.h5").is_file() and (tmp_path / "policy.npz").is_file()


def test_sawyer_leave_one_out(tmp_path):
    result = _example("sawyer_leave_one_out").main(["--quick", "--out", str(tmp_path)])
    assert result["num_folds"] == 3 and [f["name"] for f in result["folds"]] == ["p1_d0", "p2_d0", "p3_d0"]
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "folds.csv").is_file()
    assert result["methods"] == ["theta0"] and result["summary"]["median"]["theta0"]["E_g_mm"] < 1.0


def test_sweep_and_collect_from_the_command_line(tmp_path):
    bin_dir = str(Path(sys.executable).parent)  # the environment's console scripts (pip install puts jaxhybrid there)
    assert shutil.which("jaxhybrid", path=bin_dir), f"no jaxhybrid command in {bin_dir}: pip install -e . first"
    env = dict(os.environ, PATH=bin_dir + os.pathsep + os.environ.get("PATH", ""), MPLBACKEND="Agg",
               JAXHYBRID_CACHE_DIR=os.environ.get("JAXHYBRID_TEST_CACHE") or str(tmp_path / "jit"))
    out = tmp_path / "sweep"
    res = subprocess.run(["bash", str(EXAMPLES / "sweep_and_collect.sh"), "--quick", str(out)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert sorted({r["c"] for r in rows}) == [1.0, 10.0] and len(rows) == 4
    table = (out / "summary.md").read_text()
    assert table.count("\n| sweep |") == 4, table
    assert (out / "summary_joint_rms_deg_vs_c.png").is_file()
    assert f"the table: {out}/summary.md" in res.stdout
