"""Mesh files: Gmsh .msh (2.2 and 4.1) with physical groups, VTU and XDMF with cell data;
curves files (JSON). Host.

meshio does the formats, except that Gmsh 4.1 is written here: meshio's 4.1 writer
groups the nodes by entity and so renumbers them, and needs per-node entity tags.

What a file holds:

* triangles, each layer ``k`` a physical surface group with tag ``k + 1`` named
  ``layer_k`` (no ``layer`` given: every triangle in ``layer_0``);
* each curve a group of line elements on its mesh edges, named by the curve, with
  physical tags after the layers' (``max layer + 2``, ...), so every tag in the file is
  unique;
* in VTU and XDMF, cell data ``layer``, ``q`` and ``di`` on the triangles and ``curve``
  (the curve's index) on the lines, -1 where a value does not apply; the curve names go
  in the field data ``curve_names`` as JSON bytes. Extra ``cell_data`` (one value per
  triangle) is added to any format meshio can store it in (not Gmsh 4.1).

A ``.msh`` 4.1 file holds the triangles grouped by layer (one element block per layer,
stable within a layer), so they come back in that order; 2.2, VTU and XDMF keep the
order. Points are written with z = 0 and read back as (x, z).

A curves file (`read_curves`, `write_curves`) is a JSON list of objects, one per curve,
in metres (x right, z depth down): ``{"name": str, "closed": bool, "points": [[x, z],
...]}``; ``{"curves": [...]}`` is read too.

Bad input (an unknown format, a file without triangles, a malformed curves file) raises
`MeshoptError` with a message that names the file and the problem.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Int

from ._curves import Curve
from ._errors import MeshoptError
from ._mesh import Mesh

__all__ = ["write_mesh", "read_mesh", "mesh_format", "read_curves", "write_curves"]

_FORMATS = {".msh": "gmsh22", ".vtu": "vtu", ".xdmf": "xdmf"}
_ALIASES = {"gmsh22": "gmsh22", "gmsh2": "gmsh22", "2.2": "gmsh22", "gmsh": "gmsh41", "gmsh41": "gmsh41",
            "4.1": "gmsh41", "vtu": "vtu", "xdmf": "xdmf"}


def mesh_format(path, file_format: str | None = None) -> str:
    """The format `write_mesh` writes ``path`` in ("gmsh22", "gmsh41", "vtu" or "xdmf");
    raises `MeshoptError` for an unknown one, so a caller can check before long work."""
    path = os.fspath(path)
    if file_format is not None:
        if file_format not in _ALIASES:
            raise MeshoptError(f"unknown file_format {file_format!r}; use one of {sorted(_ALIASES)}")
        return _ALIASES[file_format]
    ext = os.path.splitext(path)[1].lower()
    if ext not in _FORMATS:
        raise MeshoptError(f"{path}: unknown mesh file type {ext!r}; use .msh, .vtu or .xdmf, or give file_format")
    return _FORMATS[ext]


def _check(mesh: Mesh, layer, curve_edges, cell_data):
    m = mesh.n_triangles
    if layer is None:
        lay = np.zeros(m, dtype=np.int64)
    else:
        lay = np.asarray(layer)
        if lay.shape != (m,) or not np.issubdtype(lay.dtype, np.integer):
            raise MeshoptError(f"layer must be {m} integers (one per triangle), got shape {lay.shape} dtype {lay.dtype}")
        if m and lay.min() < 0:
            raise MeshoptError(f"layer values must be >= 0, got {int(lay.min())}")
        lay = lay.astype(np.int64)
    edges: dict[str, np.ndarray] = {}
    for name, e in (curve_edges or {}).items():
        arr = np.asarray(e, dtype=np.int64).reshape(-1, 2)
        if arr.size and (arr.min() < 0 or arr.max() >= mesh.n_points):
            raise MeshoptError(f"curve_edges[{name!r}] has a vertex index outside [0, {mesh.n_points - 1}]")
        if not isinstance(name, str) or not name or any(ch in name for ch in '"\n'):
            raise MeshoptError(f"curve names must be non-empty strings without quotes or newlines, got {name!r}")
        edges[name] = arr
    extra = {}
    for name, v in (cell_data or {}).items():
        arr = np.asarray(v)
        if arr.shape[:1] != (m,):
            raise MeshoptError(f"cell_data[{name!r}] must have one value per triangle ({m}), got shape {arr.shape}")
        extra[name] = arr
    return lay, edges, extra


def _points3(mesh: Mesh) -> np.ndarray:
    return np.column_stack([mesh.points, np.zeros(mesh.n_points)])


def write_mesh(
    path,
    mesh: Mesh,
    *,
    layer: Int[np.ndarray, " m"] | None = None,
    curve_edges: Mapping[str, Int[np.ndarray, "k 2"]] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
    file_format: str | None = None,
) -> None:
    """Write a mesh with its layer tags and curve edge groups (see the module notes). Host.

    The format follows the extension (``.msh``: Gmsh 2.2, which Firedrake reads; ``.vtu``;
    ``.xdmf``), or ``file_format``: ``"gmsh22"`` or ``"gmsh"`` / ``"gmsh41"`` (4.1),
    ``"vtu"``, ``"xdmf"``. ``curve_edges`` maps a curve name to its (k, 2) mesh edges.
    """
    import meshio

    path = os.fspath(path)
    fmt = mesh_format(path, file_format)
    lay, edges, extra = _check(mesh, layer, curve_edges, cell_data)
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    n_layers = int(lay.max()) + 1 if len(lay) else 1
    curve_tag = {name: n_layers + 1 + i for i, name in enumerate(edges)}

    if fmt == "gmsh41":
        _write_gmsh41(path, mesh, lay, edges, curve_tag)
        return
    if fmt == "gmsh22":
        cells = [("triangle", tri)] + [("line", e) for e in edges.values()]
        phys = [lay + 1] + [np.full(len(e), curve_tag[n], dtype=np.int64) for n, e in edges.items()]
        field_data = {f"layer_{k}": np.array([k + 1, 2]) for k in np.unique(lay).tolist()}
        field_data.update({n: np.array([curve_tag[n], 1]) for n in edges})
        data = {"gmsh:physical": phys, "gmsh:geometrical": [p.copy() for p in phys]}
        for name, v in extra.items():
            data[name] = [v] + [np.zeros((len(e),) + v.shape[1:], dtype=v.dtype) for e in edges.values()]
        m = meshio.Mesh(_points3(mesh), cells, cell_data=data, field_data=field_data)
        meshio.write(path, m, file_format="gmsh22", binary=False)
        return

    from ._quality import triangle_quality

    tq = triangle_quality(mesh)
    cells = [("triangle", tri)] + [("line", e) for e in edges.values()]
    minus = [np.full(len(e), -1, dtype=np.int64) for e in edges.values()]
    nan = [np.full(len(e), np.nan) for e in edges.values()]
    data = {
        "layer": [lay] + minus,
        "q": [tq["q"]] + nan,
        "di": [tq["di"]] + nan,
        "curve": [np.full(len(tri), -1, dtype=np.int64)]
        + [np.full(len(e), i, dtype=np.int64) for i, e in enumerate(edges.values())],
    }
    for name, v in extra.items():
        fill = np.nan if np.issubdtype(v.dtype, np.floating) else -1
        data[name] = [v] + [np.full((len(e),) + v.shape[1:], fill, dtype=v.dtype) for e in edges.values()]
    field_data = {"curve_names": np.frombuffer(json.dumps(list(edges)).encode(), dtype=np.uint8).copy()}
    m = meshio.Mesh(_points3(mesh), cells, cell_data=data, field_data=field_data)
    try:
        meshio.write(path, m, file_format=fmt)
    except ModuleNotFoundError as err:  # meshio's XDMF writer needs h5py
        raise ImportError(f"writing {path} ({fmt}) needs {err.name}: pip install {err.name}") from err
    if fmt == "vtu" and edges:
        _add_vtu_field_data(path, "curve_names", field_data["curve_names"])


def _add_vtu_field_data(path: str, name: str, data: np.ndarray) -> None:
    """Insert a <FieldData> UInt8 array into a VTU file (meshio reads but does not write it)."""
    with open(path, "rb") as f:
        text = f.read()
    values = " ".join(str(int(v)) for v in data)
    block = (
        f'<FieldData><DataArray type="UInt8" Name="{name}" NumberOfTuples="{len(data)}" '
        f'format="ascii">{values}</DataArray></FieldData>'
    ).encode()
    head = b"<UnstructuredGrid>"
    if head not in text:
        return
    with open(path, "wb") as f:
        f.write(text.replace(head, head + block, 1))


def _write_gmsh41(path: str, mesh: Mesh, lay: np.ndarray, edges: dict, curve_tag: dict) -> None:
    """ASCII Gmsh 4.1: one surface entity per layer, one curve entity per curve, all nodes in
    one block (in order, tags 1..n) on the first surface. Host."""
    pts = _points3(mesh)
    layers = np.unique(lay).tolist() or [0]
    blocks = []  # (dim, entity tag, element type, elements)
    for k in layers:
        blocks.append((2, k + 1, 2, np.asarray(mesh.triangles, dtype=np.int64)[lay == k]))
    for i, (name, e) in enumerate(edges.items()):
        blocks.append((1, i + 1, 1, e))

    def bbox(elems):
        if len(elems) == 0:
            return "0 0 0 0 0 0"
        p = pts[np.unique(elems)]
        lo, hi = p.min(axis=0), p.max(axis=0)
        return " ".join(repr(float(v)) for v in (*lo, *hi))

    out = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat", "$PhysicalNames"]
    out.append(str(len(layers) + len(edges)))
    out += [f'2 {k + 1} "layer_{k}"' for k in layers]
    out += [f'1 {curve_tag[n]} "{n}"' for n in edges]
    out += ["$EndPhysicalNames", "$Entities", f"0 {len(edges)} {len(layers)} 0"]
    for i, (name, e) in enumerate(edges.items()):
        out.append(f"{i + 1} {bbox(e)} 1 {curve_tag[name]} 0")
    for k in layers:
        out.append(f"{k + 1} {bbox(blocks[layers.index(k)][3])} 1 {k + 1} 0")
    out += ["$EndEntities", "$Nodes", f"1 {len(pts)} 1 {len(pts)}", f"2 {layers[0] + 1} 0 {len(pts)}"]
    out += [str(i) for i in range(1, len(pts) + 1)]
    out += [f"{x!r} {z!r} 0" for x, z in mesh.points.tolist()]
    n_el = sum(len(b[3]) for b in blocks)
    out += ["$EndNodes", "$Elements", f"{len(blocks)} {n_el} 1 {max(n_el, 1)}"]
    tag = 1
    for dim, etag, etype, elems in blocks:
        out.append(f"{dim} {etag} {etype} {len(elems)}")
        for row in elems.tolist():
            out.append(" ".join(str(v) for v in (tag, *(r + 1 for r in row))))
            tag += 1
    out.append("$EndElements")
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def read_mesh(path) -> tuple[Mesh, np.ndarray | None, dict[str, np.ndarray]]:
    """Read what `write_mesh` wrote: ``(mesh, layer or None, curve_edges)``. Host.

    Also reads other Gmsh/VTU/XDMF files: ``layer`` is None when the triangles carry no
    physical tags (Gmsh) or no ``layer`` cell data (VTU/XDMF); Gmsh line groups without a
    name are called ``curve_<tag>``. Triangles are re-oriented counter-clockwise.
    """
    import meshio

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshoptError(f"mesh file not found: {path}")
    try:
        m = meshio.read(path)
    except meshio.ReadError as err:  # an unknown extension or a malformed file
        raise MeshoptError(f"{path}: cannot read the mesh file: {err}") from None
    points = np.asarray(m.points)[:, :2]
    tri_blocks = [i for i, c in enumerate(m.cells) if c.type == "triangle"]
    if not tri_blocks or not sum(len(m.cells[i].data) for i in tri_blocks):
        raise MeshoptError(f"{path}: the file has no triangle cells")
    tri = np.concatenate([m.cells[i].data for i in tri_blocks])
    mesh = Mesh(points, tri, orient=True)
    line_blocks = [i for i, c in enumerate(m.cells) if c.type == "line"]
    curve_edges: dict[str, np.ndarray] = {}
    layer = None

    if "gmsh:physical" in m.cell_data:
        phys = m.cell_data["gmsh:physical"]
        names = {(int(v[1]), int(v[0])): k for k, v in m.field_data.items()}
        tags = np.concatenate([np.asarray(phys[i]) for i in tri_blocks])
        layer_of = {}
        for t in np.unique(tags).tolist():
            name = names.get((2, t), "")
            layer_of[t] = int(name[6:]) if name.startswith("layer_") and name[6:].isdigit() else t - 1
        layer = np.array([layer_of[t] for t in tags.tolist()], dtype=np.int64)
        for i in line_blocks:
            tl = np.asarray(phys[i])
            for t in dict.fromkeys(tl.tolist()):
                name = names.get((1, t), f"curve_{t}")
                e = m.cells[i].data[tl == t].astype(np.int64)
                curve_edges[name] = np.vstack([curve_edges[name], e]) if name in curve_edges else e
    elif "layer" in m.cell_data:
        layer = np.concatenate([np.asarray(m.cell_data["layer"][i]) for i in tri_blocks]).astype(np.int64)
        if "curve_names" in m.field_data:
            names = json.loads(np.asarray(m.field_data["curve_names"], dtype=np.uint8).tobytes().decode())
        else:
            names = []
        if "curve" in m.cell_data:
            for i in line_blocks:
                ids = np.asarray(m.cell_data["curve"][i]).astype(np.int64)
                for c in dict.fromkeys(ids.tolist()):
                    if c < 0:
                        continue
                    name = names[c] if c < len(names) else f"curve_{c}"
                    e = m.cells[i].data[ids == c].astype(np.int64)
                    curve_edges[name] = np.vstack([curve_edges[name], e]) if name in curve_edges else e
    return mesh, layer, curve_edges


# ----------------------------------------------------------------------------- curves files


def _curve_item(item, k: int, path) -> Curve:
    """One curve object of a curves file, checked so that each message names the file."""
    where = f"{path}: curve {k}"
    if not isinstance(item, dict) or "points" not in item:
        raise MeshoptError(f"{where} needs a 'points' list of [x, z] pairs")
    name = item.get("name", f"curve_{k}")
    if not isinstance(name, str) or not name:
        raise MeshoptError(f"{where}: 'name' must be a non-empty string, got {name!r}")
    closed = item.get("closed", False)
    if not isinstance(closed, bool):
        raise MeshoptError(f"{where} ({name}): 'closed' must be true or false, got {closed!r}")
    try:
        points = np.asarray(item["points"], dtype=float)  # (n, 2) metres
    except (TypeError, ValueError):
        raise MeshoptError(f"{where} ({name}): 'points' must be a list of [x, z] number pairs") from None
    if points.ndim != 2 or points.shape[1] != 2:
        raise MeshoptError(f"{where} ({name}): 'points' must be [x, z] pairs, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise MeshoptError(f"{where} ({name}): 'points' has NaN or infinite coordinates")
    try:
        return Curve(points, closed=closed, name=name)
    except ValueError as err:  # Curve's own checks (too few points, a closed curve crossing itself)
        raise MeshoptError(f"{where} ({name}): {err}") from None


def read_curves(path) -> list[Curve]:
    """Curves from a JSON file (see the module notes); raises `MeshoptError` naming the
    file and the problem. Host."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise MeshoptError(f"curves file not found: {path}") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as err:
        raise MeshoptError(f"cannot read the curves file {path}: {err}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise MeshoptError(f"curves file {path} is not valid JSON: {err}") from None
    if isinstance(data, dict) and "curves" in data:
        data = data["curves"]
    if not isinstance(data, list) or not data:
        raise MeshoptError(f"curves file {path} must hold a non-empty list of curve objects")
    return [_curve_item(item, k, path) for k, item in enumerate(data)]


def write_curves(path, curves: Sequence[Curve]) -> None:
    """Write curves in the format `read_curves` reads (unnamed curves as ``curve_<k>``). Host."""
    items = [
        {"name": c.name if c.name else f"curve_{k}", "closed": bool(c.closed), "points": np.asarray(c.points).tolist()}
        for k, c in enumerate(curves)
    ]
    Path(path).write_text(json.dumps(items, indent=1))
