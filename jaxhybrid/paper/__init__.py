"""The paper's application (Huang et al., ICRA 2018) on top of the core library.

``coman`` (the robot, its start posture and goals), ``teacher`` (scripted demonstrators),
``experiment`` (the staged experiment: prepare, optimise, evaluate, write) and ``plots`` (figures).
No core module imports this package.
"""
