# Your robot: robot.path=<MJCF or URDF> robot.ee=<site or body> [robot.joints=[...]] [robot.start=<keyframe>|demos|[values]]
name: custom
path: ???
ee: ???
start: demos
