"""meshopt_jax: 2D triangular meshes for seismic finite-element modelling, by optimisation."""
