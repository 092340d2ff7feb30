# Rethink Robotics Sawyer, 7-DoF right arm, end-effector body right_hand (shipped URDF, Apache-2.0)
name: sawyer
ee: right_hand
start: demos          # the demonstrations' mean first posture
