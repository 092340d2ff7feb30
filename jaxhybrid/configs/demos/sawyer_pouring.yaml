# Real kinesthetic Sawyer pouring demonstrations (CAIRO Lab, MIT), shipped: the 15 participant demos.
# Time stamps from the file (samples arrive with jitter), linear time normalisation onto the mean
# duration, 200 samples; Cartesian demos = FK of the recorded joints through the URDF.
# Orientations: the recorded right_hand quaternions, stored in ROS order x, y, z, w (quat_order),
# kept as w, x, y, z and slerp-resampled; flags: the demonstrator's constraint buttons (upright = held
# within 15 degrees).
kind: files
name: sawyer_pouring
path: pkg://jaxhybrid.data.sawyer_pouring/sawyer_pouring.hdf5
format: hdf5
group: participants
keys: {time: t, joints: q, quats: ee_quat_xyzw}
quat_order: xyzw
flag_keys: {upright: "constraints[0]", over_target: "constraints[1]", planar_z: "constraints[2]"}
cartesian: fk
num_steps: 200
time_normalisation: auto
