"""Robot descriptions built through the MuJoCo compiler (host side, the "eager shell").

A :class:`Robot` names an end-effector point (a site or a body origin) and the hinge/slide joints
that move it; every other joint is held at a fixed value. It hands out two interchangeable
kinematics backends, :meth:`Robot.chain` (fast, pure JAX) and :meth:`Robot.mjx` (``mujoco.mjx``),
and a MuJoCo C reference (:meth:`Robot.reference_fk_and_jacobian`) for tests.

Frames: positions are in the model's world frame. COMAN, the paper's robot, lives in
:mod:`jaxhybrid.paper.coman`.

Joint limits: limited joints keep their ``range``; unlimited ones get ``-inf``/``+inf``.

Checks at load time (the chain kinematics would silently ignore these): an inverted ``range`` of a
chain joint and an active equality constraint or a constrained fixed tendon acting on a chain joint
are refused (:class:`~jaxhybrid.errors.ModelError` naming the element); an MJCF without
``<compiler angle=...>`` whose every limited hinge range lies within +-0.1 rad gets a
:class:`~jaxhybrid.errors.ModelWarning` (MuJoCo's default unit for MJCF angles is degrees, so
ranges written in radians become tiny).
"""

from __future__ import annotations

import dataclasses
import threading
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np

from jaxhybrid._validate import as_finite_array, integer
from jaxhybrid.errors import InvalidInputError, ModelError, ModelWarning, UnknownNameError

_SUPPORTED = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}
_TYPE_NAMES = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}

