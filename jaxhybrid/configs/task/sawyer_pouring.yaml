# Pouring with the Sawyer: tau from the data (mean duration), goals from the demos' end points by default
name: sawyer_pouring
goals: [[0.70, -0.37, -0.05]]   # above the target cup (base frame, m)
tau: null
num_steps: 200
