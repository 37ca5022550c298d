"""Mesh files: Gmsh .msh (2.2 and 4.1) with physical groups, VTU and XDMF with cell data;
curves files (JSON). Host.

meshio does the formats, except Gmsh 4.1 (`_gmsh`) and the two-file XDMF (`_xdmf`).
Every file is written to a temporary name in its folder and renamed when whole
(`_files`), so a failed or interrupted write leaves no partial file.

Axes: x to the right, z = depth down (the mesh's own frame), written as the file's
y = z (third coordinate 0 where the format has one); ``z_up=True`` writes y = -depth, so
that a y-up viewer shows the model the right way up (the triangles stay counter-clockwise
in the file's (x, y)); ``read_mesh(path, z_up=True)`` reads such a file back.

What a file holds:

* triangles, each layer ``k`` a physical surface group with tag ``k + 1`` named
  ``layer_k`` or its ``layer_names`` entry (no ``layer`` given: every triangle in ``layer_0``);
* each curve, then each boundary group (`boundary_groups`: ``free_surface``,
  ``absorbing``, ...), a group of line elements on its mesh edges, named by it, with
  physical tags after the layers' (``max layer + 2``, ...), so every tag is unique;
* cell data on the triangles in every format: ``layer``, then ``velocity`` when given and
  any extra ``cell_data`` (one value per triangle); Gmsh as ``$ElementData`` (0 on the
  line elements, -1 for ``layer``); VTU and XDMF also ``q`` and ``di``;
* VTU: the lines in the same file with cell data ``curve`` (the group's index, -1 on the
  triangles; NaN or -1 for the triangle data on the lines); the group names in the field
  data ``curve_names`` as JSON bytes;
* XDMF (for dolfinx): cells and facets apart, ``mesh.xdmf`` (triangles) and
  ``mesh_facets.xdmf`` (the line groups, cell data ``group`` = the physical tag, names as
  meshio field data), plus ``mesh_groups.json`` with the names (see `_xdmf`).

A ``.msh`` 4.1 file holds the triangles grouped by layer (one element block per layer,
stable within a layer), so they come back in that order; 2.2, VTU and XDMF keep the
order.

A curves file (`read_curves`, `write_curves`) is a JSON list of objects, one per curve,
in metres (x right, z depth down): ``{"name": str, "closed": bool, "points": [[x, z],
...]}``; ``{"curves": [...]}`` is read too, and ``{"curves": [...], "sides": {"top":
"free_surface", "left": "absorbing_left", ...}}`` names the domain's sides (`read_sides`;
keys ``top``, ``bottom``, ``left``, ``right``: the way a side faces, `_boundary.side_names`).

Bad input (an unknown format, a missing folder, a file without triangles, a malformed
curves file) raises `MeshoptError` with a message that names the argument and the problem.
"""
from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from ._boundary import SIDE_KEYS
from ._curves import Curve
from ._errors import MeshoptError
from ._files import FileMesh, atomic_path, check_folder
from ._gmsh import write_gmsh22, write_gmsh41
from ._mesh import Mesh
from ._xdmf import read_facets, write_xdmf

__all__ = ["write_mesh", "read_mesh", "mesh_format", "read_curves", "read_sides", "write_curves"]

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


def _edge_groups(mesh: Mesh, groups, what: str) -> dict[str, np.ndarray]:
    """Checked name -> (k, 2) int64 edges; ``what`` names the argument in messages."""
    out: dict[str, np.ndarray] = {}
    if groups is not None and not isinstance(groups, Mapping):
        raise MeshoptError(f"{what} must be a dict of name -> (k, 2) edges, got {type(groups).__name__}")
    for name, e in (groups or {}).items():
        if not isinstance(name, str) or not name or any(ch in name for ch in '"\n'):
            raise MeshoptError(f"{what} names must be non-empty strings without quotes or newlines, got {name!r}")
        try:
            arr = np.asarray(e, dtype=np.int64).reshape(-1, 2)
        except (TypeError, ValueError):
            raise MeshoptError(f"{what}[{name!r}] must be (k, 2) integer vertex pairs") from None
        if arr.size and (arr.min() < 0 or arr.max() >= mesh.n_points):
            raise MeshoptError(f"{what}[{name!r}] has a vertex index outside [0, {mesh.n_points - 1}]")
        out[name] = arr
    return out


