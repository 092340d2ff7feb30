"""The installed ``jaxhybrid`` command: evaluate on a user's robot and files from any folder, and refusals.

``jaxhybrid run`` on a user's robot and files: tests/test_submitit.py (its one run is also the reference of
the submitit multirun there).
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import jaxhybrid as jh
from tests.test_policy import _planar_demos

REPO = Path(__file__).resolve().parents[1]
TINY = ["robot=custom", "robot.name=planar", "robot.start=demos", "demos=files", "task.tau=null", "demos.num_steps=null",
        "optimizer.num_updates=2", "optimizer.num_rollouts=4", "cost.num_components=2", "figures=false"]


_CACHE = os.environ.get("JAXHYBRID_TEST_CACHE") or tempfile.mkdtemp(prefix="jaxhybrid_cli_cache_")  # conftest's; not ~/.cache


def _jaxhybrid(args, cwd, timeout=600):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO), JAXHYBRID_CACHE_DIR=_CACHE)
    return subprocess.run([sys.executable, "-m", "jaxhybrid.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def _refused(args, capsys) -> tuple[int, str, str]:
    """``jaxhybrid ARGS`` in this process (the console script's ``main``) for a command refused before hydra
    starts (unknown command, misspelt key, a finished run's folder): exit status, stdout, stderr."""
    from jaxhybrid import cli

    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        cli.main(list(args))
    out, err = capsys.readouterr()
    return exit_.value.code, out, err


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("user")
    robot = jh.planar_arm(3)
    (d / "arm.xml").write_text(jh.kinematics.robot.planar_xml(3))
    demos = _planar_demos(robot, num=3)
    jh.save_npz(demos, d / "demos.npz")
    return d, demos


def test_evaluate_leave_one_out_from_the_command_line(files):
    d, _ = files
    out = d / "loo"
    res = _jaxhybrid(["evaluate", *TINY, f"robot.path={d / 'arm.xml'}", "robot.ee=ee", f"demos.path={d / 'demos.npz'}",
                      "evaluate.methods=[theta0,joint_prior]", "evaluate.num_seeds=1", f"hydra.run.dir={out}"], cwd=d)
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["num_folds"] == 3 and m["methods"] == ["theta0", "joint_prior"]
    assert (out / "folds.csv").read_text().count("\n") == 1 + 3 * 4


def test_bad_settings_name_the_setting(files, capsys):
    d, _ = files
    res = _jaxhybrid(["run", "optimizer.num_rollouts=abc"], cwd=d)
    assert res.returncode != 0 and "optimizer.num_rollouts" in res.stderr
    rc, _, err = _refused(["run", "optimizer.c_typo=3"], capsys)  # refused before hydra: no process needed
    assert rc != 0 and "c_typo" in err
    res = _jaxhybrid(["run", "robot=custom", "robot.path=/nonexistent/arm.xml", "robot.ee=ee", "demos=files",
                      "demos.path=x.npz", f"hydra.run.dir={d / 'bad'}"], cwd=d)
    assert res.returncode == 2 and "/nonexistent/arm.xml" in res.stderr
    assert "robot.path" in (d / "bad" / "error.txt").read_text()
    res = _jaxhybrid(["run", "seed=1.5"], cwd=d)
    assert res.returncode != 0 and "seed" in res.stderr
    rc, out, err = _refused(["nope"], capsys)
    assert rc == 2 and "evaluate" in err and "unknown command 'nope'" in err
    rc, _, err = _refused(["runn"], capsys)  # a typo of a command gets the closest one
    assert rc == 2 and "did you mean 'run'?" in err


def test_configs_are_inside_the_package():
    from importlib import resources

    root = resources.files("jaxhybrid") / "configs"
    names = {p.name for p in root.iterdir()}
    assert {"run.yaml", "evaluate.yaml", "robot", "demos", "task"} <= names
    assert (root / "demos" / "sawyer_pouring.yaml").is_file()



def test_a_finished_run_folder_is_not_rewritten(files, capsys):
    d, _ = files
    done = d / "done"
    (done / ".hydra").mkdir(parents=True)
    (done / "metrics.json").write_text("{}")
    (done / ".hydra" / "config.yaml").write_text("old: true\n")
    rc, _, err = _refused(["run", f"hydra.run.dir={done}"], capsys)
    assert rc == 2 and "finished run" in err
    assert (done / ".hydra" / "config.yaml").read_text() == "old: true\n"


def test_interrupted_json_write_leaves_no_temp_file(tmp_path):
    from jaxhybrid.paper.experiment import write_json_atomic

    class Boom:
        pass

    (tmp_path / "metrics.json").write_text('{"old": 1}')
    with pytest.raises(TypeError):
        write_json_atomic(tmp_path / "metrics.json", {"x": Boom()})
    assert (tmp_path / "metrics.json").read_text() == '{"old": 1}'
    assert not list(tmp_path.glob("*.tmp"))


def test_key_typo_gets_the_closest_key():
    from jaxhybrid import cli
    from jaxhybrid.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match=r"optimiser\.c.*did you mean optimizer\.c\b"):
        cli.check_override_keys(["optimiser.c=3"])
    with pytest.raises(InvalidInputError, match=r"did you mean robot\.name"):
        cli.check_override_keys(["+robot.nmae=x"])
    # known keys, dict-valued settings, hydra's own settings and flags pass
    cli.check_override_keys(["-m", "optimizer.c=1,3", "demos.keys.time=t", "hydra.run.dir=x", "hydra/launcher=basic",
                             "task=striking", "quiet=true", "compile_cache=off", "seed=0"])


def test_key_typo_on_the_command_line(files, capsys):
    rc, _, err = _refused(["run", "optimiser.c=3"], capsys)
    assert rc == 2 and "did you mean optimizer.c?" in err


def test_sweep_job_folder_is_a_hash_of_the_job_config():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jaxhybrid import cli
    from jaxhybrid.app import checkpoint

    cli._register()

    def subdir(overrides):
        with initialize_config_dir(config_dir=str(REPO / "jaxhybrid" / "configs"), version_base="1.3"):
            cfg = compose("run", overrides=overrides, return_hydra_config=True)
        name = cfg.hydra.sweep.subdir
        job = OmegaConf.to_container(cfg, resolve=False)
        job.pop("hydra")
        for k in ("quiet", "compile_cache"):
            job.pop(k)
        return name, checkpoint.config_hash(OmegaConf.to_container(OmegaConf.create(job), resolve=True))

    a, a_ref = subdir(["seed=0"])
    b, _ = subdir(["seed=0", "quiet=true", "compile_cache=off"])  # display/cache settings: same folder
    c, _ = subdir(["seed=1"])
    d, _ = subdir(["optimizer.c=10"])
    assert a == a_ref == b and len({a, c, d}) == 3 and len(a) == 16


def test_compile_cache_setting(tmp_path, monkeypatch):
    import jax

    from jaxhybrid import cli

    names = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
             "jax_persistent_cache_min_entry_size_bytes")
    saved = {n: getattr(jax.config, n) for n in names}
    monkeypatch.setenv("HOME", str(tmp_path))  # the default folder lands here, not in the real home
    try:
        assert cli.enable_compile_cache("off") is None and cli.enable_compile_cache("false") is None
        monkeypatch.setenv(cli.CACHE_ENV, str(tmp_path / "env"))
        assert cli.enable_compile_cache(None) == str(tmp_path / "env") == jax.config.jax_compilation_cache_dir
        assert cli.enable_compile_cache(str(tmp_path / "key")) == str(tmp_path / "key")  # the key wins
        assert (tmp_path / "key").is_dir()
        monkeypatch.setenv(cli.CACHE_ENV, "off")
        assert cli.enable_compile_cache(None) is None
        monkeypatch.delenv(cli.CACHE_ENV)
        assert cli.enable_compile_cache(None) == str(tmp_path / ".cache" / "jaxhybrid" / "jax")
    finally:
        for n, v in saved.items():
            jax.config.update(n, v)


