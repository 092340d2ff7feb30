"""The ``jaxhybrid`` command (installed by pip): hydra apps over the configs shipped in the package.

    jaxhybrid run [overrides]          the paper's experiment (default: hand-shake on COMAN), or any
                                       robot + demo set adapted to task.goals with every method in ``methods``
    jaxhybrid evaluate [overrides]     leave-one-demo-out (default: the 15 Sawyer pouring demos)
    jaxhybrid random-goals [overrides] the paper's task on random reachable goals
    jaxhybrid sweep [overrides]        traced hyper-parameters (c, gamma, sigma_eps, D floor, seeds, goals)
                                       swept as one batched, compiled call
    jaxhybrid collect FOLDER [...]     one table (CSV + markdown) and a figure from a multirun/sweep folder
    jaxhybrid view RUN_FOLDER [...]    replay a finished run's executed motion (MuJoCo's viewer; without a
                                       display: the run's video, rendered if it has none)
    jaxhybrid --version                the installed version

Overrides are hydra's (``task=striking``, ``optimizer.c=10``, ``-m`` for multirun); the schema is
:mod:`jaxhybrid.app.config`; a misspelt key gets the closest known one (``optimiser.c`` -> did you
mean optimizer.c?). ``quiet=true`` hides the progress bars and the console's INFO lines (the run
log keeps them). Compiled functions are kept in JAX's persistent cache, by default
``~/.cache/jaxhybrid/jax`` (``compile_cache=<folder>`` or ``$JAXHYBRID_CACHE_DIR``;
``compile_cache=off`` switches it off). An interrupted ``run`` (Ctrl-C, a kill) started again
with the same folder (``hydra.run.dir=<folder>``) goes on from its last checkpoint; a sweep's job
folders are named by a hash of the job's configuration, so re-running a sweep with the same
``hydra.sweep.dir`` skips its finished jobs and resumes the others. See docs/runtime.md.

Presets of your own (``+experiment=NAME``, or another ``robot``/``task``/... file) are found in
``./configs`` when the command starts in a folder that has one (the repository's checkout has the
paper's experiments, evaluation sets and sweeps there: ``jaxhybrid run +experiment=paper_striking``);
from anywhere else give the folder with ``--config-dir /path/to/configs``.

This is the only module that reads configs; it builds objects and hands them to the library.
"""

from __future__ import annotations

import logging
import os
import sys
import uuid
from pathlib import Path

import numpy as np

from jaxhybrid.errors import InvalidInputError, JaxHybridError

log = logging.getLogger("jaxhybrid")
#: JAX's persistent compilation cache of the command line (``compile_cache`` / ``$JAXHYBRID_CACHE_DIR``).
DEFAULT_CACHE_DIR = "~/.cache/jaxhybrid/jax"
CACHE_ENV = "JAXHYBRID_CACHE_DIR"
#: Settings that change how a run is shown or cached, not its results: not in a job's folder hash.
_NOT_HASHED = ("hydra", "quiet", "compile_cache")
COMMANDS = ("run", "evaluate", "random-goals", "sweep", "collect", "view")
#: Commands implemented in other modules: name -> (hydra config name or None, "module:function").
#: A hydra command's function is ``body(cfg: dict, out_dir: str, progress) -> dict``; a plain one
#: (config name None) is ``main(argv: list[str]) -> int`` and parses its own arguments.
PLUGINS = {"sweep": ("sweep", "jaxhybrid.cli:sweep_command"), "collect": (None, "jaxhybrid.app.collect:main"),
           "view": (None, "jaxhybrid.cli:view_main")}
#: The folder of user presets looked for in the working directory (added to hydra's search path).
LOCAL_CONFIGS = "configs"
_CONFIG_DIR_FLAGS = ("--config-dir", "-cd")
_VALUED_FLAGS = ("--config-dir", "-cd", "--config-path", "-cp", "--config-name", "-cn", "--experimental-rerun",
                 "--cfg", "-c", "--package", "-p")


def _resolve(path: str, root: str | None) -> str:
    p = Path(os.path.expanduser(path))
    if p.is_absolute() or not root:
        return str(p)
    return str(Path(os.path.expanduser(root)) / p)


# ------------------------------------------------------------------ building objects from configs


def make_robot(cfg: dict):
    """The robot of ``cfg["robot"]``: a preset name, or a model file (``path``) with ``ee``."""
    from jaxhybrid.kinematics.robot import load_robot

    rc = cfg["robot"]
    name, path = rc.get("name"), rc.get("path")
    if path in (None, "", "???"):
        if name == "coman":
            from jaxhybrid.paper.coman import coman

            return coman()
        if name == "sawyer":
            from jaxhybrid.demos.datasets import sawyer_robot

            return sawyer_robot()
        if name == "planar":
            from jaxhybrid.kinematics.robot import planar_arm

            return planar_arm(3)
        raise InvalidInputError("robot.path", f"robot {name!r} is not built in (built in: coman, sawyer, planar); "
                                              "give robot.path=<MJCF or URDF file> and robot.ee=<site or body>")
    if rc.get("ee") in (None, "", "???"):
        raise InvalidInputError("robot.ee", f"name the end-effector site or body of {path}")
    full = _resolve(path, rc.get("data_root"))
    if not Path(full).is_file():
        hint = f" (robot.data_root={rc.get('data_root')!r})" if rc.get("data_root") else ""
        raise InvalidInputError("robot.path", f"model file {full} does not exist{hint}")
    joints = rc.get("joints")
    return load_robot(full, ee=rc["ee"], joints=list(joints) if joints else None, name=name)


def make_demos(cfg: dict, robot):
    """The demonstrations of ``cfg["demos"]``: the task's teacher, or files through a DemoSource."""
    dc = cfg["demos"]
    if dc["kind"] == "teacher":
        from jaxhybrid.demos.demonstrations import make_demonstrations
        from jaxhybrid.paper.teacher import coman_teacher

        if robot.name != "coman_right_arm":
            raise InvalidInputError("demos.kind", "the scripted teacher demonstrates on COMAN only; "
                                                  "give demos=files (or another demo preset) for this robot")
        task = cfg["task"]
        teacher = coman_teacher(robot, task["name"], duration=float(task["tau"] or 7.0), num_steps=int(task["num_steps"]))
        if task.get("orientation", False):  # the same arrays, plus the hand orientation of every sample (FK)
            from jaxhybrid.paper.teacher import teacher_demos

            return teacher_demos(robot, teacher, task["demo_goal"], int(task["num_demos"]), spread=float(task["spread"]),
                                 seed=int(task["demo_seed"]))[0]
        t, x, q, _ = teacher.demonstrations(task["demo_goal"], int(task["num_demos"]), spread=float(task["spread"]),
                                            seed=int(task["demo_seed"]))
        demos = make_demonstrations(list(t), list(x), list(q))
        return demos._replace(names=tuple(f"teacher{k}" for k in range(len(t))))
    if dc["kind"] != "files":
        raise InvalidInputError("demos.kind", f"must be 'teacher' or 'files', got {dc['kind']!r}")
    from jaxhybrid.demos.loading import DemoSource, load_demos

    path = dc.get("path")
    if path in (None, "", "???"):
        raise InvalidInputError("demos.path", "give the demonstration file, folder or glob (demos.path=...)")
    source = DemoSource(
        path=path, format=dc["format"], group=dc["group"], include=tuple(dc["include"] or ()), keys=dict(dc["keys"] or {}),
        joint_columns=dict(dc["joint_columns"] or {}), cartesian=dc["cartesian"], dt=dc["dt"],
        num_steps=dc["num_steps"], time_normalisation=_tn(dc["time_normalisation"]), duration=dc["common_duration"],
        data_root=dc.get("data_root") or "", quat_order=dc.get("quat_order"), flag_keys=dict(dc.get("flag_keys") or {}))
    return load_demos(source, robot)


