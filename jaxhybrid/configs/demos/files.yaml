# Your demonstrations: demos.path=<file, folder or glob> (npz, CSV or HDF5; see jaxhybrid.demos.demonstrations.DemoSource)
kind: files
name: files
path: ???
num_steps: 200
cartesian: file
time_normalisation: auto
