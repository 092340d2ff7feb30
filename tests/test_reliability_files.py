"""Damaged and foreign files, refused settings and robot files that MuJoCo changes or cannot fully load.

Every reader names the file and what is wrong with it (never a raw zipfile/h5py/NumPy exception, never
advice to load a pickle); every refused setting names the setting; demos built in memory are checked
like loaded ones; a URDF frame that MuJoCo fused away is named as such; a model whose mesh files are
missing still loads for kinematics, with the same kinematic chain (FK compared with MuJoCo C on the
model without the missing assets).
"""

import io
import json
import os
import xml.etree.ElementTree as ET
import zipfile

import jax
import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid.app import checkpoint
from jaxhybrid.app.checkpoint import CheckpointError
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.demos.loading import DemoSource, load_csv, load_demos, load_npz, save_npz
from jaxhybrid.errors import InvalidInputError, ModelError, ModelWarning, UnknownNameError
from jaxhybrid.kinematics.ik import make_ik_params
from jaxhybrid.kinematics.robot import load_robot, planar_xml
from jaxhybrid.methods.hybrid import HybridConfig
from jaxhybrid.methods.registry import MethodSettings
from jaxhybrid.primitives.gmm import EMConfig

# ---------------------------------------------------------------------------------------------- npz files


def _demos(m=2, n=10):
    t = np.linspace(0.0, 1.0, n)
    q = np.stack([np.linspace([0.1, 0.2, 0.3], [0.4, 0.5, 0.6], n) + 0.01 * i for i in range(m)])
    return make_demonstrations([t] * m, q[..., :3] * 0.5, q)


