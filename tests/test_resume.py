"""Checkpoints and resume (issue 11 item 3), Ctrl-C within 5 s (issue 10), sweeps that skip finished jobs.

The subprocess tests share one JAX compilation cache in a temporary folder, so only the first run
compiles; the rest load the compiled functions (as a user's second run does).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxhybrid.app import checkpoint
from jaxhybrid.paper import experiment

REPO = Path(__file__).resolve().parents[1]
# 3 chunks of 25 updates of 33 rollouts on one goal: a chunk takes seconds (long enough to be
# caught mid-chunk), the whole run well under a minute on a warm cache
TINY = ["task.num_steps=120", "task.goals=[[0.35,-0.2,0.2]]", "optimizer.num_runs=1", "optimizer.num_updates=75",
        "optimizer.chunk=25", "optimizer.num_rollouts=32", "gradient.enabled=false", "cmaes.enabled=false",
        "figures=false", "media=false", "quiet=true"]  # media: the video (test_render's) would add minutes per run


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """The session's compilation cache (``$JAXHYBRID_TEST_CACHE``, set by conftest.py: a fresh folder per
    session, or a lasting one named beforehand for repeated local runs)."""
    return os.environ.get("JAXHYBRID_TEST_CACHE") or tmp_path_factory.mktemp("jax_cache")


def _start(args, cache, cwd):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO), JAXHYBRID_CACHE_DIR=str(cache))
    # Python's own Ctrl-C handler in the child: a session started in the background (``cmd &``) ignores
    # SIGINT, and the child would inherit that and never see the Ctrl-C this file sends. Installed by the
    # child itself, not by a preexec_fn: that would fork this (multithreaded, JAX-importing) process.
    boot = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "sys.argv[0] = 'jaxhybrid'; runpy.run_module('jaxhybrid.cli', run_name='__main__', alter_sys=True)")
    return subprocess.Popen([sys.executable, "-c", boot, "run", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run(args, cache, cwd, timeout=900):
    p = _start(args, cache, cwd)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _refused(args, capsys) -> tuple[int, str]:
    """``jaxhybrid run ARGS`` in this process, for a command refused before any work (the checks that
    run ahead of hydra and JAX): its exit status and stderr, without a process start."""
    from jaxhybrid import cli

    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", *args])
    return exit_.value.code, capsys.readouterr().err


def _wait_for_chunk(proc, path: Path, chunk: int, timeout=900) -> None:
    """Poll until the checkpoint at ``path`` records ``chunk`` finished chunks."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        if path.exists():
            ck = checkpoint.load(path, None)
            if ck.stages.get("search", {}).get("chunk", 0) >= chunk:
                return
        time.sleep(0.02)
    raise AssertionError(f"no checkpoint with chunk {chunk} after {timeout} s")


def _search_arrays(folder: Path) -> dict:
    ck = checkpoint.load(folder / "checkpoint.npz", None)
    return {k: v for k, v in ck.arrays.items() if k.startswith("search/")}


def _no_half_files(folder: Path) -> None:
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture(scope="module")
def sweep(cache, tmp_path_factory):
    """A finished two-job multirun (seeds 0 and 1) of TINY: the uninterrupted reference of the resume test
    and the first pass of the sweep-rerun test (one process, so one start and one tracing of the programs)."""
    d = tmp_path_factory.mktemp("whole")
    rc, out, err = _run(["-m", *TINY, "seed=0,1", f"hydra.sweep.dir={d / 'sweep'}"], cache, d)
    assert rc == 0, err[-3000:]
    assert "[search]" not in out + err and "search:" not in err  # quiet=true: nothing on the console
    return d / "sweep", out, err


def _seed(job: Path) -> int:
    return json.loads((job / "metrics.json").read_text())["settings"]["seed"]


@pytest.fixture(scope="module")
def uninterrupted(sweep):
    """The seed-0 job of the multirun: TINY run from start to end without interruption."""
    folder, _, _ = sweep
    (job,) = [p for p in folder.iterdir() if (p / "metrics.json").is_file() and _seed(p) == 0]
    log = (job / "run.log").read_text()  # quiet=true: nothing on the console, everything in the log
    assert "[search] update 75/75" in log and "settings:" in log
    assert "compiling stages (baseline, evaluation, search) ..." in log  # one line, compiled concurrently
    return job


