"""A user's own robot and demonstrations, end to end: the Franka Panda with demos this script makes.

    python experiments/examples/panda_own_demos.py --data-root ../shared/data --out /tmp/panda_example

The shared Panda data hold one demonstration per task, too few for a probabilistic model, so a
simple demonstrator is scripted here: from the model's ``home`` keyframe, minimum-jerk reaches to
goals scattered around a nominal goal, followed by IK with a null-space pull towards a personal
"style" posture that varies a little per demo. The demos are saved in the plain HDF5 layout,
loaded back through ``load_demos`` like any user's files, and every method is scored on a new
goal against the demonstrator's own motion towards it (its ground truth).
"""

import argparse
import json
from pathlib import Path

import jax
import numpy as np

import jaxhybrid as jh
from jaxhybrid.kinematics.ik import straight_path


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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data-root", default="../shared/data")
    ap.add_argument("--out", default="panda_example")
    ap.add_argument("--updates", type=int, default=100)
    args = ap.parse_args()
    model = Path(args.data_root) / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml"
    robot = jh.load_robot(model, ee="attachment_site", q_start="home")
    rng = np.random.default_rng(0)
    home = np.asarray(robot.keyframe_q("home"))
    style = home + np.array([0.4, 0.2, -0.3, 0.2, 0.3, -0.2, 0.5])
    x_home = robot.reference_fk_and_jacobian(home)[0]
    nominal = x_home + np.array([0.15, -0.2, -0.1])
    demos = [demonstrate(robot, nominal + rng.uniform(-0.04, 0.04, 3), style + rng.normal(0, 0.05, 7))
             for _ in range(5)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recorded = jh.make_demonstrations([d[0] for d in demos], [d[1] for d in demos], [d[2] for d in demos])
    jh.save_hdf5(recorded, out / "panda_demos.h5", joint_names=robot.joint_names)
    loaded = jh.load_demos(jh.DemoSource(path=str(out / "panda_demos.h5"), cartesian="file"), robot)
    policy = jh.HybridPolicy.fit(loaded, robot, q_start="home",
                                 settings=jh.MethodSettings(num_updates=args.updates))
    goal = nominal + np.array([0.05, 0.05, 0.03])
    truth = demonstrate(robot, goal, style)[2]
    table = {}
    for method in ("hybrid", "theta0", "joint_prior", "joint_dmp0"):
        res = policy.adapt(goal, jax.random.key(0), method=method)
        table[method] = {"E_q_deg": float(np.degrees(np.sqrt(np.mean((res.q - truth) ** 2)))),
                         "goal_error_mm": float(res.goal_error * 1e3), "beyond_limits": int(res.num_beyond_limits)}
        print(method, table[method], flush=True)
    (out / "panda_example.json").write_text(json.dumps({"goal": goal.tolist(), "methods": table}, indent=2))


if __name__ == "__main__":
    main()
