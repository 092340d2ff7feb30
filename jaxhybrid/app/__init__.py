"""What a user runs: :class:`~jaxhybrid.app.policy.HybridPolicy` (fit, adapt, save, load),
leave-one-demo-out evaluation (``evaluate``), sweeps and their collection (``sweep``, ``collect``),
the command line's config schema (``config``), progress and compile logging (``progress``,
``export_cache``), checkpoints, rendering and multi-device sharding.
"""
