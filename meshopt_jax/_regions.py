"""Regions of the mesh (host, NumPy): layer tags between the curves and trimming to the domain.

The chain edges of the curves (`_conform`) cut the triangles of the padded box into
connected regions, the layers a wave solver assigns materials to; the triangles whose
centroid lies outside the closed domain curve are then removed (thesis figure 5-9), or,
with an absorbing layer (``InitialMeshOptions.absorbing_width``), kept where they lie
within that distance of the curve beside or below the domain (`absorbing_layer`).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Int
from matplotlib.path import Path
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ._boundary import surface_line
from ._conform import chain_edges
from ._curves import Curve
from ._errors import MeshoptError
from ._mesh import Mesh, radius_ratios_host

__all__ = ["layers", "renumber_layers", "inside_domain", "absorbing_layer", "trim", "edges_in"]


def layers(mesh: Mesh, chains: dict[str, Int[np.ndarray, " c"]]) -> Int[np.ndarray, " m"]:
    """Region label per triangle: connected components of the triangles with every chain
    edge cut, numbered by mean depth of their centroids (host)."""
    tri = mesh.triangles
    m = len(tri)
    n = np.int64(mesh.n_points)
    # Neighbouring triangles from the mesh's cached interior edges, less the chain edges.
    t1, k1, t2, _ = mesh.interior_edges()
    i, j = tri[t1, k1].astype(np.int64), tri[t1, (k1 + 1) % 3].astype(np.int64)
    cut = [np.sort(chain_edges(chain), axis=1).astype(np.int64) for chain in chains.values()]
    cut = np.concatenate([c[:, 0] * n + c[:, 1] for c in cut]) if cut else np.zeros(0, np.int64)
    keep = ~np.isin(np.minimum(i, j) * n + np.maximum(i, j), cut)
    graph = coo_matrix((np.ones(int(keep.sum())), (t1[keep], t2[keep])), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    return _by_depth(labels, mesh)


def _by_depth(labels: np.ndarray, mesh: Mesh) -> np.ndarray:
    zc = mesh.points[mesh.triangles, 1].mean(axis=1)
    uniq, inv = np.unique(labels, return_inverse=True)
    depth = np.bincount(inv, zc) / np.bincount(inv)
    rank = np.empty(len(uniq), np.int32)
    rank[np.argsort(depth, kind="stable")] = np.arange(len(uniq))
    return rank[inv].astype(np.int32)


def renumber_layers(layer: np.ndarray, mesh: Mesh, min_triangles: int = 3) -> np.ndarray:
    """Consecutive layer numbers, top down, after triangles were removed (host).

    A region of fewer than ``min_triangles`` triangles (a corner cut off where two chains
    meet, below the mesh's resolution) joins the neighbouring layer it shares most edges with.
    """
    if not len(layer):
        return layer.astype(np.int32)
    layer = np.asarray(layer).copy()
    t1, _, t2, _ = mesh.interior_edges()
    for _ in range(4):
        counts = np.bincount(layer)
        small = np.flatnonzero((counts > 0) & (counts < min_triangles))
        if len(small) == 0 or len(small) == np.count_nonzero(counts):
            break
        for lab in small.tolist():
            mine = layer == lab
            a = np.r_[layer[t2][mine[t1]], layer[t1][mine[t2]]]
            a = a[a != lab]
            if len(a):
                layer[mine] = np.bincount(a).argmax()
    return _by_depth(layer, mesh)


# from this many triangles the centroid test is compiled (`_mesh`'s threshold for its
# measures: runs below it, the main job's among them, never compile it)
_COMPILED_CENTROIDS = 20_000


def inside_domain(mesh: Mesh, domain: Curve) -> np.ndarray:
    """``(m,)`` bool: the triangles whose centroid lies inside the closed domain curve
    (host; from 2e4 triangles by the compiled banded test, `_point_in_polygon`, which
    gives matplotlib's answers: 0.92 s -> 0.12 s for model2's 1.4e6 centroids at 1e6 against its 204 points)."""
    if mesh.n_triangles >= _COMPILED_CENTROIDS:
        from ._point_in_polygon import contains_centroids

        return contains_centroids(domain.loop_points(), mesh.points, mesh.triangles)
    return Path(domain.loop_points()).contains_points(mesh.points[mesh.triangles].mean(axis=1))


def absorbing_layer(mesh: Mesh, domain: Curve, width: float, inside: np.ndarray | None = None) -> np.ndarray:
    """``(m,)`` bool: the triangles of an absorbing layer ``width`` metres wide around the
    domain, padding its sides and bottom only (as SeismicMesh pads a domain): centroid
    outside the domain curve, within ``width`` of it, and not above its free surface (the
    upward-facing sides, `_boundary.surface_line`, extended level beyond their ends; a
    curve with no such side is padded all round). A triangle with no edge shared with the
    domain or the rest of the layer is left out (host)."""
    inside = inside_domain(mesh, domain) if inside is None else inside
    if not width > 0:
        return np.zeros(len(inside), dtype=bool)
    c = mesh.points[mesh.triangles].mean(axis=1)
    keep = ~inside
    keep[keep] = domain.project(c[keep]).distance <= width
    line, _ = surface_line(domain)
    if len(line):
        keep &= c[:, 1] >= np.interp(c[:, 0], line[:, 0], line[:, 1])
    nb = mesh.neighbours()
    for _ in range(3):  # drop layer triangles joined to the kept mesh by a vertex at most
        kept = inside | keep
        lonely = keep & ~np.any((nb >= 0) & kept[np.maximum(nb, 0)], axis=1)
        if not lonely.any():
            break
        keep &= ~lonely
    return keep


def trim(mesh: Mesh, domain: Curve, width: float = 0.0) -> tuple[Mesh, np.ndarray, np.ndarray]:
    """Remove the triangles whose centroid lies outside the closed domain curve (figure 5-9),
    except, with ``width`` > 0, those of the absorbing layer around it (`absorbing_layer`).

    Returns ``(mesh, kept_triangles, vertex_map)``; ``vertex_map[old]`` is the new index
    or -1 for a dropped vertex. The domain's triangles and vertices come first, numbered as
    without the layer; the layer's follow.
    """
    inside = inside_domain(mesh, domain)
    kept = np.flatnonzero(inside)
    if len(kept) == 0:
        raise MeshoptError(
            f"no triangle lies inside the domain curve {domain.name!r}: the mesh must cover the "
            "domain (the first closed curve of curves)"
        )
    extra = np.flatnonzero(absorbing_layer(mesh, domain, width, inside))
    used = np.unique(mesh.triangles[kept])
    more = np.setdiff1d(np.unique(mesh.triangles[extra]), used) if len(extra) else np.zeros(0, np.int64)
    vmap = np.full(mesh.n_points, -1, np.int64)
    vmap[used] = np.arange(len(used))
    vmap[more] = len(used) + np.arange(len(more))
    kept = np.concatenate([kept, extra])
    cut = Mesh(mesh.points[np.concatenate([used, more])], vmap[mesh.triangles[kept]])
    return (cut if len(extra) else onto_domain(cut, domain)), kept, vmap


# boundary vertices outside the domain by at most this fraction of the median boundary
# edge are put on it: a vertex the chains skipped ends up to 0.01 scl outside (0.40 m on
# model2, seed 1); farther ones are left for the status to report
_ONTO = 0.05


def onto_domain(mesh: Mesh, domain: Curve) -> Mesh:
    """``mesh`` with its boundary vertices that lie just outside the domain curve moved onto
    it, each move kept only where no triangle of the vertex loses more than a tenth of its
    radius ratio (host; the triangles are unchanged)."""
    b = np.flatnonzero(mesh.boundary_vertices())
    outside = b[~Path(domain.loop_points()).contains_points(mesh.points[b])]
    if not len(outside):
        return mesh
    edges = mesh.boundary_edges()
    p = mesh.points
    scale = float(np.median(np.linalg.norm(p[edges[:, 0]] - p[edges[:, 1]], axis=1)))
    proj = domain.project(p[outside])
    near = (proj.distance > 0) & (proj.distance <= _ONTO * scale)
    if not near.any():
        return mesh
    moved = p.copy()
    moved[outside[near]] = proj.points[near]
    before, after = radius_ratios_host(p, mesh.triangles), radius_ratios_host(moved, mesh.triangles)
    worse = after < 0.9 * before  # (m,)
    undo = np.isin(outside[near], mesh.triangles[worse])
    moved[outside[near][undo]] = p[outside[near][undo]]
    return Mesh(moved, mesh.triangles)


def edges_in(chains: dict[str, np.ndarray], vertex_map: np.ndarray) -> dict[str, np.ndarray]:
    """Chain edges renumbered by ``vertex_map``, dropping edges that lost a vertex."""
    out = {}
    for name, chain in chains.items():
        e = vertex_map[chain_edges(chain)]
        out[name] = e[(e >= 0).all(axis=1)].astype(np.int32)
    return out
