"""The hybrid problem and one rollout of Algorithm 1 (paper Sec. III, eq. 6-14).

Work is split by what it depends on:

* :func:`fit_model` (once per demonstration set): the Cartesian and the joint probabilistic DMPs
  (GMM by EM + GMR at every phase), the affine responses of both DMPs to their start and goal, and
  the regularised precisions of the joint-DMP steps (:func:`jaxhybrid.methods.costs.step_precisions`).
* :func:`make_problem` (once per Cartesian goal, pure): the adapted Cartesian DMP path ``xi``.
* :func:`evaluate_rollout` / :func:`batch_cost` (per theta): the IK pass along ``xi`` (eq. 6) gives
  ``g_q*(theta) = q_N``; the joint DMP towards it is one affine evaluation; the IK increments from the
  joint DMP's own states (eq. 8, Algorithm 1 line 20) are a parallel ``vmap`` over steps; then the
  cost of eq. 14. Only the IK pass is sequential.

Full-pose tasks (position + orientation, :mod:`jaxhybrid.primitives.qdmp`, :mod:`jaxhybrid.kinematics.pose_ik`) use the
same functions: a model fitted with ``orientation=True`` holds a 6-D pose DMP as its Cartesian DMP
(tangent coordinates at the goal orientation), its problems carry the adapted path's orientations
(``HybridProblem.quat``), the kinematics backend is a :class:`~jaxhybrid.kinematics.pose.PoseKinematics`,
and the IK pass and the cost's per-step IK increments are the 6-D ones. J_e over the joint steps is
unchanged. Position-only models keep every orientation field ``None`` and run the 3-row fast path.

Shapes: N steps, D joints, P null-space parameters, H rollouts, B goals.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods import axis_cone as _axis_cone
from jaxhybrid.methods import costs as _costs
from jaxhybrid.methods.axis_cone import AxisCone, ConeModel
from jaxhybrid.primitives.dmp import AffineRollout, affine_rollout, apply_affine, endpoint_goal, make_dmp_params
from jaxhybrid._validate import check_samples, is_tracer, positive, scalar
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import EMConfig, EMInfo
from jaxhybrid.primitives.selection import ComponentSelection, select_components
from jaxhybrid.kinematics.ik import IKParams, ik_increment, ik_increments, ik_pass, ik_pass_batch, make_ik_params
from jaxhybrid.kinematics.chain import ChainKinematics
from jaxhybrid.primitives.pdmp import ProbDMP, fit_prob_dmp
from jaxhybrid.primitives.pdmp import pad_demos as _pad_demos
from jaxhybrid.kinematics.pose import PoseKinematics
from jaxhybrid.primitives.qdmp import pose_coordinates, pose_coordinates_at
from jaxhybrid.primitives.quaternion import align_hemisphere, check_quaternion, lift_rotvec, quat_angle, quat_error, quat_exp, quat_multiply


ORIENTATION_CHARTS = ("start", "goal")


#: ``HybridConfig.num_components`` value that chooses the GMM states from the demonstrations.
AUTO = "auto"


def gmm_slots(config: "HybridConfig") -> int:
    """The static number of GMM components of a model fitted with ``config``."""
    return config.selection.max_components if config.num_components == AUTO else int(config.num_components)


def gmm_kwargs(config: "HybridConfig") -> dict:
    """The GMM keyword arguments of :func:`fit_model_arrays` for ``config``."""
    auto = config.num_components == AUTO
    return dict(num_components=gmm_slots(config), em_config=config.em, selection=config.selection if auto else None)


@dataclass(frozen=True)
class HybridConfig:
    """Static settings of the hybrid problem (hashable, kept apart from traced arrays).

    Attributes:
        num_components: GMM states of both probabilistic DMPs: a positive integer (the paper: 4), or
            ``"auto"`` (the default): each probabilistic DMP's number of states and covariance
            regulariser are chosen from its demonstrations by held-out-demonstration likelihood
            (:mod:`jaxhybrid.primitives.selection`, settings in ``selection``); the model then has
            ``selection.max_components`` GMM slots of which the chosen number are active.
        selection: the candidates and rule of ``num_components="auto"``.
        enforce_limits: methods that execute the IK pass (theta0, joint_prior, hybrid_residual) keep every
            joint within its limits (clamp and re-solve, :func:`jaxhybrid.kinematics.ik.limited_step`;
            :func:`jaxhybrid.kinematics.pose_ik.limited_pose_step` for full-pose tasks); ``False`` executes
            eq. 6 as published and only reports the violations.
        em: EM settings.
        ik_feedback: closed-loop IK pass (``xi_n - fk(q_{n-1})``); identical to eq. 6 when tracking is
            exact, and what makes the executed goal error sub-millimetre.
        cost_feedback: use the closed-loop increment in eq. 8 too (the paper: open loop, ``False``).
        exact_endpoint: place both DMPs' attractors so that their 7-s rollouts *end* at the goal
            (:func:`jaxhybrid.primitives.dmp.endpoint_goal`); ``False`` uses the goal itself as attractor
            (the textbook DMP, which leaves a ~2 mm end offset with a 4-state GMR forcing).
        goal_tolerance: a goal counts as reached (``reached`` of the rollout, baseline and
            :class:`~jaxhybrid.methods.registry.AdaptResult`) when the executed hand ends within this
            distance of it (m; default 1 mm; finite and > 0).
        goal_angle_tolerance_deg: for full-pose tasks, the hand must also end within this angle of
            the goal orientation (degrees; default 0.5; finite and > 0).
        orientation_chart: coordinates of the orientation DMP of full-pose tasks: ``"start"`` (one
            fixed chart at the demonstrations' mean start orientation,
            :func:`jaxhybrid.primitives.qdmp.pose_coordinates_at`) or ``"goal"`` (the tangent space at each
            goal, :func:`jaxhybrid.primitives.qdmp.pose_coordinates`). Both lift the coordinates continuously,
            so motions may turn the hand by more than 180 degrees.
    """

    num_components: int | str = AUTO
    em: EMConfig = field(default_factory=EMConfig)
    ik_feedback: bool = True
    cost_feedback: bool = False
    exact_endpoint: bool = True
    goal_tolerance: float = 1e-3
    goal_angle_tolerance_deg: float = 0.5
    orientation_chart: str = "start"
    selection: ComponentSelection = field(default_factory=ComponentSelection)
    enforce_limits: bool = True

    def __post_init__(self):  # plain Python settings (static under jit): validated here, when built
        n = self.num_components
        if isinstance(n, str) and n.strip().lower() == AUTO:
            object.__setattr__(self, "num_components", AUTO)
        elif isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidInputError("num_components", f"must be a positive integer or 'auto', got {n!r}")
        else:
            object.__setattr__(self, "num_components", int(n))
        if not isinstance(self.selection, ComponentSelection):
            raise InvalidInputError("config.selection", f"must be a ComponentSelection, got {self.selection!r}")
        if not isinstance(self.em, EMConfig):
            raise InvalidInputError("config.em", f"must be an EMConfig, got {self.em!r} ({type(self.em).__name__})")
        for name in ("ik_feedback", "cost_feedback", "exact_endpoint", "enforce_limits"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InvalidInputError(f"config.{name}", f"must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        if not isinstance(self.orientation_chart, str) or self.orientation_chart not in ORIENTATION_CHARTS:
            raise InvalidInputError("config.orientation_chart", f"must be one of {ORIENTATION_CHARTS}, got "
                                                                f"{self.orientation_chart!r}")
        for name in ("goal_tolerance", "goal_angle_tolerance_deg"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)):
                raise InvalidInputError(f"config.{name}", f"must be a number, got the string {value!r}")
            if not is_tracer(value):
                object.__setattr__(self, name, float(positive(f"config.{name}", scalar(f"config.{name}", value))))


class HybridParams(NamedTuple):
    """Traced hyper-parameters of the cost (a sweep over them can be one vmap)."""

    gamma: jax.Array  # (3,) weights of J_e, J_l, J_s (eq. 14); paper (0.01, 0.1, 1)
    d_floor: jax.Array  # () relative floor rho of the step covariances D_n (costs.step_precisions)
    ik: IKParams
    # () m/rad, weight of the rotational rows of the 6-D IK (full-pose tasks only; None: position only)
    orientation_weight: jax.Array | None = None


#: Default weight of the orientation rows (m/rad) when a full-pose task gives none.
DEFAULT_ORIENTATION_WEIGHT = 0.5


def make_hybrid_params(gamma=(0.01, 0.1, 1.0), d_floor: float = 1e-2, *, orientation_weight: float | None = None,
                       **ik_kwargs) -> HybridParams:
    """Validated cost hyper-parameters; ``ik_kwargs`` go to :func:`jaxhybrid.kinematics.ik.make_ik_params`.

    ``orientation_weight`` (m/rad, >= 0) weighs the rotational rows of the 6-D IK of full-pose tasks
    (:func:`jaxhybrid.kinematics.pose_ik.make_pose_ik_params`); ``None`` uses :data:`DEFAULT_ORIENTATION_WEIGHT`
    there and leaves the field out of position-only parameter pytrees.
    """
    g = np.asarray(gamma, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or np.any(g < 0):
        raise InvalidInputError("gamma", f"must be 3 finite non-negative weights, got {gamma}")
    if not np.isfinite(d_floor) or d_floor <= 0:
        raise InvalidInputError("d_floor", f"must be positive, got {d_floor}")
    dtype = jnp.result_type(float)  # float64 when jax_enable_x64 is on
    w = None
    if orientation_weight is not None:
        w = jnp.asarray(positive("orientation_weight", scalar("orientation_weight", orientation_weight),
                                 allow_zero=True), dtype)
    return HybridParams(jnp.asarray(g, dtype), jnp.asarray(d_floor, dtype), make_ik_params(**ik_kwargs), w)


def pose_ik_params(params: HybridParams):
    """The :class:`~jaxhybrid.kinematics.pose_ik.PoseIKParams` of a full-pose task (damping as the 3-row IK)."""
    from jaxhybrid.kinematics.pose_ik import PoseIKParams

    w = params.orientation_weight
    if w is None:
        w = jnp.asarray(DEFAULT_ORIENTATION_WEIGHT, params.ik.damping.dtype)
    return PoseIKParams(params.ik.damping, params.ik.singular_threshold, jnp.asarray(w, params.ik.damping.dtype))


class HybridModel(NamedTuple):
    """Everything learned from the demonstrations; independent of the goal and of theta."""

    cart: ProbDMP  # Cartesian probabilistic DMP (C = 3 dims)
    joint: ProbDMP  # joint probabilistic DMP (D dims)
    cart_affine: AffineRollout  # Cartesian DMP positions, affine in (start, goal)
    joint_affine: AffineRollout  # joint DMP positions, affine in (start, goal)
    precisions: jax.Array  # (N, D, D) regularised inverse step covariances of the joint DMP
    q_start: jax.Array  # (D,) default start posture (a problem may carry another one)
    x_start: jax.Array  # (3,) start hand position fk(q_start)
    lower: jax.Array  # (D,) joint limits
    upper: jax.Array  # (D,)
    q_final_mean: jax.Array  # (D,) mean demonstrated final posture
    q_demo_mean: jax.Array  # (N, D) mean of the (time-normalised) joint demonstrations
    x_demo_mean: jax.Array  # (N, 3) mean of the Cartesian demonstrations
    # full-pose models only (None otherwise); ``cart`` is then the 6-D pose DMP (qdmp)
    quat_start: jax.Array | None = None  # (4,) wxyz hand orientation at q_start
    quat_final_mean: jax.Array | None = None  # (4,) mean demonstrated final hand orientation (default goal)
    rot_start_mean: jax.Array | None = None  # (3,) mean start orientation coordinates (lifted, qdmp) of the demos
    rot_goal_mean: jax.Array | None = None  # (3,) mean goal orientation coordinates (zero in the goal chart)
    quat_center: jax.Array | None = None  # (4,) centre of the fixed orientation chart (chart "start")
    cone: ConeModel | None = None  # axis-cone constraint on the pose path (:mod:`jaxhybrid.methods.axis_cone`)
    # the demonstrations' spread (the ``fusion`` method, :mod:`jaxhybrid.methods.fusion`); weight-0 (padded) demos ignored
    q_demo_cov: jax.Array | None = None  # (N, D, D) covariance of the joint demos at each step
    q_cond_cov: jax.Array | None = None  # (N, D, D) the same of their deviation from the joint pDMP given start and end
    x_cond_cov: jax.Array | None = None  # (N, 3, 3) the same for the Cartesian demos
    q_demos: jax.Array | None = None  # (M, N, D) the joint demonstrations themselves
    demo_weight: jax.Array | None = None  # (M,) each demonstration's weight (0: a padded copy)
    # num_components="auto": (4,) [K, reg] of the Cartesian then the joint pDMP, as chosen (None when K was given)
    gmm_choice: jax.Array | None = None


class HybridProblem(NamedTuple):
    """One Cartesian goal's theta-independent arrays (and the start posture it is reached from)."""

    goal: jax.Array  # (3,)
    path: jax.Array  # (N, 3) adapted Cartesian DMP (xi); path[0] = fk(q_start)
    q_start: jax.Array  # (D,) start posture of the IK pass and of the joint DMP
    goal_quat: jax.Array | None = None  # (4,) wxyz goal orientation (full-pose tasks; None: position only)
    quat: jax.Array | None = None  # (N, 4) wxyz orientations of the adapted pose path


