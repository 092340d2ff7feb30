kind: rbf
num_basis: 5     # rbf only
gain: 1.0        # attractor only