def _tn(value):
    if isinstance(value, bool):
        return value
    return {"true": True, "false": False, "on": True, "off": False}.get(str(value).lower(), value)


def _num_components(value):
    """``cost.num_components``: ``auto`` or a positive integer (named when neither)."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    if isinstance(value, str) and value.strip().isdigit():
        value = int(value.strip())
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidInputError("cost.num_components", f"must be 'auto' or a positive integer, got {value!r}")
    return value


def make_policy(cfg: dict, robot, demos):
    """Fit the :class:`~jaxhybrid.app.policy.HybridPolicy` with the configured settings."""
    from jaxhybrid.methods import hybrid
    from jaxhybrid.primitives.gmm import EMConfig
    from jaxhybrid.methods.registry import MethodSettings
    from jaxhybrid.app.policy import HybridPolicy

    c, opt, task = cfg["cost"], cfg["optimizer"], cfg["task"]
    orientation = bool(task.get("orientation", False))
    params = hybrid.make_hybrid_params(gamma=c["gamma"], d_floor=float(c["d_floor"]),
                                       orientation_weight=float(task.get("orientation_weight", 0.5)) if orientation else None)
    try:
        em = EMConfig(max_iter=c["em_max_iter"], tol=c["em_tol"])
    except InvalidInputError as exc:  # name the command line's key, not the dataclass field
        raise InvalidInputError(f"cost.em_{exc.field}", str(exc).split(": ", 1)[-1]) from None
    from jaxhybrid.primitives.selection import ComponentSelection

    try:
        selection = ComponentSelection(max_components=c.get("gmm_max_components", 6),
                                       regs=tuple(c.get("gmm_regs", (1e-4, 1e-3, 1e-2))),
                                       rule=c.get("gmm_rule", "one_se"), k_offset=c.get("gmm_k_offset", 0))
    except InvalidInputError as exc:  # the command line's key
        key = {"selection.max_components": "cost.gmm_max_components", "selection.regs": "cost.gmm_regs",
               "selection.rule": "cost.gmm_rule", "selection.k_offset": "cost.gmm_k_offset"}.get(exc.field, exc.field)
        raise InvalidInputError(key, str(exc).split(": ", 1)[-1]) from None
    hconfig = hybrid.HybridConfig(num_components=_num_components(c["num_components"]), em=em, selection=selection,
                                  ik_feedback=bool(cfg["ik"]["feedback"]), cost_feedback=bool(c["cost_feedback"]),
                                  enforce_limits=cfg["ik"].get("enforce_limits") is not False,
                                  exact_endpoint=bool(c["exact_endpoint"]),
                                  goal_angle_tolerance_deg=float(task.get("goal_angle_tolerance_deg", 0.5)),
                                  orientation_chart=str(task.get("orientation_chart", "start")))
    settings = MethodSettings(num_updates=int(opt["num_updates"]), num_rollouts=int(opt["num_rollouts"]),
                              c=float(opt["c"]), sigma_eps=float(opt["sigma_eps"]), weighting=str(opt["weighting"]),
                              prior=cfg["prior"]["kind"], prior_gain=float(cfg["prior"]["gain"]),
                              learning_rate=float(cfg["gradient"]["learning_rate"]),
                              cmaes_sigma0=float(cfg["cmaes"]["sigma0"]),
                              branches=bool(cfg["prior"].get("branches", True)))  # a bool by the schema
    start = cfg["robot"].get("start")
    if isinstance(start, (list, tuple)):
        start = np.asarray(start, float)
    ns = cfg["nullspace"]
    return HybridPolicy.fit(demos, robot, tau=cfg["task"]["tau"], q_start=start, nullspace=ns["kind"],
                            num_basis=int(ns["num_basis"]), attractor_gain=float(ns["gain"]),
                            kinematics=cfg["kinematics"], params=params, config=hconfig, settings=settings,
                            orientation=orientation, cone=_cone_setting(task))


def _cone_setting(task: dict):
    """The :class:`~jaxhybrid.methods.axis_cone.AxisCone` of ``task.cone_*`` (None without ``task.cone_deg``)."""
    if task.get("cone_deg") is None:
        if task.get("cone_flag") is not None:
            raise InvalidInputError("task.cone_flag", "given, but task.cone_deg is null (set the cone's half-angle)")
        return None
    from jaxhybrid.methods.axis_cone import AxisCone

    if not task.get("orientation", False):
        raise InvalidInputError("task.cone_deg", "an axis-cone constraint needs a full-pose task (set task.orientation=true)")
    names = {"cone_deg": "task.cone_deg", "axis": "task.cone_axis", "flag": "task.cone_flag",
             "smoothing": "task.cone_smoothing", "margin_deg": "task.cone_margin_deg"}
    try:
        return AxisCone(flag=task.get("cone_flag"), cone_deg=task["cone_deg"], axis=task.get("cone_axis", 2),
                        smoothing=task.get("cone_smoothing", 0.02), margin_deg=task.get("cone_margin_deg", 1.0))
    except InvalidInputError as exc:
        raise InvalidInputError(names[exc.field.split(".", 1)[1]], str(exc).split(": ", 1)[-1]) from None


def goal_quats(cfg: dict, num_goals: int):
    """(B, 4) wxyz goal orientations of ``task.goal_quats`` (in ``task.goal_quat_order``), or None."""
    task = cfg["task"]
    gq = task.get("goal_quats")
    if gq is None:
        return None
    if not task.get("orientation", False):
        raise InvalidInputError("task.goal_quats", "given, but task.orientation is false (set task.orientation=true)")
    from jaxhybrid.primitives.quaternion import check_quaternion

    from jaxhybrid.primitives.quaternion import check_order

    order = check_order("task.goal_quat_order", task.get("goal_quat_order"))
    q = check_quaternion("task.goal_quats", np.asarray(gq, float).reshape(-1, 4), order)
    if q.shape[0] not in (1, num_goals):
        raise InvalidInputError("task.goal_quats", f"give one orientation for all goals or one per goal ({num_goals}), "
                                                   f"got {q.shape[0]}")
    return np.broadcast_to(q, (num_goals, 4))


# ------------------------------------------------------------------ the commands (hydra-free cores)


def run_command(cfg: dict, out_dir, progress=print) -> dict:
    """``jaxhybrid run``: the paper's experiment for COMAN + teacher, else adapt a fitted policy to every goal."""
    from jaxhybrid.paper import experiment

    _cone_setting(cfg["task"])  # a cone on a position-only task is refused here, not silently dropped
    if cfg["robot"]["name"] == "coman" and not cfg["robot"].get("path") and cfg["demos"]["kind"] == "teacher" \
            and not cfg["task"].get("orientation", False):
        return experiment.run_experiment({k: cfg[k] for k in experiment.PAPER_KEYS}, out_dir, progress=progress)
    return adapt_goals(cfg, out_dir, progress)


#: Methods that fuse hand positions only (a full-pose task runs without them, saying so).
POSITION_ONLY = ("fusion",)


