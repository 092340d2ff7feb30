"""Movement primitives with no robot and no method in them.

``gmm`` (EM for Gaussian mixtures), ``gmr`` (Gaussian mixture regression), ``dmp`` (dynamic movement
primitives), ``pdmp`` (probabilistic DMP: a GMM over the forcing term), ``qdmp`` (unit-quaternion DMP),
``quaternion`` (the quaternion algebra they share).
"""