def _damaged(kind, tmp_path):
    """A file named ``*.npz`` damaged in one way; returns (path, words the message must hold)."""
    good = save_npz(_demos(), tmp_path / "good.npz").read_bytes()
    path = tmp_path / "demos.npz"
    if kind == "empty":
        path.write_bytes(b"")
        return path, "empty"
    if kind == "truncated":
        path.write_bytes(good[: len(good) // 2])
        return path, "truncated or corrupted"
    if kind == "random":
        path.write_bytes(np.random.default_rng(0).bytes(3000))
        return path, "not"
    if kind == "text":
        path.write_text("t,x,y\n0,1,2\n")
        return path, "text"
    if kind == "hdf5":
        import h5py

        with h5py.File(tmp_path / "x.h5", "w") as f:
            f["q"] = np.zeros(3)
        os.replace(tmp_path / "x.h5", path)
        return path, "HDF5"
    if kind == "npy":
        with open(path, "wb") as fh:
            np.save(fh, np.zeros(3))
        return path, "single array"
    if kind == "pickle":  # an object array: must be refused, never unpickled
        np.savez(path, time=np.zeros((2, 10)), cartesian=np.zeros((2, 10, 3)), __header__=np.zeros(3),
                 joints=np.array([{"a": 1}, None], dtype=object), __meta__=np.zeros(3))
        return path, "Python objects"
    if kind == "corrupt-member":  # a flipped byte inside the first stored array: CRC error on reading it
        buf = bytearray(good)
        with zipfile.ZipFile(io.BytesIO(good)) as z:
            info = z.infolist()[0]
        start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 130
        buf[start] ^= 0xFF
        path.write_bytes(bytes(buf))
        return path, "damaged"
    raise AssertionError(kind)


KINDS = ["empty", "truncated", "random", "text", "hdf5", "npy", "pickle", "corrupt-member"]
DEMO_KINDS = [k for k in KINDS if k != "npy"]  # the demo readers already named a single .npy array


def _check_message(exc, path, words):
    text = str(exc)
    assert str(path) in text and words in text, text
    assert "allow_pickle" not in text  # never the advice to load a pickle


@pytest.mark.parametrize("kind", DEMO_KINDS)
def test_load_npz_names_the_file_and_the_damage(kind, tmp_path):
    path, words = _damaged(kind, tmp_path)
    with pytest.raises(InvalidInputError) as exc:
        load_npz(path)
    _check_message(exc.value, path, words)


@pytest.mark.parametrize("kind", [k for k in DEMO_KINDS if k != "corrupt-member"])  # (fk: the member is never read)
def test_load_demos_npz_names_the_file_and_the_damage(kind, tmp_path):
    path, words = _damaged(kind, tmp_path)
    with pytest.raises(InvalidInputError) as exc:
        load_demos(DemoSource(path=str(path), cartesian="fk", dt=0.1), jh.planar_arm(3))
    _check_message(exc.value, path, words)


@pytest.mark.parametrize("kind", KINDS)
def test_policy_load_names_the_file_and_the_damage(kind, tmp_path):
    path, words = _damaged(kind, tmp_path)
    with pytest.raises(InvalidInputError) as exc:
        jh.HybridPolicy.load(path)
    _check_message(exc.value, path, words)


@pytest.mark.parametrize("kind", [k for k in KINDS if k != "corrupt-member"])  # that one was already "damaged"
def test_checkpoint_load_names_the_file_and_the_damage(kind, tmp_path):
    path, words = _damaged(kind, tmp_path)
    with pytest.raises(CheckpointError) as exc:
        checkpoint.load(path, None)
    _check_message(exc.value, path, words)


def test_checkpoint_with_a_garbled_record_is_refused(tmp_path):
    path = tmp_path / "checkpoint.npz"
    meta = {"format": checkpoint.FORMAT, "config_hash": "abc", "stages": ["search"], "config": {}}
    np.savez(path, **{checkpoint.META: np.asarray(json.dumps(meta))})
    with pytest.raises(CheckpointError, match="'stages' must be a mapping") as exc:
        checkpoint.load(path, "abc")
    assert str(path) in str(exc.value)


@pytest.mark.parametrize("header", [b"{not json", b"\xff\xfe", json.dumps({"format": "jaxhybrid-policy"}).encode()])
def test_policy_with_a_damaged_header_is_refused_naming_the_file(header, tmp_path):
    from jaxhybrid.app import policy as _policy

    path = tmp_path / "p.npz"
    text = json.loads(header) if header.startswith(b"{\"") else None
    if text is not None:  # the right format name, but the fields load reads are missing
        text = {"format": _policy.FORMAT, "version": _policy.FORMAT_VERSION}
        header = json.dumps(text).encode()
    np.savez(path, __header__=np.frombuffer(header, dtype=np.uint8))
    with pytest.raises(InvalidInputError) as exc:
        jh.HybridPolicy.load(path)
    assert str(path) in str(exc.value) and exc.value.field == "path"


def test_load_npz_content_errors_name_the_file(tmp_path):
    path = tmp_path / "d.npz"
    demos = _demos()
    np.savez(path, time=demos.time[0], cartesian=demos.cartesian, joints=demos.joints)  # time not (M, N)
    with pytest.raises(InvalidInputError) as exc:
        load_npz(path)
    assert str(path) in str(exc.value)


# ---------------------------------------------------------------------------------------------- CSV files


@pytest.mark.parametrize("content, words", [
    (b"", "empty"),
    (bytes(range(256)) * 4, "not a UTF-8 text"),
    ("t,x,\u00e9\n0,1,2\n".encode("latin-1"), "not a UTF-8 text"),
    (b"t,c0,c1,c2,q0,q1,q2\n0,1,2,3,4,5,6\n1,2,3\n", "line 3 has 3 value(s) but the header names 7 columns"),
    (b"t,c0,c1,c2,q0,q1,q2\n0,1,2,3,4,5,abc\n", "line 2, column 7: 'abc' is not a number"),
])
def test_csv_damage_is_named_in_words(content, words, tmp_path):
    path = tmp_path / "demo.csv"
    path.write_bytes(content)
    for call in (lambda: load_csv([path]), lambda: load_demos(DemoSource(path=str(path)))):
        with pytest.raises(InvalidInputError) as exc:
            call()
        assert str(path) in str(exc.value) and words in str(exc.value), str(exc.value)
        assert "usecols" not in str(exc.value) and "StopIteration" not in str(exc.value)


def test_csv_directory_and_byte_order_mark(tmp_path):
    with pytest.raises(InvalidInputError, match="is a directory"):
        load_csv([tmp_path])
    path = tmp_path / "bom.csv"  # a spreadsheet's UTF-8 export starts with a byte-order mark
    rows = "\n".join(f"{0.1 * i},{i},0,0,0.{i},0.2,0.3" for i in range(5))
    path.write_bytes("\ufefft,c0,c1,c2,q0,q1,q2\n".encode() + rows.encode())
    demos = load_csv([path])
    np.testing.assert_allclose(demos.time[0], 0.1 * np.arange(5))


# ---------------------------------------------------------------------------------------------- demos in memory


def test_make_demonstrations_names_nan_and_float32_overflow_by_demo_row_and_column():
    t = np.linspace(0.0, 1.0, 6)
    c, q = np.zeros((6, 3)), np.zeros((6, 2))
    bad_c = c.copy()
    bad_c[4, 2] = np.nan
    with pytest.raises(InvalidInputError, match=r"demo 1 \('b'\): cartesian has a NaN/inf value at row 4, column 2") \
            as exc:
        make_demonstrations([t, t], [c, bad_c], [q, q], names=["a", "b"])
    assert exc.value.field == "cartesian[1]"
    big_q = q.copy()
    big_q[3, 1] = 1e300  # finite in float64, inf once the fit casts to float32
    with pytest.raises(InvalidInputError, match=r"joints has a value beyond the float32 range .* at row 3, column 1") \
            as exc:
        make_demonstrations([t, t], [c, c], [big_q, q])
    assert exc.value.field == "joints[0]"
    with pytest.raises(InvalidInputError, match=r"time has a NaN/inf value at row 2"):
        make_demonstrations([t, np.where(np.arange(6) == 2, np.nan, t)], [c, c], [q, q])


def test_load_csv_and_load_npz_name_bad_values_by_file_demo_row_and_column(tmp_path):
    path = tmp_path / "demo_000.csv"
    path.write_text("t,c0,c1,c2,q0,q1,q2\n" + "\n".join(f"{0.1 * i},0,0,{'nan' if i == 3 else 0},0,0,0"
                                                        for i in range(5)))
    with pytest.raises(InvalidInputError, match=r"cartesian has a NaN/inf value at row 3, column 2") as exc:
        load_csv([path])
    assert str(path) in str(exc.value) and exc.value.field == "paths[0]"
    demos = _demos()
    joints = demos.joints.copy()
    joints[1, 5, 0] = 1e300
    npz = tmp_path / "d.npz"
    np.savez(npz, time=demos.time, cartesian=demos.cartesian, joints=joints)
    with pytest.raises(InvalidInputError, match=r"demo 1 .*beyond the float32 range .* at row 5, column 0") as exc:
        load_npz(npz)
    assert str(npz) in str(exc.value)


# ---------------------------------------------------------------------------------------------- settings


@pytest.mark.parametrize("field, value", [
    ("num_components", 0), ("num_components", 2.5), ("num_components", "3"), ("num_components", True),
    ("em", None), ("em", {"max_iter": 10}),
    ("ik_feedback", "yes"), ("cost_feedback", 1), ("exact_endpoint", None),
    ("goal_tolerance", "0.001"),
])
def test_hybrid_config_is_refused_when_built_naming_the_field(field, value):
    with pytest.raises(InvalidInputError) as exc:
        HybridConfig(**{field: value})
    assert exc.value.field.endswith(field)


def test_hybrid_config_still_traces():
    """A tolerance given as a traced value is kept, not converted with float() (which fails on a tracer)."""
    out = jax.jit(lambda tol: jax.numpy.asarray(HybridConfig(goal_tolerance=tol).goal_tolerance) * 2)(0.25)
    assert float(out) == 0.5


@pytest.mark.parametrize("settings, field", [
    (lambda: EMConfig(tol=True), "tol"),
    (lambda: MethodSettings(c=1e300), "method.c"),
    (lambda: MethodSettings(sigma_eps=1e300), "method.sigma_eps"),
    (lambda: make_ik_params(damping=1e300), "damping"),
    (lambda: make_ik_params(damping="0.05"), "damping"),
    (lambda: make_ik_params(singular_threshold=1e300), "singular_threshold"),
])
def test_numbers_that_would_overflow_or_are_strings_are_refused(settings, field):
    with pytest.raises(InvalidInputError) as exc:
        settings()
    assert exc.value.field == field


@pytest.mark.parametrize("field, value", [("group", 5), ("dt", "0.1"), ("data_root", 7)])
def test_demo_source_settings_of_the_wrong_type_are_named(field, value, tmp_path):
    path = save_npz(_demos(), tmp_path / "d.npz")
    settings = {"path": str(path), field: value}
    with pytest.raises(InvalidInputError) as exc:
        load_demos(DemoSource(**settings))
    assert exc.value.field == field


# ---------------------------------------------------------------------------------------------- robot files


def test_robot_source_and_ee_of_the_wrong_kind_are_named(tmp_path):
    with pytest.raises(ModelError, match="is a directory"):
        load_robot(tmp_path, ee="tip")
    with pytest.raises(InvalidInputError) as exc:
        load_robot(None, ee="tip")
    assert exc.value.field == "source"
    with pytest.raises(InvalidInputError) as exc:
        load_robot(planar_xml(2), ee=3)
    assert exc.value.field == "ee"


_INERTIAL = '<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'


def _urdf(extension=""):
    return (f'<robot name="r">{extension}<link name="base"/><link name="l1">{_INERTIAL}</link>'
            f'<link name="tool_link">{_INERTIAL}</link>'
            '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
            '<joint name="tool_mount" type="fixed"><parent link="l1"/><child link="tool_link"/>'
            '<origin xyz="0.5 0 0"/></joint></robot>')


def test_a_urdf_link_fused_away_is_named_with_how_to_keep_it(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(_urdf())
    for source in (path, _urdf()):
        with pytest.raises(UnknownNameError) as exc:
            load_robot(source, ee="tool_link")
        text = str(exc.value)
        assert "merged through the fixed joint 'tool_mount' into its parent link 'l1'" in text, text
        assert 'fusestatic="false"' in text
    # the advice works: with MuJoCo's URDF extension the frame is kept, 0.5 m beyond l1 along its x axis
    robot = load_robot(_urdf('<mujoco><compiler fusestatic="false"/></mujoco>'), ee="tool_link")
    x, _ = robot.reference_fk_and_jacobian(np.array([0.3]))
    np.testing.assert_allclose(x, [0.5 * np.cos(0.3), 0.5 * np.sin(0.3), 0.0], atol=1e-12)
    # a name that is no link of the URDF keeps the plain message
    with pytest.raises(UnknownNameError) as exc:
        load_robot(path, ee="nothing")
    assert "fusestatic" not in str(exc.value)


def _fk(robot, qs):
    return np.stack([robot.reference_fk_and_jacobian(q)[0] for q in qs])


_ARM = """<mujoco model="arm"><compiler angle="radian" meshdir="meshes" texturedir="textures"/>
<default><default class="visual"><geom type="mesh" contype="0" conaffinity="0"/></default></default>
<asset>{assets}</asset>
<worldbody><body name="l1" pos="0 0 0.1"><joint name="j1" axis="0 0 1" range="-2 2"/>{geom1}
<body name="l2" pos="0.4 0 0" quat="0.9238795 0 0.3826834 0"><joint name="j2" axis="0 1 0" range="-2 2"/>{geom2}
<body name="l3" pos="0.3 0 0"><joint name="j3" axis="0 1 0" range="-2 2"/>{geom3}<site name="tip" pos="0.2 0 0.05"/>
</body></body></body></worldbody></mujoco>"""


def test_a_model_with_missing_mesh_files_loads_for_kinematics_with_the_same_chain(tmp_path):
    assets = ('<mesh name="link1" file="link1.stl"/><mesh file="link2.obj"/><texture name="wood" type="2d" '
              'file="wood.png"/><material name="wood" texture="wood"/>')
    meshed = _ARM.format(assets=assets, geom1='<geom class="visual" mesh="link1" material="wood"/>',
                         geom2='<geom class="visual" mesh="link2"/>', geom3='<geom type="capsule" size="0.02 0.1"/>')
    plain = _ARM.format(assets="", geom1='<geom size="0.02"/>', geom2='<geom size="0.02"/>',
                        geom3='<geom type="capsule" size="0.02 0.1"/>')
    path = tmp_path / "arm.xml"
    path.write_text(meshed)
    with pytest.warns(ModelWarning, match=r"3 asset file\(s\) not found") as record:
        robot = load_robot(path, ee="tip")
    text = str(record[0].message)
    assert all(str(tmp_path / f) in text for f in ("meshes/link1.stl", "meshes/link2.obj", "textures/wood.png"))
    ref = load_robot(plain, ee="tip")  # the same chain, written without any asset
    assert robot.joint_names == ref.joint_names and robot.model.nbody == ref.model.nbody
    np.testing.assert_array_equal(robot.lower, ref.lower)
    qs = np.random.default_rng(1).uniform(-2, 2, size=(20, 3))
    np.testing.assert_allclose(_fk(robot, qs), _fk(ref, qs), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(robot.chain().fk(qs[0])), _fk(ref, qs[:1])[0], atol=1e-5)
    # an error besides the missing files is still reported
    path.write_text(_ARM.format(assets='<mesh name="link1" file="link1.stl"/>', geom1='<geom class="visual" mesh="l"/>',
                                geom2="", geom3=""))  # a geom naming a mesh that is not declared
    with pytest.raises(ModelError, match="MuJoCo could not compile"):
        load_robot(path, ee="tip")


@pytest.mark.parametrize("folder, xml, ee", [
    ("menagerie-panda-kinematic", "panda_nohand_kinematic.xml", "attachment_site"),
    ("menagerie-iiwa14-kinematic", "iiwa14_kinematic.xml", "attachment_site"),
])
def test_a_menagerie_model_without_its_meshes_keeps_its_kinematics(shared_data, folder, xml, ee, tmp_path):
    """The shared copies have their meshes stripped; put mesh geoms back (files absent, as in a user's
    copy of the XML without its assets folder) and compare FK with the shared file."""
    original = shared_data / folder / xml
    root = ET.parse(original).getroot()
    compiler = root.find("compiler")
    compiler.set("meshdir", "assets")
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    bodies = [b for b in root.iter("body") if b.get("name")]
    for b in bodies:
        ET.SubElement(asset, "mesh", name=f"{b.get('name')}_visual", file=f"{b.get('name')}.stl")
        ET.SubElement(b, "geom", type="mesh", mesh=f"{b.get('name')}_visual", contype="0", conaffinity="0")
    path = tmp_path / xml
    ET.ElementTree(root).write(path)
    with pytest.warns(ModelWarning, match=rf"{len(bodies)} asset file\(s\) not found"):
        robot = load_robot(path, ee=ee)
    ref = load_robot(original, ee=ee)
    assert robot.joint_names == ref.joint_names and robot.model.nbody == ref.model.nbody
    assert robot.model.nsite == ref.model.nsite
    np.testing.assert_array_equal(robot.lower, ref.lower)
    np.testing.assert_array_equal(robot.upper, ref.upper)
    qs = ref.random_q(np.random.default_rng(2), 50)
    np.testing.assert_allclose(_fk(robot, qs), _fk(ref, qs), rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------- exported programs


def test_exported_program_files_cannot_reach_other_code_through_a_dotted_name():
    """The unpickler of the exported-program files resolved any attribute of a jax module ('os.getcwd' inside
    jax._src.api): a file in the cache folder could run code. Now only the tree definition types load."""
    import pickle

    from jaxhybrid.app.export_cache import _TreeUnpickler
    from jaxhybrid.methods.hybrid import RolloutResult

    def text(s):
        b = s.encode()
        return b"\x8c" + bytes([len(b)]) + b

    for module, name in (("jax._src.api", "os.getcwd"), ("jaxhybrid.app.export_cache", "os.getcwd"),
                         ("jax.numpy", "save"), ("jaxhybrid.app.export_cache", "compile_exported")):
        payload = b"\x80\x04" + text(module) + text(name) + b"\x93" + b")" + b"R" + b"."  # module.name()
        with pytest.raises(pickle.UnpicklingError, match="refusing"):
            _TreeUnpickler(io.BytesIO(payload)).load()
    tree = jax.tree_util.tree_structure(RolloutResult(*range(len(RolloutResult._fields))))
    blob = _TreeUnpickler(io.BytesIO(pickle.dumps({"exported": b"x", "out_tree": tree}))).load()
    assert blob["out_tree"] == tree


@pytest.mark.parametrize("key,value", [("em_tol", -1.0), ("em_tol", "1e-3x"), ("em_max_iter", 0)])
def test_the_em_settings_are_refused_under_their_command_line_key(key, value):
    from jaxhybrid import cli
    from jaxhybrid.app.config import defaults

    cfg = defaults()
    cfg["cost"][key] = value
    with pytest.raises(InvalidInputError, match=f"cost.{key}"):
        cli.make_policy(cfg, None, None)
