# IIT's COMAN, waist (3) + right arm (7) = 10 DoF, goals in the Waist frame (jaxhybrid.robot.coman)
name: coman
