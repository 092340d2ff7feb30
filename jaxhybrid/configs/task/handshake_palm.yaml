# The hand-shake with a palm orientation goal (full pose, issue 13): at both paper goals the palm
# (the +x axis of COMAN's right_hand frame: the side the thumb closes on, normal of the palm box)
# faces the robot's left (+y of the Waist frame) and the fingers (-z of the hand) point forward (+x):
# hand axes x, y, z -> world +y, -z, -x, i.e. the quaternion (w, x, y, z) = (0.5, -0.5, -0.5, 0.5).
# The teacher's own final hand orientations are 20-29 degrees from it.
name: handshake
demo_goal: [0.25, -0.20, 0.15]
spread: 0.04
num_demos: 4
demo_seed: 0
goals:
  - [0.35, -0.2, 0.2]
  - [0.15, -0.15, 0.1]
tau: 7.0
num_steps: 700
orientation: true
orientation_weight: 0.5
goal_quats: [[0.5, -0.5, -0.5, 0.5]]
goal_quat_order: wxyz
goal_angle_tolerance_deg: 0.5
