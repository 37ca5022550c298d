"""What a wave solver needs beside the triangles: the domain boundary in named groups
(free surface, absorbing sides) and a velocity per element. Host NumPy.

`boundary_groups` cuts the domain curve at its corners (vertices where it turns by more
than ``angle`` degrees, `Curve.corners`) into sides, numbered in the curve's order from
its first corner; each domain edge goes to the side of the curve segment its midpoint
projects onto. By default a side is ``free_surface`` when its mean outward normal
(length-weighted, pointing out of the mesh) points up within 45 degrees, n_z < -|n_x|
(z is depth, so up is -z): the topography or sea surface at the top; every other side is
``absorbing``. ``names`` gives each side its own name instead: a list in the curve's order,
or by the way the sides face, ``{"top": ..., "left": ..., "right": ..., "bottom": ...}``
(`side_names`; the curves file's ``"sides"``).

With an absorbing layer kept around the domain (``absorbing_layer``: its triangles), the
groups describe the outer boundary of the mesh instead: each outer edge goes to the domain
side its midpoint projects onto (the layer's left edge to the left side, ...), except the
layer's top beside the free surface (outer edges off the domain curve, facing up within 45
degrees, at most half an edge below the free surface extended level beyond its ends, `surface_line`),
which joins the free-surface side nearest it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Float, Int

from ._curves import Curve
from ._errors import MeshoptError
from ._mesh import Mesh

__all__ = [
    "boundary_groups", "element_velocity", "edge_normals", "curve_sides", "surface_line", "side_directions",
    "side_names", "free_surface_names", "SIDE_KEYS",
]

#: the keys of a ``{direction: name}`` side naming (the curves file's ``"sides"``)
SIDE_KEYS = ("top", "bottom", "left", "right")


def edge_normals(mesh: Mesh, edges: Int[np.ndarray, "k 2"], what: str = "edges") -> Float[np.ndarray, "k 2"]:
    """Outward unit normals (x, z) of mesh edges, pointing away from the triangle that
    holds each edge (for a boundary edge: out of the mesh). `MeshoptError` naming
    ``what`` for an edge that is not an edge of the mesh."""
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    n = max(mesh.n_points, 1)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ends = np.concatenate([np.c_[a, b], np.c_[b, c], np.c_[c, a]])
    third = np.concatenate([c, a, b])
    key = np.sort(ends, axis=1) @ np.array([n, 1])
    order = np.argsort(key, kind="stable")
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    want = np.sort(e, axis=1) @ np.array([n, 1])
    pos = np.searchsorted(key[order], want)
    found = (pos < len(key)) & (key[order][np.minimum(pos, len(key) - 1)] == want)
    if not found.all():
        k = int(np.flatnonzero(~found)[0])
        raise MeshoptError(f"{what}: edge {k} {e[k].tolist()} is not an edge of the mesh")
    opposite = third[order][pos]
    p, q, r = mesh.points[e[:, 0]], mesh.points[e[:, 1]], mesh.points[opposite]
    d = q - p
    normal = np.c_[d[:, 1], -d[:, 0]] / np.linalg.norm(d, axis=1)[:, None]
    inward = np.sum(normal * (r - p), axis=1) > 0
    normal[inward] *= -1
    return normal


def _side_of_segment(corners: np.ndarray, segment: np.ndarray) -> np.ndarray:
    if len(corners) == 0:
        return np.zeros(len(segment), dtype=np.int64)
    side = np.searchsorted(corners, segment, side="right") - 1
    side[side < 0] = len(corners) - 1  # before the first corner: the side that wraps round
    return side.astype(np.int64)


def _side_normals(curve: Curve, angle: float) -> tuple[Int[np.ndarray, " k"], np.ndarray]:
    """The side of each segment of a closed curve and each side's summed outward normal (s, 2)."""
    pts = curve.points
    d = np.roll(pts, -1, axis=0) - pts  # segment i: point i -> i + 1 (the closing one last)
    area = np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    outward = np.sign(area) * np.c_[d[:, 1], -d[:, 0]]  # (dz, -dx) points out of a positive loop
    corners = np.sort(curve.corners(angle))
    side = _side_of_segment(corners, np.arange(len(pts)))
    n_sides = max(len(corners), 1)
    return side, np.array([outward[side == s].sum(axis=0) for s in range(n_sides)]).reshape(-1, 2)


