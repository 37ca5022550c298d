"""meshopt_jax: 2D triangular meshes for seismic finite-element modelling, by optimisation.

float64 is not switched on here; call ``jax.config.update("jax_enable_x64", True)`` first.
"""

from . import examples
from .curves import Curve
from .energies import shape_energy, size_energy, size_shape_energy
from .mesh import Mesh
from .plotting import plot_model
from .sizing import (
    SizeField,
    VelocityModel,
    check_triangle_count,
    expected_triangles,
    limit_gradation,
    sample_scl,
    size_field,
)

__all__ = [
    "Curve",
    "Mesh",
    "SizeField",
    "VelocityModel",
    "check_triangle_count",
    "examples",
    "expected_triangles",
    "limit_gradation",
    "plot_model",
    "sample_scl",
    "shape_energy",
    "size_energy",
    "size_shape_energy",
    "size_field",
]
