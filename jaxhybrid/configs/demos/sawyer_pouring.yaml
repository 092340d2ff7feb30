# Real kinesthetic Sawyer pouring demonstrations (CAIRO Lab, MIT), shipped: the 15 participant demos.
# Time stamps from the file (samples arrive with jitter), linear time normalisation onto the mean
# duration, 200 samples; Cartesian demos = FK of the recorded joints through the URDF.
kind: files
name: sawyer_pouring
path: pkg://jaxhybrid.data.sawyer_pouring/sawyer_pouring.hdf5
format: hdf5
group: participants
keys: {time: t, joints: q}
cartesian: fk
num_steps: 200
time_normalisation: auto
