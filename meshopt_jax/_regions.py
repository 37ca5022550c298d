"""Regions of the mesh (host, NumPy): layer tags between the curves and trimming to the domain.

The chain edges of the curves (`_conform`) cut the triangles of the padded box into
connected regions, the layers a wave solver assigns materials to; the triangles whose
centroid lies outside the closed domain curve are then removed (thesis figure 5-9).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Int
from matplotlib.path import Path
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ._conform import chain_edges
from ._curves import Curve
from ._errors import MeshoptError
from ._flips import interior_edges
from ._mesh import Mesh

__all__ = ["layers", "renumber_layers", "inside_domain", "trim", "edges_in"]


def layers(mesh: Mesh, chains: dict[str, Int[np.ndarray, " c"]]) -> Int[np.ndarray, " m"]:
    """Region label per triangle: connected components of the triangles with every chain
    edge cut, numbered by mean depth of their centroids (host)."""
    tri = mesh.triangles
    m = len(tri)
    e = np.sort(tri[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(m), 3)
    key = e[:, 0].astype(np.int64) * mesh.n_points + e[:, 1]
    cut = set()
    for name, chain in chains.items():
        for a, b in chain_edges(chain).tolist():
            cut.add(min(a, b) * mesh.n_points + max(a, b))
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = ks[1:] == ks[:-1]
    if cut:
        same &= ~np.isin(ks[1:], np.fromiter(cut, np.int64))
    a, b = owner[order][:-1][same], owner[order][1:][same]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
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
    t1, k1, t2, k2 = interior_edges(mesh.triangles)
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


def inside_domain(mesh: Mesh, domain: Curve) -> np.ndarray:
    """``(m,)`` bool: the triangles whose centroid lies inside the closed domain curve (host)."""
    return Path(domain.loop_points()).contains_points(mesh.points[mesh.triangles].mean(axis=1))


def trim(mesh: Mesh, domain: Curve) -> tuple[Mesh, np.ndarray, np.ndarray]:
    """Remove the triangles whose centroid lies outside the closed domain curve (figure 5-9).

    Returns ``(mesh, kept_triangles, vertex_map)``; ``vertex_map[old]`` is the new index
    or -1 for a dropped vertex.
    """
    kept = np.flatnonzero(inside_domain(mesh, domain))
    if len(kept) == 0:
        raise MeshoptError(
            f"no triangle lies inside the domain curve {domain.name!r}: the mesh must cover the "
            "domain (the first closed curve of curves)"
        )
    used = np.unique(mesh.triangles[kept])
    vmap = np.full(mesh.n_points, -1, np.int64)
    vmap[used] = np.arange(len(used))
    return Mesh(mesh.points[used], vmap[mesh.triangles[kept]]), kept, vmap


def edges_in(chains: dict[str, np.ndarray], vertex_map: np.ndarray) -> dict[str, np.ndarray]:
    """Chain edges renumbered by ``vertex_map``, dropping edges that lost a vertex."""
    out = {}
    for name, chain in chains.items():
        e = vertex_map[chain_edges(chain)]
        out[name] = e[(e >= 0).all(axis=1)].astype(np.int32)
    return out
