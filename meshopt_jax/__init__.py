"""meshopt_jax: 2D triangular meshes for seismic finite-element modelling, by optimisation.

float64 is not switched on here; call ``jax.config.update("jax_enable_x64", True)`` first.

The names below load on first use (PEP 562): ``import meshopt_jax`` alone imports no
JAX, so the command line answers ``--help`` and argument errors at once. Every name in
``__all__`` behaves as an eager import would (``from meshopt_jax import *`` included).
To add a public name, list it under its module here and in ``__all__``.
"""

import importlib

# module -> the public names it gives the package ("examples" is the module itself)
_EXPORTS = {
    "_examples": ("examples",),
    "_locate": ("locate_points",),
    "_polygons": ("Polygons", "curve_polygons"),
    "_walk": ("find_crossings",),
    "_curves": ("Curve",),
    "_contours": ("curves_from_velocity", "jump_levels"),
    "_energies": ("shape_energy", "size_energy", "size_shape_energy"),
    "_errors": ("MeshoptError",),
    "_fit": ("fit_energy", "normalised_weight", "polygon_areas"),
    "_flips": ("flip_edges",),
    "_initial": ("initial_mesh", "size_adapted_mesh"),
    "_io": ("read_curves", "read_mesh", "read_sides", "write_curves", "write_mesh"),
    "_boundary": ("boundary_groups", "element_velocity"),
    "_specfem": ("quad_quality", "triangles_to_quads", "write_specfem2d"),
    "_mesh": ("Mesh",),
    "_caches": ("clear_caches",),
    "_options": (
        "CurveOptions", "DEFAULT_WEIGHTS", "EnergyOptions", "InitialMeshOptions", "Options", "PolishOptions",
        "SolveOptions", "Stage2Options",
    ),
    "_energy": ("energy_and_gradient",),
    "_joins": ("Join", "join_curves"),
    "_pipeline": ("mesh_model", "optimize"),
    "_records": ("RESULTS", "SolveRecord"),
    "_relax": ("RelaxTopology", "relax", "relax_topology"),
    "_result": ("LastSolve", "MeshResult"),
    "_plotting": ("plot_comparison", "plot_histograms", "plot_history", "plot_mesh", "plot_model"),
    "_quality": ("curve_distances", "quality_report"),
    "_operator": ("TimeStep", "stable_time_step"),
    "_sizing": (
        "SizeField", "VelocityModel", "check_triangle_count", "expected_triangles", "limit_gradation",
        "sample_scl", "size_field",
    ),
}
_SOURCE = {name: module for module, names in _EXPORTS.items() for name in names}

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
    "CurveOptions",
    "Join",
    "energy_and_gradient",
    "join_curves",
    "clear_caches",
    "Curve",
    "Mesh",
    "MeshResult",
    "LastSolve",
    "MeshoptError",
    "Polygons",
    "RelaxTopology",
    "boundary_groups",
    "element_velocity",
    "quad_quality",
    "triangles_to_quads",
    "write_specfem2d",
    "SizeField",
    "TimeStep",
    "VelocityModel",
    "check_triangle_count",
    "curve_distances",
    "curve_polygons",
    "curves_from_velocity",
    "examples",
    "expected_triangles",
    "find_crossings",
    "fit_energy",
    "flip_edges",
    "initial_mesh",
    "jump_levels",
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
    "read_sides",
    "read_mesh",
    "relax",
    "relax_topology",
    "sample_scl",
    "shape_energy",
    "size_adapted_mesh",
    "size_energy",
    "size_field",
    "size_shape_energy",
    "stable_time_step",
    "write_curves",
    "write_mesh",
]


def __getattr__(name):
    module = _SOURCE.get(name)
    if module is None:
        raise AttributeError(f"module 'meshopt_jax' has no attribute {name!r}")
    mod = importlib.import_module(f".{module}", __name__)
    value = mod if name == "examples" else getattr(mod, name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__():
    # the public names and the private submodules imported so far (no helper names)
    loaded = [n for n, v in globals().items() if n.startswith("_") and not n.startswith("__")
              and getattr(v, "__name__", None) == f"{__name__}.{n}"]
    return sorted(set(__all__) | set(loaded))
