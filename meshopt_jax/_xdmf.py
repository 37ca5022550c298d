"""XDMF for dolfinx: the cells and the facets in two files, the group names kept. Host.

meshio writes one XDMF grid per file, with a ``Mixed`` topology when given triangles and
lines together, which dolfinx cannot read, and it drops field data (its writer leaves the
``Information`` element out). So `write_xdmf` writes, for ``mesh.xdmf``:

* ``mesh.xdmf`` + ``mesh.h5``: the points as (x, y) (a 2D geometry) and the triangles
  only, with the cell data ``layer`` first (the attribute dolfinx's ``read_meshtags``
  reads when none is named), then ``q``, ``di``, ``velocity`` and any extras;
* ``mesh_facets.xdmf`` + ``mesh_facets.h5``: the same points and the line groups' edges,
  each edge once, with the cell data ``group``: the group's physical tag (as in the Gmsh
  file; an edge in two groups, such as a domain edge that is also a ``free_surface``
  edge, keeps the tag of the group given last: boundary groups come after the curves);
  an ``Information`` element maps each name to ``[tag, 1]``, which meshio reads back as
  ``field_data``, as it does for Gmsh;
* ``mesh_groups.json``: ``{"layer": {"layer_0": 0, ...}, "group": {name: tag, ...}}``, the
  names for a reader without meshio.

The HDF5 data are not compressed: meshio's default gzip filter is one the HDF5 inside
DOLFINx's binary wheel (dolfinx-solver-real 0.11) lacks ("Failed to read HDF5 data",
looking for a filter plugin), so such a file does not read there (tests/test_dolfinx.py).

dolfinx: ``XDMFFile(comm, "mesh.xdmf", "r").read_mesh(name="Grid")`` and, for the
facets, ``XDMFFile(comm, "mesh_facets.xdmf", "r").read_meshtags(mesh, name="Grid")``
after ``mesh.topology.create_connectivity(1, 2)``.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET

import numpy as np

from ._files import FileMesh, atomic_folder, check_folder

__all__ = ["write_xdmf", "facets_path", "groups_path", "read_facets"]


def facets_path(path: str) -> str:
    """The facets file beside the cells file ``path`` (``mesh.xdmf`` -> ``mesh_facets.xdmf``)."""
    return os.path.splitext(path)[0] + "_facets.xdmf"


def groups_path(path: str) -> str:
    return os.path.splitext(path)[0] + "_groups.json"


def _unique_facets(fm: FileMesh) -> tuple[np.ndarray, np.ndarray]:
    """Each group edge once, with the tag of the last group that holds it (first seen order)."""
    if not fm.groups:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int32)
    edges = np.concatenate(list(fm.groups.values()))
    tags = np.concatenate([np.full(len(e), fm.tags[n], dtype=np.int32) for n, e in fm.groups.items()])
    key = np.sort(edges, axis=1)
    _, first = np.unique(key[::-1], axis=0, return_index=True)  # the last occurrence of each edge
    keep = np.sort(len(key) - 1 - first)
    return edges[keep], tags[keep]


def _add_information(path: str, names: dict[str, int]) -> None:
    """Put the group names in the grid's ``Information`` element, in the form meshio's
    XDMF reader turns into field data (``<main><map key=name dim=1>tag</map>...``)."""
    tree = ET.parse(path)
    grid = tree.getroot().find("Domain/Grid")
    main = ET.Element("main")
    for name, tag in names.items():
        item = ET.SubElement(main, "map", key=name, dim="1")
        item.text = str(tag)
    info = ET.Element("Information", Name="Information", Value=str(len(names)))
    info.text = ET.tostring(main, encoding="unicode")
    grid.insert(0, info)
    tree.write(path, xml_declaration=True, encoding="utf-8")


def write_xdmf(path: str, fm: FileMesh, quality: dict[str, np.ndarray]) -> None:
    """The three XDMF outputs of the module notes (five files with the HDF5 data), each
    renamed into place from a temporary folder. ``quality``: extra per-triangle data
    (``q``, ``di``) written after ``layer``."""
    import meshio

    folder = check_folder(path)
    base = os.path.basename(path)
    cell_data = {"layer": [fm.layer], **{k: [v] for k, v in quality.items()}}
    cell_data.update({k: [v] for k, v in fm.cell_data.items()})
    edges, tags = _unique_facets(fm)
    try:
        with atomic_folder(folder) as tmp:
            cells_file = os.path.join(tmp, base)
            meshio.write(cells_file, meshio.Mesh(fm.points, [("triangle", fm.triangles)], cell_data=cell_data),
                         compression=None)
            facets = facets_path(cells_file)
            meshio.write(facets, meshio.Mesh(fm.points, [("line", edges)], cell_data={"group": [tags]}), compression=None)
            _add_information(facets, {n: fm.tags[n] for n in fm.groups})
            names = {"layer": {fm.layer_name(k): k for k in np.unique(fm.layer).tolist()}, "group": dict(fm.tags)}
            with open(groups_path(cells_file), "w") as f:
                json.dump(names, f, indent=1)
    except ModuleNotFoundError as err:  # meshio's XDMF writer needs h5py
        raise ImportError(f"writing {path} (xdmf) needs {err.name}: pip install {err.name}") from err


def read_facets(path: str) -> dict[str, np.ndarray]:
    """The line groups of the facets file beside ``path`` ({} if there is none)."""
    import meshio

    facets = facets_path(path)
    if not os.path.isfile(facets):
        return {}
    m = meshio.read(facets)
    names = {int(v[0]): k for k, v in m.field_data.items()}
    out: dict[str, np.ndarray] = {}
    for block, tags in zip(m.cells, m.cell_data.get("group", [])):
        tags = np.asarray(tags).astype(np.int64)
        for t in dict.fromkeys(tags.tolist()):
            name = names.get(t, f"curve_{t}")
            e = block.data[tags == t].astype(np.int64)
            out[name] = np.vstack([out[name], e]) if name in out else e
    return out