def is_pose(problem: HybridProblem) -> bool:
    """Whether ``problem`` is a full-pose task (static: decided by the pytree structure)."""
    return problem.quat is not None


def position_fk(kin):
    """The hand-position function ``q (D,) -> (3,)`` of a kinematics backend (3-row or pose)."""
    return kin.chain.fk if isinstance(kin, PoseKinematics) else kin.fk


class RolloutResult(NamedTuple):
    """One rollout (leading axes added by vmap)."""

    cost: _costs.CostParts
    q: jax.Array  # (N, D) executed joint trajectory (the joint DMP towards g_q*)
    ee: jax.Array  # (N, 3) its hand path
    joint_goal: jax.Array  # (D,) g_q*(theta), the last state of the IK pass
    goal_error: jax.Array  # () |fk(q_N) - goal| in m
    ik_goal_error: jax.Array  # () |fk(g_q*) - goal| in m (the IK pass's own final error)
    cartesian_rms: jax.Array  # () RMS distance between the hand path and xi, in m
    min_sigma: jax.Array  # () smallest singular value met (IK pass and cost increments)
    limit_violation: jax.Array  # () largest distance of the executed trajectory beyond a joint limit (rad)
    num_beyond_limits: jax.Array  # () samples of the executed trajectory with some joint beyond its limits
    ik_q: jax.Array | None = None  # (N, D) the IK pass at theta (only with ``store_ik=True``)
    reached: jax.Array | None = None  # () bool: goal_error <= config.goal_tolerance (and the angle, full pose)
    ee_quat: jax.Array | None = None  # (N, 4) executed hand orientations (full-pose tasks)
    angle_error: jax.Array | None = None  # () rad, executed final orientation vs the goal orientation
    path_angle_rms: jax.Array | None = None  # () rad, RMS angle between executed and adapted path orientations
    # () bool: every input (goal, path, start, theta) and the result (cost, trajectory) is finite; under
    # jit a NaN goal gives a flagged result (finite=False, reached=False) instead of silent NaNs
    finite: jax.Array | None = None


