#!/usr/bin/env bash
# A hyper-parameter sweep and its table, from the command line only, on the Sawyer pouring set shipped
# with jaxhybrid. `jaxhybrid sweep` runs every combination of the listed temperatures c and seeds as one
# batched, compiled call; `jaxhybrid collect` turns the folder into summary.csv, summary.md and a figure.
#
#   bash examples/sweep_and_collect.sh [OUT]            # 3 temperatures x 3 seeds, 50 updates
#   bash examples/sweep_and_collect.sh --quick [OUT]    # a smoke run: 2 x 2, 3 updates, 50 samples
#
# OUT defaults to ./sweep_example. On a cluster, a multirun over structural settings (-m task=...,
# hydra/launcher=submitit_slurm) runs one such sweep per job; `jaxhybrid collect` reads that folder too.
set -euo pipefail
quick=0
if [ "${1:-}" = "--quick" ]; then quick=1; shift; fi
out="${1:-sweep_example}"
if [ "$quick" = 1 ]; then
    budget=(demos.num_steps=50 optimizer.num_updates=3 optimizer.num_rollouts=8 "sweep.c=[1,10]" "sweep.seeds=[0,1]")
else
    budget=(optimizer.num_updates=50 "sweep.c=[1,3,10]" "sweep.seeds=[0,1,2]")
fi
jaxhybrid sweep robot=sawyer demos=sawyer_pouring task=sawyer_pouring "${budget[@]}" \
    hydra.run.dir="$out"
jaxhybrid collect "$out" --against sweep.c --metric joint_rms_deg
echo "the table: $out/summary.md"
