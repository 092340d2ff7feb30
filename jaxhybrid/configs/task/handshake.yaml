name: handshake
demo_goal: [0.25, -0.20, 0.15]   # the teacher's demos scatter around this goal
spread: 0.04                     # m
num_demos: 4                     # paper: 4
demo_seed: 0
goals:                           # the paper's two new goals (Waist frame, m)
  - [0.35, -0.2, 0.2]
  - [0.15, -0.15, 0.1]
tau: 7.0                         # s, paper
num_steps: 700