def _default_dtype():
    return jnp.result_type(float)  # float32, or float64 when jax_enable_x64 is on


def fit_model_arrays(p_cart, p_joint, cart, joints, q_start, x_start, lower, upper, d_floor, *,
                     num_components: int = 4, em_config: EMConfig = EMConfig(),
                     demo_weights=None, quats=None, quat_start=None,
                     orientation_chart: str = "start",
                     selection: ComponentSelection | None = None,
                     gmm_choice=None) -> tuple[HybridModel, tuple[EMInfo, EMInfo]]:
    """Pure core of :func:`fit_model` (jit with ``num_components``/``em_config`` static; vmappable).

    Args:
        p_cart, p_joint: :class:`~jaxhybrid.primitives.dmp.DMPParams` of the Cartesian (3) and joint (D) DMPs.
        cart: (M, N, 3) Cartesian demonstrations; joints: (M, N, D) joint demonstrations.
        q_start: (D,) default start posture; x_start: (3,) its hand position.
        lower, upper: (D,) joint limits; d_floor: () relative floor of the step covariances.
        demo_weights: optional (M,) weight of each demonstration (traced; ``None``: all one), used by
            both GMM fits and the demonstrations' means; demos padded by
            :func:`jaxhybrid.primitives.pdmp.pad_demos` with weight-0 copies fit exactly as the unpadded ones,
            so one compile serves every M of a bucket.
        quats: optional (M, N, 4) wxyz hand orientations (unit, sign-continuous per demo): a full-pose
            model, whose Cartesian DMP is the 6-D pose DMP of :mod:`jaxhybrid.primitives.qdmp` (``p_cart`` then
            has 6 dimensions); ``quat_start`` (4,) is the hand orientation at ``q_start``;
            ``orientation_chart`` (static) as :attr:`HybridConfig.orientation_chart`.
        selection: static; when given, each probabilistic DMP's number of states and regulariser are
            chosen from these demonstrations (:func:`jaxhybrid.primitives.selection.select_components`)
            and fitted in ``num_components`` slots (``selection.max_components``, see :func:`gmm_kwargs`);
            the choice is kept in ``model.gmm_choice``. ``gmm_choice`` (4,) ``[K, reg]`` of the
            Cartesian then the joint pDMP (traced; from :func:`choose_gmm`) skips the choosing: under
            ``vmap`` over many demo sets, choose first with :func:`choose_gmm` under ``lax.map``, which is
            several times faster than choosing inside the vmapped fit (batched EM waits for its slowest lane).

    Folds of a leave-one-out evaluation stack as a leading axis of every array argument
    (``jax.vmap(fit_model_arrays, in_axes=(None, None, 0, 0, ...))``): all folds fit in one call.
    """
    center = None
    if quats is None:
        cart_data = cart
    elif orientation_chart == "goal":
        cart_data = pose_coordinates(cart, quats)
    else:
        center = mean_quat(quats[:, 0], demo_weights)
        cart_data = pose_coordinates_at(cart, quats, center)
    choice = None
    if selection is not None:
        choice = (_choose(p_cart, p_joint, cart_data, joints, demo_weights, selection, em_config) if gmm_choice is None
                  else jnp.asarray(gmm_choice, joints.dtype))
    fits = []
    for i, (p, data) in enumerate(((p_cart, cart_data), (p_joint, joints))):
        kw = {} if choice is None else dict(num_active=choice[2 * i].astype(jnp.int32), reg=choice[2 * i + 1])
        fits.append(fit_prob_dmp(p, data, num_components=num_components, em_config=em_config,
                                 demo_weights=demo_weights, **kw))
    (cart_dmp, cart_info), (joint_dmp, joint_info) = fits
    model = _assemble(cart_dmp, joint_dmp, cart, joints, q_start, x_start, lower, upper, d_floor, demo_weights,
                      quats=quats, quat_start=quat_start, pose_data=None if quats is None else cart_data,
                      quat_center=center)
    if choice is not None:
        model = model._replace(gmm_choice=choice)
    return model, (cart_info, joint_info)


def _choose(p_cart, p_joint, cart_data, joints, demo_weights, selection, em_config):
    out = []
    for p, data in ((p_cart, cart_data), (p_joint, joints)):
        sel = select_components(p, data, demo_weights, selection, em_config)
        out += [sel.num_components.astype(joints.dtype), sel.reg.astype(joints.dtype)]
    return jnp.stack(out)


