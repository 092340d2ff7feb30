"""How much of fusion's Sawyer leave-one-out error is the branch choice: every candidate branch of every
fold executed and scored against the held-out demonstration (the oracle candidate) next to the chosen one.

    python experiments/branch_oracle.py        # ~1 min on a 2-core CPU; prints one line per fold

A diagnostic, not a method: the oracle uses the held-out joints, which no method may see.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

import jaxhybrid as jh
from jaxhybrid.app.evaluate import fit_folds
from jaxhybrid.demos import datasets
from jaxhybrid.methods import fusion, hybrid


def main() -> dict:
    warnings.simplefilter("ignore")  # EM convergence notes
    robot = datasets.sawyer_robot()
    demos = datasets.sawyer_pouring(robot=robot)
    pol = jh.HybridPolicy.fit(demos, robot)
    models, _ = fit_folds(pol, demos)  # each fold's model, fitted on its training demos only
    held_q, goals = np.asarray(demos.joints, float), np.asarray(demos.cartesian)[:, -1]
    cfg, kin = pol.config, pol.kin
    problems = jax.jit(jax.vmap(lambda mdl, g: hybrid.make_problem(mdl, g, cfg)))(
        models, jnp.asarray(goals, pol.model.q_start.dtype))

    def candidates(mdl, prob):  # fusion.fuse without the pick: every candidate's executed trajectory
        sigma_q = fusion.floored(mdl.q_cond_cov, absolute=fusion.Q_FLOOR_ABS)
        sigma_x = fusion.floored(mdl.x_cond_cov, absolute=fusion.X_FLOOR_ABS)
        goals_b, nll, valid = fusion.branch_goals(kin, mdl, prob)

        def one(g):
            mu_q = hybrid._towards(mdl.joint_affine, prob.q_start, g, cfg.exact_endpoint)
            return fusion.fusion_pass(kin, mu_q, sigma_q, prob.path, sigma_x, prob.q_start, mdl.lower, mdl.upper)

        return jax.vmap(one)(goals_b), nll, valid

    qs, nll, valid = (np.asarray(a) for a in jax.jit(jax.vmap(candidates))(models, problems))
    out = {}
    for f, name in enumerate(demos.names):
        e = np.where(valid[f], np.degrees(np.sqrt(np.mean((qs[f] - held_q[f][None]) ** 2, axis=(1, 2)))), np.nan)
        order = np.argsort(np.where(valid[f], nll[f], np.inf))
        chosen, oracle = int(order[0]), int(np.nanargmin(e))
        print(f"{name}: chosen candidate {chosen} E_q {e[chosen]:.1f} deg; oracle {oracle} {e[oracle]:.1f}; "
              f"the mean's {e[0]:.1f}; by score: " + ", ".join(f"{i}:{e[i]:.0f}" for i in order[:6]))
        out[name] = {"chosen": chosen, "chosen_E_q_deg": float(e[chosen]), "oracle_E_q_deg": float(e[oracle])}
    return out


if __name__ == "__main__":
    main()