def test_killed_run_resumes_bitwise(uninterrupted, cache, tmp_path, capsys):
    folder = tmp_path / "killed"
    proc = _start([*TINY, f"hydra.run.dir={folder}"], cache, tmp_path)
    _wait_for_chunk(proc, folder / "checkpoint.npz", 1)
    proc.send_signal(signal.SIGKILL)  # mid-chunk 2: no handler, no cleanup
    proc.communicate(timeout=30)
    assert not (folder / "metrics.json").exists()
    _no_half_files(folder)
    before = checkpoint.load(folder / "checkpoint.npz", None).stages["search"]["chunk"]
    assert 1 <= before < 3
    rc, out, err = _run([*TINY, f"hydra.run.dir={folder}"], cache, tmp_path)  # the same command again
    assert rc == 0, err[-3000:]
    log = (folder / "run.log").read_text()
    assert f"[resume] search from update {25 * before}/75" in log
    whole, resumed = _search_arrays(uninterrupted), _search_arrays(folder)
    assert whole.keys() == resumed.keys() and "search/theta" in whole
    for k in whole:
        np.testing.assert_array_equal(resumed[k], whole[k], err_msg=k)  # bitwise
    a = json.loads((uninterrupted / "metrics.json").read_text())["goals"]
    b = json.loads((folder / "metrics.json").read_text())["goals"]
    assert a == b
    # a finished run's folder is still refused
    rc, err = _refused([*TINY, f"hydra.run.dir={folder}"], capsys)
    assert rc == 2 and "finished run" in err


# chunks of 50 updates x 513 rollouts: each takes longer than the 5 s an interrupt may take
LONG = [o for o in TINY if not o.startswith(("optimizer.num_rollouts", "optimizer.chunk", "optimizer.num_updates"))] + [
    "optimizer.num_rollouts=512", "optimizer.chunk=50", "optimizer.num_updates=150"]


def test_ctrl_c_stops_within_5_s_and_keeps_the_checkpoint(cache, tmp_path, capsys):
    folder = tmp_path / "interrupted"
    proc = _start([*LONG, f"hydra.run.dir={folder}"], cache, tmp_path)
    _wait_for_chunk(proc, folder / "checkpoint.npz", 1)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)  # chunk 2 has just started
    _, err = proc.communicate(timeout=60)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 130, err[-3000:]
    ck = checkpoint.load(folder / "checkpoint.npz", experiment.config_hash(_paper_cfg(LONG)))
    chunk_s = ck.stages["search"]["wall_s"]  # how long chunk 1 took
    assert elapsed < 5.0 and elapsed < chunk_s, (elapsed, chunk_s)  # not after the chunk in flight
    assert ck.stages["search"]["chunk"] == 1  # the last complete chunk; the one in flight was dropped
    assert ck.arrays["search/trace/cost"].shape[-1] == 50
    assert "interrupted" in (folder / "interrupted.txt").read_text()
    assert "interrupted (Ctrl-C)" in (folder / "run.log").read_text()
    assert not (folder / "metrics.json").exists()
    _no_half_files(folder)
    # another configuration in the unfinished folder: refused, naming the checkpoint; nothing loaded
    rc, err = _refused([*LONG, "seed=1", f"hydra.run.dir={folder}"], capsys)
    assert rc == 2 and "another configuration" in err and str(folder / "checkpoint.npz") in err
    assert "seed: 0" in (folder / ".hydra" / "config.yaml").read_text()  # refused before hydra rewrote it
    assert checkpoint.load(folder / "checkpoint.npz", None).stages == ck.stages