def choose_gmm(p_cart, p_joint, cart, joints, demo_weights=None, *, selection: ComponentSelection,
               em_config: EMConfig = EMConfig(), quats=None, orientation_chart: str = "start") -> jax.Array:
    """(4,) ``[K, reg]`` of the Cartesian then the joint probabilistic DMP, chosen from these demos
    (:func:`jaxhybrid.primitives.selection.select_components`); the arguments as :func:`fit_model_arrays`'s."""
    if quats is None:
        cart_data = cart
    elif orientation_chart == "goal":
        cart_data = pose_coordinates(cart, quats)
    else:
        cart_data = pose_coordinates_at(cart, quats, mean_quat(quats[:, 0], demo_weights))
    return _choose(p_cart, p_joint, cart_data, joints, demo_weights, selection, em_config)


def mean_quat(quats, weights=None):
    """(4,) normalised (weighted) mean of unit quaternions (M, 4) after aligning each to the first
    one's hemisphere: the chordal mean, accurate for orientations a few tens of degrees apart."""
    aligned = align_hemisphere(quats, quats[:1])
    w = jnp.ones(quats.shape[:1], quats.dtype) if weights is None else jnp.asarray(weights, quats.dtype)
    total = jnp.sum(w[:, None] * aligned, axis=0)
    return total / jnp.linalg.norm(total)


def _demo_mean(a, demo_weights):
    """Mean over the leading demo axis, weighted when ``demo_weights`` (M,) is given (weight 0: ignored)."""
    if demo_weights is None:
        return jnp.mean(a, axis=0)
    w = jnp.asarray(demo_weights, a.dtype).reshape((-1,) + (1,) * (a.ndim - 1))
    keep = w > 0
    return jnp.sum(jnp.where(keep, w * a, 0.0), axis=0) / jnp.sum(jnp.where(keep, w, 0.0))


def _demo_cov(a, demo_weights):
    """(..., K, K) weighted covariance over the leading demo axis of ``a`` (M, ..., K) (weight 0: ignored)."""
    w = jnp.ones(a.shape[:1], a.dtype) if demo_weights is None else jnp.asarray(demo_weights, a.dtype)
    w = jnp.where(w > 0, w, 0.0)
    d = jnp.where((w > 0).reshape((-1,) + (1,) * (a.ndim - 1)), a - _demo_mean(a, demo_weights)[None], 0.0)
    return jnp.einsum("m,m...i,m...j->...ij", w / jnp.sum(w), d, d)


def _conditional_deviation(aff: AffineRollout, demos):
    """(M, N, K) each demo minus the probabilistic DMP's mean rollout between that demo's own start and end."""
    mean = jax.vmap(lambda y: _towards(aff, y[0], y[-1], True))(demos)
    return demos - mean


def _assemble(cart_dmp, joint_dmp, cart, joints, q_start, x_start, lower, upper, d_floor,
              demo_weights=None, *, quats=None, quat_start=None, pose_data=None, quat_center=None) -> HybridModel:
    """The goal-independent precomputation on top of the two fitted probabilistic DMPs."""
    p_joint = joint_dmp.params
    precisions = _costs.step_precisions(joint_dmp.forcing_cov, joint_dmp.phase, p_joint.tau, p_joint.dt, d_floor)
    joint_affine = affine_rollout(p_joint, joint_dmp.forcing_mean)
    # the position-only Cartesian DMP's affine map; a pose model's first three dimensions are the position
    cart_affine = affine_rollout(cart_dmp.params, cart_dmp.forcing_mean)
    cart_pos_affine = cart_affine if quats is None else AffineRollout(*(c[:, :3] for c in cart_affine))
    weights = jnp.ones(joints.shape[:1], joints.dtype) if demo_weights is None else jnp.asarray(demo_weights, joints.dtype)
    return HybridModel(
        cart=cart_dmp,
        joint=joint_dmp,
        cart_affine=cart_affine,
        joint_affine=joint_affine,
        precisions=precisions,
        q_start=q_start,
        x_start=x_start,
        lower=lower,
        upper=upper,
        q_final_mean=_demo_mean(joints[:, -1], demo_weights),
        q_demo_mean=_demo_mean(joints, demo_weights),
        x_demo_mean=_demo_mean(cart, demo_weights),
        quat_start=quat_start,
        quat_final_mean=None if quats is None else mean_quat(quats[:, -1], demo_weights),
        rot_start_mean=None if pose_data is None else _demo_mean(pose_data[:, 0, 3:], demo_weights),
        rot_goal_mean=None if pose_data is None else _demo_mean(pose_data[:, -1, 3:], demo_weights),
        quat_center=None if quats is None else (jnp.asarray([1.0, 0.0, 0.0, 0.0], quats.dtype) if quat_center is None
                                                else quat_center),
        q_demo_cov=_demo_cov(joints, demo_weights),
        q_cond_cov=_demo_cov(_conditional_deviation(joint_affine, joints), demo_weights),
        x_cond_cov=_demo_cov(_conditional_deviation(cart_pos_affine, cart), demo_weights),
        q_demos=joints,
        demo_weight=weights,
    )