def _check_layer(mesh: Mesh, layer) -> np.ndarray:
    m = mesh.n_triangles
    if layer is None:
        return np.zeros(m, dtype=np.int64)
    lay = np.asarray(layer)
    if lay.shape != (m,) or not np.issubdtype(lay.dtype, np.integer):
        raise MeshoptError(f"layer must be {m} integers (one per triangle), got shape {lay.shape} dtype {lay.dtype}")
    if m and lay.min() < 0:
        raise MeshoptError(f"layer values must be >= 0, got {int(lay.min())}")
    return lay.astype(np.int64)


def _check_cell_data(mesh: Mesh, cell_data, velocity) -> dict[str, np.ndarray]:
    m = mesh.n_triangles
    extra: dict[str, np.ndarray] = {}
    if velocity is not None:
        v = np.asarray(velocity)
        if v.shape != (m,) or not np.issubdtype(v.dtype, np.number) or not np.all(np.isfinite(v)):
            raise MeshoptError(f"velocity must be {m} finite numbers (one per triangle), got shape {v.shape}")
        extra["velocity"] = v.astype(np.float64)
    for name, v in (cell_data or {}).items():
        arr = np.asarray(v)
        if arr.shape[:1] != (m,):
            raise MeshoptError(f"cell_data[{name!r}] must have one value per triangle ({m}), got shape {arr.shape}")
        if name in ("layer", "q", "di", "curve", "group") or name in extra:
            raise MeshoptError(f"cell_data[{name!r}]: the name is taken (layer, q, di, curve, group, velocity)")
        extra[name] = arr
    return extra


def _check_layer_names(layer_names, lay: np.ndarray, taken) -> dict[int, str]:
    """``layer_names`` as {layer: name}: layers that exist, distinct non-empty names that
    are no line group's."""
    names = {int(k): v for k, v in dict(layer_names or {}).items()}
    for k, v in names.items():
        if not (isinstance(v, str) and v) or k not in set(lay.tolist()):
            raise MeshoptError(f"layer_names: {k!r}: {v!r} must name a layer of the mesh (0 .. {int(lay.max())}) with a non-empty string")
    clash = sorted((set(names.values()) & set(taken)) | {v for v in names.values() if list(names.values()).count(v) > 1})
    if clash:
        raise MeshoptError(f"layer_names: the name {clash[0]!r} is taken (by another layer or a line group); rename it")
    return names


def _file_mesh(mesh: Mesh, layer, curve_edges, boundary, cell_data, velocity, z_up: bool, layer_names=None) -> FileMesh:
    """Everything write_mesh writes, checked, in the file's axes."""
    lay = _check_layer(mesh, layer)
    groups = _edge_groups(mesh, curve_edges, "curve_edges")
    bound = _edge_groups(mesh, boundary, "boundary")
    both = sorted(set(groups) & set(bound))
    if both:
        raise MeshoptError(f"boundary group {both[0]!r} has the name of a curve in curve_edges; rename it")
    groups.update(bound)
    extra = _check_cell_data(mesh, cell_data, velocity)
    n_layers = int(lay.max()) + 1 if len(lay) else 1
    tags = {name: n_layers + 1 + i for i, name in enumerate(groups)}
    pts = np.array(mesh.points, dtype=np.float64)
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    if z_up:  # y = -depth mirrors the mesh: keep the triangles counter-clockwise in (x, y)
        pts[:, 1] = -pts[:, 1]
        tri = tri[:, [0, 2, 1]]
    return FileMesh(pts, tri, lay, groups, tags, extra, _check_layer_names(layer_names, lay, groups))