def position_only_methods(policy, methods, key: str) -> tuple:
    """``methods`` without the position-only ones when ``policy`` is a full-pose policy (logged)."""
    methods = tuple(methods)
    if not policy.orientation:
        return methods
    dropped = [m for m in methods if m in POSITION_ONLY]
    if dropped:
        log.warning("%s: %s fuse(s) hand positions only: left out of this full-pose task (joint_prior or "
                    "hybrid_residual adapt the orientation too)", key, ", ".join(dropped))
    return tuple(m for m in methods if m not in POSITION_ONLY)


def adapt_goals(cfg: dict, out_dir, progress=print) -> dict:
    """Fit on the configured demos, then run every method of ``cfg["methods"]`` towards ``task.goals``."""
    import time

    import jax

    from jaxhybrid.app.evaluate import _atomic_text
    from jaxhybrid.methods.registry import get_method
    from jaxhybrid.paper.experiment import versions

    for m in cfg["methods"]:
        get_method(m)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = make_robot(cfg)
    demos = make_demos(cfg, robot)
    goals = np.asarray(cfg["task"]["goals"], float).reshape(-1, 3)
    policy = make_policy(cfg, robot, demos)
    progress(f"[fit] {robot.name}: {demos.joints.shape[0]} demos x {demos.joints.shape[1]} samples, "
             f"tau {policy.info['tau']:.2f} s, start from {policy.info['q_start_source']}")
    gqs = goal_quats(cfg, len(goals))
    metrics = {"settings": cfg, "versions": versions(), "policy": policy.info, "goals": goals.tolist(), "methods": {}}
    num_steps = int(policy.model.joint.phase.shape[0])
    trajectories = {"goals": goals, "time_s": np.arange(num_steps) * float(policy.model.joint.params.dt),
                    "joint_names": np.asarray(robot.joint_names)}
    run_methods = position_only_methods(policy, cfg["methods"], "methods")
    for name in run_methods:
        t0 = time.perf_counter()
        res = policy.adapt(goals, jax.random.key(int(cfg["seed"])), method=name, goal_quat=gqs)
        wall = time.perf_counter() - t0
        trajectories[f"{name}/q"] = np.asarray(res.q, dtype=float)  # (G, N, D) executed joint trajectory
        trajectories[f"{name}/ee"] = np.asarray(res.ee, dtype=float)  # (G, N, 3) its hand path
        trajectories.setdefault("adapted_path", np.asarray(res.path, dtype=float)[..., :3])  # (G, N, 3) the Cartesian DMP
        metrics["methods"][name] = {
            "goal_error_mm": (res.goal_error * 1e3).tolist(), "path_rms_mm": (res.path_rms * 1e3).tolist(),
            "samples_beyond_limits": res.num_beyond_limits.tolist(), "limit_violation_rad": res.limit_violation.tolist(),
            "cost": res.cost.total.tolist(), "initial_cost": res.initial_cost.tolist(),
            "joint_rms_to_demo_mean_deg": np.degrees(np.sqrt(np.mean((res.q - np.asarray(policy.model.q_demo_mean)) ** 2,
                                                                      axis=(-2, -1)))).tolist(),
            "wall_s_with_compile": wall}
        angle = ""
        if res.goal_angle_error is not None:
            metrics["methods"][name].update({
                "goal_angle_error_deg": np.degrees(res.goal_angle_error).tolist(),
                "path_angle_rms_deg": np.degrees(res.path_angle_rms).tolist(),
                "goal_quat_wxyz": np.asarray(res.goal_quat).tolist()})
            angle = f", {np.round(np.asarray(np.degrees(res.goal_angle_error), dtype=float), 3).tolist()} deg"
        progress(f"[{name}] goal error {np.round(np.asarray(res.goal_error * 1e3, dtype=float), 3).tolist()} mm{angle}  ({wall:.1f} s)")
    policy.save(out / "policy.npz", overwrite=True)  # the run folder is claimed by this run
    import json

    write_trajectories(out, trajectories, run_methods)
    if cfg.get("figures", True):
        metrics["figures"] = run_figures(out, robot, policy, demos, trajectories, cfg["task"]["name"], progress)
    if cfg.get("media", True):
        metrics["media"] = run_video(out, robot, trajectories, run_methods, progress)
    _atomic_text(out / "metrics.json", json.dumps(metrics, indent=2, default=float))
    progress(f"[metrics] written {out / 'metrics.json'}; trajectories in {out / 'trajectories.npz'} (+ CSV)")
    progress(results_table(metrics))
    return metrics


def run_figures(out: Path, robot, policy, demos, arrays: dict, task_name: str, progress=print) -> dict:
    """``fig_joints.png`` and ``fig_hand_paths.png`` of a run on any robot (:mod:`jaxhybrid.app.figures`).

    A figure that fails is logged (with its traceback in the run log) and named in the result; the
    run's results are kept either way."""
    import time

    from jaxhybrid.app import figures

    t0 = time.perf_counter()
    methods = [k[:-2] for k in arrays if k.endswith("/q")]
    model = policy.model
    weight = None if model.demo_weight is None else np.asarray(model.demo_weight) > 0
    demos_q = None if model.q_demos is None else np.asarray(model.q_demos, float)
    if demos_q is not None and weight is not None:
        demos_q = demos_q[weight]  # padded copies left out
    demo_std = None
    if demos_q is None and model.q_demo_cov is not None:
        demo_std = np.sqrt(np.clip(np.diagonal(np.asarray(model.q_demo_cov, float), axis1=-2, axis2=-1), 0, None))
    title = f"{robot.name}, {task_name}"
    jobs = {
        "fig_joints.png": lambda path: figures.joints_figure(
            path, arrays["time_s"], {m: arrays[f"{m}/q"] for m in methods}, demos_q=demos_q,
            demo_mean=None if demos_q is not None else np.asarray(model.q_demo_mean, float), demo_std=demo_std,
            joint_names=robot.joint_names, lower=robot.lower, upper=robot.upper,
            title=f"{title}: executed joint trajectories"),
        "fig_hand_paths.png": lambda path: figures.hand_paths_figure(
            path, arrays["time_s"], {m: arrays[f"{m}/ee"] for m in methods}, arrays["goals"],
            adapted=arrays.get("adapted_path"), demos_x=np.asarray(demos.cartesian, float)[..., :3],
            title=f"{title}: hand paths"),
    }
    written, failed = [], {}
    for name, job in jobs.items():
        try:
            job(out / name)
            written.append(name)
        except Exception as exc:  # a figure that cannot be drawn must not lose the run's results
            log.exception("[figures] %s failed", name)
            failed[name] = f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    progress(f"[figures] {', '.join(written) or 'none'} written into {out} ({wall:.1f} s)"
             + "".join(f"; {n} FAILED ({why})" for n, why in failed.items()))
    return {"files": written, "failed": failed, "wall_s": wall}


