name: striking
demo_goal: [0.25, -0.20, 0.15]
spread: 0.04
num_demos: 4
demo_seed: 0
goals:
  - [0.35, -0.2, 0.2]
  - [0.15, -0.15, 0.1]
tau: 7.0
num_steps: 700
