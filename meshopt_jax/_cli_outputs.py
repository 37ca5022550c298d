"""The files ``meshopt-jax run`` writes after the mesh is made (host): the mesh file (with
the per-element velocity and the boundary groups), the SPECFEM2D folder, the pictures.
Every path was checked before the run (``_cli_args.check_outputs``)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["write_solver_files", "write_pictures"]


def _absorbing_layer(args, problem, result):
    """The triangles of the ``--absorbing-width`` layer (outside the domain curve: the
    last layer), or None when there is none."""
    from ._regions import inside_domain

    if not getattr(args, "absorbing_width", None):
        return None
    outside = ~inside_domain(result.mesh, problem.domain)
    return outside if outside.any() else None


def _solver_data(args, problem, result) -> dict:
    """The velocity per triangle and the boundary groups (free surface and absorbing sides,
    or the curves file's ``"sides"`` names: of the domain curve's edges, or with
    ``--absorbing-width`` of the layer's outer edges) that every written file carries."""
    from ._boundary import boundary_groups, element_velocity

    domain = problem.domain
    name = domain.label(list(problem.curves).index(domain))
    return {
        "velocity": element_velocity(result.mesh, problem.model),
        "boundary": boundary_groups(result.mesh, domain, result.curve_edges[name], names=problem.sides,
                                    absorbing_layer=_absorbing_layer(args, problem, result)),
    }


def write_solver_files(args, problem, result) -> list[str]:
    """The mesh file (``-o``, ``--format``, ``--z-up``) and the ``--specfem`` folder; the paths written."""
    from ._boundary import free_surface_names
    from ._io import write_mesh
    from ._specfem import write_specfem2d

    data = _solver_data(args, problem, result)
    layer = _absorbing_layer(args, problem, result)
    names = {int(result.layer.max()): "absorbing_layer"} if layer is not None else None
    write_mesh(Path(args.output), result.mesh, layer=result.layer, curve_edges=result.curve_edges,
               file_format=args.format, z_up=bool(args.z_up), layer_names=names, **data)
    written = [str(args.output)]
    if args.specfem:
        free = free_surface_names(problem.domain, problem.sides)  # the upward sides, whatever their names
        write_specfem2d(Path(args.specfem), result.mesh, layer=result.layer, free_surface=free, **data)
        written.append(str(args.specfem))
    return written


def write_pictures(args, problem, result) -> list[str]:
    """``--plot`` (the mesh over the velocity model) and ``--plot-quality`` (histograms)."""
    if not (args.plot or args.plot_quality):
        return []
    import matplotlib

    matplotlib.use("Agg")  # files only, no window
    import matplotlib.pyplot as plt

    from ._plotting import plot_histograms, plot_mesh

    written = []
    if args.plot:
        fig = plot_mesh(result.mesh, problem.model, problem.curves).figure
        fig.savefig(args.plot, dpi=150, bbox_inches="tight")
        plt.close(fig)
        written.append(args.plot)
    if args.plot_quality:
        fig = plot_histograms(result.mesh, problem.size)[0].figure
        fig.savefig(args.plot_quality, dpi=120, bbox_inches="tight")
        plt.close(fig)
        written.append(args.plot_quality)
    return written