def run_video(out: Path, robot, arrays: dict, methods, progress=print) -> dict:
    """``motion_goal0.mp4`` (+ ``motion_goal0_frame.png``): every method's executed motion towards the
    first goal, overlaid (:func:`jaxhybrid.app.render.render_motion`), small and short (480 x 360, at
    most about 60 frames). Without a working offscreen OpenGL it says why in one line and renders nothing."""
    import time
    import warnings

    from jaxhybrid.app import render

    t0 = time.perf_counter()
    t = np.asarray(arrays["time_s"], float)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.01
    duration = max(float(t[-1] - t[0]), dt)
    fps = float(np.clip(60.0 / duration, 2.0, 15.0))  # plays in real time, at most about 60 frames
    motions = {m: np.asarray(arrays[f"{m}/q"][0], float) for m in methods}
    pts = np.concatenate([np.asarray(arrays[f"{m}/ee"][0], float) for m in methods] + [np.asarray(arrays["goals"])[:1]])
    span = pts.max(0) - pts.min(0)
    flat = span[2] < 0.2 * max(span[0], span[1])  # a motion in a horizontal plane: seen from above, not edge-on
    settings = render.RenderSettings(width=480, height=360, fps=fps, outputs=("mp4", "png"), frame_at=1.0,
                                     elevation=-65.0 if flat else -15.0, timeout_s=300.0)
    try:
        with warnings.catch_warnings():  # unavailable GL: reported below in one line, not as a Python warning
            warnings.simplefilter("ignore", render.RenderWarning)
            res = render.render_motion(out, robot, motions, dt, np.asarray(arrays["goals"][0], float),
                                       settings=settings, name="motion_goal0")
    except Exception as exc:  # a render failure must not lose the run's results
        log.exception("[media] the video failed")
        res = None
        reason = f"the video failed ({type(exc).__name__}: {exc})"
    else:
        reason = res.reason
    wall = time.perf_counter() - t0
    if res is None or not res.available:
        progress(f"[media] no video: {reason}")
        return {"available": False, "reason": reason, "wall_s": wall}
    files = sorted(p.name for p in res.files.values())
    progress(f"[media] {', '.join(files)}: {', '.join(methods)} towards goal 0, {res.num_frames} frames "
             f"({res.width} x {res.height}, {res.backend}) in {wall:.1f} s")
    return {"available": True, "files": files, "frames": res.num_frames, "fps": res.fps, "width": res.width,
            "height": res.height, "backend": res.backend, "render_s": res.render_s, "wall_s": wall}


