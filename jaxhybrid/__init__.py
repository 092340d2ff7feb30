"""jaxhybrid: hybrid probabilistic trajectory optimisation with null-space exploration, in JAX."""