def write_mesh(
    path,
    mesh: Mesh,
    *,
    layer: Int[np.ndarray, " m"] | None = None,
    curve_edges: Mapping[str, Int[np.ndarray, "k 2"]] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
    file_format: str | None = None,
    velocity: Float[np.ndarray, " m"] | None = None,
    z_up: bool = False,
    boundary: Mapping[str, Int[np.ndarray, "k 2"]] | None = None,
    layer_names: Mapping[int, str] | None = None,
) -> None:
    """Write a mesh with its layer tags, line groups and cell data (see the module notes). Host.

    The format follows the extension (``.msh``: Gmsh 2.2, which Firedrake reads; ``.vtu``;
    ``.xdmf``: two files for dolfinx), or ``file_format``: ``"gmsh22"`` or ``"gmsh"`` /
    ``"gmsh41"`` (4.1), ``"vtu"``, ``"xdmf"``. ``curve_edges`` and ``boundary`` map a name
    to its (k, 2) mesh edges (``boundary``: e.g. `boundary_groups`), written as named line
    groups, the boundary groups after the curves; ``velocity``: (m,) per triangle (e.g.
    `element_velocity`), the cell data ``velocity``. Axes: x right, z = depth down, written
    as y = z; ``z_up=True`` writes y = -depth (a y-up view shows the model upright).
    ``layer_names``: {layer: name} for groups not called ``layer_k`` (the command line
    names an absorbing layer ``absorbing_layer``).
    The file appears whole or not at all (written to a temporary file, then renamed).
    """
    path = os.fspath(path)
    fmt = mesh_format(path, file_format)
    fm = _file_mesh(mesh, layer, curve_edges, boundary, cell_data, velocity, bool(z_up), layer_names)
    check_folder(path)
    if fmt == "xdmf":
        write_xdmf(path, fm, _quality(mesh))
        return
    with atomic_path(path) as tmp:
        if fmt == "vtu":
            _write_vtu(tmp, fm, _quality(mesh))
        else:
            (write_gmsh22 if fmt == "gmsh22" else write_gmsh41)(tmp, fm)


def _quality(mesh: Mesh) -> dict[str, np.ndarray]:
    from ._quality import triangle_quality

    tq = triangle_quality(mesh)
    return {"q": np.asarray(tq["q"]), "di": np.asarray(tq["di"])}


def _write_vtu(path: str, fm: FileMesh, quality: dict[str, np.ndarray]) -> None:
    """VTU through meshio: triangles then one line block per group; cell data ``layer``,
    ``q``, ``di``, the extras (NaN or -1 on the lines) and ``curve`` (the group's index,
    -1 on the triangles); the group names as the field data ``curve_names``."""
    import meshio

    cells = [("triangle", fm.triangles)] + [("line", e) for e in fm.groups.values()]
    sizes = [len(e) for e in fm.groups.values()]
    data = {"layer": [fm.layer] + [np.full(k, -1, dtype=np.int64) for k in sizes]}
    for name, v in {**quality, **fm.cell_data}.items():
        fill = np.nan if np.issubdtype(v.dtype, np.floating) else -1
        data[name] = [v] + [np.full((k,) + v.shape[1:], fill, dtype=v.dtype) for k in sizes]
    data["curve"] = [np.full(len(fm.triangles), -1, dtype=np.int64)] + [
        np.full(k, i, dtype=np.int64) for i, k in enumerate(sizes)
    ]
    names = np.frombuffer(json.dumps(list(fm.groups)).encode(), dtype=np.uint8).copy()
    points = np.column_stack([fm.points, np.zeros(len(fm.points))])
    meshio.write(path, meshio.Mesh(points, cells, cell_data=data), file_format="vtu")
    if fm.groups:
        _add_vtu_field_data(path, "curve_names", names)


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


def meshio_read(path: str):
    """meshio.read, except that meshio 5.3 cannot read a Gmsh 2.2 file with $ElementData
    (its reader splits the data by the length of (type, cells) tuples): such a file is
    read from a copy without those sections."""
    import tempfile

    import meshio

    try:
        return meshio.read(path)
    except ValueError as err:
        if not path.lower().endswith(".msh") or "Incompatible cell data" not in str(err):
            raise
    text = re.sub(r"\$ElementData\n.*?\$EndElementData\n", "", Path(path).read_text(), flags=re.S)
    with tempfile.TemporaryDirectory() as tmp:
        plain = os.path.join(tmp, "plain.msh")
        Path(plain).write_text(text)
        return meshio.read(plain)