@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """Host-side description of a kinematic chain inside a compiled MuJoCo model.

    Attributes:
        name: model name.
        joint_names: (D,) names of the chain joints, root to tip (the order of q).
        ee_name: end-effector site or body name.
        lower, upper: (D,) joint limits (``-inf``/``+inf`` for unlimited joints).
        q_start: (D,) a default start posture.
        model: the compiled ``mujoco.MjModel``.
        ee_kind: ``"site"`` or ``"body"`` (a body's end-effector point is its origin).
        ee_id: MuJoCo id of the site or body.
        joint_ids, qpos_adr, dof_adr: (D,) MuJoCo ids / qpos and dof addresses of the chain joints.
        joint_types: (D,) ``"hinge"`` or ``"slide"``.
        qpos_held: (nq,) full qpos with the held joints at their values (chain entries are ignored).
        keyframe_names: names of the model's keyframes (``<keyframe><key name=.../>``), in model
            order; an unnamed key is listed as ``""``.
    """

    name: str
    joint_names: tuple[str, ...]
    ee_name: str
    lower: np.ndarray
    upper: np.ndarray
    q_start: np.ndarray
    model: mujoco.MjModel
    ee_kind: str
    ee_id: int
    joint_ids: tuple[int, ...]
    qpos_adr: tuple[int, ...]
    dof_adr: tuple[int, ...]
    joint_types: tuple[str, ...]
    qpos_held: np.ndarray
    keyframe_names: tuple[str, ...] = ()

    @property
    def num_dofs(self) -> int:
        """Number D of chain joints."""
        return len(self.joint_names)

    def chain(self):
        """The fast pure-JAX backend, :class:`jaxhybrid.kinematics.chain.ChainKinematics`."""
        from jaxhybrid.kinematics.chain import chain_from_robot

        return chain_from_robot(self)

    def mjx(self, jacobian: str = "geometric"):
        """The ``mujoco.mjx`` backend, :class:`jaxhybrid.kinematics.mjx.MjxKinematics`."""
        from jaxhybrid.kinematics.mjx import mjx_from_robot

        return mjx_from_robot(self, jacobian=jacobian)

    def full_qpos(self, q) -> np.ndarray:
        """(nq,) MuJoCo qpos with the chain joints at ``q`` (D,) and the others held."""
        q = self.check_q(q)
        qpos = self.qpos_held.copy()
        qpos[list(self.qpos_adr)] = q
        return qpos

    def keyframe_q(self, name: str) -> np.ndarray:
        """(D,) the chain posture stored in keyframe ``name`` (its ``qpos`` at the chain joints).

        Raises:
            UnknownNameError: no keyframe of that name (the message lists the keyframe names).
        """
        return _keyframe_q(self.model, name, self.qpos_adr, self.keyframe_names)

    def check_q(self, q, field: str = "q") -> np.ndarray:
        """Validate a joint vector eagerly: finite, shape (D,)."""
        return as_finite_array(field, q, shape=(self.num_dofs,))

    def check_posture(self, q, field: str = "q_start") -> np.ndarray:
        """Validate a posture eagerly: finite, shape (D,) and within the joint limits (names the joints)."""
        q = self.check_q(q, field)
        _check_within_limits(field, q, self.lower, self.upper, self.joint_names)
        return q

    def reference_fk_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (3,) and position Jacobian (3, D) from MuJoCo C, float64.

        Uses ``mj_kinematics``, ``mj_comPos`` and ``mj_jacSite``/``mj_jacBody``.
        """
        m = self.model
        d = _scratch_data(m)  # one MjData per model and thread: allocating one per call was most of the cost
        d.qpos[:] = self.full_qpos(q)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp = np.zeros((3, m.nv))
        if self.ee_kind == "site":
            mujoco.mj_jacSite(m, d, jacp, None, self.ee_id)
            pos = d.site_xpos[self.ee_id].copy()
        else:
            mujoco.mj_jacBody(m, d, jacp, None, self.ee_id)
            pos = d.xpos[self.ee_id].copy()
        return pos, jacp[:, list(self.dof_adr)]

    def random_q(self, rng: np.random.Generator, num: int, margin: float = 0.0) -> np.ndarray:
        """(num, D) uniform samples within the limits (unlimited joints: within +-pi)."""
        lo = np.where(np.isfinite(self.lower), self.lower, -np.pi) + margin
        hi = np.where(np.isfinite(self.upper), self.upper, np.pi) - margin
        return rng.uniform(lo, hi, size=(num, self.num_dofs))


_SCRATCH = threading.local()


def _scratch_data(m: mujoco.MjModel) -> mujoco.MjData:
    """A reusable ``MjData`` of ``m`` for this thread (kinematics read only qpos, so reuse is exact)."""
    cache = getattr(_SCRATCH, "data", None)
    if cache is None:
        cache = _SCRATCH.data = {}
    entry = cache.get(id(m))
    if entry is None or entry[0] is not m:
        if len(cache) > 16:
            cache.clear()
        entry = cache[id(m)] = (m, mujoco.MjData(m))
    return entry[1]


def _compile(source: str | Path) -> mujoco.MjModel:
    if not isinstance(source, (str, Path)):
        raise InvalidInputError("source", f"must be a model file path or an XML string, got {source!r} "
                                          f"({type(source).__name__})")
    is_xml = isinstance(source, str) and source.lstrip().startswith("<")
    where = "XML string" if is_xml else repr(str(source))
    try:
        if is_xml:
            return mujoco.MjModel.from_xml_string(source)
        path = Path(source).expanduser()
        if path.is_dir():
            raise ModelError(f"model file {str(path)!r} is a directory; name the MJCF or URDF file inside it")
        if not path.is_file():
            raise ModelError(f"model file {str(path)!r} does not exist")
        return mujoco.MjModel.from_xml_path(str(path))
    except ModelError:
        raise
    except Exception as exc:  # mujoco raises ValueError / FatalError with the compiler's message
        model = _compile_without_missing_assets(source, is_xml, where, exc)
        if model is not None:
            return model
        raise ModelError(f"MuJoCo could not compile the {where}: {exc}") from None


_GEOM_STAND_IN = 0.005  # m, radius of the sphere that stands in for a geom whose mesh file is missing


def _asset_path(spec, file: str, folder: str) -> Path:
    """Where MuJoCo looks for an asset ``file`` of ``spec`` (the model's folder, then ``meshdir``/``texturedir``)."""
    name = Path(file).name if spec.strippath else file
    if Path(name).is_absolute():
        return Path(name)
    base = Path(folder) if Path(folder).is_absolute() else Path(spec.modelfiledir or ".") / folder
    return base / name


def _compile_without_missing_assets(source, is_xml: bool, where: str, error: Exception) -> mujoco.MjModel | None:
    """A kinematics-only compile of a model whose mesh, texture, height-field or skin files are missing.

    The geoms of a missing mesh or height field become small spheres of the same body (no contact, a tiny
    mass), the missing textures and skins are left out; bodies, joints, sites and their frames are
    unchanged. Warns naming the missing files. ``None`` when no asset file is missing (another error).
    """
    try:
        spec = mujoco.MjSpec.from_string(source) if is_xml else mujoco.MjSpec.from_file(str(Path(source).expanduser()))
    except Exception:  # the XML itself is broken: the first error says it
        return None
    known = set(dict(spec.assets)) if hasattr(spec, "assets") else set()

    def missing(file: str, folder: str) -> bool:
        return bool(file) and file not in known and not _asset_path(spec, file, folder).is_file()

    gone: list[str] = []
    lost_meshes = {m.name: m for m in spec.meshes if missing(m.file, spec.meshdir)}
    lost_fields = {h.name: h for h in spec.hfields if missing(h.file, spec.meshdir)}
    lost_textures = {t.name: t for t in spec.textures
                     if missing(t.file, spec.texturedir) or any(missing(f, spec.texturedir) for f in t.cubefiles)}
    lost_skins = [k for k in spec.skins if missing(k.file, spec.meshdir)]
    if not (lost_meshes or lost_fields or lost_textures or lost_skins):
        return None
    for g in spec.geoms:
        if g.meshname in lost_meshes or g.hfieldname in lost_fields:
            g.type, g.size, g.meshname, g.hfieldname = mujoco.mjtGeom.mjGEOM_SPHERE, [_GEOM_STAND_IN, 0, 0], "", ""
            g.contype = g.conaffinity = 0
    for mat in spec.materials:
        mat.textures = ["" if t in lost_textures else t for t in mat.textures]
    for kind, lost, folder in (("mesh", lost_meshes, spec.meshdir), ("height field", lost_fields, spec.meshdir),
                               ("texture", lost_textures, spec.texturedir)):
        for name, asset in lost.items():
            files = [asset.file] if asset.file else [f for f in asset.cubefiles if f]
            gone.extend(f"{kind} {str(_asset_path(spec, f, folder))!r}" for f in files if missing(f, folder))
            spec.delete(asset)
    for skin in lost_skins:
        gone.append(f"skin {str(_asset_path(spec, skin.file, spec.meshdir))!r}")
        spec.delete(skin)
    try:
        model = spec.compile()
    except Exception as exc:
        raise ModelError(f"MuJoCo could not compile the {where} even without its {len(gone)} missing asset file(s) "
                         f"({error}): {exc}") from None
    shown = ", ".join(gone[:5]) + (f" and {len(gone) - 5} more" if len(gone) > 5 else "")
    warnings.warn(f"{where}: {len(gone)} asset file(s) not found ({shown}); loaded for kinematics only: bodies, joints "
                  f"and sites are as in the file, the geoms of a missing mesh are {_GEOM_STAND_IN * 1000:g} mm spheres "
                  "without contact (no collision or visual shape, their inertia differs)", ModelWarning, stacklevel=4)
    return model


def _names(m: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(m, obj, i) or "" for i in range(count)]


def _keyframe_q(m: mujoco.MjModel, name: str, qpos_adr, keyframe_names, where=None) -> np.ndarray:
    if not isinstance(name, str) or name not in keyframe_names or not name:
        valid = [k for k in keyframe_names if k] or ["(no named keyframes)"]
        raise UnknownNameError("keyframe", name, valid, where)
    key = keyframe_names.index(name)
    return np.array(m.key_qpos[key][list(qpos_adr)], dtype=float)


def _source_name(source) -> str:
    """How messages name the model: its file path, or "XML string"."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return "XML string"
    return repr(str(source))


def _resolve_ee(m: mujoco.MjModel, ee: str, where: str = "the model") -> tuple[str, int, int]:
    sites = _names(m, mujoco.mjtObj.mjOBJ_SITE, m.nsite)
    bodies = _names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)
    kind = None
    if ee.startswith(("site:", "body:")):  # an explicit kind: "site:tool" / "body:hand"
        kind, ee = ee.split(":", 1)
        if kind == "site" and ee not in sites or kind == "body" and not (ee in bodies and bodies.index(ee) > 0):
            valid = [s for s in sites if s] if kind == "site" else [b for b in bodies[1:] if b]
            raise UnknownNameError(f"end-effector {kind}", ee, valid or [f"(no {kind}s)"], where)
    elif ee in sites and ee in bodies and bodies.index(ee) > 0:
        from jaxhybrid.errors import InvalidInputError

        raise InvalidInputError("ee", f"{ee!r} is both a site and a body of {where}; say which: ee='site:{ee}' or "
                                      f"ee='body:{ee}'")
    if ee in sites and kind != "body":
        sid = sites.index(ee)
        return "site", sid, int(m.site_bodyid[sid])
    if ee in bodies and bodies.index(ee) > 0:
        bid = bodies.index(ee)
        return "body", bid, bid
    valid = [f"site:{s}" for s in sites if s] + [f"body:{b}" for b in bodies[1:] if b]
    raise UnknownNameError("end-effector (site or body)", ee, valid or ["(no sites or bodies)"], where)


def _fused_urdf_link(source, name: str) -> str | None:
    """Why a ``<link>`` of a URDF is no body of the compiled model (MuJoCo fuses a link hanging on a fixed
    joint into its parent), and how to keep it; ``None`` when ``source`` is no URDF with that link."""
    try:
        if isinstance(source, str) and source.lstrip().startswith("<"):
            root = ET.fromstring(source)
        else:
            root = ET.parse(str(Path(source).expanduser())).getroot()
    except (ET.ParseError, OSError, ValueError):
        return None
    if root.tag != "robot" or name not in {link.get("name") for link in root.iter("link")}:
        return None
    joint, kind, parent = None, None, None
    for j in root.iter("joint"):
        child, up = j.find("child"), j.find("parent")
        if child is not None and child.get("link") == name:
            joint, kind, parent = j.get("name"), j.get("type"), None if up is None else up.get("link")
    how = (f"through the fixed joint {joint!r} into its parent link {parent!r}" if kind == "fixed" and parent
           else "into its parent (a link without a moving joint)")
    return (f"{name!r} is a <link> of the URDF that MuJoCo merged {how} when it compiled the model (fusestatic). To "
            "keep the frame, add <mujoco><compiler fusestatic=\"false\"/></mujoco> inside <robot>; or use the parent "
            "link as ee (its origin, not the fixed joint's offset)")


def _path_joints(m: mujoco.MjModel, body: int) -> list[int]:
    """Joint ids on the path root -> body, in kinematic order."""
    bodies = []
    while body > 0:
        bodies.append(body)
        body = int(m.body_parentid[body])
    out = []
    for b in reversed(bodies):
        adr, num = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        out.extend(range(adr, adr + num))
    return out


def load_robot(
    source: str | Path,
    ee: str,
    joints: Sequence[str] | None = None,
    held: Mapping[str, float] | None = None,
    q_start=None,
    name: str | None = None,
) -> Robot:
    """Build a :class:`Robot` from an MJCF/URDF file or an MJCF string.

    Args:
        source: path of an MJCF or URDF file, or an XML string (starting with ``<``).
        ee: end-effector site name, or body name (the body origin is used).
        joints: chain joint names (any order; sorted root to tip). Default: all hinge/slide joints
            on the path from the root to the end-effector.
        held: values for joints outside the chain (default: the model's ``qpos0``).
        q_start: (D,) default start posture, or the name (str) of a keyframe of the model whose
            ``qpos`` at the chain joints is used (held joints keep ``held``/``qpos0``). Default: the
            middle of finite limits, else 0. It must lie within the joint limits.
        name: robot name (default: the model's name).

    Returns:
        The robot.

    Raises:
        ModelError: missing/uncompilable file, ball/free joint on the path, empty chain, or a
            chosen joint that does not move the end-effector.
        UnknownNameError: unknown end-effector, joint or keyframe name (the message names the
            model file and lists the valid names).
        InvalidInputError: bad ``held`` or ``q_start`` values (non-finite, wrong size, outside the
            joint limits).

    Examples:
        >>> robot = load_robot('<mujoco><worldbody><body><joint name="j" axis="0 0 1"/>'
        ...     '<geom size=".1"/><site name="tip" pos="1 0 0"/></body></worldbody></mujoco>', ee="tip")
        >>> robot.joint_names, robot.num_dofs
        (('j',), 1)
    """
    if not isinstance(ee, str) or not ee:
        raise InvalidInputError("ee", f"must be the name of a site or body (a string), got {ee!r}")
    m = _compile(source)
    where = _source_name(source)
    try:
        ee_kind, ee_id, ee_body = _resolve_ee(m, ee, where)
    except UnknownNameError as exc:
        fused = _fused_urdf_link(source, ee.split(":", 1)[1] if ee.startswith(("site:", "body:")) else ee)
        if fused:
            exc.args = (f"{exc.args[0]}. {fused}",)
        raise
    all_joints = _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    path = _path_joints(m, ee_body)
    for j in path:
        if int(m.jnt_type[j]) not in _SUPPORTED:
            raise ModelError(
                f"joint {all_joints[j]!r} on the path to {ee!r} is a {_TYPE_NAMES[int(m.jnt_type[j])]} joint;"
                " only hinge and slide joints are supported (fix it in the model or end the chain below it)")
    if joints is None:
        chain = path
    else:
        chain = []
        for jn in joints:
            if jn not in all_joints:
                raise UnknownNameError("joint", jn, [n for n in all_joints if n], where)
            j = all_joints.index(jn)
            if j not in path:
                on_path = [all_joints[k] for k in path]
                raise ModelError(f"joint {jn!r} does not move {ee!r}; joints on its path: {', '.join(on_path)}")
            chain.append(j)
        if len(set(chain)) != len(chain):
            raise InvalidInputError("joints", f"names repeated: {list(joints)}")
        chain = sorted(chain, key=path.index)
    if not chain:
        raise ModelError(f"the chain to {ee!r} has no hinge/slide joints; pass joints=... or choose another end-effector")
    _check_ranges(m, chain, all_joints, where)
    _check_couplings(m, chain, all_joints, where)
    _warn_if_degree_ranges(source, m, where)

    qpos_held = np.array(m.qpos0, dtype=float)
    for jn, val in (held or {}).items():
        if jn not in all_joints:
            raise UnknownNameError("joint", jn, [n for n in all_joints if n], where)
        j = all_joints.index(jn)
        if j in chain:
            raise InvalidInputError("held", f"joint {jn!r} is in the chain; hold only other joints")
        if int(m.jnt_type[j]) not in _SUPPORTED:
            raise InvalidInputError("held", f"joint {jn!r} is a {_TYPE_NAMES[int(m.jnt_type[j])]} joint; only scalar joints can be held")
        qpos_held[m.jnt_qposadr[j]] = float(as_finite_array(f"held[{jn!r}]", val, ndim=0))

    limited = np.asarray(m.jnt_limited[chain], dtype=bool)
    rng = np.asarray(m.jnt_range[chain], dtype=float)
    lower = np.where(limited, rng[:, 0], -np.inf)
    upper = np.where(limited, rng[:, 1], np.inf)
    keyframe_names = tuple(_names(m, mujoco.mjtObj.mjOBJ_KEY, m.nkey))
    qpos_adr = tuple(int(m.jnt_qposadr[j]) for j in chain)
    chain_names = [all_joints[j] for j in chain]
    if q_start is None:
        q_start = np.where(np.isfinite(lower) & np.isfinite(upper), 0.5 * (np.nan_to_num(lower) + np.nan_to_num(upper)), 0.0)
        field = "q_start"
    elif isinstance(q_start, str):
        field = f"q_start (keyframe {q_start!r})"
        q_start = _keyframe_q(m, q_start, qpos_adr, keyframe_names, where)
    else:
        field = "q_start"
    q_start = as_finite_array(field, q_start, shape=(len(chain),))
    _check_within_limits(field, q_start, lower, upper, chain_names)
    return Robot(
        name=name or m.names.split(b"\0")[0].decode() or "robot",
        joint_names=tuple(all_joints[j] for j in chain),
        ee_name=ee,
        lower=lower,
        upper=upper,
        q_start=q_start,
        model=m,
        ee_kind=ee_kind,
        ee_id=ee_id,
        joint_ids=tuple(int(j) for j in chain),
        qpos_adr=qpos_adr,
        dof_adr=tuple(int(m.jnt_dofadr[j]) for j in chain),
        joint_types=tuple(_SUPPORTED[int(m.jnt_type[j])] for j in chain),
        qpos_held=qpos_held,
        keyframe_names=keyframe_names,
    )


def _check_ranges(m: mujoco.MjModel, chain, all_joints, where: str) -> None:
    """Refuse a chain joint whose range is inverted (MuJoCo then loads it as unlimited)."""
    for j in chain:
        lo, hi = (float(v) for v in m.jnt_range[j])
        if lo > hi:
            raise ModelError(f"joint {all_joints[j]!r} in {where} has an inverted range [{lo:g}, {hi:g}] (lower > upper), "
                             "which MuJoCo loads as an unlimited joint; write range=\"lower upper\"")


def _tendon_joints(m: mujoco.MjModel, t: int) -> list[int]:
    adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
    return [int(m.wrap_objid[w]) for w in range(adr, adr + num) if int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT)]


def _check_couplings(m: mujoco.MjModel, chain, all_joints, where: str) -> None:
    """Refuse constraints that tie chain joints to each other or to a value (the chain ignores them).

    Active joint equalities, tendon equalities and limited fixed tendons that involve a chain joint.
    """
    chain_set = set(int(j) for j in chain)
    eq_names = _names(m, mujoco.mjtObj.mjOBJ_EQUALITY, m.neq)
    ten_names = _names(m, mujoco.mjtObj.mjOBJ_TENDON, m.ntendon)
    label = lambda kind, names, i: f"{kind} {names[i]!r}" if names[i] else f"{kind} #{i} (unnamed)"  # noqa: E731
    hint = "; the chain kinematics cannot follow it: remove it, or leave the coupled joints out of joints=..."
    for t in range(m.ntendon):
        joints = [j for j in _tendon_joints(m, t) if j in chain_set]
        if joints and bool(m.tendon_limited[t]):
            raise ModelError(f"{label('fixed tendon', ten_names, t)} in {where} limits chain joint(s) "
                             f"{', '.join(all_joints[j] for j in joints)}{hint}")
    for e in range(m.neq):
        if not bool(m.eq_active0[e]):
            continue
        kind = int(m.eq_type[e])
        ids = [int(m.eq_obj1id[e]), int(m.eq_obj2id[e])]
        if kind == int(mujoco.mjtEq.mjEQ_JOINT):
            joints = [j for j in ids if j in chain_set]
        elif kind == int(mujoco.mjtEq.mjEQ_TENDON):
            joints = [j for t in ids if t >= 0 for j in _tendon_joints(m, t) if j in chain_set]
        else:
            continue
        if joints:
            raise ModelError(f"{label('equality constraint', eq_names, e)} in {where} couples chain joint(s) "
                             f"{', '.join(dict.fromkeys(all_joints[j] for j in joints))}{hint}")


_SMALL_RANGE = 0.1  # rad; every hinge limit within +-0.1 rad suggests radians read as degrees


def _compiler_angle_set(source) -> bool | None:
    """Whether the MJCF sets ``<compiler angle=...>`` (following ``<include>``); None for URDF/unreadable."""
    try:
        if isinstance(source, str) and source.lstrip().startswith("<"):
            root, base = ET.fromstring(source), Path.cwd()
        else:
            root, base = ET.parse(str(source)).getroot(), Path(source).parent
    except (ET.ParseError, OSError):
        return None
    if root.tag != "mujoco":
        return None  # URDF angles are always radians
    pending, seen = [(root, base)], set()
    while pending:
        node, folder = pending.pop()
        if any("angle" in c.attrib for c in node.iter("compiler")):
            return True
        for inc in node.iter("include"):
            path = (folder / inc.attrib.get("file", "")).resolve()
            if path in seen or not path.is_file():
                continue
            seen.add(path)
            try:
                pending.append((ET.parse(str(path)).getroot(), path.parent))
            except (ET.ParseError, OSError):
                continue
    return False


def _warn_if_degree_ranges(source, m: mujoco.MjModel, where: str) -> None:
    hinges = [j for j in range(m.njnt) if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE) and bool(m.jnt_limited[j])]
    if not hinges:
        return
    ranges = np.abs(np.asarray(m.jnt_range[hinges], dtype=float))
    if np.max(ranges) >= _SMALL_RANGE or _compiler_angle_set(source) is not False:
        return
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, hinges[0]) or f"#{hinges[0]}"
    lo, hi = m.jnt_range[hinges[0]]
    warnings.warn(
        f"{where} has no <compiler angle=...>, so MuJoCo read its angles in degrees, and every hinge range is within "
        f"+-{_SMALL_RANGE:g} rad (e.g. joint {name!r}: [{lo:.4g}, {hi:.4g}] rad). If the ranges are meant in radians, "
        "add <compiler angle=\"radian\"/>", ModelWarning, stacklevel=3)


def _check_within_limits(field: str, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, names) -> None:
    """Raise naming ``field`` and the joints where ``q`` lies outside ``[lower, upper]``."""
    tol = 1e-9 * (1.0 + np.abs(q))
    bad = np.flatnonzero((q < lower - tol) | (q > upper + tol))
    if bad.size:
        detail = ", ".join(f"{names[i]}={q[i]:.4g} not in [{lower[i]:.4g}, {upper[i]:.4g}]" for i in bad)
        raise InvalidInputError(field, f"outside the joint limits: {detail}")


def planar_xml(num_links: int = 3, link_length: float | None = None) -> str:
    """MJCF of a planar arm: ``num_links`` z-axis hinges in the x-y plane, site ``ee`` at the tip."""
    length = 1.0 / num_links if link_length is None else link_length
    body = f'<site name="ee" pos="{length} 0 0" size="0.01"/>'
    for i in reversed(range(num_links)):
        pos = "0 0 0" if i == 0 else f"{length} 0 0"
        body = (f'<body name="link{i}" pos="{pos}"><joint name="joint{i}" axis="0 0 1" range="-2.6 2.6"/>'
                f'<geom type="capsule" fromto="0 0 0 {length} 0 0" size="0.02"/>{body}</body>')
    return (f'<mujoco model="planar_arm_{num_links}"><compiler angle="radian" autolimits="true"/>'
            f"<worldbody>{body}</worldbody></mujoco>")


def planar_arm(num_links: int = 3) -> Robot:
    """A planar arm of ``num_links`` revolute links (total length 1 m), site ``ee`` at the tip.

    ``q_start`` bends every joint by 0.4 rad (away from the stretched singularity).
    """
    num_links = integer("num_links", num_links, minimum=1)
    return load_robot(planar_xml(num_links), ee="ee", q_start=np.full(num_links, 0.4))