def _paper_cfg(overrides) -> dict:
    """The experiment's configuration for command-line overrides (hydra composition, in process)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jaxhybrid import cli

    cli._register()
    keep = [o for o in overrides if not o.startswith(("hydra.", "quiet"))]
    with initialize_config_dir(config_dir=str(REPO / "jaxhybrid" / "configs"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("run", overrides=keep), resolve=True)
    return {k: cfg[k] for k in experiment.PAPER_KEYS}


def test_rerun_sweep_skips_finished_jobs_and_keys_folders_by_config(sweep, cache, tmp_path):
    sweep, _, _ = sweep  # `-m TINY seed=0,1`, finished (the module's fixture)
    first = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert len(first) == 2 and all((sweep / f / "metrics.json").is_file() for f in first)
    assert {_seed(sweep / f) for f in first} == {0, 1}
    stamp = {f: (sweep / f / "metrics.json").stat().st_mtime_ns for f in first}
    small = TINY  # the same shapes as the other runs: the compiled functions come from the cache
    rc, out, err = _run(["-m", *small, "seed=0,1,2", f"hydra.sweep.dir={sweep}"], cache, tmp_path)
    assert rc == 0, err[-3000:]
    folders = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert len(folders) == 3 and set(first) <= set(folders)
    for f in first:  # finished jobs were skipped: their results untouched, the skip logged
        assert (sweep / f / "metrics.json").stat().st_mtime_ns == stamp[f]
        assert "skipping finished job" in (sweep / f / "run.log").read_text()
    seeds = {json.loads((sweep / f / "metrics.json").read_text())["settings"]["seed"] for f in folders}
    assert seeds == {0, 1, 2}


def test_stage_helper_skips_finished_stages(tmp_path):
    from jaxhybrid.methods.gradient import GradientTrace

    arrays, stages, saved = {}, {}, []
    trace = GradientTrace(cost=np.arange(3.0), grad_norm=np.ones(3), theta=np.zeros((3, 2)))
    out = experiment._stage(arrays, stages, "gradient", GradientTrace, lambda: saved.append(1), lambda s: None,
                            lambda: (1.5, 2.5, (np.ones(2), trace), None))
    assert saved == [1] and stages["gradient"] == {"done": True, "compile_s": 1.5, "wall_s": 2.5}
    checkpoint.save(tmp_path / "c.npz", "h", arrays, stages)
    ck = checkpoint.load(tmp_path / "c.npz", "h")

    def must_not_run():
        raise AssertionError("a finished stage was run again")

    theta, tr, c, w = experiment._stage(dict(ck.arrays), dict(ck.stages), "gradient", GradientTrace,
                                        must_not_run, lambda s: None, must_not_run)
    np.testing.assert_array_equal(np.asarray(theta), out[0])
    np.testing.assert_array_equal(tr.cost, trace.cost)
    assert (c, w) == (1.5, 2.5)


def test_checkpoint_round_trip_and_refusals(tmp_path):
    path = tmp_path / "checkpoint.npz"
    arrays = {"search/theta": np.random.default_rng(0).normal(size=(2, 3)).astype(np.float32),
              "search/key": np.array([0, 7], np.uint32)}
    h = checkpoint.config_hash({"a": 1, "b": [1, 2]})
    assert h == checkpoint.config_hash({"b": [1, 2], "a": 1}) != checkpoint.config_hash({"a": 2, "b": [1, 2]})
    checkpoint.save(path, h, arrays, {"search": {"chunk": 2}}, config={"a": 1})
    ck = checkpoint.load(path, h)
    for k, v in arrays.items():
        np.testing.assert_array_equal(ck.arrays[k], v)
        assert ck.arrays[k].dtype == v.dtype
    assert ck.stages == {"search": {"chunk": 2}} and ck.config == {"a": 1}
    assert checkpoint.load(tmp_path / "none.npz", h) is None
    with pytest.raises(checkpoint.CheckpointError, match="another configuration") as e:
        checkpoint.load(path, "0" * 16)
    assert str(path) in str(e.value)
    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(checkpoint.CheckpointError, match="damaged") as e:
        checkpoint.load(damaged, h)
    assert str(damaged) in str(e.value)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, theta=np.zeros(3))  # an npz, but not a checkpoint
    with pytest.raises(checkpoint.CheckpointError, match="foreign.npz"):
        checkpoint.load(foreign, h)
    assert not list(tmp_path.glob("*.tmp"))


def test_experiment_config_hash_ignores_figures_only():
    base = experiment.config_hash(None)
    assert experiment.config_hash({"figures": False}) == base
    assert experiment.config_hash({"seed": 1}) != base
    assert experiment.config_hash({"optimizer": {"c": 10.0}}) != base