def curve_sides(curve: Curve, angle: float = 30.0) -> tuple[Int[np.ndarray, " k"], np.ndarray]:
    """The sides of a closed curve from its own geometry: ``(side of each segment, up)``,
    ``up[s]`` True where side s's mean outward normal points up within 45 degrees (the
    rule `boundary_groups` applies to the mesh edges). Host."""
    side, mean = _side_normals(curve, angle)
    return side, mean[:, 1] < -np.abs(mean[:, 0])


def side_directions(curve: Curve, angle: float = 30.0) -> list[str]:
    """The way each side of a closed curve faces (`curve_sides`' order): ``top``,
    ``bottom``, ``left`` or ``right``, whichever its mean outward normal is nearest (z is
    depth: ``top`` is -z; a tie between up or down and a side goes to the side, as
    SPECFEM2D's absorbing edges do). Host."""
    _, mean = _side_normals(curve, angle)
    return ["top" if nz < -abs(nx) else "bottom" if nz > abs(nx) else "right" if nx > 0 else "left"
            for nx, nz in mean.tolist()]


def side_names(curve: Curve, sides: Mapping[str, str], angle: float = 30.0) -> list[str]:
    """One name per side of a closed curve from a ``{direction: name}`` mapping (the curves
    file's ``"sides"``, keys in `SIDE_KEYS`); a side whose direction is not given keeps its
    default name (``free_surface`` facing up, else ``absorbing``). `MeshoptError` for an
    unknown key or a direction no side faces. Host."""
    facing = side_directions(curve, angle)
    for key in sides:
        if key not in SIDE_KEYS:
            raise MeshoptError(f"sides: unknown key {key!r}; use {', '.join(SIDE_KEYS)}")
        if key not in facing:
            raise MeshoptError(f"sides: no side of the domain curve faces {key} (its sides face {', '.join(facing)})")
    return [sides.get(f, "free_surface" if f == "top" else "absorbing") for f in facing]


def free_surface_names(
    curve: Curve, names: Sequence[str] | Mapping[str, str] | None, angle: float = 30.0
) -> tuple[str, ...]:
    """The boundary groups a SPECFEM2D folder puts in its free-surface file: the names of
    the sides facing up and of no other side, and ``free_surface``; never ``absorbing``. Host."""
    if names is None:
        return ("free_surface",)
    per_side = side_names(curve, names, angle) if isinstance(names, Mapping) else list(names)
    up = set(np.flatnonzero(curve_sides(curve, angle)[1]).tolist())
    top = {n for s, n in enumerate(per_side) if s in up} - {n for s, n in enumerate(per_side) if s not in up}
    return tuple(sorted((top | {"free_surface"}) - {"absorbing"}))


def surface_line(curve: Curve, angle: float = 30.0) -> tuple[Float[np.ndarray, "p 2"], Int[np.ndarray, " p"]]:
    """The free surface of a closed curve: the end points of the segments of its upward
    facing sides (`curve_sides`), sorted by x, and the side of each; empty when no side
    faces up. Host."""
    side, up = curve_sides(curve, angle)
    seg = np.flatnonzero(up[side])
    pts = curve.points
    line = np.concatenate([pts[seg], pts[(seg + 1) % len(pts)]])
    of = np.concatenate([side[seg], side[seg]])
    order = np.argsort(line[:, 0], kind="stable")
    return line[order], of[order]


def _sides(curve: Curve, mids: np.ndarray, angle: float) -> tuple[np.ndarray, int]:
    """Side index of each point (projected onto the curve) and the number of sides."""
    corners = np.sort(curve.corners(angle))
    return _side_of_segment(corners, curve.project(mids).segment), max(len(corners), 1)


