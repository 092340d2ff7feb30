# KUKA iiwa14 (MuJoCo Menagerie kinematic model; not shipped: set robot.data_root)
name: iiwa14
path: menagerie-iiwa14-kinematic/iiwa14_kinematic.xml
ee: link7
start: demos
data_root: ../shared/data
