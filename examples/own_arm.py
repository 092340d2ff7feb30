"""Your own arm and your own demonstrations, end to end, with nothing but jaxhybrid installed.

    python examples/own_arm.py --out own_arm_example            # about a minute on a laptop CPU
    python examples/own_arm.py --quick                          # a smoke run (a few seconds of search)
    python examples/own_arm.py --model /path/to/panda.xml --ee attachment_site   # a real model file

The arm is a 7-joint Panda-like arm written below as MJCF text (the Franka Panda's link offsets and
joint limits, capsules for links); any MJCF or URDF file with an end-effector site or body works the
same way (``--model``). No demonstrations ship with it, so a simple demonstrator is scripted: from
the ``home`` keyframe, minimum-jerk reaches to goals scattered around a nominal goal, tracked by
inverse kinematics whose null space is pulled towards a personal "style" posture that varies a
little per demonstration. The demonstrations are saved as HDF5, loaded back through ``load_demos``
like any user's files, and every method adapts to a new goal; each is scored against the
demonstrator's own motion towards that goal (its ground truth), in degrees of joint RMS.
"""

import argparse
import json
from pathlib import Path

import jax
import numpy as np

import jaxhybrid as jh
from jaxhybrid.kinematics.ik import straight_path

#: A Panda-like arm: the Franka Panda's kinematic chain (link offsets in m, limits in rad), capsule links.
ARM_XML = """
<mujoco model="panda_like">
  <compiler angle="radian"/>
  <default><geom type="capsule" size="0.04" rgba="0.85 0.85 0.9 1"/></default>
  <worldbody>
    <geom type="plane" size="1 1 0.01" rgba="0.3 0.3 0.35 1"/>
    <body name="link0">
      <geom fromto="0 0 0 0 0 0.2"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom fromto="0 0 -0.13 0 0 0"/>
        <body name="link2" quat="1 -1 0 0">
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom fromto="0 0 0 0 -0.316 0"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom fromto="0 0 0 0.0825 0 0"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom fromto="0 0 0 -0.0825 0.384 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom fromto="0 0 0 0 0 -0.1"/>
                <body name="link6" quat="1 1 0 0">
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom fromto="0 0 0 0.088 0 0"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom fromto="0 0 0 0 0 0.107" size="0.03"/>
                    <site name="attachment_site" pos="0 0 0.107"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe><key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853"/></keyframe>
</mujoco>
"""


def demonstrate(robot, goal, style, num_steps=200, duration=4.0, gain=2.0):
    """Closed-loop IK (MuJoCo C FK/Jacobian) along a minimum-jerk line, null space pulled to ``style``."""
    q = np.asarray(robot.keyframe_q("home"), float)
    x0 = robot.reference_fk_and_jacobian(q)[0]
    path = straight_path(x0, goal, num_steps)
    dt = duration / (num_steps - 1)
    qs = [q.copy()]
    for n in range(1, num_steps):
        x, jac = robot.reference_fk_and_jacobian(q)
        pinv = np.linalg.pinv(jac)
        v = gain * (style - q)
        q = q + pinv @ (path[n] - x) + (np.eye(len(q)) - pinv @ jac) @ v * dt
        qs.append(q.copy())
    qs = np.asarray(qs)
    xs = np.stack([robot.reference_fk_and_jacobian(qq)[0] for qq in qs])
    return np.linspace(0.0, duration, num_steps), xs, qs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="own_arm_example", help="output folder (demonstrations, policy, scores)")
    ap.add_argument("--model", default=None, help="an MJCF/URDF file of your own (default: the Panda-like arm above)")
    ap.add_argument("--ee", default="attachment_site", help="its end-effector site or body")
    ap.add_argument("--updates", type=int, default=100, help="search updates per adaptation (the paper: 250)")
    ap.add_argument("--quick", action="store_true", help="a smoke run: fewer demos, samples and updates")
    args = ap.parse_args(argv)
    num_demos, num_steps, updates = (4, 60, 5) if args.quick else (5, 200, args.updates)
    methods = ("hybrid", "theta0") if args.quick else ("hybrid", "theta0", "joint_prior", "joint_dmp0")

    robot = jh.load_robot(args.model or ARM_XML, ee=args.ee, q_start="home")
    rng = np.random.default_rng(0)
    home = np.asarray(robot.keyframe_q("home"))
    style = home + np.array([0.4, 0.2, -0.3, 0.2, 0.3, -0.2, 0.5])[: robot.num_dofs]
    x_home = robot.reference_fk_and_jacobian(home)[0]
    nominal = x_home + np.array([0.15, -0.2, -0.1])
    demos = [demonstrate(robot, nominal + rng.uniform(-0.04, 0.04, 3), style + rng.normal(0, 0.05, robot.num_dofs),
                         num_steps=num_steps) for _ in range(num_demos)]

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recorded = jh.make_demonstrations([d[0] for d in demos], [d[1] for d in demos], [d[2] for d in demos])
    jh.save_hdf5(recorded, out / "demos.h5", joint_names=robot.joint_names)  # as your recorder might write them
    loaded = jh.load_demos(jh.DemoSource(path=str(out / "demos.h5"), cartesian="file"), robot)
    policy = jh.HybridPolicy.fit(loaded, robot, q_start="home", settings=jh.MethodSettings(num_updates=updates))
    policy.save(out / "policy.npz", overwrite=True)

    goal = nominal + np.array([0.05, 0.05, 0.03])
    truth = demonstrate(robot, goal, style, num_steps=num_steps)[2]
    table = {}
    for method in methods:
        res = policy.adapt(goal, jax.random.key(0), method=method)
        table[method] = {"joint_rms_to_truth_deg": round(float(np.degrees(np.sqrt(np.mean((res.q - truth) ** 2)))), 3),
                         "goal_error_mm": round(float(res.goal_error * 1e3), 3),
                         "samples_beyond_limits": int(res.num_beyond_limits)}
        print(f"{method:12s} {table[method]}", flush=True)
    result = {"robot": robot.name, "goal": np.round(goal, 4).tolist(), "num_updates": updates, "methods": table}
    (out / "scores.json").write_text(json.dumps(result, indent=2))
    print(f"written {out / 'scores.json'}")
    return result


if __name__ == "__main__":
    main()
