"""SPECFEM2D external-mesh export: each triangle split into three quadrilaterals. Host.

SPECFEM2D takes 4-node quadrilaterals only. Each triangle (a, b, c) is cut through its
centroid g and its edge midpoints into the quads (a, m_ab, g, m_ca), (b, m_bc, g, m_ab),
(c, m_ca, g, m_bc); a midpoint is one node shared by the two triangles of its edge, so
the quad mesh is conforming, and every triangle edge (curves and boundary included) is two
quad edges. Nodes: the n vertices, then one per edge (sorted as `Mesh.edges`), then one
per triangle. An equilateral triangle gives quads with angles 60, 90, 120, 90 degrees.

The files (`write_specfem2d`), as SPECFEM2D's ``read_external_mesh`` reads them: the
user manual, doc/USER_MANUAL/03_mesh_generation.tex ("read_external_mesh"), and
src/meshfem2D/read_external_mesh_files.F90 (``read_external_mesh_file``,
``read_external_mesh_nodes_coords``, ``read_external_materials_file``,
``read_external_acoustic_surface``, ``read_external_abs_surface``); all ids 1-based:

* ``nodes_coords_file``: the node count, then ``x z`` per line, z up (z = -depth, as
  SPECFEM2D's z axis points up);
* ``mesh_file``: the element count, then 4 node ids per quad, counter-clockwise in (x, z);
* ``materials_file``: one material number per element (layer + 1), no count line;
* ``free_surface_file``: the edge count, then ``element 2 node1 node2`` per edge;
* ``absorbing_surface_file``: the edge count, then ``element 2 node1 node2 type`` with
  type 1 bottom, 2 right, 3 top, 4 left: the side of the model the edge's outward normal
  faces most (|n_x| >= |n_z|: right or left);
* ``materials_velocity.txt`` (ours, for the Par_file's material lines): per material its
  number, the layer, the median element velocity of the layer (m/s) and its element count.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Float, Int

from ._boundary import edge_normals
from ._errors import MeshoptError
from ._files import atomic_folder
from ._mesh import Mesh

__all__ = ["triangles_to_quads", "quad_quality", "quad_report", "write_specfem2d", "SPECFEM2D_FILES", "SKEWNESS_LIMIT"]

#: equiangle skewness (largest departure of a corner from 90 degrees, over 90) at which
#: SPECFEM3D's check_mesh_quality calls a mesh bad ("max skewness >= 0.75"): corners
#: outside (22.5, 157.5) degrees. SPECFEM2D checks no angles; it is the same method.
SKEWNESS_LIMIT = 0.75

SPECFEM2D_FILES = (
    "nodes_coords_file", "mesh_file", "materials_file", "free_surface_file", "absorbing_surface_file",
    "materials_velocity.txt",
)


def _edge_ids(mesh: Mesh, ends: np.ndarray) -> np.ndarray:
    """Index in `Mesh.edges` of each (k, 2) vertex pair (all are edges of the mesh)."""
    n = max(mesh.n_points, 1)
    key = mesh.edges().astype(np.int64) @ np.array([n, 1])
    return np.searchsorted(key, np.sort(ends, axis=1).astype(np.int64) @ np.array([n, 1]))


def triangles_to_quads(mesh: Mesh) -> tuple[Float[np.ndarray, "N 2"], Int[np.ndarray, "q 4"]]:
    """``(nodes, quads)``: the quad mesh of the module notes, in the mesh's (x, z = depth)
    frame, quads counter-clockwise there like the triangles; quad 3t + k is at corner k of
    triangle t. N = n_vertices + n_edges + n_triangles. Host."""
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    pts = np.asarray(mesh.points)
    edges = mesh.edges().astype(np.int64)
    n, n_e = mesh.n_points, len(edges)
    nodes = np.vstack([pts, pts[edges].mean(axis=1), pts[tri].mean(axis=1)])
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    m_ab, m_bc, m_ca = (n + _edge_ids(mesh, np.c_[u, v]) for u, v in ((a, b), (b, c), (c, a)))
    g = n + n_e + np.arange(len(tri))
    quads = np.stack([np.c_[a, m_ab, g, m_ca], np.c_[b, m_bc, g, m_ab], np.c_[c, m_ca, g, m_bc]], axis=1)
    return nodes, quads.reshape(-1, 4)


def quad_quality(nodes: Float[np.ndarray, "N 2"], quads: Int[np.ndarray, "q 4"]) -> dict[str, np.ndarray]:
    """Per quad: ``min_angle`` and ``max_angle`` (interior angles, degrees) and
    ``scaled_jacobian`` (the least sine of a corner angle: 1 for a rectangle, <= 0 for a
    corner that folds over). Orientation-free: a clockwise quad is measured as its mirror. Host."""
    p = np.asarray(nodes)[np.asarray(quads)]  # (q, 4, 2)
    prev, nxt = np.roll(p, 1, axis=1) - p, np.roll(p, -1, axis=1) - p
    cross = nxt[..., 0] * prev[..., 1] - nxt[..., 1] * prev[..., 0]
    dot = np.sum(nxt * prev, axis=-1)
    sign = np.where(cross.sum(axis=1) >= 0, 1.0, -1.0)[:, None]
    ang = np.degrees(np.arctan2(sign * cross, dot)) % 360.0
    norms = np.linalg.norm(nxt, axis=-1) * np.linalg.norm(prev, axis=-1)
    return {
        "min_angle": ang.min(axis=1),
        "max_angle": ang.max(axis=1),
        "scaled_jacobian": (sign * cross / norms).min(axis=1),
    }


def quad_report(nodes: Float[np.ndarray, "N 2"], quads: Int[np.ndarray, "q 4"]) -> dict:
    """The quads' quality for the command line's report (`quad_quality`): their count,
    ``scaled_jacobian`` min and mean, the smallest and largest corner angle (degrees), the
    largest equiangle skewness and the count of quads beyond `SKEWNESS_LIMIT`, i.e. with a
    corner outside (22.5, 157.5) degrees. Plain floats and ints (JSON). Host."""
    qq = quad_quality(nodes, quads)
    skew = np.maximum(qq["max_angle"] - 90.0, 90.0 - qq["min_angle"]) / 90.0  # (q,)
    lo, hi = 90.0 * (1.0 - SKEWNESS_LIMIT), 90.0 * (1.0 + SKEWNESS_LIMIT)
    return {
        "count": int(len(skew)),
        "scaled_jacobian": {"min": float(qq["scaled_jacobian"].min()), "mean": float(qq["scaled_jacobian"].mean())},
        "angles": {"min": float(qq["min_angle"].min()), "max": float(qq["max_angle"].max())},
        "skewness_max": float(skew.max()),
        f"outside_{lo:g}_{hi:g}": int(np.sum(skew >= SKEWNESS_LIMIT)),
    }


def _surface_lines(mesh: Mesh, holder_of, edges: np.ndarray, absorbing: bool, what: str) -> list[str]:
    """The lines of a free-surface or absorbing file for triangle edges: each edge as its
    two quad edges (vertex - midpoint, midpoint - vertex), ids 1-based."""
    if len(edges) == 0:
        return ["0"]
    normal = edge_normals(mesh, edges, what)
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    n = mesh.n_points
    mid = n + _edge_ids(mesh, edges)
    # the triangle holding each edge and the corner index of each end in it
    holder = holder_of(edges)
    corner_u = np.argmax(tri[holder] == edges[:, :1], axis=1)
    corner_v = np.argmax(tri[holder] == edges[:, 1:], axis=1)
    kind = np.where(np.abs(normal[:, 0]) >= np.abs(normal[:, 1]),
                    np.where(normal[:, 0] > 0, 2, 4), np.where(normal[:, 1] < 0, 3, 1))  # z depth: -z is top
    lines = [str(2 * len(edges))]
    for e in range(len(edges)):
        for corner, node in ((corner_u[e], edges[e, 0]), (corner_v[e], edges[e, 1])):
            row = [3 * holder[e] + corner + 1, 2, node + 1, mid[e] + 1] + ([kind[e]] if absorbing else [])
            lines.append(" ".join(str(int(v)) for v in row))
    return lines


def _holder(mesh: Mesh):
    """A function: (k, 2) edges -> the triangle holding each (the first one found)."""
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    n = max(mesh.n_points, 1)
    ends = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(ends, axis=1) @ np.array([n, 1])
    order = np.argsort(key, kind="stable")
    owner = np.tile(np.arange(len(tri)), 3)[order]

    def find(edges):
        return owner[np.searchsorted(key[order], np.sort(edges, axis=1) @ np.array([n, 1]))]

    return find


def _materials(layer: np.ndarray, velocity: np.ndarray) -> list[str]:
    lines = ["# material layer vp_median_m_s n_triangles  (Par_file: model_number 1 rho Vp Vs 0 0 QKappa Qmu 0 0 0 0 0 0)"]
    for k in range(int(layer.max()) + 1 if len(layer) else 0):
        v = velocity[layer == k]
        vp = f"{float(np.median(v)):.6g}" if len(v) else "nan"
        lines.append(f"{k + 1} {k} {vp} {len(v)}")
    return lines


def _check(mesh: Mesh, layer, velocity, boundary) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    m = mesh.n_triangles
    lay = np.asarray(layer)
    if lay.shape != (m,) or not np.issubdtype(lay.dtype, np.integer) or (m and lay.min() < 0):
        raise MeshoptError(f"layer must be {m} integers >= 0 (one per triangle), got shape {lay.shape}")
    vel = np.asarray(velocity)
    if vel.shape != (m,) or not np.issubdtype(vel.dtype, np.number) or not np.all(np.isfinite(vel)):
        raise MeshoptError(f"velocity must be {m} finite numbers (one per triangle), got shape {vel.shape}")
    if not isinstance(boundary, Mapping):
        raise MeshoptError("boundary must be a dict of group name -> (k, 2) edges (boundary_groups)")
    groups = {}
    for name, e in boundary.items():
        arr = np.asarray(e, dtype=np.int64).reshape(-1, 2)
        if arr.size and (arr.min() < 0 or arr.max() >= mesh.n_points):
            raise MeshoptError(f"boundary[{name!r}] has a vertex index outside [0, {mesh.n_points - 1}]")
        groups[name] = arr
    return lay.astype(np.int64), vel.astype(np.float64), groups


def write_specfem2d(
    directory,
    mesh: Mesh,
    *,
    layer: Int[np.ndarray, " m"],
    velocity: Float[np.ndarray, " m"],
    boundary: Mapping[str, Int[np.ndarray, "k 2"]],
    free_surface: Sequence[str] = ("free_surface",),
) -> dict[str, str]:
    """Write the SPECFEM2D external-mesh files into ``directory`` (made if its parent
    exists; see the module notes). ``boundary``: group name -> (k, 2) triangle edges
    (`boundary_groups`); the groups named in ``free_surface`` go to the free-surface file,
    all others to the absorbing file. Each file is renamed into place whole. Returns the
    file name -> path. Host."""
    lay, vel, groups = _check(mesh, layer, velocity, boundary)
    directory = os.fspath(directory)
    if not os.path.isdir(directory):
        parent = os.path.dirname(os.path.abspath(directory))
        if not os.path.isdir(parent):
            raise MeshoptError(f"directory {directory}: its parent folder {parent} does not exist")
        os.makedirs(directory, exist_ok=True)
    nodes, quads = triangles_to_quads(mesh)
    # SPECFEM2D's z points up: z = -depth mirrors the quads, so reverse their order to keep them counter-clockwise
    z_up = np.c_[nodes[:, 0], -nodes[:, 1]]
    quads = quads[:, ::-1]
    empty = np.zeros((0, 2), dtype=np.int64)
    free = np.concatenate([groups[n] for n in groups if n in free_surface] or [empty])
    absorb = np.concatenate([groups[n] for n in groups if n not in free_surface] or [empty])
    holder = _holder(mesh)
    texts = {
        "nodes_coords_file": [str(len(z_up))] + [f"{x!r} {z!r}" for x, z in z_up.tolist()],
        "mesh_file": [str(len(quads))] + [" ".join(str(v + 1) for v in q) for q in quads.tolist()],
        "materials_file": [str(k + 1) for k in np.repeat(lay, 3).tolist()],
        "free_surface_file": _surface_lines(mesh, holder, free, False, "boundary (free surface)"),
        "absorbing_surface_file": _surface_lines(mesh, holder, absorb, True, "boundary (absorbing)"),
        "materials_velocity.txt": _materials(lay, vel),
    }
    with atomic_folder(directory) as tmp:
        for name, lines in texts.items():
            with open(os.path.join(tmp, name), "w") as f:
                f.write("\n".join(lines) + "\n")
    return {name: os.path.join(directory, name) for name in texts}
