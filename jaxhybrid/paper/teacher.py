"""A demonstration generator ("teacher") for the paper's two COMAN tasks.

The paper's COMAN recordings are not public, so demonstrations come from a scripted teacher that
moves in **joint space** with a posture style of its own; Cartesian positions are then obtained by
forward kinematics, so both spaces are exactly consistent, as in a kinesthetic recording.

How the teacher moves towards a Cartesian goal ``g`` (all host-side NumPy + MuJoCo C):

1. Final posture ``q_g``: damped-least-squares IK of the position ``g`` from the start posture
   with a null-space attractor towards the teacher's *style posture* (torso turned and bent, elbow
   out and strongly flexed). Plain ``theta = 0`` IK is the minimum-norm motion and does not produce
   this style, which is what makes the hybrid experiment informative (measured in the tests).
2. ``handshake``: a minimum-jerk reach ``q_start -> q_g`` over the first ``reach_fraction`` of the
   movement (the torso lags the arm a little), then a waving motion carried mainly by the elbow
   (``waves`` cycles under a ``sin`` envelope, a small shoulder-yaw co-motion) until ``wave_end``,
   then the hand holds still at ``q_g`` (the hand-shake position) to the end.
3. ``striking``: a wind-up away from the target, then a fast minimum-jerk swing through the target
   that ends, at rest, at ``q_g`` (the goal is the end of the swing).

Teacher families (``family``), four plausible ways a person resolves the arm's redundancy; each
is written from how a demonstrator might move, not from what any adaptation method needs:

* ``"posture"`` -- the style above: every reach ends near one preferred posture (torso turned and
  bent, elbow out and strongly flexed), whatever the goal.
* ``"minimal"`` -- minimal motion: the preferred posture is the start posture, so the final posture
  is the IK solution closest to where the arm already is (a demonstrator who moves as little as
  possible).
* ``"goal_following"`` -- the preferred posture moves with the goal: the torso turns towards the
  goal's azimuth and bends towards a low goal, and the elbow opens for a far goal (a person who
  "faces" the target and stretches for it).
* ``"time_varying"`` -- the redundancy resolution changes during the movement: the posture style
  at the end, but on the way the demonstrator leans into the reach with the torso and swings the
  elbow out, a joint excursion projected into the hand's null space (so the hand path is that of
  the posture style to first order) that peaks mid-reach and returns to zero at the end.

:func:`teacher_family` builds one; its ``person`` seed jitters the preferred posture by a few
degrees (different demonstrators of one family), and :func:`demo_sets` draws several demonstration
sets (one per seed) of a family.

Variation between demonstrations is controlled by one seed: goals scattered around the nominal
goal, wave amplitude and phase timing jittered by a few percent. Because the teacher can
demonstrate any goal, ``demonstrate(goal)`` with the nominal style is the ground truth for an
unseen goal (never used for fitting).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from jaxhybrid.errors import InvalidInputError

TASKS = ("handshake", "striking")
FAMILIES = ("posture", "minimal", "goal_following", "time_varying")
#: goal around which the goal-following style equals the posture style (the handshake demo goal)
REFERENCE_GOAL = (0.25, -0.20, 0.15)

# Style of the teacher on COMAN (radians), by joint name; joints not named keep their start value.
COMAN_HANDSHAKE_STYLE: Mapping[str, float] = {
    "WaistLat": 0.0,
    "WaistSag": 0.25,
    "WaistYaw": -0.45,
    "RShLat": -0.6,
    "RShYaw": 0.5,
    "RElbj": -1.6,
    "RForearmPlate": 0.6,
    "RWrj1": 0.2,
}
COMAN_STRIKING_STYLE: Mapping[str, float] = {
    "WaistSag": 0.15,
    "WaistYaw": 0.5,
    "RShLat": -0.3,
    "RShYaw": -0.4,
    "RElbj": -0.5,
}


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile ``10u^3 - 15u^4 + 6u^5`` on ``u`` clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


@dataclass(frozen=True)
class Teacher:
    """Scripted demonstrator for one robot and task.

    Attributes:
        fk_jac: host function q (D,) -> (position (3,), position Jacobian (3, D)), e.g.
            ``Robot.reference_fk_and_jacobian`` (MuJoCo C).
        joint_names: (D,) names of the chain's joints.
        q_start: (D,) start posture; lower, upper: (D,) joint limits.
        task: ``"handshake"`` or ``"striking"``.
        style: joint name -> preferred angle of the teacher.
        duration: seconds (the paper's tau = 7 s); num_steps: samples per demo.
    """

    fk_jac: Callable
    joint_names: tuple
    q_start: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    task: str = "handshake"
    style: Mapping[str, float] = field(default_factory=lambda: dict(COMAN_HANDSHAKE_STYLE))
    duration: float = 7.0
    num_steps: int = 700
    reach_fraction: float = 0.45
    wave_end: float = 0.8  # then the hand holds the hand-shake position (the DMP settles)
    waves: int = 1
    wave_amplitude: float = 0.35  # rad, elbow
    windup_fraction: float = 0.45
    family: str = "posture"
    #: goal_following: rad of WaistYaw per rad of goal azimuth, WaistSag per m of goal height below
    #: the reference, RElbj opening per m of goal distance beyond the reference
    goal_gains: tuple = (0.8, 1.5, 3.0)
    #: time_varying: peak of the null-space excursion (rad) of WaistYaw, WaistSag, RShYaw, RElbj
    excursion: tuple = (0.35, 0.15, 0.3, -0.3)

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise InvalidInputError("family", f"must be one of {FAMILIES}, got {self.family!r}")
        if self.task not in TASKS:
            raise InvalidInputError("task", f"must be one of {TASKS}, got {self.task!r}")
        unknown = sorted(set(self.style) - set(self.joint_names))
        if unknown:
            raise InvalidInputError("style", f"unknown joints {unknown}; the chain has {list(self.joint_names)}")
        if self.num_steps < 3 or self.duration <= 0:
            raise InvalidInputError("num_steps/duration", "need num_steps >= 3 and duration > 0")

    # ----------------------------------------------------------------- postures
    def _set(self, q, name, delta):
        if name in self.joint_names:
            q[self.joint_names.index(name)] += delta

    def style_posture(self, goal=None) -> np.ndarray:
        """The preferred posture of the family (for ``goal_following`` it depends on ``goal``)."""
        q = np.array(self.q_start, dtype=float)
        if self.family == "minimal":
            return np.clip(q, self.lower, self.upper)
        for name, value in self.style.items():
            q[self.joint_names.index(name)] = value
        if self.family == "goal_following" and goal is not None:
            g, r = np.asarray(goal, dtype=float), np.asarray(REFERENCE_GOAL)
            k_yaw, k_sag, k_elb = self.goal_gains
            d_az = np.arctan2(g[1], g[0]) - np.arctan2(r[1], r[0])
            self._set(q, "WaistYaw", k_yaw * d_az)
            self._set(q, "WaistSag", k_sag * (r[2] - g[2]))
            self._set(q, "RElbj", k_elb * (np.linalg.norm(g) - np.linalg.norm(r)))
        return np.clip(q, self.lower, self.upper)

    def final_posture(self, goal, *, iters: int = 400, tol: float = 1e-6) -> tuple[np.ndarray, float]:
        """IK of ``goal`` with a null-space pull towards the style posture; returns (q_g, error in m)."""
        goal = np.asarray(goal, dtype=float)
        q = np.array(self.q_start, dtype=float)
        q_style = self.style_posture(goal)
        margin = 1e-3
        # first with the pull towards the style, then (if a limit blocks the goal) without it
        for pull_gain in (0.2, 0.0):
            for _ in range(iters):
                pos, jac = self.fk_jac(q)
                err = goal - pos
                pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-4 * np.eye(3))
                pull = pull_gain * (q_style - q)
                step = pinv @ (0.5 * err) + pull - pinv @ (jac @ pull)
                q = np.clip(q + step, self.lower + margin, self.upper - margin)
                if np.linalg.norm(err) < tol and np.linalg.norm(pull) < 1e-4:
                    break
            if np.linalg.norm(goal - self.fk_jac(q)[0]) < 1e-4:
                break
        err = float(np.linalg.norm(goal - self.fk_jac(q)[0]))
        return q, err

    # ---------------------------------------------------------------- movements
    def joint_trajectory(self, goal, *, amplitude_scale: float = 1.0, timing_scale: float = 1.0) -> np.ndarray:
        """(N, D) joint trajectory towards ``goal`` (the end posture reaches it exactly)."""
        q_goal, err = self.final_posture(goal)
        if err > 1e-3:
            raise InvalidInputError("goal", f"{np.round(np.asarray(goal, dtype=float), 4).tolist()} is out of the teacher's reach ({err * 1e3:.1f} mm)")
        u = np.linspace(0.0, 1.0, self.num_steps)[:, None]
        dq = q_goal - self.q_start
        names = self.joint_names
        if self.task == "handshake":
            t_reach = self.reach_fraction * timing_scale
            lag = np.array([0.15 if n.startswith("Waist") else 0.0 for n in names])  # torso lags the arm
            prog = minimum_jerk((u - lag * t_reach) / (t_reach * (1.0 - lag) + 1e-12))
            q = self.q_start + prog * dq
            w = np.clip((u - t_reach) / (self.wave_end - t_reach), 0.0, 1.0)
            wave = np.sin(2 * np.pi * self.waves * w) * np.sin(np.pi * w)
            amp = np.zeros(len(names))
            for name, share in (("RElbj", 1.0), ("RShYaw", 0.25), ("RForearmPlate", 0.15)):
                if name in names:
                    amp[names.index(name)] = share * self.wave_amplitude * amplitude_scale
            q = q + wave * amp
        else:  # striking: wind-up (away from the target), then a fast swing through it
            t_wind = self.windup_fraction * timing_scale
            q_back = self.q_start - 0.6 * amplitude_scale * dq
            q_back = np.clip(q_back, self.lower + 1e-3, self.upper - 1e-3)
            wind = minimum_jerk(u / t_wind)
            swing = minimum_jerk((u - t_wind) / 0.25)  # fast swing, then a still follow-through
            q = self.q_start + wind * (q_back - self.q_start) + swing * (q_goal - q_back)
        if self.family == "time_varying":
            q = self._nullspace_excursion(q, u[:, 0], amplitude_scale)
        return np.clip(q, self.lower, self.upper)

    def _nullspace_excursion(self, q, u, amplitude_scale):
        """Add a joint excursion, projected into the hand's null space at every sample, peaking
        mid-reach (``sin^2`` bump over the first 80 % of the movement, zero at both ends)."""
        d = np.zeros(q.shape[1])
        for name, value in zip(("WaistYaw", "WaistSag", "RShYaw", "RElbj"), self.excursion):
            self._set(d, name, value * amplitude_scale)
        bump = np.sin(np.pi * np.clip(u / 0.8, 0.0, 1.0)) ** 2
        out = np.array(q)
        for n in range(q.shape[0]):
            if bump[n] == 0.0:
                continue
            _, jac = self.fk_jac(q[n])
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-6 * np.eye(3))
            out[n] = q[n] + bump[n] * (d - pinv @ (jac @ d))
        margin = 1e-3
        return np.clip(out, self.lower + margin, self.upper - margin)

    def demonstrate(self, goal, *, amplitude_scale: float = 1.0, timing_scale: float = 1.0):
        """One demonstration in both spaces: (time (N,), cartesian (N,3), joints (N,D))."""
        q = self.joint_trajectory(goal, amplitude_scale=amplitude_scale, timing_scale=timing_scale)
        x = np.stack([self.fk_jac(qi)[0] for qi in q])
        t = np.linspace(0.0, self.duration, self.num_steps)
        return t, x, q

    def demonstrations(self, goal, num_demos: int = 4, *, spread: float = 0.04, seed: int = 0):
        """``num_demos`` demos towards goals scattered (``spread`` m) around ``goal``, jittered by seed.

        Returns: time (M, N), cartesian (M, N, 3), joints (M, N, D), goals (M, 3).
        """
        rng = np.random.default_rng(seed)
        goal = np.asarray(goal, dtype=float)
        corners = np.array([[1, 1, 0], [1, -1, 0], [-1, 1, 1], [-1, -1, -1]], dtype=float)
        offsets = (corners[np.arange(num_demos) % 4] + 0.3 * rng.standard_normal((num_demos, 3))) * spread
        out_t, out_x, out_q = [], [], []
        for m in range(num_demos):
            t, x, q = self.demonstrate(
                goal + offsets[m],
                amplitude_scale=1.0 + 0.1 * rng.standard_normal(),
                timing_scale=1.0 + 0.04 * rng.standard_normal(),
            )
            out_t.append(t), out_x.append(x), out_q.append(q)
        return np.stack(out_t), np.stack(out_x), np.stack(out_q), goal + offsets


def coman_teacher(robot, task: str = "handshake", *, style=None, **kwargs) -> Teacher:
    """The teacher for the built-in COMAN robot (``jaxhybrid.paper.coman.coman()``) and a task."""
    if style is None:
        style = COMAN_HANDSHAKE_STYLE if task == "handshake" else COMAN_STRIKING_STYLE
    return Teacher(
        fk_jac=robot.reference_fk_and_jacobian,
        joint_names=tuple(robot.joint_names),
        q_start=np.asarray(robot.q_start, dtype=float),
        lower=np.asarray(robot.lower, dtype=float),
        upper=np.asarray(robot.upper, dtype=float),
        task=task,
        style=dict(style),
        **kwargs,
    )


def teacher_family(robot, family: str = "posture", task: str = "handshake", *, person: int = 0,
                   jitter: float = 0.08, **kwargs) -> Teacher:
    """A COMAN teacher of one family (see the module docstring).

    ``person`` seeds a jitter of the style posture (each styled joint moves by ``jitter`` rad times
    a standard normal; ``person = 0`` keeps the nominal style): several demonstrators of one family.
    """
    if family not in FAMILIES:
        raise InvalidInputError("family", f"must be one of {FAMILIES}, got {family!r}")
    base = COMAN_HANDSHAKE_STYLE if task == "handshake" else COMAN_STRIKING_STYLE
    style = dict(base)
    if person:
        rng = np.random.default_rng(1000 + int(person))
        style = {k: float(v + jitter * rng.standard_normal()) for k, v in base.items()}
    return coman_teacher(robot, task, style=style, family=family, **kwargs)


def teacher_demos(robot, teacher: Teacher, goal, num_demos: int = 4, *, spread: float = 0.04, seed: int = 0,
                  orientation: bool = True):
    """The teacher's demonstrations as :class:`~jaxhybrid.demos.demonstrations.Demonstrations`, with hand orientations.

    ``time``, ``cartesian`` and ``joints`` are exactly those of :meth:`Teacher.demonstrations`
    stacked (the arrays the paper reproduction uses, bit for bit); the demos are named
    ``teacher0, teacher1, ...``. With ``orientation`` the hand orientation of every sample is added
    as ``quats`` (M, N, 4) wxyz: the chain's pose FK of the joint motion
    (:func:`jaxhybrid.demos.loading.fk_orientations`, i.e. ``pose_kinematics(robot).fk_pose`` vmapped),
    so that full-pose tasks can run on COMAN.

    Args:
        robot: the robot the teacher moves (COMAN, :func:`jaxhybrid.paper.coman.coman`).
        teacher: e.g. :func:`coman_teacher` ``(robot, task)``.
        goal, num_demos, spread, seed: as :meth:`Teacher.demonstrations`.
        orientation: add ``quats``.

    Returns:
        ``(demos, goals)``: the :class:`~jaxhybrid.demos.demonstrations.Demonstrations` and the (M, 3) goals demonstrated.
    """
    from jaxhybrid.demos.demonstrations import make_demonstrations
    from jaxhybrid.demos.loading import fk_orientations

    t, x, q, goals = teacher.demonstrations(goal, num_demos, spread=spread, seed=seed)
    demos = make_demonstrations(list(t), list(x), list(q))
    demos = demos._replace(names=tuple(f"teacher{k}" for k in range(len(t))))
    if orientation:
        demos = demos._replace(quats=fk_orientations(robot, demos.joints))
    return demos, goals


def demo_sets(robot, family: str, task: str = "handshake", *, num_sets: int = 3, num_demos: int = 6,
              goal=REFERENCE_GOAL, spread: float = 0.04, **kwargs):
    """``num_sets`` demonstration sets of a family: set ``i`` is demonstrator ``person = i`` with
    demo seed ``i``. Returns a list of (teacher, (time, cartesian, joints, goals))."""
    out = []
    for i in range(int(num_sets)):
        teacher = teacher_family(robot, family, task, person=i, **kwargs)
        out.append((teacher, teacher.demonstrations(goal, num_demos, spread=spread, seed=i)))
    return out
