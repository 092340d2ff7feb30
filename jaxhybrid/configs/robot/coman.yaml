# IIT's COMAN, waist (3) + right arm (7) = 10 DoF, goals in the Waist frame (shipped model)
name: coman
start: robot          # the paper's start posture (jaxhybrid.paper.coman.COMAN_Q_START)
