"""Leave-one-demo-out on real demonstrations: the Sawyer pouring set shipped inside jaxhybrid.

    python examples/sawyer_leave_one_out.py --out sawyer_loo_example   # all 15 folds, 50 updates, 2 seeds: ~2 min
    python examples/sawyer_leave_one_out.py --updates 250 --seeds 5    # the paper's search budget
    python examples/sawyer_leave_one_out.py --folds 5                  # one demonstration of each person
    python examples/sawyer_leave_one_out.py --quick                    # a smoke run: 3 folds, theta0 only

People moved the arm of a Rethink Robotics Sawyer by hand through a pouring motion (15 demonstrations
by 5 people). Leave-one-out asks how well each method predicts a demonstration it never saw: fold k
fits the model on the other demonstrations, adapts to the held-out demonstration's end point and
compares the adapted joint motion with the held-out one (E_q, degrees of joint RMS). ``--folds`` keeps
fewer demonstrations (one of each person first) to make it shorter; with so few, each fold's model
is fitted on very little data and the errors grow. The command-line equivalent on all 15 is
``jaxhybrid evaluate`` (or ``jaxhybrid evaluate +experiment=sawyer_loo`` from the repository's checkout).
"""

import argparse
import dataclasses
from pathlib import Path

import jaxhybrid as jh
from jaxhybrid.app import evaluate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="sawyer_loo_example", help="output folder (metrics.json, folds.csv, figure)")
    ap.add_argument("--folds", type=int, default=15, help="demonstrations taken into the evaluation (2..15)")
    ap.add_argument("--updates", type=int, default=50, help="search updates per adaptation (the paper: 250)")
    ap.add_argument("--seeds", type=int, default=2, help="search seeds per fold")
    ap.add_argument("--quick", action="store_true", help="a smoke run: 3 folds, 50 samples, 3 updates, 1 seed, "
                                                         "theta0 only (no search)")
    args = ap.parse_args(argv)
    num_steps, folds, updates, seeds = (50, 3, 3, 1) if args.quick else (200, args.folds, args.updates, args.seeds)
    methods = ("theta0",) if args.quick else ("hybrid", "theta0", "joint_prior", "joint_dmp0")
    if not 2 <= folds <= 15:
        ap.error(f"--folds must lie in 2..15, got {folds}")

    robot = jh.datasets.sawyer_robot()
    names = [f"p{person}_d{k}" for k in range(3) for person in range(1, 6)]  # p1_d0, p2_d0, ..., p5_d0, p1_d1, ...
    # the set as a DemoSource, keeping the chosen demonstrations (their time rows normalised among themselves)
    source = dataclasses.replace(jh.datasets.sawyer_pouring_source(num_steps=num_steps), include=tuple(names[:folds]))
    demos = jh.load_demos(source, robot)
    print(f"{demos.num_demos} folds: {', '.join(demos.names)} ({num_steps} samples each)", flush=True)
    policy = jh.HybridPolicy.fit(demos, robot, settings=jh.MethodSettings(num_updates=updates))
    result = jh.leave_one_out(policy, demos, methods=methods, num_seeds=seeds,
                              progress=lambda line: print(line, flush=True))
    out = Path(args.out)
    evaluate.write_results(result, out, figure=not args.quick, title="Sawyer pouring: leave-one-demo-out")
    print(evaluate.format_table(result))
    print(f"written {out / 'metrics.json'} and {out / 'folds.csv'}")
    return result


if __name__ == "__main__":
    main()
