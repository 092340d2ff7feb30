"""Demonstrations: the :class:`~jaxhybrid.demos.demonstrations.Demonstrations` type, its validation
and resampling (``demonstrations``), the npz / CSV / HDF5 readers (``readers``) and the shipped sets
(``datasets``).
"""