def test_multirun_with_failed_jobs_exits_non_zero_and_names_them(tmp_path):
    """The basic launcher: every job runs, and the process's exit status says some failed."""
    res = _jaxhybrid(["run", "-m", "optimizer.c=-1,-2", f"hydra.sweep.dir={tmp_path / 'sweep'}", "figures=false",
                      "media=false"], cwd=tmp_path)
    assert res.returncode == 1, res.stderr[-3000:]
    failed = sorted(p.parent for p in (tmp_path / "sweep").glob("*/error.txt"))
    assert len(failed) == 2 and "2 job(s) of the multirun failed" in res.stderr
    for folder in failed:
        assert str(folder) in res.stderr


def test_a_run_folder_in_use_is_refused_naming_the_holder(tmp_path, capsys):
    """Two processes on one hydra.run.dir: the second is refused at once with the first one's pid,
    before hydra writes into the folder (the lock is the kernel's: gone when its process ends)."""
    import fcntl

    folder = tmp_path / "run"
    folder.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time\n"
        f"fd = os.open({str(folder / '.jaxhybrid.lock')!r}, os.O_RDWR | os.O_CREAT)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, str(os.getpid()).encode()); print('locked', flush=True)\n"
        "time.sleep(60)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        rc, _, err = _refused(["run", f"hydra.run.dir={folder}"], capsys)
        assert rc == 2 and f"pid {holder.pid}" in err and str(folder) in err
        assert not (folder / ".hydra").exists() and not (folder / "run.log").exists()
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    fd = os.open(folder / ".jaxhybrid.lock", os.O_RDWR)  # free again once the holder is gone
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.close(fd)
