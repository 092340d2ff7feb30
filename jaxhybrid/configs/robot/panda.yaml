# Franka Panda (MuJoCo Menagerie kinematic model; not shipped: set robot.data_root to the folder holding it)
name: panda
path: menagerie-panda-kinematic/panda_nohand_kinematic.xml
ee: attachment_site
start: home          # the model's keyframe
data_root: ../shared/data
