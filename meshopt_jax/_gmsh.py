"""Gmsh .msh writers (2.2 through meshio, 4.1 here) for a checked `FileMesh`. Host.

meshio's 4.1 writer groups the nodes by entity and so renumbers them, and needs per-node
entity tags; the 4.1 file is therefore written here: one surface entity per layer, one
curve entity per line group, all nodes in one block in order (tags 1..n).

Both files hold the triangles in physical surface groups ``layer_k`` (tag k + 1), the line
groups (curves, then boundary groups) as physical curves with the tags after the layers',
and, per element, ``$ElementData`` views ``layer`` and each cell data array (``velocity``
...): the triangles' values, 0 on the line elements (-1 for ``layer``).
"""

from __future__ import annotations

import numpy as np

from ._files import FileMesh

__all__ = ["write_gmsh22", "write_gmsh41"]


def _points3(fm: FileMesh) -> np.ndarray:
    return np.column_stack([fm.points, np.zeros(len(fm.points))])


def _element_data(fm: FileMesh) -> dict[str, np.ndarray]:
    """Per-triangle data written as element data, as float64 (Gmsh's views hold reals):
    ``layer`` first, then the cell data."""
    return {k: np.asarray(v, dtype=np.float64) for k, v in {"layer": fm.layer, **fm.cell_data}.items()}


def write_gmsh22(path: str, fm: FileMesh) -> None:
    """ASCII Gmsh 2.2 through meshio (Firedrake and Gmsh read it)."""
    import meshio

    cells = [("triangle", fm.triangles)] + [("line", e) for e in fm.groups.values()]
    phys = [fm.layer + 1] + [np.full(len(e), fm.tags[n], dtype=np.int64) for n, e in fm.groups.items()]
    field_data = {fm.layer_name(k): np.array([k + 1, 2]) for k in np.unique(fm.layer).tolist()}
    field_data.update({n: np.array([fm.tags[n], 1]) for n in fm.groups})
    data = {"gmsh:physical": phys, "gmsh:geometrical": [p.copy() for p in phys]}
    m = meshio.Mesh(_points3(fm), cells, cell_data=data, field_data=field_data)
    meshio.write(path, m, file_format="gmsh22", binary=False)
    # meshio 5.3's ASCII $ElementData writer prints NumPy 2 reprs ("np.float64(1.0)"), so
    # the views are appended here; its elements are numbered 1.. in block order.
    n_tri, n_el = len(fm.triangles), len(fm.triangles) + sum(len(e) for e in fm.groups.values())
    with open(path, "a") as f:
        f.write("\n".join(_all_element_data(fm, np.arange(n_tri), n_el)) + "\n")


def _bbox(pts: np.ndarray, elems: np.ndarray) -> str:
    if len(elems) == 0:
        return "0 0 0 0 0 0"
    p = pts[np.unique(elems)]
    lo, hi = p.min(axis=0), p.max(axis=0)
    return " ".join(repr(float(v)) for v in (*lo, *hi))


def _element_data_view(name: str, values: np.ndarray, tags: np.ndarray) -> list[str]:
    """One ``$ElementData`` view (the same in Gmsh 2.2 and 4.1): a string tag (the name),
    a real tag (time 0), three integer tags (step 0, components, count), then tag values."""
    v = values.reshape(len(values), -1)
    out = ["$ElementData", "1", f'"{name}"', "1", "0.0", "3", "0", str(v.shape[1]), str(len(v))]
    out += [" ".join([str(int(t)), *(repr(x) for x in row)]) for t, row in zip(tags.tolist(), v.tolist())]
    out.append("$EndElementData")
    return out


def _all_element_data(fm: FileMesh, order: np.ndarray, n_el: int) -> list[str]:
    """Every element data view: the triangles (tags 1.. in ``order``), then the lines."""
    out: list[str] = []
    n_tri = len(order)
    for name, v in _element_data(fm).items():
        pad = np.full((n_el - n_tri,) + v.shape[1:], -1.0 if name == "layer" else 0.0)
        out += _element_data_view(name, np.concatenate([v[order], pad]), np.arange(1, n_el + 1))
    return out


def write_gmsh41(path: str, fm: FileMesh) -> None:
    """ASCII Gmsh 4.1 (see the module notes); the triangles are grouped by layer (stable
    within a layer), the order in which they come back."""
    pts = _points3(fm)
    layers = np.unique(fm.layer).tolist() or [0]
    order = np.concatenate([np.flatnonzero(fm.layer == k) for k in layers]) if len(fm.layer) else np.zeros(0, int)
    blocks = [(2, k + 1, 2, fm.triangles[fm.layer == k]) for k in layers]  # (dim, entity, type, elements)
    blocks += [(1, i + 1, 1, e) for i, e in enumerate(fm.groups.values())]

    out = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat", "$PhysicalNames", str(len(layers) + len(fm.groups))]
    out += [f'2 {k + 1} "{fm.layer_name(k)}"' for k in layers]
    out += [f'1 {fm.tags[n]} "{n}"' for n in fm.groups]
    out += ["$EndPhysicalNames", "$Entities", f"0 {len(fm.groups)} {len(layers)} 0"]
    for i, (name, e) in enumerate(fm.groups.items()):
        out.append(f"{i + 1} {_bbox(pts, e)} 1 {fm.tags[name]} 0")
    for k, block in zip(layers, blocks):
        out.append(f"{k + 1} {_bbox(pts, block[3])} 1 {k + 1} 0")
    out += ["$EndEntities", "$Nodes", f"1 {len(pts)} 1 {len(pts)}", f"2 {layers[0] + 1} 0 {len(pts)}"]
    out += [str(i) for i in range(1, len(pts) + 1)]
    out += [f"{x!r} {y!r} 0" for x, y in fm.points.tolist()]
    n_el = sum(len(b[3]) for b in blocks)
    out += ["$EndNodes", "$Elements", f"{len(blocks)} {n_el} 1 {max(n_el, 1)}"]
    tag = 1
    for dim, etag, etype, elems in blocks:
        out.append(f"{dim} {etag} {etype} {len(elems)}")
        for row in elems.tolist():
            out.append(" ".join(str(v) for v in (tag, *(r + 1 for r in row))))
            tag += 1
    out.append("$EndElements")
    out += _all_element_data(fm, order, n_el)
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")
