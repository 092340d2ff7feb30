"""Robots and their kinematics: everything that maps joint angles to the hand and back.

``robot`` (MuJoCo MJCF/URDF models, :class:`~jaxhybrid.kinematics.robot.Robot`), three backends of the
same forward kinematics and Jacobian (``chain``: pure-JAX chain walk, the fast path; ``mjx``: MuJoCo XLA,
the general one; ``pallas``: a fused GPU kernel of the whole IK pass), ``pose`` (position + orientation),
``ik`` / ``pose_ik`` (the paper's null-space IK integration, eq. 6), ``nullspace`` (the N(θ)
parameterisations). Nothing here knows of demonstrations or methods.
"""
