"""DOLFINx reads the XDMF files (issue 22): the cells file's triangles and layer tags, the
facets file's tags, the names in mesh_groups.json, against the mesh written. Skipped
where dolfinx is not installed (the binary wheel dolfinx-solver-real needs Python >= 3.12)."""

import json

import numpy as np
import pytest

try:  # the binary wheel's MPI must load before dolfinx (dolfinx-solver's README)
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass
dolfinx = pytest.importorskip("dolfinx")

import dolfinx.io  # noqa: E402
from mpi4py import MPI  # noqa: E402

import meshopt_jax as mj  # noqa: E402
from meshopt_jax._curves import Curve  # noqa: E402

from test_io import two_layer_mesh  # noqa: E402


def _written(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    top = Curve(np.array([[0.0, 0.0], [600.0, 0.0], [600.0, 600.0], [0.0, 600.0]]), closed=True, name="domain")
    boundary = mj.boundary_groups(mesh, top, mesh.boundary_edges(), names={"top": "topography"})
    path = tmp_path / "mesh.xdmf"
    mj.write_mesh(path, mesh, layer=layer, curve_edges={"interface": edges["interface"]}, boundary=boundary,
                  velocity=np.full(mesh.n_triangles, 1500.0))
    return path, mesh, layer, {"interface": edges["interface"], **boundary}


def _key(points):
    """A facet or cell by its vertices' rounded coordinates, whatever the numbering."""
    return tuple(sorted(map(tuple, np.round(points, 6).tolist())))


def test_dolfinx_reads_the_cells_the_layers_and_the_facet_tags(tmp_path):
    path, mesh, layer, groups = _written(tmp_path)
    with dolfinx.io.XDMFFile(MPI.COMM_WORLD, str(path), "r") as f:
        dmesh = f.read_mesh(name="Grid")
        cell_tags = f.read_meshtags(dmesh, name="Grid")  # the first attribute: layer
    assert dmesh.geometry.dim == 2 and dmesh.topology.index_map(2).size_local == mesh.n_triangles
    x = dmesh.geometry.x[:, :2]
    geometry = dmesh.geometry
    cells = geometry.dofmaps[0] if hasattr(geometry, "dofmaps") else geometry.dofmap  # (m, 3) nodes of each cell
    want = {_key(mesh.points[t]): int(k) for t, k in zip(mesh.triangles, layer)}
    got = {_key(x[cells[c]]): int(v) for c, v in zip(cell_tags.indices, cell_tags.values)}
    assert got == want
    dmesh.topology.create_connectivity(1, 2)
    with dolfinx.io.XDMFFile(MPI.COMM_WORLD, str(tmp_path / "mesh_facets.xdmf"), "r") as f:
        facet_tags = f.read_meshtags(dmesh, name="Grid")
    names = json.loads((tmp_path / "mesh_groups.json").read_text())
    assert set(names["layer"]) == {"layer_0", "layer_1"}
    name_of = {tag: name for name, tag in names["group"].items()}
    assert set(name_of.values()) == {"interface", "topography", "absorbing"}
    geom = dolfinx.mesh.entities_to_geometry(dmesh, 1, facet_tags.indices)  # (k, 2) geometry nodes
    got = {_key(x[g]): name_of[int(v)] for g, v in zip(geom, facet_tags.values)}
    want = {_key(mesh.points[e]): name for name, es in groups.items() for e in es}
    assert got == want
