"""One object a user holds: a fitted hybrid policy (a thin, eager shell over the functional core).

:class:`HybridPolicy` bundles the robot and its kinematics backend, both probabilistic DMPs (the
:class:`~jaxhybrid.methods.hybrid.HybridModel`), the null-space parameterisation, the cost parameters and
the settings. ``fit`` takes its defaults from the data (tau = the mean demonstration duration,
the start posture = the demos' mean first posture) and warns where the data and the settings
disagree; ``adapt`` runs any registered method (:mod:`jaxhybrid.methods.registry`) towards a new goal, from
any start posture, without refitting; ``save``/``load`` write ``.npz`` + JSON (no pickle).

Examples:
    >>> import jax, numpy as np, jaxhybrid as jh
    >>> robot = jh.planar_arm(3)
    >>> t = np.linspace(0.0, 2.0, 60)
    >>> q = [robot.q_start + np.outer(np.sin(np.pi * t / 4), [0.3 + 0.02 * k, -0.2, 0.1]) for k in range(3)]
    >>> x = [np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in qk]) for qk in q]
    >>> demos = jh.make_demonstrations([t] * 3, x, q)
    >>> policy = jh.HybridPolicy.fit(demos, robot, num_components=2)
    >>> res = policy.adapt(x[0][-1] + [0.02, 0.0, 0.0], method="joint_prior")
    >>> bool(res.goal_error < 1e-3), res.q.shape
    (True, (60, 3))
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods import hybrid
from jaxhybrid.methods import registry as _methods
from jaxhybrid.kinematics import nullspace as _ns
from jaxhybrid.methods.axis_cone import AxisCone, ConeModel
from jaxhybrid._files import atomic_write
from jaxhybrid.demos.demonstrations import DUPLICATE_RTOL, find_duplicate_demos
from jaxhybrid.demos.readers import npz_arrays
from jaxhybrid.errors import DataWarning, GoalNotReachedWarning, InvalidInputError, JaxHybridError, UnknownNameError
from jaxhybrid.primitives.gmm import EMConfig

FORMAT = "jaxhybrid-policy"
FORMAT_VERSION = 1
KINEMATICS = ("chain", "mjx", "pallas")
NULLSPACES = ("constant", "rbf", "attractor")


def make_nullspace(kind: str, num_dofs: int, *, num_basis: int = 5, gain: float = 1.0, q_preferred=None):
    """A null-space parameterisation by name: ``constant`` (the paper's N(theta) read as a constant
    joint velocity), ``rbf`` (time-varying, ``num_basis`` RBFs in the phase) or ``attractor``."""
    if kind == "constant":
        return _ns.ConstantVelocity(num_dofs)
    if kind == "rbf":
        return _ns.RBFVelocity(num_dofs, int(num_basis))
    if kind == "attractor":
        qp = np.zeros(num_dofs) if q_preferred is None else np.asarray(q_preferred, float)
        return _ns.PostureAttractor(num_dofs, float(gain), tuple(qp.tolist()))
    raise UnknownNameError("nullspace", kind, NULLSPACES)


def make_kinematics(robot, kind: str = "chain"):
    """The kinematics backend of ``robot`` by name: ``chain`` (fast, pure JAX), ``mjx`` (MuJoCo
    MJX, general and differentiable) or ``pallas`` (single-kernel GPU rollout of the IK pass)."""
    if kind == "chain":
        return robot.chain()
    if kind == "mjx":
        return robot.mjx()
    if kind == "pallas":
        from jaxhybrid.kinematics import pallas as pallas_ik

        return pallas_ik.pallas_from_robot(robot)
    raise UnknownNameError("kinematics backend", kind, KINEMATICS)


def _start_from(robot, demos, q_start) -> tuple[np.ndarray, str]:
    if q_start is None or (isinstance(q_start, str) and q_start == "demos"):
        return np.mean(np.asarray(demos.joints)[:, 0], axis=0), "demos"
    if isinstance(q_start, str) and q_start == "robot":
        return np.asarray(robot.q_start, float), "robot"
    if isinstance(q_start, str):
        return np.asarray(robot.keyframe_q(q_start), float), f"keyframe {q_start}"
    q = np.asarray(q_start, dtype=float)
    if q.shape != (robot.num_dofs,) or not np.all(np.isfinite(q)):
        raise InvalidInputError("q_start", f"expected {robot.num_dofs} finite values, 'demos', 'robot' or a keyframe name, got {q_start!r}")
    return q, "given"


def _warn(msg: str, log: list, category=DataWarning) -> None:
    log.append(msg)
    warnings.warn(msg, category, stacklevel=3)


def _durations(demos) -> np.ndarray:
    if getattr(demos, "durations", None) is not None:
        return np.asarray(demos.durations, float)
    t = np.asarray(demos.time, float)
    return t[:, -1] - t[:, 0]


@dataclasses.dataclass(eq=False)
class HybridPolicy:
    """A fitted hybrid policy. Build it with :meth:`fit` or :meth:`load`.

    Attributes:
        model: the :class:`~jaxhybrid.methods.hybrid.HybridModel` (both probabilistic DMPs, precomputation).
        kin: kinematics backend (``kinematics``: its name).
        robot: the :class:`~jaxhybrid.kinematics.robot.Robot` (``None`` after :meth:`load` without one: the
            chain backend is then rebuilt from the saved arrays).
        nullspace: the null-space parameterisation N(theta).
        params, config: traced cost hyper-parameters and static settings of the hybrid problem.
        settings: :class:`~jaxhybrid.methods.registry.MethodSettings` used by :meth:`adapt` by default.
        info: what ``fit`` decided and measured (tau, start posture and its source, EM diagnostics,
            the warnings it gave).
    """

    model: hybrid.HybridModel
    kin: object
    robot: object
    nullspace: object
    params: hybrid.HybridParams
    config: hybrid.HybridConfig
    settings: _methods.MethodSettings
    kinematics: str = "chain"
    info: dict = dataclasses.field(default_factory=dict)
    nullspace_spec: dict = dataclasses.field(default_factory=dict)
    cone: AxisCone | None = None  # axis-cone constraint on the pose path (static settings; its arrays: model.cone)
    _compiled: dict = dataclasses.field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ fit

    @classmethod
    def fit(cls, demos, robot, *, tau: float | None = None, q_start=None, nullspace: str = "constant",
            num_basis: int = 5, attractor_gain: float = 1.0, kinematics: str = "chain", num_components: int | str = "auto",
            em: EMConfig = EMConfig(), params: hybrid.HybridParams | None = None,
            config: hybrid.HybridConfig | None = None, settings: _methods.MethodSettings | None = None,
            dmp_kwargs=None, duplicate_rtol: float = DUPLICATE_RTOL, orientation: bool = False,
            orientation_weight: float | None = None, cone: AxisCone | None = None) -> "HybridPolicy":
        """Fit both probabilistic DMPs on ``demos`` for ``robot`` (eager; validated before any compile).

        Args:
            demos: :class:`~jaxhybrid.demos.demonstrations.Demonstrations` (M, N) in both spaces.
            robot: the :class:`~jaxhybrid.kinematics.robot.Robot`.
            tau: DMP time constant (s); default the mean recorded demonstration duration.
            q_start: default start posture: ``None``/``"demos"`` (the demos' mean first posture),
                ``"robot"`` (``robot.q_start``), a keyframe name of the model, or (D,) values.
            nullspace: ``constant`` | ``rbf`` | ``attractor`` (see :func:`make_nullspace`).
            kinematics: ``chain`` | ``mjx`` | ``pallas``.
            num_components, em: GMM states of both probabilistic DMPs, ``"auto"`` (default: each one's
                number of states and regulariser chosen from the demos by held-out-demo likelihood,
                :mod:`jaxhybrid.primitives.selection`; logged and kept in ``info["gmm"]``) or an integer
                (the paper: 4); and the EM settings of both probabilistic DMPs (one
                default everywhere: :class:`~jaxhybrid.primitives.gmm.EMConfig`, tol 1e-6 on the mean
                log-likelihood or the working precision's resolution of it; the command line's
                ``cost.em_max_iter`` / ``cost.em_tol``). The iterations run and convergence are logged
                and kept in ``info["em"]``.
            params, config, settings: cost hyper-parameters, static problem settings, method settings.
            duplicate_rtol: demos closer than this (relative to the data's extent, in both spaces)
                are reported as near-identical (:func:`jaxhybrid.demos.demonstrations.find_duplicate_demos`).
            orientation: a full-pose task: the demos' hand orientations (``demos.quats``, wxyz) are
                fitted jointly with the positions (:mod:`jaxhybrid.primitives.qdmp`), goals get an orientation
                and the IK is the 6-D one (:mod:`jaxhybrid.kinematics.pose_ik`; chain backend, >= 6 DoF).
            orientation_weight: m/rad weight of the orientation rows of the 6-D IK (default
                :data:`jaxhybrid.methods.hybrid.DEFAULT_ORIENTATION_WEIGHT`); only with ``orientation``.
            cone: an :class:`~jaxhybrid.methods.axis_cone.AxisCone` constraint on the adapted pose path
                (e.g. "upright within 15 degrees where the demonstrators flagged it"); only with
                ``orientation``. Every method then tracks the constrained path.

        Warns:
            DataWarning: fk(q_start) more than 1 cm from the demos' Cartesian start; durations that
                differ by more than 20 % without time normalisation; (N - 1) dt different from tau;
                identical or near-identical demos (named).
            ConvergenceWarning: a GMM fit ended unconverged or singular.
            EmptyComponentWarning: components with weight ~0 (a ConvergenceWarning and a ModelWarning).

        Every warning is also kept in ``info["warnings"]``.
        """
        hybrid.check_demo_arrays(demos, robot)
        if not isinstance(orientation, bool):
            raise InvalidInputError("orientation", f"must be True or False, got {orientation!r}")
        if config is None:
            config = hybrid.HybridConfig(num_components=num_components, em=em)
        settings = settings or _methods.MethodSettings()
        if orientation_weight is not None and not orientation:
            raise InvalidInputError("orientation_weight", "applies to full-pose tasks only (orientation=True)")
        if params is None:
            params = hybrid.make_hybrid_params(orientation_weight=orientation_weight)
        elif orientation_weight is not None:
            params = params._replace(orientation_weight=hybrid.make_hybrid_params(
                orientation_weight=orientation_weight).orientation_weight)
        if kinematics not in KINEMATICS:
            raise UnknownNameError("kinematics backend", kinematics, KINEMATICS)
        if orientation and kinematics != "chain":
            raise InvalidInputError("kinematics", f"full-pose (orientation) tasks run on the 'chain' backend, got "
                                                  f"{kinematics!r}")
        log: list[str] = []
        _check_units(demos, robot, log)
        durations = _durations(demos)
        time = np.asarray(demos.time, float)
        spans = time[:, -1] - time[:, 0]
        if tau is None:
            tau = float(np.mean(durations))
            tau_source = "mean demonstration duration"
        else:
            tau_source = "given"
        if not (isinstance(tau, (int, float, np.floating)) and np.isfinite(tau) and tau > 0):
            raise InvalidInputError("tau", f"must be a positive number of seconds, got {tau!r}")
        if np.max(spans) > 1.2 * np.min(spans):
            _warn(f"demonstration durations differ by more than 20 % ({np.min(spans):.2f}-{np.max(spans):.2f} s) and "
                  "they are not time-normalised: the DMPs use one time base (normalise time, e.g. "
                  "DemoSource(time_normalisation=True))", log)
        dt = float(np.median(np.diff(time, axis=-1)))
        span = (time.shape[1] - 1) * dt
        if abs(span - tau) > 0.01 * tau:
            _warn(f"(N - 1) dt = {span:.3f} s differs from tau = {tau:.3f} s: the DMPs run at {tau:.3f} s while the "
                  f"demonstrations last {span:.3f} s (leave tau unset to take it from the data)", log)
        labels = list(getattr(demos, "names", ()) or ())
        label = lambda i: f"{i} ({labels[i]!r})" if i < len(labels) and labels[i] else str(i)  # noqa: E731
        dups = find_duplicate_demos(demos, duplicate_rtol)
        if dups:
            pairs = ", ".join(f"{label(i)} and {label(j)}" + (" (identical)" if d == 0 else f" (differ by {d:.2g} of the "
                                                                                              "data's extent)")
                              for i, j, d in dups)
            _warn(f"near-identical demonstrations (rtol={duplicate_rtol:g}): demos {pairs}; a duplicated demo adds "
                  "no information but counts twice in the GMM fits (remove the copies)", log)
        q0, q_source = _start_from(robot, demos, q_start)
        lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
        if np.any(q0 < lo - 1e-9) or np.any(q0 > hi + 1e-9):
            bad = [n for n, v, a, b in zip(robot.joint_names, q0, lo, hi) if v < a or v > b]
            raise InvalidInputError("q_start", f"outside the joint limits at {', '.join(bad)}")
        x0 = np.asarray(robot.reference_fk_and_jacobian(q0)[0])
        x_demo = np.mean(np.asarray(demos.cartesian)[:, 0], axis=0)
        gap = float(np.linalg.norm(x0 - x_demo))
        if gap > 0.01:
            _warn(f"fk(q_start) is {gap * 100:.1f} cm from the demonstrations' mean Cartesian start "
                  f"(q_start from {q_source}); the adapted path starts at fk(q_start)", log)
        kin = make_kinematics(robot, kinematics)
        angle_gap = None
        if orientation:
            kin = _pose_kinematics(robot, kin)
            quats = hybrid.check_demo_quats(demos, kin)  # also refuses < 6 DoF, naming the robot
            if robot.num_dofs == 6:
                from jaxhybrid.kinematics.pose_ik import NoNullSpaceWarning

                _warn("the robot has exactly 6 DoF: a full-pose task uses them all, so no null space is left to "
                      "explore (theta has no effect on the IK pass)", log, NoNullSpaceWarning)
            from jaxhybrid.primitives.quaternion import quat_angle

            quat0 = np.asarray(kin.fk_pose(jnp.asarray(q0))[1], float)
            demo_q0 = np.asarray(hybrid.mean_quat(jnp.asarray(quats[:, 0])), float)
            angle_gap = float(np.degrees(quat_angle(quat0, demo_q0)))
            if angle_gap > 5.0:
                _warn(f"the hand orientation at q_start is {angle_gap:.1f} degrees from the demonstrations' mean start "
                      f"orientation (q_start from {q_source}); the adapted pose path starts at fk(q_start)", log)
        from jaxhybrid.primitives.gmm import warn_if_degenerate

        model, (cart_info, joint_info) = hybrid.fit_model(demos, robot, kin, q_start=q0, tau=float(tau), config=config,
                                                          params=params, dmp_kwargs=dmp_kwargs, orientation=orientation,
                                                          cone=cone)
        for what, inf in (("Cartesian GMM", cart_info), ("joint GMM", joint_info)):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                warn_if_degenerate(inf, config.em, what)
            for w in caught:
                _warn(str(w.message), log, w.category)
        logging.getLogger("jaxhybrid.app.policy").info(
            "EM (max_iter %d, tol %g): Cartesian GMM %d iterations (%s), joint GMM %d iterations (%s)",
            config.em.max_iter, config.em.tol, int(cart_info.num_iter),
            "converged" if bool(cart_info.converged) else "not converged", int(joint_info.num_iter),
            "converged" if bool(joint_info.converged) else "not converged")
        gmm_info = {"num_components": config.num_components}
        if model.gmm_choice is not None:
            from jaxhybrid.primitives.selection import ComponentSelection

            ch = np.asarray(model.gmm_choice, float)
            gmm_info.update({"rule": config.selection.rule, "candidates_k": list(range(1, config.selection.max_components + 1)),
                             "candidates_reg": list(config.selection.regs),
                             "cartesian": {"num_components": int(ch[0]), "reg": float(ch[1])},
                             "joint": {"num_components": int(ch[2]), "reg": float(ch[3])}})
            logging.getLogger("jaxhybrid.app.policy").info(
                "GMM states chosen by held-out-demo likelihood (rule %s, K <= %d, reg in %s): Cartesian K=%d reg %g, "
                "joint K=%d reg %g", config.selection.rule, config.selection.max_components,
                list(config.selection.regs), int(ch[0]), ch[1], int(ch[2]), ch[3])
        ns_spec = {"kind": nullspace, "num_basis": int(num_basis), "gain": float(attractor_gain),
                   "q_preferred": q0.tolist()}
        ns = make_nullspace(nullspace, robot.num_dofs, num_basis=num_basis, gain=attractor_gain, q_preferred=q0)
        info = {
            "tau": float(tau), "tau_source": tau_source, "dt": dt, "num_demos": int(time.shape[0]),
            "num_steps": int(time.shape[1]), "q_start": q0.tolist(), "q_start_source": q_source,
            "start_gap_m": gap, "durations_s": durations.tolist(), "warnings": log,
            "orientation": bool(orientation), "start_angle_gap_deg": angle_gap,
            "em": {"max_iter": int(config.em.max_iter), "tol": float(config.em.tol),
                   **{name: {"log_likelihood": float(i.log_likelihood), "num_iter": int(i.num_iter),
                             "converged": bool(i.converged)} for name, i in (("cartesian", cart_info), ("joint", joint_info))}},
            "gmm": gmm_info,
        }
        if cone is not None:
            info["cone"] = {**dataclasses.asdict(cone), "direction": np.asarray(model.cone.direction).tolist(),
                            "active_fraction": float(np.mean(np.asarray(model.cone.weight) >= 1.0))}
        return cls(model=model, kin=kin, robot=robot, nullspace=ns, params=params, config=config, settings=settings,
                   kinematics=kinematics, info=info, nullspace_spec=ns_spec, cone=cone)

    # ------------------------------------------------------------------ adapt

    @property
    def num_dofs(self) -> int:
        return int(self.model.q_start.shape[-1])

    def context(self, settings: _methods.MethodSettings | None = None) -> _methods.MethodContext:
        """The :class:`~jaxhybrid.methods.registry.MethodContext` of this policy (for the functional API)."""
        return _methods.MethodContext(self.kin, self.nullspace, self.params, self.config, settings or self.settings)

    @property
    def orientation(self) -> bool:
        """Whether this is a full-pose policy (goals have an orientation)."""
        return self.model.quat_start is not None

    def problem(self, goal, start=None, goal_quat=None) -> hybrid.HybridProblem:
        """The eager, validated :class:`~jaxhybrid.methods.hybrid.HybridProblem` of one goal (3,)
        (full-pose policies: and one goal orientation (4,) wxyz; default the demos' mean final one)."""
        goal = hybrid.check_goals(goal, "goal")
        if goal.ndim != 1:
            raise InvalidInputError("goal", f"expected shape (3,), got {goal.shape}")
        dtype = self.model.q_start.dtype
        gq = None if goal_quat is None else jnp.asarray(self._check_goal_quats(goal_quat, 1)[0], dtype)
        if start is None:
            return hybrid.make_problem(self.model, jnp.asarray(goal, dtype), self.config, goal_quat=gq)
        q = self._check_start(start)
        return hybrid.make_problem(self.model, jnp.asarray(goal, dtype), self.config, q_start=jnp.asarray(q, dtype),
                                   kin=self.kin, goal_quat=gq)

    def _check_goal_quats(self, goal_quat, num_goals: int) -> np.ndarray:
        """(B, 4) validated wxyz goal orientations for B goals (one (4,) serves them all)."""
        if not self.orientation:
            raise InvalidInputError("goal_quat", "this policy is position-only; fit it with orientation=True for "
                                                 "orientation goals")
        from jaxhybrid.primitives.quaternion import check_quaternion

        gq = check_quaternion("goal_quat", goal_quat, "wxyz")
        if gq.ndim == 1:
            gq = np.broadcast_to(gq, (num_goals, 4))
        if gq.shape != (num_goals, 4):
            raise InvalidInputError("goal_quat", f"expected (4,) or ({num_goals}, 4) (one per goal), got {gq.shape}")
        return gq

    def _check_start(self, start) -> np.ndarray:
        q = np.asarray(start, dtype=float)
        if q.shape != (self.num_dofs,) or not np.all(np.isfinite(q)):
            raise InvalidInputError("start", f"expected {self.num_dofs} finite joint values, got shape {q.shape}")
        lo, hi = np.asarray(self.model.lower), np.asarray(self.model.upper)
        if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
            raise InvalidInputError("start", "outside the joint limits")
        return q

    def compiled(self, method: str, settings: _methods.MethodSettings | None = None, batched: bool = False):
        """The jitted method (cached): ``fn(model, problem, key)``, vmapped over goals if ``batched``."""
        settings = settings or self.settings
        fn = _methods.get_method(method)
        # the context (kinematics constants, cost parameters, c, sigma_eps, ...) is a traced argument:
        # settings that differ only in those numbers share one compiled program
        cache_key = (method, _methods.program_settings(settings), batched)
        if cache_key not in self._compiled:
            self._compiled[cache_key] = jax.jit(jax.vmap(fn, in_axes=(None, None, 0, 0)) if batched else fn)
        return functools.partial(self._compiled[cache_key], self.context(settings))

    @property
    def default_method(self) -> str:
        """The method :meth:`adapt` runs when none is named: ``fusion`` (the closest imitation measured
        on real and taught demonstrations, no search), ``joint_prior`` for full-pose policies (fusion
        fuses hand positions only)."""
        return "joint_prior" if self.orientation else "fusion"

    def adapt(self, goal, key=None, *, start=None, method: str | None = None,
              settings: _methods.MethodSettings | None = None, goal_quat=None) -> _methods.AdaptResult:
        """Adapt to a new Cartesian goal with a registered method.

        Args:
            goal: (3,) Cartesian goal, or (B, 3) goals (then the result has a leading axis B).
            goal_quat: full-pose policies only: (4,) or (B, 4) goal orientations, unit quaternions in
                **wxyz** order (MuJoCo's; convert ROS/SciPy xyzw with
                :func:`jaxhybrid.primitives.quaternion.from_xyzw`); default the demos' mean final orientation.
            key: PRNG key (default ``jax.random.key(0)``); split over the B goals.
            start: (D,) start posture (default: the policy's); no refit is needed.
            method: a name of :func:`jaxhybrid.methods.registry.registered_methods` (default
                :attr:`default_method`: ``fusion``; the paper's method is ``"hybrid"``).
            settings: :class:`~jaxhybrid.methods.registry.MethodSettings` (default: the policy's).

        Returns:
            :class:`~jaxhybrid.methods.registry.AdaptResult` (NumPy arrays): the executed joint trajectory,
            the IK pass at theta*, the hand path, the goal error, joint-limit violations, the cost
            parts, the search trace and ``reached`` (goal error within ``config.goal_tolerance``).

        Warns:
            GoalNotReachedWarning: per goal not reached, naming the goal index, the goal, the error
                and the joint-limit violation (the result is still returned, with ``reached = False``).
        """
        method = self.default_method if method is None else method
        _methods.get_method(method)  # unknown names fail before anything is built
        goals = hybrid.check_goals(goal, "goal")
        key = jax.random.key(0) if key is None else key
        gqs = None if goal_quat is None else self._check_goal_quats(goal_quat, 1 if goals.ndim == 1 else len(goals))
        if goals.ndim == 1:
            res = self.compiled(method, settings)(self.model, self.problem(goals, start, None if gqs is None else gqs[0]),
                                                  key)
        else:
            probs = [self.problem(g, start, None if gqs is None else gqs[i]) for i, g in enumerate(goals)]
            problems = jax.tree.map(lambda *a: jnp.stack(a), *probs)
            res = self.compiled(method, settings, batched=True)(self.model, problems, jax.random.split(key, len(goals)))
        res = jax.tree.map(np.asarray, jax.device_get(res))
        return self._report_reached(res, goals, method)

    def _report_reached(self, res: _methods.AdaptResult, goals: np.ndarray, method: str) -> _methods.AdaptResult:
        """Fill ``reached`` where a method left it unset and warn about every goal not reached."""
        tol = float(self.config.goal_tolerance)
        if res.reached is None:
            res = res._replace(reached=np.asarray(res.goal_error) <= tol)
        flags, errors = np.atleast_1d(res.reached), np.atleast_1d(res.goal_error)
        angles = None if res.goal_angle_error is None else np.degrees(np.atleast_1d(res.goal_angle_error))
        viol, beyond = np.atleast_1d(res.limit_violation), np.atleast_1d(res.num_beyond_limits)
        for i in np.flatnonzero(~flags.astype(bool)):
            goal = np.atleast_2d(goals)[i]
            limits = (f"; the joints go up to {float(viol[i]):.3g} rad beyond their limits in {int(beyond[i])} samples"
                      if float(viol[i]) > 0 else "")
            angle = ("" if angles is None else f" and {float(angles[i]):.3f} degrees from its orientation "
                                               f"(goal_angle_tolerance_deg {self.config.goal_angle_tolerance_deg:g})")
            warnings.warn(f"goal {int(i)} {np.round(np.asarray(goal, dtype=float), 4).tolist()} not reached by method {method!r}: the hand ends "
                          f"{float(errors[i]) * 1e3:.3f} mm from it (goal_tolerance {tol * 1e3:g} mm){angle}{limits}; "
                          "result.reached is False", GoalNotReachedWarning, stacklevel=3)
        return res

    # ------------------------------------------------------------------ save / load

    def save(self, path, *, overwrite: bool = False) -> Path:
        """Write the policy to ``path`` (``.npz`` arrays + a JSON header inside it), atomically.

        The name is kept as given, with ``.npz`` appended when it does not end in it
        (``"pour_v1.5"`` -> ``pour_v1.5.npz``; no suffix is replaced). An existing file is never
        replaced unless ``overwrite=True``.

        Returns:
            The path written.

        Raises:
            InvalidInputError: ``path`` exists (naming it) and ``overwrite`` is false.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        if path.exists() and not overwrite:
            raise InvalidInputError("path", f"{path} exists; pass overwrite=True to replace it")
        arrays = {}
        chain = self.kin.chain if self.orientation else self.kin
        for prefix, tree in (("model", self.model), ("params", self.params), ("kin", chain)):
            if prefix == "kin" and self.kinematics != "chain":
                continue
            for kp, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
                arrays[f"{prefix}{jax.tree_util.keystr(kp)}"] = np.asarray(leaf)
        header = {
            "format": FORMAT, "version": FORMAT_VERSION,
            "shapes": {"num_demos": self.info.get("num_demos"), "num_steps": int(self.model.joint.phase.shape[0]),
                       "num_fitted": int(self.model.demo_weight.shape[0]),  # demos as fitted (padded copies included)
                       "num_dofs": self.num_dofs, "num_components": hybrid.gmm_slots(self.config),
                       "orientation": self.orientation},
            "config": {"num_components": self.config.num_components, "em": dataclasses.asdict(self.config.em),
                       "selection": dataclasses.asdict(self.config.selection),
                       "ik_feedback": self.config.ik_feedback, "cost_feedback": self.config.cost_feedback,
                       "exact_endpoint": self.config.exact_endpoint, "goal_tolerance": self.config.goal_tolerance,
                       "enforce_limits": self.config.enforce_limits,
                       "goal_angle_tolerance_deg": self.config.goal_angle_tolerance_deg,
                       "orientation_chart": self.config.orientation_chart},
            "settings": dataclasses.asdict(self.settings),
            "nullspace": self.nullspace_spec, "kinematics": self.kinematics,
            "kin_static": {"joint_types": list(getattr(chain, "joint_types", ())),
                           "joint_names": list(getattr(chain, "joint_names", ()))},
            "ee_rot": np.asarray(self.kin.ee_rot).tolist() if self.orientation else None,
            "cone": None if self.cone is None else dataclasses.asdict(self.cone),
            "robot": None if self.robot is None else {"name": self.robot.name, "ee": self.robot.ee_name,
                                                      "joint_names": list(self.robot.joint_names)},
            "info": self.info,
        }
        arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        with atomic_write(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path, robot=None) -> "HybridPolicy":
        """Read a policy written by :meth:`save` (``allow_pickle=False``).

        ``robot`` is needed for the ``mjx``/``pallas`` backends; without it a ``chain`` policy
        rebuilds its kinematics from the saved arrays.
        """
        path = Path(path)
        # missing, empty, a folder, truncated, not a zip, a damaged or pickled array: refused naming the file
        arrays = npz_arrays(path, "a jaxhybrid policy file (an npz archive)")
        if "__header__" not in arrays:
            raise InvalidInputError("path", f"{path} is not a jaxhybrid policy file (no header)")
        try:
            header = json.loads(np.asarray(arrays.pop("__header__")).tobytes().decode())
        except (ValueError, AttributeError) as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
            raise InvalidInputError("path", f"{path}: the policy header is damaged ({exc}); refit and save again") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise InvalidInputError("path", f"{path} is not a jaxhybrid policy file (format "
                                            f"{header.get('format') if isinstance(header, dict) else header!r})")
        bad = [k for k, kind in _HEADER_FIELDS.items() if not isinstance(header.get(k), kind)]
        if bad and header.get("version") == FORMAT_VERSION:
            raise InvalidInputError("path", f"{path}: the policy header lacks or garbles {', '.join(bad)} (the file is "
                                            "damaged); refit and save again")
        _check_saved_arrays(path, arrays)
        if header.get("version") != FORMAT_VERSION:
            raise JaxHybridError(f"{path}: policy file version {header.get('version')} is not supported by this "
                                 f"jaxhybrid (reads version {FORMAT_VERSION}); refit and save again")
        c = header["config"]
        from jaxhybrid.primitives.selection import ComponentSelection

        config = hybrid.HybridConfig(num_components=c["num_components"], em=EMConfig(**c["em"]),
                                     selection=ComponentSelection(**{k: tuple(v) if isinstance(v, list) else v
                                                                     for k, v in c.get("selection", {}).items()}),
                                     ik_feedback=c["ik_feedback"], cost_feedback=c["cost_feedback"],
                                     enforce_limits=c.get("enforce_limits", True),
                                     exact_endpoint=c["exact_endpoint"], goal_tolerance=c.get("goal_tolerance", 1e-3),
                                     goal_angle_tolerance_deg=c.get("goal_angle_tolerance_deg", 0.5),
                                     orientation_chart=c.get("orientation_chart", "start"))
        sh = header["shapes"]
        template_model = _model_template(sh, config)
        cone = None if header.get("cone") is None else AxisCone(**header["cone"])
        if cone is not None:
            spec = jax.ShapeDtypeStruct
            dt = template_model.q_start.dtype
            template_model = template_model._replace(cone=ConeModel(
                weight=spec((sh["num_steps"],), dt), direction=spec((3,), dt), body_axis=spec((3,), dt),
                half_angle=spec((), dt)))
        model = _unflatten(template_model, arrays, "model", path)
        with_weight = "params.orientation_weight" in arrays
        params = _unflatten(hybrid.make_hybrid_params(orientation_weight=1.0 if with_weight else None), arrays, "params",
                            path)
        kinematics = header["kinematics"]
        if robot is not None:
            if header["robot"] and list(robot.joint_names) != header["robot"]["joint_names"]:
                raise InvalidInputError("robot", f"joints {list(robot.joint_names)} differ from the policy's "
                                                 f"{header['robot']['joint_names']}")
            _check_same_kinematics(path, robot, arrays)
            kin = make_kinematics(robot, kinematics)
        elif kinematics == "chain":
            from jaxhybrid.kinematics.chain import ChainKinematics

            st = header["kin_static"]
            leaves = {k[len("kin."):]: v for k, v in arrays.items() if k.startswith("kin.")}
            kin = ChainKinematics(**{k: np.asarray(v) for k, v in leaves.items()},  # as saved (float64 constants)
                                  joint_types=tuple(st["joint_types"]), joint_names=tuple(st["joint_names"]))
        else:
            raise InvalidInputError("robot", f"the {kinematics!r} backend needs the robot: load(path, robot=...)")
        if sh.get("orientation"):
            from jaxhybrid.kinematics.pose import PoseKinematics

            kin = PoseKinematics(kin, np.asarray(header["ee_rot"], float)) if robot is None else \
                _pose_kinematics(robot, kin)
        ns = header["nullspace"]
        nspace = make_nullspace(ns["kind"], sh["num_dofs"], num_basis=ns["num_basis"], gain=ns["gain"],
                                q_preferred=ns["q_preferred"])
        return cls(model=model, kin=kin, robot=robot, nullspace=nspace, params=params, config=config,
                   settings=_methods.MethodSettings(**header["settings"]), kinematics=kinematics,
                   info=header["info"], nullspace_spec=ns, cone=cone)


_HEADER_FIELDS = {"config": dict, "shapes": dict, "settings": dict, "nullspace": dict, "kin_static": dict,
                  "kinematics": str, "info": dict}  # what load reads from a policy file's header


def _check_saved_arrays(path, arrays: dict) -> None:
    """Every saved array finite (joint limits may be infinite), the step precisions positive definite."""
    for name, arr in arrays.items():
        if not np.issubdtype(arr.dtype, np.floating):
            continue
        if np.isnan(arr).any() or (np.isinf(arr).any() and not name.endswith(("lower", "upper"))):
            raise InvalidInputError("path", f"{path}: array {name!r} holds NaN or inf values (the file is damaged); "
                                            "refit the policy and save it again")
    prec = arrays.get("model.precisions")
    if prec is not None and prec.ndim == 3:
        sym = 0.5 * (prec + np.swapaxes(prec, -1, -2))
        if not np.allclose(prec, sym, rtol=1e-5, atol=1e-8 * max(1.0, float(np.abs(prec).max()))) or \
                np.linalg.eigvalsh(sym.astype(float)).min() <= 0:
            raise InvalidInputError("path", f"{path}: array 'model.precisions' is not symmetric positive definite "
                                            "(the file is damaged); refit the policy and save it again")


def _check_same_kinematics(path, robot, arrays: dict) -> None:
    """A policy loaded against a robot whose kinematics changed since it was saved is refused, naming what changed."""
    saved = {k[len("kin."):]: v for k, v in arrays.items() if k.startswith("kin.")}
    if not saved:
        return
    now = robot.chain()
    names = {"frame_rot": "link rotations", "frame_pos": "link offsets", "ee_local": "end-effector offset",
             "lower": "lower joint limits", "upper": "upper joint limits"}
    changed = [label for key, label in names.items() if key in saved and (
        np.shape(saved[key]) != np.shape(getattr(now, key))
        or not np.allclose(saved[key], getattr(now, key), rtol=1e-9, atol=1e-9, equal_nan=True))]
    if changed:
        raise InvalidInputError("robot", f"{path} was fitted for another kinematic chain than {robot.name!r} has now "
                                         f"(changed: {', '.join(changed)}); refit the policy on this robot")


def _check_units(demos, robot, log: list) -> None:
    """Warn when the demonstrations' numbers look like other units than the robot's (rad/m): hinge angles
    far beyond every limit and beyond 2 pi (degrees?), hand paths of tens of metres (mm or cm?)."""
    q = np.asarray(demos.joints, float)
    hinge = np.array([t == "hinge" for t in robot.joint_types])
    lo, hi = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    if hinge.any():
        qa = np.abs(q[..., hinge])
        span = np.where(np.isfinite(hi - lo), hi - lo, 2 * np.pi)[hinge]
        far = (q[..., hinge] < lo[hinge] - span) | (q[..., hinge] > hi[hinge] + span)
        if np.nanmax(qa) > 2 * np.pi and far.mean() > 0.05:
            _warn(f"demos.joints: hinge angles up to {np.nanmax(qa):.1f} and {100 * far.mean():.0f} % of the samples "
                  "more than a joint range beyond the limits: are they in degrees? The robot's joints are in "
                  "radians (np.radians(joints))", log)
    x = np.asarray(demos.cartesian, float)
    if x.size and np.nanmax(np.abs(x)) > 10.0:
        _warn(f"demos.cartesian: hand positions up to {np.nanmax(np.abs(x)):.1f} from the origin: are they in mm or "
              "cm? Positions are in metres", log)


def _pose_kinematics(robot, chain):
    """The full-pose kinematics (hand orientation + 6-row Jacobian) on top of a chain backend."""
    from jaxhybrid.kinematics.pose import pose_kinematics

    return pose_kinematics(robot, chain)


def _model_template(shapes: dict, config: hybrid.HybridConfig):
    """The pytree structure of a HybridModel of the saved shapes (no computation: eval_shape)."""
    from jaxhybrid.primitives.dmp import make_dmp_params

    m, n, d = shapes.get("num_fitted", shapes["num_demos"]), shapes["num_steps"], shapes["num_dofs"]
    pose = bool(shapes.get("orientation", False))
    dtype = jnp.result_type(float)
    p_cart, p_joint = make_dmp_params(6 if pose else 3, tau=1.0, dt=0.01), make_dmp_params(d, tau=1.0, dt=0.01)
    spec = lambda *s: jax.ShapeDtypeStruct(s, dtype)  # noqa: E731
    extra = (spec(m, n, 4), spec(4)) if pose else (None, None)
    return jax.eval_shape(
        lambda pc, pj, c, j, q, x, lo, hi, fl, qu, q0: hybrid.fit_model_arrays(
            pc, pj, c, j, q, x, lo, hi, fl, **hybrid.gmm_kwargs(config),
            quats=qu, quat_start=q0, **({"orientation_chart": config.orientation_chart} if pose else {}))[0],
        p_cart, p_joint, spec(m, n, 3), spec(m, n, d), spec(d), spec(3), spec(d), spec(d), spec(), *extra)


def _unflatten(template, arrays: dict, prefix: str, path):
    leaves_with_path, treedef = jax.tree_util.tree_flatten_with_path(template)
    out = []
    for kp, leaf in leaves_with_path:
        name = f"{prefix}{jax.tree_util.keystr(kp)}"
        if name not in arrays:
            raise InvalidInputError("path", f"{path} lacks the array {name!r} (damaged or incompatible file)")
        arr = arrays[name]
        if tuple(arr.shape) != tuple(leaf.shape):
            raise InvalidInputError("path", f"{path}: array {name!r} has shape {arr.shape}, expected {tuple(leaf.shape)}")
        out.append(jnp.asarray(arr))
    return jax.tree_util.tree_unflatten(treedef, out)
