"""Random reachable goals from a checkout: same as the installed ``jaxhybrid random-goals``.

Every comparator (theta0, joint_prior, joint_dmp0, hybrid, hybrid_residual) on ``num_goals``
random goals of the COMAN teacher, scored against the teacher's own motion; writes
``random_goals.json`` and ``fig_random_goals.png`` (see :mod:`jaxhybrid.paper.random_goals`).

    python experiments/random_goals.py num_goals=100 optimizer.num_updates=80
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from jaxhybrid.cli import main  # noqa: E402

if __name__ == "__main__":
    main(["random-goals", *sys.argv[1:]])
