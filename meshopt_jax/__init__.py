"""meshopt_jax: 2D triangular meshes for seismic finite-element modelling, by optimisation.

float64 is not switched on here; call ``jax.config.update("jax_enable_x64", True)`` first.
"""

from . import _examples as examples
from ._locate import locate_points
from ._polygons import Polygons, curve_polygons
from ._walk import find_crossings
from ._curves import Curve
from ._energies import shape_energy, size_energy, size_shape_energy
from ._errors import MeshoptError
from ._fit import fit_energy, normalised_weight, polygon_areas
from ._flips import flip_edges
from ._initial import initial_mesh, size_adapted_mesh
from ._io import read_curves, read_mesh, write_curves, write_mesh
from ._mesh import Mesh
from ._caches import clear_caches
from ._options import (
    DEFAULT_WEIGHTS,
    EnergyOptions,
    InitialMeshOptions,
    Options,
    PolishOptions,
    SolveOptions,
    Stage2Options,
)
from ._pipeline import mesh_model, optimize
from ._records import RESULTS, SolveRecord
from ._result import MeshResult
from ._plotting import plot_comparison, plot_histograms, plot_history, plot_mesh, plot_model
from ._quality import curve_distances, quality_report
from ._sizing import (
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
    "RESULTS",
    "EnergyOptions",
    "InitialMeshOptions",
    "Options",
    "PolishOptions",
    "SolveOptions",
    "SolveRecord",
    "Stage2Options",
    "clear_caches",
    "Curve",
    "Mesh",
    "MeshResult",
    "MeshoptError",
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
    "read_curves",
    "read_mesh",
    "sample_scl",
    "shape_energy",
    "size_adapted_mesh",
    "size_energy",
    "size_field",
    "size_shape_energy",
    "write_curves",
    "write_mesh",
]
