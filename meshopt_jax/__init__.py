"""meshopt_jax: 2D triangular meshes for seismic finite-element modelling, by optimisation.

float64 is not switched on here; call ``jax.config.update("jax_enable_x64", True)`` first.
"""

from . import examples
from .crossings import Polygons, curve_polygons, find_crossings, locate_points
from .curves import Curve
from .energies import shape_energy, size_energy, size_shape_energy
from .fit import fit_energy, normalised_weight, polygon_areas
from .flips import flip_edges
from .initial import initial_mesh, size_adapted_mesh
from .io import read_mesh, write_mesh
from .mesh import Mesh
from .optimize import DEFAULT_WEIGHTS, MeshResult, mesh_model, optimize
from .plotting import plot_comparison, plot_histograms, plot_history, plot_mesh, plot_model
from .quality import curve_distances, quality_report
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
    "DEFAULT_WEIGHTS",
    "Curve",
    "Mesh",
    "MeshResult",
    "Polygons",
    "SizeField",
    "VelocityModel",
    "check_triangle_count",
    "curve_distances",
    "curve_polygons",
    "examples",
    "expected_triangles",
    "find_crossings",
    "fit_energy",
    "flip_edges",
    "initial_mesh",
    "limit_gradation",
    "locate_points",
    "mesh_model",
    "normalised_weight",
    "optimize",
    "plot_comparison",
    "plot_histograms",
    "plot_history",
    "plot_mesh",
    "plot_model",
    "polygon_areas",
    "quality_report",
    "read_mesh",
    "sample_scl",
    "shape_energy",
    "size_energy",
    "size_field",
    "size_shape_energy",
    "write_mesh",
]
