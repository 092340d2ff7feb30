"""The trajectory-optimisation methods and what they are built from.

``hybrid`` (the paper's Algorithm 1: model, problem, rollout, cost), ``costs`` (eq. 8-14), ``search``
(reward-weighted policy search, eq. 15), ``gradient`` and ``cmaes`` (other optimisers of the same cost),
``variants`` (hybrid_residual), ``tracking`` and ``axis_cone`` (orientation terms), ``scores``
(orientation error measures) and ``registry`` (the method registry that ``HybridPolicy.adapt`` and
``jaxhybrid evaluate`` look names up in).
"""