def boundary_groups(
    mesh: Mesh,
    domain_curve: Curve,
    domain_edges: Int[np.ndarray, "k 2"],
    names: Sequence[str] | Mapping[str, str] | None = None,
    *,
    angle: float = 30.0,
    absorbing_layer: np.ndarray | None = None,
) -> dict[str, Int[np.ndarray, "g 2"]]:
    """The domain boundary split into named groups of edges (see the module notes). Host.

    ``domain_curve``: the closed curve that bounds the mesh; ``domain_edges``: its (k, 2)
    mesh edges (``result.curve_edges["domain"]``). ``names``: one name per side, in the
    curve's order from its first corner (turn > ``angle`` degrees; with no corner, the
    whole curve is one side), or a ``{direction: name}`` mapping (`side_names`: ``top``,
    ``bottom``, ``left``, ``right``, by the way each side faces); sides with the same
    name form one group. Returns name ->
    (g, 2) int64 edges in the order of ``domain_edges``, groups in the order of first
    appearance (default: ``free_surface`` first, then ``absorbing``); empty groups left out.
    ``absorbing_layer``: (m,) bool, the triangles of an absorbing layer kept outside the
    domain curve (``result.layer == result.layer.max()`` with
    ``InitialMeshOptions.absorbing_width``); the groups then hold the mesh's outer
    boundary edges (in `Mesh.boundary_edges` order), each side's name as without it.
    """
    if not isinstance(domain_curve, Curve) or not domain_curve.closed:
        raise MeshoptError("domain_curve must be the closed Curve that bounds the domain")
    edges = np.asarray(domain_edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0:
        raise MeshoptError("domain_edges is empty: give the mesh edges along the domain curve")
    normal = edge_normals(mesh, edges, "domain_edges")
    p, q = mesh.points[edges[:, 0]], mesh.points[edges[:, 1]]
    side, n_sides = _sides(domain_curve, 0.5 * (p + q), angle)
    layered = absorbing_layer is not None and bool(np.any(absorbing_layer))
    if names is None:
        if layered:  # the domain edges are inside the mesh now: the curve's own normals
            name_of = ["free_surface" if u else "absorbing" for u in curve_sides(domain_curve, angle)[1]]
        else:
            length = np.linalg.norm(q - p, axis=1)
            name_of = []
            for s in range(n_sides):
                mean = (normal[side == s] * length[side == s, None]).sum(axis=0)
                name_of.append("free_surface" if mean[1] < -abs(mean[0]) else "absorbing")
        first = {"free_surface": 0, "absorbing": 1}
        order = sorted(set(name_of), key=first.get)
    else:
        if isinstance(names, Mapping):
            names = side_names(domain_curve, names, angle)
        name_of = [names] if isinstance(names, str) else list(names)
        if len(name_of) != n_sides or not all(isinstance(n, str) and n for n in name_of):
            corners = domain_curve.points[np.sort(domain_curve.corners(angle))].tolist()
            raise MeshoptError(
                f"names must give {n_sides} non-empty names, one per side of the domain curve "
                f"(cut at its corners {corners}), got {list(names)!r}"
            )
        order = list(dict.fromkeys(name_of))
    if layered:
        edges, label = _outer_groups(mesh, domain_curve, edges, np.array(name_of, dtype=object), angle)
    else:
        label = np.array(name_of, dtype=object)[side]
    out = {n: edges[label == n] for n in order}
    return {n: e for n, e in out.items() if len(e)}


def _outer_groups(mesh: Mesh, curve: Curve, domain_edges: np.ndarray, name_of: np.ndarray, angle: float):
    """The mesh's outer boundary edges and the side name of each, with an absorbing layer
    (see the module notes): the side each projects onto; the layer's top beside the free
    surface takes the name of the free-surface side nearest it."""
    outer = mesh.boundary_edges().astype(np.int64)
    p, q = mesh.points[outer[:, 0]], mesh.points[outer[:, 1]]
    mid = 0.5 * (p + q)
    side, _ = _sides(curve, mid, angle)
    label = name_of[side]
    line, line_side = surface_line(curve, angle)
    if len(line):
        n = np.int64(max(mesh.n_points, 1))
        on_domain = np.isin(np.sort(outer, axis=1) @ [n, 1], np.sort(domain_edges, axis=1) @ [n, 1])
        normal = edge_normals(mesh, outer, "outer boundary")
        top = np.interp(mid[:, 0], line[:, 0], line[:, 1])
        up = normal[:, 1] < -np.abs(normal[:, 0])
        strip = ~on_domain & up & (mid[:, 1] <= top + 0.5 * np.linalg.norm(q - p, axis=1))
        nearest = np.where(mid[:, 0] <= line[:, 0].mean(), line_side[0], line_side[-1])
        label[strip] = name_of[nearest[strip]]
    return outer, label


def element_velocity(mesh: Mesh, model) -> Float[np.ndarray, " m"]:
    """The velocity model at each triangle's centroid (bilinear, `VelocityModel.sample`),
    (m,) float64 in m/s: the per-element velocity a solver takes. Host."""
    if not hasattr(model, "sample"):
        raise MeshoptError(f"model must be a VelocityModel, got {type(model).__name__}")
    centroids = np.asarray(mesh.points)[np.asarray(mesh.triangles)].mean(axis=1)
    return np.asarray(model.sample(centroids), dtype=np.float64)
