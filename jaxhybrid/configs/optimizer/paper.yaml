# Reward-weighted policy search of eq. 15 with the paper's settings
num_runs: 5          # runs per goal
num_updates: 250
num_rollouts: 32     # H (not given in the paper; see SearchConfig)
c: 3.0
sigma_eps: 1.0e-4    # times I
weighting: paper     # exp(-c (J - min J)) == eq. 15
chunk: 50            # updates per compiled call (progress is printed between chunks)
