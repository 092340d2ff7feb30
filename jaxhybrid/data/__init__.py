"""Data sets shipped inside jaxhybrid (read them through :mod:`jaxhybrid.demos.datasets`)."""