def write_trajectories(out: Path, arrays: dict, methods) -> None:
    """``trajectories.npz`` (every method's executed joints and hand path per goal) and one CSV per
    method and goal (``trajectories/<method>_goal<g>.csv``: time, joints, hand x y z), atomically."""
    from jaxhybrid._files import atomic_write

    with atomic_write(out / "trajectories.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    folder = out / "trajectories"
    folder.mkdir(exist_ok=True)
    names = [str(n) for n in arrays["joint_names"]]
    header = ",".join(["time_s", *names, "ee_x", "ee_y", "ee_z"])
    for m in methods:
        for g in range(arrays[f"{m}/q"].shape[0]):
            table = np.column_stack([arrays["time_s"], arrays[f"{m}/q"][g], arrays[f"{m}/ee"][g]])
            with atomic_write(folder / f"{m}_goal{g}.csv") as tmp:
                np.savetxt(tmp, table, delimiter=",", header=header, comments="", fmt="%.9g")


def results_table(metrics: dict) -> str:
    """The run's results as a markdown table (medians over goals), printed at the end of ``jaxhybrid run``."""
    rows = ["| method | goal error [mm] | path RMS [mm] | samples beyond limits | joint RMS to the demos' mean [deg] |",
            "|---|---|---|---|---|"]
    for name, m in metrics["methods"].items():
        med = lambda k: float(np.median(np.asarray(m[k], dtype=float)))  # noqa: E731
        rows.append(f"| {name} | {med('goal_error_mm'):.3f} | {med('path_rms_mm'):.2f} | "
                    f"{int(np.sum(m['samples_beyond_limits']))} | {med('joint_rms_to_demo_mean_deg'):.2f} |")
    return "results (median over goals):\n" + "\n".join(rows)


def evaluate_command(cfg: dict, out_dir, progress=print) -> dict:
    """``jaxhybrid evaluate``: leave-one-demo-out of ``evaluate.methods`` with ``evaluate.num_seeds`` seeds."""
    import time

    from jaxhybrid.app import evaluate
    from jaxhybrid.methods.registry import get_method

    for m in cfg["evaluate"]["methods"]:
        get_method(m)
    t0 = time.perf_counter()
    robot = make_robot(cfg)
    demos = make_demos(cfg, robot)
    if demos.joints.shape[0] < 2:
        raise InvalidInputError("demos", f"leave-one-out needs at least 2 demonstrations, got {demos.joints.shape[0]}")
    policy = make_policy(cfg, robot, demos)
    progress(f"[fit] {robot.name}: {demos.joints.shape[0]} demos x {demos.joints.shape[1]} samples, "
             f"tau {policy.info['tau']:.2f} s")
    from jaxhybrid.app import progress as progress_

    methods = position_only_methods(policy, cfg["evaluate"]["methods"], "evaluate.methods")
    with progress_.bar(1 + len(methods), "leave-one-out (fit, then methods)", unit="stage") as bar:
        def say(line: str) -> None:  # one line per stage of leave_one_out: the folds' fit, then each method
            progress(line)
            bar.update(1)
            bar.set_postfix_str(line[:60])

        res = progress_.call(evaluate.leave_one_out, policy, demos, methods=methods,
                             num_seeds=int(cfg["evaluate"]["num_seeds"]), seed=int(cfg["seed"]), progress=say,
                             cone_deg=cfg["evaluate"].get("cone_deg"), cone_axis=int(cfg["evaluate"].get("cone_axis", 2)),
                             label=f"leave-one-out over {demos.joints.shape[0]} folds")
    res["total_wall_s"] = time.perf_counter() - t0
    res["config"] = cfg
    evaluate.write_results(res, out_dir, figure=bool(cfg["figures"]),
                           title=f"{cfg['demos']['name']} on {robot.name}: leave-one-demo-out")
    progress(evaluate.format_table(res))
    progress(f"[evaluate] written {out_dir} ({res['total_wall_s']:.1f} s)")
    return res


# ------------------------------------------------------------------ hydra front end


def _register():
    from omegaconf import OmegaConf

    from jaxhybrid.app import config

    if not OmegaConf.has_resolver("uid"):
        OmegaConf.register_new_resolver("uid", lambda: uuid.uuid4().hex[:8])  # unique run folders
    if not OmegaConf.has_resolver("cfg_hash"):
        OmegaConf.register_new_resolver("cfg_hash", _config_hash_resolver)  # sweep job folders
    if not OmegaConf.has_resolver("run_name"):
        OmegaConf.register_new_resolver("run_name", run_folder_name)  # run folders named after robot and task
    config.register()


def run_folder_name(robot: str, task: str) -> str:
    """``${run_name:${robot.name},${task.name}}``: the run folder's name, ``<robot>_<task>``
    (``coman_handshake``, ``myarm_handshake``); a task already named after the robot keeps its name
    (``sawyer`` + ``sawyer_pouring`` -> ``sawyer_pouring``). Characters other than letters, digits,
    ``-``, ``_`` and ``.`` become ``_``."""
    import re

    robot, task = (re.sub(r"[^A-Za-z0-9._-]+", "_", str(v)).strip("._") or "run" for v in (robot, task))
    return task if task == robot or task.startswith(f"{robot}_") else f"{robot}_{task}"


def _config_hash_resolver(*, _root_) -> str:
    """``${cfg_hash:}``: a hash of the job's whole configuration (hydra's own node and display settings left out)."""
    from omegaconf import OmegaConf

    from jaxhybrid.app import checkpoint

    data = {}
    for k in _root_:
        if k in _NOT_HASHED:
            continue
        v = _root_[k]
        data[k] = OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v
    return checkpoint.config_hash(data)


def enable_compile_cache(setting=None) -> str | None:
    """Switch on JAX's persistent compilation cache; returns the folder, or None when switched off.

    Args:
        setting: the ``compile_cache`` config value: a folder, ``off``/``false``/``none`` (no cache),
            or None/empty for ``$JAXHYBRID_CACHE_DIR``, else :data:`DEFAULT_CACHE_DIR`.
    """
    import jax

    value = setting if setting not in (None, "") else os.environ.get(CACHE_ENV) or DEFAULT_CACHE_DIR
    if str(value).strip().lower() in ("off", "false", "none", "no", "0"):
        return None
    folder = Path(os.path.expanduser(str(value)))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        log.warning("compile cache %s is not usable (%s); compiling without it", folder, exc)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # small ones too: many per run
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    share_compile_cache()
    return str(folder)


#: Size bound of the compilation cache folder (least recently used entries are removed beyond it).
CACHE_MAX_BYTES = 8 << 30


def share_compile_cache(max_bytes: int = CACHE_MAX_BYTES) -> None:
    """Make the persistent compilation cache safe for processes that share its folder (the jobs of a
    parallel multirun, or a run beside a sweep): with a size bound JAX holds a file lock (``filelock``)
    around every read and write of the folder; without one, a process can read an entry another one is
    still writing."""
    import jax

    jax.config.update("jax_compilation_cache_max_size", int(max_bytes))


def _interrupted(out_dir: str, t_start: float) -> None:
    """Ctrl-C: say where the run stopped and leave at once (the compiled call in flight is abandoned)."""
    import time

    from jaxhybrid._files import atomic_write

    ck = Path(out_dir, "checkpoint.npz")
    where = f"the last complete checkpoint is {ck}" if ck.exists() else "no checkpoint was written yet"
    msg = (f"interrupted (Ctrl-C) after {time.perf_counter() - t_start:.1f} s; {where}. Run the same command with "
           f"hydra.run.dir={out_dir} to go on from there.")
    try:
        with atomic_write(Path(out_dir, "interrupted.txt")) as tmp:
            tmp.write_text(msg + "\n")
    except OSError:
        pass
    log.warning("%s", msg)
    print(f"\n{msg}", file=sys.stderr)
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(130)


def _log_file_only(msg: str, *args) -> None:
    """An INFO record for the run's log file(s) only (e.g. the ~120-line settings dump), not the console."""
    record = log.makeRecord(log.name, logging.INFO, __file__, 0, msg, args, None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler):
            handler.handle(record)


class FailedJobs:
    """Hydra callback: after a multirun, collect the job folders that hold ``error.txt`` or
    ``traceback.txt`` (written by a failed job, in this process or in a launcher's worker), so that
    :func:`main` exits non-zero and names them."""

    failed: list = []

    def on_multirun_end(self, config, **kwargs) -> None:
        root = Path(str(config.hydra.sweep.dir))
        found = sorted({p.parent for name in ("error.txt", "traceback.txt") for p in root.glob(f"**/{name}")})
        FailedJobs.failed.extend(str(p) for p in found)

    def __getattr__(self, name):  # the other callback hooks: nothing to do
        if name.startswith("on_"):
            return lambda *args, **kwargs: None
        raise AttributeError(name)


def _app(config_name: str, body):
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    @hydra.main(config_path="configs", config_name=config_name, version_base="1.3")
    def main(cfg):
        import time

        from hydra.types import RunMode

        from jaxhybrid.app import progress as progress_

        t_start = time.perf_counter()
        logging.getLogger("jax").setLevel(logging.WARNING)
        logging.captureWarnings(True)  # DataWarning & co. land in the run log too
        hc = HydraConfig.get()
        out_dir = hc.runtime.output_dir
        multirun = hc.mode == RunMode.MULTIRUN
        quiet = bool(cfg.get("quiet", False))
        progress_.quiet_console(quiet)
        progress_.configure(enabled=not quiet)
        try:
            if multirun and Path(out_dir, "metrics.json").exists():
                log.info("skipping finished job %s (metrics.json exists; same configuration hash)", out_dir)
                return
            cache = enable_compile_cache(cfg.get("compile_cache"))
            log.info("jaxhybrid %s into %s; compile cache %s", config_name, out_dir, cache or "off")
            _log_file_only("settings:\n%s", OmegaConf.to_yaml(cfg, resolve=True))  # the console stays short
            body(OmegaConf.to_container(cfg, resolve=True), out_dir, progress=log.info)
            log.info("done in %.1f s", time.perf_counter() - t_start)
        except KeyboardInterrupt:
            _interrupted(out_dir, t_start)
        except JaxHybridError as exc:  # a clear message, no traceback; the job folder keeps it
            Path(out_dir, "error.txt").write_text(f"{type(exc).__name__}: {exc}\n")
            log.error("%s", exc)
            print(f"error: {exc}", file=sys.stderr)
            if not multirun:
                raise SystemExit(2) from None
        except Exception:  # an unexpected failure: its traceback goes to the job folder too
            import traceback

            Path(out_dir, "traceback.txt").write_text(traceback.format_exc())
            log.exception("job failed")
            if not multirun:  # in a sweep the other jobs go on
                raise

    return main


_RUN_DIR_LOCK: list = []  # the open lock file of this process's run folder (released when the process ends)


def _claim_run_dir(overrides) -> None:
    """``hydra.run.dir=X`` given: claim X with an exclusive lock (``X/.jaxhybrid.lock``, holding the pid)
    before hydra writes anything there; a second process on the same folder is refused at once.

    The lock is an ``flock``: the kernel drops it when its process ends, so a killed run leaves
    no stale claim (its folder resumes as before).
    """
    import fcntl

    for o in overrides:
        if o.startswith("hydra.run.dir="):
            folder = Path(o.split("=", 1)[1]).expanduser()
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(folder / ".jaxhybrid.lock", os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
                os.close(fd)
                print(f"error: hydra.run.dir={folder} is in use by another jaxhybrid process (pid {holder}); "
                      "choose another folder or wait for it to end", file=sys.stderr)
                raise SystemExit(2) from None
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            _RUN_DIR_LOCK.append(fd)


def _refuse_finished_run_dir(overrides) -> None:
    """A run pointed at a finished run's folder would rewrite its ``.hydra/`` next to the old results.

    An unfinished run's folder (a ``checkpoint.npz``, no ``metrics.json``) is accepted: the run goes
    on from the checkpoint, and a checkpoint of another configuration is refused there.
    """
    for o in overrides:
        if o.startswith("hydra.run.dir="):
            folder = Path(o.split("=", 1)[1])
            if (folder / "metrics.json").exists():
                print(f"error: hydra.run.dir={folder} holds a finished run (metrics.json); choose another folder",
                      file=sys.stderr)
                raise SystemExit(2)


def _refuse_foreign_checkpoint(config_name: str, overrides) -> None:
    """Before hydra rewrites ``.hydra/`` of an unfinished run's folder: its checkpoint must be this configuration's.

    Composes the configuration the run would get (hydra's compose API, no job) and checks the
    folder's ``checkpoint.npz`` against it, so a mismatch is refused with the old folder untouched.
    """
    folder = next((Path(o.split("=", 1)[1]) for o in overrides if o.startswith("hydra.run.dir=")), None)
    if folder is None or not (folder / "checkpoint.npz").exists() or (folder / "metrics.json").exists():
        return
    from jaxhybrid.app import checkpoint
    from jaxhybrid.paper import experiment

    cfg = compose_config(config_name, overrides)
    if not (cfg["robot"]["name"] == "coman" and not cfg["robot"].get("path") and cfg["demos"]["kind"] == "teacher"):
        return
    checkpoint.load(folder / "checkpoint.npz", experiment.config_hash({k: cfg[k] for k in experiment.PAPER_KEYS}))


def _flag_value(argv, flags) -> str | None:
    """The value of a hydra flag (``--config-dir DIR`` or ``--config-dir=DIR``) in ``argv``, else None."""
    for i, a in enumerate(argv):
        for f in flags:
            if a == f and i + 1 < len(argv):
                return argv[i + 1]
            if a.startswith(f + "="):
                return a.split("=", 1)[1]
    return None


def _searchpath_override(folder) -> str:
    quoted = str(Path(folder).resolve()).replace("\\", "\\\\").replace("'", "\\'")
    return f"hydra.searchpath=['file://{quoted}']"


def config_search_overrides(argv, cwd=None) -> list[str]:
    """The override that adds ``./configs`` (of ``cwd``, default the working directory) to hydra's search path.

    Empty when the folder does not exist, or when the command line already says where to look
    (``--config-dir`` or a ``hydra.searchpath=`` override): those win.
    """
    if _flag_value(argv, _CONFIG_DIR_FLAGS) is not None or any(a.startswith("hydra.searchpath=") for a in argv):
        return []
    folder = Path(cwd or os.getcwd()) / LOCAL_CONFIGS
    return [_searchpath_override(folder)] if folder.is_dir() else []


def with_overrides(argv, extra) -> list[str]:
    """``argv`` with the overrides ``extra`` put next to the given ones (argparse takes the overrides
    as one run of positional arguments: ``run a=1 --cfg job b=2`` is refused), else at the end."""
    argv, extra = list(argv), list(extra)
    skip = False
    for i, a in enumerate(argv):
        if skip:
            skip = False
        elif a in _VALUED_FLAGS:
            skip = True
        elif not a.startswith("-"):
            return argv[:i] + extra + argv[i:]
    return argv + extra


def _search_folders(argv, cwd=None) -> list[Path]:
    """The config folders the command line adds to the package's: ``--config-dir``, else ``./configs``."""
    given = _flag_value(argv, _CONFIG_DIR_FLAGS)
    if given is not None:
        return [Path(os.path.expanduser(given))]
    for a in argv:  # hydra.searchpath=[file:///a,'file:///b'] (pkg:// entries hold no files to look at)
        if a.startswith("hydra.searchpath="):
            entries = a.split("=", 1)[1].strip().strip("[]").split(",")
            return [Path(e.strip().strip("'\"")[len("file://"):]) for e in entries
                    if e.strip().strip("'\"").startswith("file://")]
    folder = Path(cwd or os.getcwd()) / LOCAL_CONFIGS
    return [folder] if folder.is_dir() else []


def _config_groups(argv, cwd=None) -> set:
    """Names of the config groups (sub-folders) of the package's configs and of the added folders."""
    from importlib import resources

    groups = {p.name for p in resources.files("jaxhybrid.configs").iterdir() if p.is_dir() and p.name[0] not in "._"}
    for folder in _search_folders(argv, cwd):
        if folder.is_dir():
            groups |= {p.name for p in folder.iterdir() if p.is_dir() and p.name[0] not in "._"}
    return groups


def compose_config(config_name: str, overrides=(), cwd=None) -> dict:
    """The configuration a command would run with (hydra's compose API: no job, no output folder).

    Reads the package's configs plus the folders :func:`config_search_overrides` adds (or
    ``--config-dir``), applies ``overrides`` (hydra's own ``hydra.*`` settings and flags are left out),
    and returns the resolved dict.
    """
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    _register()
    if config_name == "sweep":
        from jaxhybrid.app import sweep

        sweep.register()
    argv = list(overrides)
    keep, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in _VALUED_FLAGS:
            skip = True
            continue
        if a.startswith("-") or (a.startswith("hydra.") and not a.startswith("hydra.searchpath=")):
            continue
        keep.append(a)
    given = _flag_value(argv, _CONFIG_DIR_FLAGS)
    if given is not None:
        keep.append(_searchpath_override(os.path.expanduser(given)))
    else:
        keep += config_search_overrides(argv, cwd)
    with initialize_config_module(config_module="jaxhybrid.configs", version_base="1.3"):
        return OmegaConf.to_container(compose(config_name, overrides=keep), resolve=True)


def _check_presets(argv, cwd=None) -> None:
    """``+experiment=NAME`` (or ``experiment=NAME``) naming no preset file: say where presets are looked for."""
    for a in argv:
        key, _, value = a.partition("=")
        if key.lstrip("+~") != "experiment" or not value or key.startswith("~"):
            continue
        folders = _search_folders(argv, cwd)
        if any((f / "experiment" / f"{value}.yaml").is_file() for f in folders):
            continue
        known = sorted({p.stem for f in folders for p in (f / "experiment").glob("*.yaml")})
        where = ", ".join(str(f) for f in folders) or f"none (no ./{LOCAL_CONFIGS} here and no --config-dir)"
        hint = f"; presets found: {', '.join(known)}" if known else ""
        raise InvalidInputError("experiment", f"no preset {value!r} (experiment/{value}.yaml) in the config folders "
                                              f"searched: {where}{hint}. Run from the repository's checkout (its "
                                              f"configs/ folder) or give --config-dir /path/to/configs")


def schema_keys() -> tuple[set, set]:
    """``(keys, open_prefixes)`` of the run schema: every dotted setting name, and the dict-valued ones
    (``demos.keys``) that take any sub-key."""
    import dataclasses
    import typing

    from jaxhybrid.app import config

    keys, open_ = set(), set()

    def walk(cls, prefix):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            name = f"{prefix}{f.name}"
            keys.add(name)
            tp = hints[f.name]
            if dataclasses.is_dataclass(tp):
                walk(tp, name + ".")
            elif typing.get_origin(tp) in (dict, typing.Dict) or tp is typing.Any:
                open_.add(name)

    walk(config.RunConfig, "")
    return keys, open_


def check_override_keys(overrides, groups=()) -> None:
    """Refuse an override of an unknown setting, with the closest known names (difflib).

    Hydra's own settings (``hydra.*``), config-group paths (``hydra/launcher=...``), the names of
    config ``groups`` that are no setting (``+experiment=...``) and command line flags are left to hydra.

    Raises:
        InvalidInputError: naming the unknown key, e.g. ``optimiser.c: unknown setting; did you mean optimizer.c?``.
    """
    import difflib

    keys, open_ = schema_keys()
    for o in overrides:
        if o.startswith("-") or "=" not in o:
            continue
        key = o.split("=", 1)[0].lstrip("+~").strip()
        if not key or key.startswith("hydra") or "/" in key or "@" in key:
            continue
        if key in keys or key in groups or any(key.startswith(p + ".") for p in open_):
            continue
        close = difflib.get_close_matches(key, sorted(keys), n=3, cutoff=0.6)
        if not close:
            close = difflib.get_close_matches(key, sorted(keys), n=3, cutoff=0.4)
        hint = f"; did you mean {close[0]}?" if close else ""
        if len(close) > 1:
            hint += f" (also close: {', '.join(close[1:])})"
        raise InvalidInputError(key, f"unknown setting (override {o!r}){hint}")


# ------------------------------------------------------------------ jaxhybrid view


def _has_display() -> bool:
    """Whether a window can open: a display server on Linux (``$DISPLAY``/``$WAYLAND_DISPLAY``); elsewhere assumed."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _run_settings(folder: Path) -> dict | None:
    """The settings a run folder was made with: ``metrics.json``'s, else hydra's ``.hydra/config.yaml``."""
    import json

    metrics = folder / "metrics.json"
    if metrics.is_file():
        try:
            settings = json.loads(metrics.read_text()).get("settings")
        except (OSError, ValueError):
            settings = None
        if isinstance(settings, dict) and "robot" in settings:
            return settings
    config = folder / ".hydra" / "config.yaml"
    if config.is_file():
        from omegaconf import OmegaConf

        return OmegaConf.to_container(OmegaConf.load(config), resolve=False)
    return None


def _run_robot(folder: Path, settings: dict):
    """The run's robot, its model file found from the folder the run started in when given relatively."""
    import copy

    cfg = copy.deepcopy(settings)
    rc = cfg["robot"]
    hydra_yaml = folder / ".hydra" / "hydra.yaml"
    started_in = None
    if hydra_yaml.is_file():
        from omegaconf import OmegaConf

        started_in = OmegaConf.select(OmegaConf.load(hydra_yaml), "hydra.runtime.cwd")
    if started_in and rc.get("path") not in (None, "", "???"):
        root = rc.get("data_root")
        if root and not Path(os.path.expanduser(root)).is_absolute():
            rc["data_root"] = str(Path(started_in) / root)
        elif not root and not Path(os.path.expanduser(rc["path"])).is_absolute():
            rc["path"] = str(Path(started_in) / rc["path"])
    return make_robot(cfg)


def _replay(robot, q: np.ndarray, dt: float, goal=None, *, loop: bool = True) -> None:
    """Play the joint trajectory ``q`` (N, D) in real time in MuJoCo's interactive viewer (until it is closed)."""
    import time

    import mujoco
    import mujoco.viewer

    m = robot.model
    d = mujoco.MjData(m)
    qpos = np.stack([robot.full_qpos(qk) for qk in q])
    with mujoco.viewer.launch_passive(m, d) as viewer:
        if goal is not None:
            with viewer.lock():
                viewer.user_scn.ngeom = 1
                mujoco.mjv_initGeom(viewer.user_scn.geoms[0], int(mujoco.mjtGeom.mjGEOM_SPHERE), np.array([0.02, 0, 0]),
                                    np.asarray(goal, float), np.eye(3).ravel(), np.array([1.0, 0.8, 0.0, 1.0], np.float32))
        n = 0
        while viewer.is_running():
            t0 = time.perf_counter()
            with viewer.lock():
                d.qpos[:] = qpos[n]
                mujoco.mj_forward(m, d)
            viewer.sync()
            n += 1
            if n == len(qpos):
                if not loop:
                    break
                n = 0
                time.sleep(1.0)  # a pause between repeats
            time.sleep(max(0.0, dt - (time.perf_counter() - t0)))


def view_run(folder, *, method: str | None = None, goal: int = 0, viewer: bool | None = None,
             render: bool = False, loop: bool = True, say=print) -> Path | None:
    """Show the executed motion of the finished run in ``folder``.

    With a display (and ``viewer`` not False) the motion of ``method`` towards goal ``goal`` is replayed
    in MuJoCo's interactive viewer. Without one, the run's video is named (``say``) and returned; a run
    without a video (or ``render=True``) gets one rendered into the folder
    (``view_<method>_goal<g>.mp4``, :func:`jaxhybrid.app.render.render_motion`).

    Args:
        folder: a run folder of ``jaxhybrid run`` (``trajectories.npz``, or a video).
        method: the method to show (default ``hybrid`` when the run has it, else its first method).
        goal: index of the goal.
        viewer: True: the viewer or an error; False: never the viewer; None: the viewer where a display exists.
        render: render a video of this method and goal even when the run has one.
        loop: the viewer repeats the motion until its window is closed.

    Returns:
        The video shown, or None after the interactive viewer.

    Raises:
        InvalidInputError: ``RUN_FOLDER`` holds no run, or ``method``/``goal`` are not in it, or there is
            nothing to show here (no display, no video, no offscreen OpenGL to render one).
    """
    folder = Path(os.path.expanduser(str(folder)))
    if not folder.is_dir():
        raise InvalidInputError("RUN_FOLDER", f"{folder} is not a folder")
    traj_path = folder / "trajectories.npz"
    marks = ("trajectories.npz", "metrics.json", "checkpoint.npz", ".hydra/config.yaml")
    if not any((folder / m).is_file() for m in marks):
        inside = sorted({p.parent for m in marks[:2] for p in folder.glob(f"*/{m}")})
        hint = f"; runs inside it: {', '.join(str(p) for p in inside[:5])}{' ...' if len(inside) > 5 else ''}" \
            if inside else ""
        raise InvalidInputError("RUN_FOLDER", f"{folder} holds no jaxhybrid run (none of {', '.join(marks)}){hint}")
    videos = [v for pattern in ("*.mp4", "*/*.mp4") for v in sorted(folder.glob(pattern))] or \
        [v for pattern in ("*.gif", "*/*.gif") for v in sorted(folder.glob(pattern))]
    if not traj_path.is_file() and not videos:
        if (folder / "checkpoint.npz").is_file() and not (folder / "metrics.json").is_file():
            why = ("it holds an unfinished run (a checkpoint, no results): finish it with the same command and "
                   f"hydra.run.dir={folder}")
        else:
            why = "no trajectories.npz and no video"
        raise InvalidInputError("RUN_FOLDER", f"{folder} holds no motion to view: {why}")
    motions, dt, goal_xyz = {}, None, None
    if traj_path.is_file():
        with np.load(traj_path) as f:
            arrays = {k: f[k] for k in f.files}
        methods = [k[:-2] for k in arrays if k.endswith("/q")]
        if not methods:
            raise InvalidInputError("RUN_FOLDER", f"{traj_path} holds no executed motion (no '<method>/q' array)")
        method = method or ("hybrid" if "hybrid" in methods else methods[0])
        if method not in methods:
            raise InvalidInputError("method", f"{method!r} is not in this run; it has {', '.join(methods)}")
        num_goals = arrays[f"{method}/q"].shape[0]
        if isinstance(goal, bool) or not isinstance(goal, (int, np.integer)) or not 0 <= goal < num_goals:
            raise InvalidInputError("goal", f"must be a goal index in 0..{num_goals - 1}, got {goal!r}")
        motions = {method: arrays[f"{method}/q"][goal], **{m: arrays[f"{m}/q"][goal] for m in methods if m != method}}
        t = np.asarray(arrays["time_s"], float)
        dt = float(t[1] - t[0]) if t.size > 1 else 0.01
        goal_xyz = np.asarray(arrays["goals"], float)[goal] if "goals" in arrays else None
    elif method is not None or viewer:
        raise InvalidInputError("RUN_FOLDER", f"{folder} holds videos but no trajectories.npz: nothing to replay "
                                              f"(the videos: {', '.join(str(v) for v in videos)})")
    want_viewer = _has_display() if viewer is None else bool(viewer)
    if viewer and not _has_display():
        raise InvalidInputError("viewer", "no display here ($DISPLAY is not set); leave out --viewer to get the video")
    robot = None
    if motions:
        settings = _run_settings(folder)
        if settings is None:
            raise InvalidInputError("RUN_FOLDER", f"{folder} does not say which robot ran (no metrics.json settings "
                                                  "and no .hydra/config.yaml)")
        robot = _run_robot(folder, settings)
    if want_viewer and motions:
        try:
            say(f"[view] {method}, goal {goal}: {len(motions[method])} samples in MuJoCo's viewer (close it to end)")
            _replay(robot, motions[method], dt, goal_xyz, loop=loop)
            return None
        except Exception as exc:  # a viewer that cannot open (e.g. no mjpython on macOS): the video instead
            if viewer:
                raise
            say(f"[view] the viewer did not open ({type(exc).__name__}: {exc}); showing the video instead")
    own = folder / f"view_{method}_goal{goal}.mp4"  # rendered by an earlier view
    made = [v for v in videos if not v.name.startswith("view_")]  # the run's own
    wanted = [own] if motions and own.is_file() else [v for v in made if f"goal{goal}" in v.as_posix()]
    if not wanted and (len(made) == 1 or not motions):
        wanted = made
    if wanted and not render:
        why = ("no display" if not _has_display() else "viewer off") if motions else "no trajectories.npz to replay"
        for v in wanted:
            say(f"[view] {why}: the run's video is {v}")
        return wanted[0]
    if not motions:
        raise InvalidInputError("RUN_FOLDER", f"{folder} holds no trajectories.npz: nothing to render")
    from jaxhybrid.app import render as render_

    name = f"view_{method}_goal{goal}"
    res = render_.render_motion(folder, robot, motions, dt, goal_xyz, name=name,
                                settings=render_.RenderSettings(outputs=("mp4",)))
    if not res.available:
        raise InvalidInputError("RUN_FOLDER", f"no display and no video in {folder}, and none can be rendered here "
                                              f"({res.reason}); the executed joints are in {traj_path} and "
                                              f"{folder / 'trajectories'}/*.csv")
    say(f"[view] {'no display' if not _has_display() else 'viewer off'}: rendered {res.files['mp4']} ({res.num_frames} frames, {method} opaque, "
        f"{', '.join(m for m in motions if m != method) or 'no other method'} translucent)")
    return res.files["mp4"]


def view_main(argv) -> int:
    """``jaxhybrid view RUN_FOLDER [--method NAME] [--goal G] [--no-viewer | --viewer] [--render] [--once]``."""
    import argparse
    import warnings

    ap = argparse.ArgumentParser(prog="jaxhybrid view", description=(
        "Replay the executed motion of a finished run in MuJoCo's viewer where a display exists; "
        "otherwise name the run's video, or render one into the run folder."))
    ap.add_argument("run_folder", metavar="RUN_FOLDER", help="a folder written by jaxhybrid run")
    ap.add_argument("--method", default=None, help="the method to show (default: hybrid, else the run's first)")
    ap.add_argument("--goal", type=int, default=0, help="index of the goal (default 0)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--no-viewer", dest="viewer", action="store_false", default=None,
                       help="never open the viewer: the video (rendered if the run has none)")
    group.add_argument("--viewer", dest="viewer", action="store_true", help="the viewer or an error")
    ap.add_argument("--render", action="store_true", help="render this method and goal even when the run has a video")
    ap.add_argument("--once", action="store_true", help="play the motion once, then close the viewer")
    args = ap.parse_args(argv)
    try:
        from jaxhybrid.app.render import RenderWarning

        with warnings.catch_warnings():  # the reason is in the error below
            warnings.simplefilter("ignore", RenderWarning)
            view_run(args.run_folder, method=args.method, goal=args.goal, viewer=args.viewer, render=args.render,
                     loop=not args.once)
    except JaxHybridError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> None:
    """Entry point of the ``jaxhybrid`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-V", "--version"):
        from jaxhybrid import __version__

        print(f"jaxhybrid {__version__}")
        raise SystemExit(0)
    if argv and argv[0] not in ("-h", "--help") and argv[0] not in COMMANDS:
        import difflib

        close = difflib.get_close_matches(argv[0], list(COMMANDS), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        print(f"error: unknown command '{argv[0]}'{hint} (commands: {', '.join(COMMANDS)}; jaxhybrid --help)",
              file=sys.stderr)
        raise SystemExit(2)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        raise SystemExit(0)
    command, rest = argv[0], argv[1:]
    os.environ.setdefault("MPLBACKEND", "Agg")
    _register()
    from jaxhybrid.paper import random_goals

    bodies = {"run": ("run", run_command), "evaluate": ("evaluate", evaluate_command),
              "random-goals": ("random_goals", lambda cfg, out, progress: random_goals.run_random_goals(
                  {k: cfg[k] for k in ("robot", "task", "optimizer", "gradient", "cmaes", "nullspace", "cost", "ik",
                                       "seed", "figures")}, out, num_goals=int(cfg["num_goals"]),
                  seed=int(cfg["goal_seed"]), progress=progress))}
    if command in PLUGINS:
        import importlib

        config_name, target = PLUGINS[command]
        module, func = target.split(":")
        fn = getattr(importlib.import_module(module), func)
        if config_name is None:
            raise SystemExit(fn(rest) or 0)
        bodies[command] = (config_name, fn)
        if config_name == "sweep":
            from jaxhybrid.app import sweep as sweep_module

            sweep_module.register()  # the sweep schema (hydra's ConfigStore) before hydra composes
    config_name, body = bodies[command]
    rest = with_overrides(rest, config_search_overrides(rest))  # ./configs (the checkout's presets), unless told otherwise
    try:
        _check_presets(rest)
        if config_name in ("run", "evaluate", "random_goals"):  # the run schema's commands
            check_override_keys(rest, groups=_config_groups(rest))
    except InvalidInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    _refuse_finished_run_dir(rest)
    if "-m" not in rest and "--multirun" not in rest:
        _claim_run_dir(rest)
    if config_name == "run":
        try:
            _refuse_foreign_checkpoint(config_name, rest)
        except JaxHybridError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
    sys.argv = [f"jaxhybrid {command}"] + rest
    import jaxhybrid.cli as this  # the module hydra's callback target names (not __main__ under python -m)

    failed = this.FailedJobs.failed
    failed.clear()
    _app(config_name, body)()
    if failed:
        print(f"error: {len(failed)} job(s) of the multirun failed (error.txt / traceback.txt inside):",
              file=sys.stderr)
        for folder in failed:
            print(f"  {folder}", file=sys.stderr)
        raise SystemExit(1)


if __name__ == "__main__":
    main()


def sweep_references(cfg: dict, robot, policy, goals: list) -> tuple[np.ndarray, str]:
    """(G, N, D) joint reference per goal: the teacher's ground truth for the COMAN teacher, else the
    mean demonstrated joint trajectory."""
    n, d = policy.model.q_demo_mean.shape
    if cfg["demos"]["kind"] == "teacher":
        from jaxhybrid.paper.teacher import coman_teacher

        task = cfg["task"]
        teacher = coman_teacher(robot, task["name"], duration=float(task["tau"] or 7.0), num_steps=int(task["num_steps"]))
        refs = np.stack([np.asarray(teacher.demonstrate(np.asarray(g))[2], float) for g in goals])
        if refs.shape[1:] == (n, d):
            return refs, "teacher"
    return np.broadcast_to(np.asarray(policy.model.q_demo_mean, float), (len(goals), n, d)), "demo_mean"


def sweep_command(cfg: dict, out_dir: str, progress=log.info) -> dict:
    """``jaxhybrid sweep``: :func:`jaxhybrid.app.sweep.sweep_job` on the robot, demos and policy the
    config names, each goal scored against the teacher (COMAN) or the mean demonstration."""
    from jaxhybrid.app import sweep

    def build(cfg, goals):
        robot = make_robot(cfg)
        demos = make_demos(cfg, robot)
        policy = make_policy(cfg, robot, demos)
        return (robot, demos, policy, *sweep_references(cfg, robot, policy, goals))

    return sweep.sweep_job(cfg, out_dir, build, progress)