def check_demo_arrays(demos, robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eager shape checks of a demonstration set against the robot; returns (time, cart, joints)."""
    cart = np.asarray(demos.cartesian, dtype=float)
    joints = np.asarray(demos.joints, dtype=float)
    if cart.ndim != 3 or cart.shape[-1] != 3:
        raise InvalidInputError("demos.cartesian", f"expected (M, N, 3), got {cart.shape}")
    if joints.ndim != 3 or joints.shape[:2] != cart.shape[:2]:
        raise InvalidInputError("demos.joints", f"expected (M, N, D) with the same M and N as demos.cartesian {cart.shape[:2]}, got {joints.shape}")
    if joints.shape[-1] != robot.num_dofs:
        raise InvalidInputError("demos.joints", f"has {joints.shape[-1]} joints, the robot {robot.num_dofs} ({', '.join(robot.joint_names)})")
    time = np.asarray(demos.time, dtype=float)
    if time.shape != cart.shape[:2]:
        raise InvalidInputError("demos.time", f"expected {cart.shape[:2]}, got {time.shape}")
    names = tuple(getattr(demos, "names", ()) or ())
    for field_name, arr in (("demos.time", time), ("demos.cartesian", cart), ("demos.joints", joints)):
        _check_demo_values(field_name, arr, names)
    return time, cart, joints


def _check_demo_values(field_name: str, arr: np.ndarray, names: tuple) -> None:
    """NaN/inf, or a magnitude the working float dtype cannot hold (float32: 3.4e38), named by demo,
    row and column -- checked on the float64 input, before the cast would turn it into inf."""
    check_samples(field_name, arr, names=names, dtype=_default_dtype())


def fit_model(demos, robot, kin, *, q_start=None, tau=7.0, config: HybridConfig = HybridConfig(),
              params: HybridParams | None = None, dmp_kwargs=None,
              pad_demos: bool = True, orientation: bool = False,
              cone: AxisCone | None = None) -> tuple[HybridModel, tuple[EMInfo, EMInfo]]:
    """Fit both probabilistic DMPs and precompute what no rollout changes (eager, validated).

    Arrays keep the default float dtype (float64 when ``jax_enable_x64`` is on). Most users want
    :meth:`jaxhybrid.app.policy.HybridPolicy.fit`, which also takes tau and q_start from the data.

    Args:
        demos: :class:`jaxhybrid.demos.demonstrations.Demonstrations` with ``cartesian`` (M, N, 3) and ``joints``
            (M, N, D) sampled on common time stamps.
        robot: the :class:`jaxhybrid.kinematics.robot.Robot` (joint limits, default start posture).
        kin: a kinematics backend of that robot (``robot.chain()`` or ``robot.mjx()``).
        q_start: (D,) start posture; default ``robot.q_start``.
        tau: DMP time constant in s (the paper: 7).
        config, params: static settings and traced cost hyper-parameters.
        dmp_kwargs: extra keyword arguments of :func:`jaxhybrid.primitives.dmp.make_dmp_params`.
        pad_demos: pad the M demonstrations to the next power of two with weight-0 copies
            (:func:`jaxhybrid.primitives.pdmp.pad_demos`) before the jitted fits, so that M = 3 and 4 (or
            5..8) share one compile; the fit equals the unpadded one to float round-off.
            ``False`` fits the M demonstrations as they are (one compile per M).
        orientation: a full-pose model: ``demos.quats`` (M, N, 4, wxyz) are fitted jointly with the
            positions by one GMM (:mod:`jaxhybrid.primitives.qdmp`); ``kin`` must then be a
            :class:`~jaxhybrid.kinematics.pose.PoseKinematics` of at least 6 DoF.
        cone: an axis-cone constraint on the adapted pose path (full-pose models only), active
            where the demonstrators flagged it (:mod:`jaxhybrid.methods.axis_cone`).

    Returns:
        The model and the EM diagnostics of the Cartesian and the joint GMM.
    """
    params = params or make_hybrid_params()
    time, cart, joints = check_demo_arrays(demos, robot)
    if cone is not None and not isinstance(cone, AxisCone):
        raise InvalidInputError("cone", f"must be a jaxhybrid.methods.axis_cone.AxisCone or None, got {type(cone).__name__}")
    if cone is not None and not orientation:
        raise InvalidInputError("cone", "an axis-cone constraint needs a full-pose task (orientation=True)")
    quats = check_demo_quats(demos, kin) if orientation else None
    cone_model = None if cone is None else _axis_cone.fit_cone(cone, quats, getattr(demos, "flags", None),
                                                               dtype=_default_dtype())
    dt = float(np.median(np.diff(time, axis=-1)))
    if not np.isfinite(tau) or tau <= 0:
        raise InvalidInputError("tau", f"must be positive, got {tau}")
    auto = config.num_components == AUTO
    if not auto and (isinstance(config.num_components, bool) or not isinstance(config.num_components, (int, np.integer))
                     or config.num_components < 1):
        raise InvalidInputError("num_components", f"must be a positive integer or 'auto', got {config.num_components!r}")
    q0 = np.asarray(robot.q_start if q_start is None else q_start, dtype=float)
    if q0.shape != (robot.num_dofs,) or not np.all(np.isfinite(q0)):
        raise InvalidInputError("q_start", f"expected {robot.num_dofs} finite values, got {q0.shape}")
    if hasattr(robot, "check_posture"):
        robot.check_posture(q0, "q_start")  # within the joint limits (names the joints)
    dmp_kwargs = dict(dmp_kwargs or {})
    p_cart = make_dmp_params(3 if quats is None else 6, tau=tau, dt=dt, **dmp_kwargs)
    p_joint = make_dmp_params(robot.num_dofs, tau=tau, dt=dt, **dmp_kwargs)
    dtype = _default_dtype()
    q0 = jnp.asarray(q0, dtype)
    # each probabilistic DMP is fitted by one jitted call (compiled once per shapes); the rest is eager
    fit = _fit_jit
    num_samples = cart.shape[0] * cart.shape[1]  # checked here: padding would hide it from init_kbins
    slots = gmm_slots(config)
    if slots > num_samples:
        raise InvalidInputError("selection.max_components" if auto else "num_components",
                                f"is {slots}, more than the {num_samples} samples of the demonstrations")
    weights = None
    if pad_demos:  # weight-0 copies up to a power of two: one compile per bucket of M, same fit
        if quats is None:
            (cart, joints), weights = _pad_demos(cart, joints)
        else:
            (cart, joints, quats), weights = _pad_demos(cart, joints, quats)
        weights = jnp.asarray(weights, dtype)
    cart_j, joints_j = jnp.asarray(cart, dtype), jnp.asarray(joints, dtype)
    quats_j = None if quats is None else jnp.asarray(quats, dtype)
    center = None
    if quats is None:
        cart_data = cart_j
    elif config.orientation_chart == "goal":
        cart_data = _pose_coordinates_jit(cart_j, quats_j)
    else:
        center = mean_quat(quats_j[:, 0], weights)
        cart_data = _pose_coordinates_at_jit(cart_j, quats_j, center)
    fits, choice = [], None
    for p, data in ((p_cart, cart_data), (p_joint, joints_j)):
        kw = {}
        if auto:
            sel = _select_jit(p, data, weights, selection=config.selection, em_config=config.em)
            kw = dict(num_active=sel.num_components, reg=sel.reg)
            choice = (choice or []) + [sel.num_components.astype(dtype), sel.reg.astype(dtype)]
        fits.append(fit(p, data, num_components=slots, em_config=config.em, demo_weights=weights, **kw))
    (cart_dmp, cart_info), (joint_dmp, joint_info) = fits
    infos = (cart_info, joint_info)
    if quats is None:
        x0, quat0 = _fk_jit(kin, q0), None
    else:
        x0, quat0 = _fk_pose_jit(kin, q0)
    model = _assemble_jit(cart_dmp, joint_dmp, cart_j, joints_j, q0, x0, jnp.asarray(robot.lower, dtype),
                      jnp.asarray(robot.upper, dtype), params.d_floor, weights, quats=quats_j, quat_start=quat0,
                      pose_data=None if quats is None else cart_data, quat_center=center)
    model = model._replace(cone=cone_model, gmm_choice=None if choice is None else jnp.stack(choice))
    for name, info in zip(("cartesian", "joint"), infos):
        if not np.isfinite(float(info.log_likelihood)):
            raise InvalidInputError(f"demos.{name}", "the GMM fit did not give a finite likelihood")
    return model, infos


#: One jitted :func:`fit_prob_dmp` shared by every eager caller (compiled once per shapes and settings).
_fit_jit = jax.jit(fit_prob_dmp, static_argnames=("num_components", "em_config"))
_select_jit = jax.jit(select_components, static_argnames=("selection", "em_config"))
_pose_coordinates_jit = jax.jit(pose_coordinates)
#: The goal-independent precomputation as one program (eagerly it was ~50 small compiles, ~6 s cold).
_assemble_jit = jax.jit(_assemble)
_fk_jit = jax.jit(lambda kin, q: kin.fk(q))
_fk_pose_jit = jax.jit(lambda kin, q: kin.fk_pose(q))
_pose_coordinates_at_jit = jax.jit(pose_coordinates_at)


def check_demo_quats(demos, kin) -> np.ndarray:
    """Eager checks of a full-pose task: ``demos.quats`` present, (M, N, 4) wxyz unit quaternions
    (made sign-continuous), and a :class:`~jaxhybrid.kinematics.pose.PoseKinematics` of >= 6 DoF."""
    if not isinstance(kin, PoseKinematics):
        raise InvalidInputError("kinematics", "a full-pose (orientation) task needs the chain backend with the hand "
                                              f"orientation (jaxhybrid.kinematics.pose.pose_kinematics), got "
                                              f"{type(kin).__name__}")
    if kin.num_dofs < 6:
        raise InvalidInputError("robot", f"an orientation goal needs at least 6 DoF (3 position + 3 orientation); "
                                         f"this robot has {kin.num_dofs}: use a position-only task")
    quats = getattr(demos, "quats", None)
    if quats is None:
        raise InvalidInputError("demos.quats", "a full-pose (orientation) task needs the demonstrations' hand "
                                               "orientations (load them with an orientation key and its stated "
                                               "order, e.g. DemoSource(keys={'quats': ...}, quat_order='xyzw'))")
    from jaxhybrid.primitives.qdmp import check_pose_demos

    quats = check_quaternion("demos.quats", quats, "wxyz")
    shape = np.shape(demos.cartesian)[:2] + (4,)
    if quats.shape != shape:
        raise InvalidInputError("demos.quats", f"expected {shape} (one orientation per sample), got {quats.shape}")
    try:  # sign continuity, and consecutive samples close enough for the continuous lift (qdmp)
        return check_pose_demos(np.asarray(demos.cartesian, float), quats, quat_order="wxyz")[1]
    except InvalidInputError as exc:
        msg = str(exc)
        raise InvalidInputError("demos.quats", msg.split(": ", 1)[1] if msg.startswith(exc.field + ": ") else msg) from None


def check_goals(goals, field_name: str = "goals") -> np.ndarray:
    """Eager validation of Cartesian goals: (3,) or (B, 3), finite."""
    g = np.asarray(goals, dtype=float)
    if g.shape[-1:] != (3,) or g.ndim not in (1, 2):
        raise InvalidInputError(field_name, f"expected (3,) or (B, 3), got shape {g.shape}")
    if not np.all(np.isfinite(g)):
        raise InvalidInputError(field_name, "contains NaN/inf")
    return g


def _towards(aff: AffineRollout, start, goal, exact_endpoint: bool):
    attractor = endpoint_goal(aff, start, goal) if exact_endpoint else goal
    return apply_affine(aff, start, attractor)


def make_problem(model: HybridModel, goal: jax.Array, config: HybridConfig = HybridConfig(), *,
                 q_start: jax.Array | None = None, kin=None, goal_quat: jax.Array | None = None) -> HybridProblem:
    """The adapted Cartesian DMP towards ``goal`` (3,) from the start hand position (pure).

    ``q_start`` (D,) replaces the model's start posture (no refit needed); then ``kin`` gives its
    hand position. Goals are checked eagerly when concrete (shape always, finiteness when not traced).

    Full-pose models (``model.quat_start`` set): ``goal_quat`` (4,) wxyz is the goal orientation
    (default: the mean demonstrated final orientation ``model.quat_final_mean``); the pose DMP runs
    in the tangent space at the goal orientation (:mod:`jaxhybrid.primitives.qdmp`), its attractor placed so
    that the path ends exactly on the goal pose, and the problem carries the path's orientations.
    """
    goal = jnp.asarray(goal)
    if goal.shape != (3,):
        raise InvalidInputError("goal", f"expected shape (3,), got {goal.shape}")
    if not isinstance(goal, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(goal))):
        raise InvalidInputError("goal", f"contains NaN/inf: {np.asarray(goal).tolist()}")
    pose = model.quat_start is not None
    if goal_quat is not None and not pose:
        raise InvalidInputError("goal_quat", "the model is position-only (fitted without orientation); "
                                             "fit it with orientation=True for orientation goals")
    if q_start is None:
        q0, x0, quat0 = model.q_start, model.x_start, model.quat_start
    else:
        if kin is None:
            raise InvalidInputError("kin", "a kinematics backend is needed with q_start (for its hand position)")
        q0 = jnp.asarray(q_start, model.q_start.dtype)
        if q0.shape != model.q_start.shape:
            raise InvalidInputError("q_start", f"expected shape {model.q_start.shape}, got {q0.shape}")
        if pose:
            x0, quat0 = kin.fk_pose(q0)
        else:
            x0, quat0 = position_fk(kin)(q0), None
    goal = goal.astype(x0.dtype)
    if not pose:
        path = _towards(model.cart_affine, x0, goal, config.exact_endpoint)
        return HybridProblem(goal=goal, path=path, q_start=q0)
    g_quat = model.quat_final_mean if goal_quat is None else jnp.asarray(goal_quat, x0.dtype)
    if g_quat.shape != (4,):
        raise InvalidInputError("goal_quat", f"expected shape (4,) (wxyz), got {g_quat.shape}")
    g_quat = align_hemisphere(g_quat, quat0)
    # start (and goal) coordinates on the demonstrations' branch (motions may turn the hand > 180 degrees)
    center = g_quat if config.orientation_chart == "goal" else model.quat_center
    y0 = lift_rotvec(quat_error(quat0, center), model.rot_start_mean)
    yg = jnp.zeros(3, x0.dtype) if config.orientation_chart == "goal" else \
        lift_rotvec(quat_error(g_quat, center), model.rot_goal_mean)
    start6 = jnp.concatenate([x0, y0])
    goal6 = jnp.concatenate([goal, yg])
    path6 = _towards(model.cart_affine, start6, goal6, config.exact_endpoint)
    quat = _axis_cone.apply(model.cone, quat_multiply(quat_exp(path6[:, 3:]), center))
    return HybridProblem(goal=goal, path=path6[:, :3], q_start=q0, goal_quat=g_quat, quat=quat)


def nullspace_inputs(model: HybridModel, nullspace) -> jax.Array:
    """(N,) what the null-space velocity receives per step: the phase, or the step index for
    parameterisations that follow a time-indexed reference (``nullspace.indexed``)."""
    if getattr(nullspace, "indexed", False):
        return jnp.arange(model.joint.phase.shape[0], dtype=model.joint.phase.dtype)
    return model.joint.phase


def task_ik_pass(kin, model: HybridModel, problem: HybridProblem, theta, nullspace, params: HybridParams,
                 config: HybridConfig, *, store_trajectory: bool, executed: bool = False):
    """The IK pass along the problem's path (eq. 6): the 3-row pass, or the 6-D pass of a full-pose task.

    ``executed``: the pass is the motion a method executes (theta0, joint_prior, hybrid_residual), so
    ``config.enforce_limits`` applies to it (:func:`jaxhybrid.kinematics.ik.limited_step`, and
    :func:`jaxhybrid.kinematics.pose_ik.limited_pose_step` for a full-pose task).
    The search's passes, which only give the joint goal g_q*(theta) of the joint DMP, are eq. 6 as published.

    Returns an :class:`~jaxhybrid.kinematics.ik.IKResult` or a :class:`~jaxhybrid.kinematics.pose_ik.PoseIKResult` (both have
    ``q_final``, ``q``, ``final_error``, ``min_sigma``).
    """
    inputs, dt = nullspace_inputs(model, nullspace), model.joint.params.dt
    if not is_pose(problem):
        return ik_pass(kin, problem.q_start, problem.path, theta, nullspace, inputs, dt, params.ik,
                       feedback=config.ik_feedback, store_trajectory=store_trajectory,
                       enforce_limits=executed and config.enforce_limits)
    from jaxhybrid.kinematics.pose_ik import PoseIKConfig, pose_ik_pass

    return pose_ik_pass(kin, problem.q_start, problem.path, problem.quat, theta, nullspace, inputs, dt,
                        pose_ik_params(params), PoseIKConfig(feedback=config.ik_feedback,
                                                             enforce_limits=executed and config.enforce_limits),
                        store_trajectory=store_trajectory)


def task_ik_pass_batch(kin, model: HybridModel, problem: HybridProblem, thetas, nullspace, params: HybridParams,
                       config: HybridConfig):
    """:func:`task_ik_pass` for H thetas (H, P) at once (no trajectory), batch on the last axis inside."""
    inputs, dt = nullspace_inputs(model, nullspace), model.joint.params.dt
    if not is_pose(problem):
        return ik_pass_batch(kin, problem.q_start, problem.path, thetas, nullspace, inputs, dt, params.ik,
                             feedback=config.ik_feedback)
    from jaxhybrid.kinematics.pose_ik import PoseIKConfig, pose_ik_pass_batch

    return pose_ik_pass_batch(kin, problem.q_start, problem.path, problem.quat, thetas, nullspace, inputs, dt,
                              pose_ik_params(params), PoseIKConfig(feedback=config.ik_feedback))


class HandScores(NamedTuple):
    """Hand-side scores of an executed joint trajectory (orientation fields None for position tasks)."""

    ee: jax.Array  # (N, 3)
    goal_error: jax.Array  # () m
    cartesian_rms: jax.Array  # () m, RMS distance to the adapted path
    reached: jax.Array  # () bool
    ee_quat: jax.Array | None = None  # (N, 4)
    angle_error: jax.Array | None = None  # () rad
    path_angle_rms: jax.Array | None = None  # () rad


def hand_scores(kin, problem: HybridProblem, q: jax.Array, config: HybridConfig) -> HandScores:
    """The executed hand path of ``q`` (N, D) against the problem's goal and adapted path (pure)."""
    if is_pose(problem):
        ee, ee_quat = jax.vmap(kin.fk_pose)(q)
    else:
        ee, ee_quat = jax.vmap(position_fk(kin))(q), None
    goal_error = jnp.linalg.norm(ee[-1] - problem.goal)
    rms = jnp.sqrt(jnp.mean(jnp.sum((ee - problem.path) ** 2, axis=-1)))
    if ee_quat is None:
        return HandScores(ee, goal_error, rms, goal_error <= config.goal_tolerance)
    angle = quat_angle(ee_quat[-1], problem.goal_quat)
    path_angle = jnp.sqrt(jnp.mean(quat_angle(ee_quat, problem.quat) ** 2))
    reached = (goal_error <= config.goal_tolerance) & (angle <= np.radians(config.goal_angle_tolerance_deg))
    return HandScores(ee, goal_error, rms, reached, ee_quat, angle, path_angle)


def _limit_scores(q, lower, upper):
    beyond = jnp.maximum(jnp.maximum(lower[None] - q, q - upper[None]), 0.0)  # (N, D)
    return jnp.max(beyond), jnp.sum(jnp.any(beyond > 0, axis=-1))


def evaluate_rollout(kin, model: HybridModel, problem: HybridProblem, theta: jax.Array, nullspace,
                     params: HybridParams, config: HybridConfig = HybridConfig(), *, store_ik: bool = False) -> RolloutResult:
    """Algorithm 1, lines 7-24, for one theta (P,): IK pass, joint DMP, per-step mismatch, cost.

    ``store_ik`` keeps the IK pass's joint trajectory in ``ik_q``.
    """
    ik = task_ik_pass(kin, model, problem, theta, nullspace, params, config, store_trajectory=store_ik)
    res = _rollout_from_joint_goal(kin, model, problem, theta, ik.q_final, ik.final_error, ik.min_sigma, nullspace, params, config)
    finite = _all_finite(problem.goal, problem.path, problem.q_start, theta, res.cost.total, res.q)
    res = res._replace(finite=finite, reached=res.reached & finite)
    return res._replace(ik_q=ik.q) if store_ik else res


def _all_finite(*arrays) -> jax.Array:
    out = jnp.asarray(True)
    for a in arrays:
        out = out & jnp.all(jnp.isfinite(a))
    return out


def _rollout_from_joint_goal(kin, model, problem, theta, joint_goal, ik_error, ik_sigma, nullspace, params, config):
    inputs, dt = nullspace_inputs(model, nullspace), model.joint.params.dt
    q = _towards(model.joint_affine, problem.q_start, joint_goal, config.exact_endpoint)  # (N, D) joint DMP towards g_q*
    q_prev = q[:-1]
    null_vel = jax.vmap(nullspace.velocity, in_axes=(None, 0, 0))(theta, inputs[1:], q_prev)
    if is_pose(problem):  # the 6-D step from the joint DMP's own states (eq. 8 on the full pose)
        from jaxhybrid.kinematics.pose_ik import pose_ik_increments

        if config.cost_feedback:
            pos, quat = jax.vmap(kin.fk_pose)(q_prev)
            r_pos, r_rot = problem.path[1:] - pos, quat_error(problem.quat[1:], quat)
        else:
            r_pos, r_rot = problem.path[1:] - problem.path[:-1], quat_error(problem.quat[1:], problem.quat[:-1])
        dq_ik, sigma = pose_ik_increments(kin, q_prev, r_pos, r_rot, null_vel, dt, pose_ik_params(params))
    else:
        if config.cost_feedback:
            dxi = problem.path[1:] - jax.vmap(kin.fk)(q_prev)
        else:
            dxi = problem.path[1:] - problem.path[:-1]
        if isinstance(kin, ChainKinematics):  # all steps at once on per-joint entries (see ik.ik_increments)
            dq_ik, sigma = ik_increments(kin, q_prev, dxi, null_vel, dt, params.ik)
        else:
            dq_ik, sigma = jax.vmap(ik_increment, in_axes=(None, 0, 0, 0, None, None))(kin, q_prev, dxi, null_vel, dt,
                                                                                         params.ik)
    mismatch = _costs.mismatch_cost(q[1:] - q_prev, dq_ik, model.precisions[1:])
    parts = _costs.hybrid_cost(
        params.gamma, mismatch, _costs.joint_limit_cost(q, model.lower, model.upper), _costs.smoothness_cost(q)
    )
    hand = hand_scores(kin, problem, q, config)
    viol, num_beyond = _limit_scores(q, model.lower, model.upper)
    return RolloutResult(
        cost=parts,
        q=q,
        ee=hand.ee,
        joint_goal=joint_goal,
        goal_error=hand.goal_error,
        reached=hand.reached,
        ik_goal_error=ik_error,
        cartesian_rms=hand.cartesian_rms,
        min_sigma=jnp.minimum(ik_sigma, jnp.min(sigma)),
        limit_violation=viol,
        num_beyond_limits=num_beyond,
        ee_quat=hand.ee_quat,
        angle_error=hand.angle_error,
        path_angle_rms=hand.path_angle_rms,
    )


def batch_cost(kin, model: HybridModel, problem: HybridProblem, thetas: jax.Array, nullspace,
               params: HybridParams, config: HybridConfig = HybridConfig()) -> jax.Array:
    """Total costs (H,) of H thetas (H, P) in one call: the batched IK fast path + vmapped cost.

    Non-finite costs (never expected; a guard) become ``+inf`` so the search gives them no weight.
    """
    return batch_cost_parts(kin, model, problem, thetas, nullspace, params, config).total


def batch_cost_parts(kin, model: HybridModel, problem: HybridProblem, thetas: jax.Array, nullspace,
                     params: HybridParams, config: HybridConfig = HybridConfig()) -> _costs.CostParts:
    """:func:`batch_cost` with the parts: a :class:`~jaxhybrid.methods.costs.CostParts` of (H,) arrays.

    ``total`` is :func:`batch_cost`'s (non-finite -> ``+inf``); ``mismatch``, ``limits`` and
    ``smoothness`` are J_e, J_l, J_s (eq. 11-13, unweighted) as computed. A
    :func:`jaxhybrid.methods.search.run_search` on this cost keeps them per update (``SearchTrace.parts``).
    """
    if getattr(kin, "backend", None) == "pallas" and getattr(kin, "cost_kernel", "xla") != "xla" and not is_pose(problem):
        # the IK pass and the cost's per-step increments in the Pallas kernel (jaxhybrid.kinematics.pallas_cost)
        from jaxhybrid.kinematics.pallas_cost import cost_parts_pallas

        aff = model.joint_affine
        res = cost_parts_pallas(kin, problem.q_start, problem.path, thetas, nullspace, nullspace_inputs(model, nullspace),
                                model.joint.params.dt, params.ik, aff.offset, aff.start, aff.goal, model.precisions,
                                model.lower, model.upper, ik_feedback=config.ik_feedback,
                                cost_feedback=config.cost_feedback, exact_endpoint=config.exact_endpoint)
        parts = _costs.hybrid_cost(params.gamma, res.mismatch, res.limits, res.smoothness)
        return parts._replace(total=jnp.where(jnp.isfinite(parts.total), parts.total, jnp.inf))
    ik = task_ik_pass_batch(kin, model, problem, thetas, nullspace, params, config)
    parts = jax.vmap(_rollout_from_joint_goal, in_axes=(None, None, None, 0, 0, 0, 0, None, None, None))(
        kin, model, problem, thetas, ik.q_final, ik.final_error, ik.min_sigma, nullspace, params, config).cost
    return parts._replace(total=jnp.where(jnp.isfinite(parts.total), parts.total, jnp.inf))


class BaselineResult(NamedTuple):
    """The Cartesian-only baseline: the IK pass with theta = 0 is the executed trajectory."""

    q: jax.Array  # (N, D)
    ee: jax.Array  # (N, 3)
    goal_error: jax.Array  # ()
    cartesian_rms: jax.Array  # ()
    min_sigma: jax.Array  # ()
    cost: _costs.CostParts  # the hybrid cost of theta = 0, for reference
    limit_violation: jax.Array  # () rad
    num_beyond_limits: jax.Array  # ()
    reached: jax.Array | None = None  # () bool: goal_error <= config.goal_tolerance (and the angle, full pose)
    ee_quat: jax.Array | None = None  # (N, 4) executed hand orientations (full-pose tasks)
    angle_error: jax.Array | None = None  # () rad at the goal (full-pose tasks)
    path_angle_rms: jax.Array | None = None  # () rad along the adapted path (full-pose tasks)


def baseline(kin, model: HybridModel, problem: HybridProblem, nullspace, params: HybridParams,
             config: HybridConfig = HybridConfig(), theta: jax.Array | None = None) -> BaselineResult:
    """Cartesian-only imitation: the same IK along the same adapted Cartesian DMP, with theta = 0.

    With ``theta`` (and e.g. a reference-tracking ``nullspace``) the executed trajectory is the
    IK pass at that theta instead: the ``joint_prior`` comparator is this function.
    """
    theta0 = jnp.zeros((nullspace.num_params,), model.q_start.dtype) if theta is None else theta
    ik = task_ik_pass(kin, model, problem, theta0, nullspace, params, config, store_trajectory=True, executed=True)
    hand = hand_scores(kin, problem, ik.q, config)
    # the hybrid cost of theta = 0, from the same IK pass (its last state is g_q*(0))
    hybrid_at_zero = _rollout_from_joint_goal(kin, model, problem, theta0, ik.q_final, ik.final_error, ik.min_sigma,
                                              nullspace, params, config)
    viol, num_beyond = _limit_scores(ik.q, model.lower, model.upper)
    return BaselineResult(
        q=ik.q,
        ee=hand.ee,
        goal_error=hand.goal_error,
        reached=hand.reached,
        cartesian_rms=hand.cartesian_rms,
        min_sigma=ik.min_sigma,
        cost=hybrid_at_zero.cost,
        limit_violation=viol,
        num_beyond_limits=num_beyond,
        ee_quat=hand.ee_quat,
        angle_error=hand.angle_error,
        path_angle_rms=hand.path_angle_rms,
    )
