# robosuite HDF5 layout (data/demo_N/states = [time, qpos, qvel]), through the generic HDF5 loader.
# Not shipped: demos.data_root=../shared/data/robosuite-panda-teleop demos.path=lift.hdf5
kind: files
name: robosuite
path: lift.hdf5
data_root: ../shared/data/robosuite-panda-teleop
format: hdf5
group: data
keys: {time: "states[0]", joints: "states[1:8]"}
cartesian: fk
num_steps: 200
time_normalisation: auto