def read_mesh(path, *, z_up: bool = False) -> tuple[Mesh, np.ndarray | None, dict[str, np.ndarray]]:
    """Read what `write_mesh` wrote: ``(mesh, layer or None, curve_edges)``. Host.

    ``curve_edges`` holds every line group (curves and boundary groups; for XDMF, those
    of the facets file beside it). ``z_up=True``: the file's y is -depth (written so).

    Also reads other Gmsh/VTU/XDMF files: ``layer`` is None when the triangles carry no
    physical tags (Gmsh) or no ``layer`` cell data (VTU/XDMF); Gmsh line groups without a
    name are called ``curve_<tag>``. Triangles are re-oriented counter-clockwise.
    """
    import meshio

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshoptError(f"mesh file not found: {path}")
    try:
        m = meshio_read(path)
    except meshio.ReadError as err:  # an unknown extension or a malformed file
        raise MeshoptError(f"{path}: cannot read the mesh file: {err}") from None
    points = np.array(m.points)[:, :2]
    if z_up:
        points[:, 1] = -points[:, 1]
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
    if path.lower().endswith(".xdmf") and not curve_edges:
        curve_edges = read_facets(path)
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


def _load_curves_file(path):
    """The parsed JSON of a curves file: ``(curve items, sides or None)``; each error names the file."""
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
    sides = None
    if isinstance(data, dict) and "curves" in data:
        unknown = sorted(set(data) - {"curves", "sides"})
        if unknown:
            raise MeshoptError(f"curves file {path}: unknown key {unknown[0]!r}; the object holds 'curves' and 'sides'")
        data, sides = data["curves"], data.get("sides")
    if not isinstance(data, list) or not data:
        raise MeshoptError(f"curves file {path} must hold a non-empty list of curve objects")
    return data, sides


def read_curves(path) -> list[Curve]:
    """Curves from a JSON file (see the module notes); raises `MeshoptError` naming the
    file and the problem. Host."""
    items, _ = _load_curves_file(path)
    return [_curve_item(item, k, path) for k, item in enumerate(items)]


def _check_sides(sides, path, curves: Sequence[Curve]) -> dict[str, str]:
    """The ``"sides"`` of a curves file: keys in SIDE_KEYS, values usable as group names."""
    if not isinstance(sides, dict):
        raise MeshoptError(f"curves file {path}: 'sides' must be an object such as "
                           '{"top": "free_surface", "left": "absorbing_left"}, got ' + type(sides).__name__)
    taken = {c.name for c in curves if c.name}
    for key, name in sides.items():
        if key not in SIDE_KEYS:
            raise MeshoptError(f"curves file {path}: 'sides' key {key!r} is not one of {', '.join(SIDE_KEYS)}")
        if not isinstance(name, str) or not name or any(ch in name for ch in '"\n'):
            raise MeshoptError(f"curves file {path}: 'sides' {key!r} must be a non-empty name without quotes or "
                               f"newlines, got {name!r}")
        if name in taken:
            raise MeshoptError(f"curves file {path}: 'sides' {key!r}: {name!r} is the name of a curve; rename it")
    return dict(sides)


def read_sides(path) -> dict[str, str]:
    """The user's names for the domain's sides in a curves file (its ``"sides"`` object,
    see the module notes), ``{}`` when it has none; `MeshoptError` naming the file and the
    bad key. The names go to `boundary_groups` as ``names=``. Host."""
    items, sides = _load_curves_file(path)
    if sides is None:
        return {}
    return _check_sides(sides, path, [_curve_item(item, k, path) for k, item in enumerate(items)])


def write_curves(path, curves: Sequence[Curve], sides: Mapping[str, str] | None = None) -> None:
    """Write curves in the format `read_curves` reads (unnamed curves as ``curve_<k>``),
    with ``sides`` (`read_sides`) as ``{"curves": [...], "sides": {...}}``. Host."""
    items = [
        {"name": c.name if c.name else f"curve_{k}", "closed": bool(c.closed), "points": np.asarray(c.points).tolist()}
        for k, c in enumerate(curves)
    ]
    data = {"curves": items, "sides": _check_sides(dict(sides), path, curves)} if sides else items
    Path(path).write_text(json.dumps(data, indent=1))
