"""Delaunay triangulations on the host (NumPy/SciPy): Qhull's, and a flip repair.

`triangulate` is ``scipy.spatial.Delaunay`` (Qhull) with every triangle turned
counter-clockwise and the (near) zero-area ones dropped. `repair` makes the Delaunay
triangulation of points that moved a little since a valid triangulation of them was
made: Lawson's flips (an edge whose opposite vertex lies inside the circumcircle of the
other triangle is flipped, rounds of independent flips, vectorised), which end on a
locally, hence globally, Delaunay triangulation of the same points (Lawson 1977; the
same triangles as Qhull's up to cocircular ties). Measured on the initial mesh of model2
at 1.4e6 triangles: Qhull 5-7 s, a repair after the last DistMesh steps well under a
second. It returns None where a triangle turned over or flattened, and the caller then
asks Qhull.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int
from scipy.spatial import Delaunay

from ._mesh import interior_edges, signed_areas_host

__all__ = ["triangulate", "repair", "unique_edges"]


def unique_edges(tri: Int[np.ndarray, "m 3"], n: int) -> Int[np.ndarray, "e 2"]:
    """Each edge of the triangles once, as (lower, higher) vertex index (host)."""
    a = tri.reshape(-1).astype(np.int64)
    b = np.roll(tri, -1, axis=1).reshape(-1).astype(np.int64)
    key = np.sort(np.minimum(a, b) * n + np.maximum(a, b))  # a sort: np.unique took 4x longer here
    key = key[np.r_[True, key[1:] != key[:-1]]]
    return np.column_stack([key // n, key % n])


def _orient_clean(p: np.ndarray, tri: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """Host: flip clockwise triangles, drop triangles with area below rtol * (longest edge)^2."""
    s = signed_areas_host(p, tri)
    flip = s < 0
    tri = tri.copy()
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri[np.abs(s) > rtol * _longest_squared(p, tri)]


def _longest_squared(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    return np.maximum.reduce([(v - u)[:, 0] ** 2 + (v - u)[:, 1] ** 2 for u, v in ((a, b), (b, c), (c, a))])


def triangulate(p: Float[np.ndarray, "n 2"]) -> Int[np.ndarray, "m 3"]:
    """Qhull's Delaunay triangles of ``p``, counter-clockwise, (near) zero-area ones dropped."""
    return _orient_clean(p, Delaunay(p).simplices.astype(np.int64))


def _incircle(p: np.ndarray, a, b, c, d) -> np.ndarray:
    """> 0 where d lies inside the circle through the counter-clockwise a, b, c, scaled
    by the fourth power of the local length so that one tolerance fits every size."""
    ad, bd, cd = p[a] - p[d], p[b] - p[d], p[c] - p[d]  # (e, 2) each
    la, lb, lc = (u[:, 0] ** 2 + u[:, 1] ** 2 for u in (ad, bd, cd))
    det = (
        la * (bd[:, 0] * cd[:, 1] - bd[:, 1] * cd[:, 0])
        - lb * (ad[:, 0] * cd[:, 1] - ad[:, 1] * cd[:, 0])
        + lc * (ad[:, 0] * bd[:, 1] - ad[:, 1] * bd[:, 0])
    )
    return det / np.maximum(la + lb + lc, 1e-300) ** 2


def _flip_round(p, tri, edges, tol: float) -> np.ndarray:
    """One round of independent Delaunay flips on the interior ``edges`` of ``tri``
    (changed in place); returns the vertices of the flipped quads."""
    t1, k1, t2, k2 = edges  # t1's edge k1 (corner k1 to k1 + 1) is t2's edge k2
    a, b = tri[t1, k1], tri[t1, (k1 + 1) % 3]
    c, d = tri[t1, (k1 + 2) % 3], tri[t2, (k2 + 2) % 3]
    gain = _incircle(p, a, b, c, d)
    new1, new2 = np.stack([a, d, c], axis=1), np.stack([d, b, c], axis=1)  # (e, 3)
    cand = np.flatnonzero(gain > tol)
    cand = cand[(signed_areas_host(p, new1[cand]) > 0) & (signed_areas_host(p, new2[cand]) > 0)]
    if len(cand) == 0:
        return np.zeros(0, np.int64)
    # each triangle takes its worst edge: an edge flips where it is that of both triangles
    cand = cand[np.argsort(-gain[cand], kind="stable")]  # largest gain first
    owner = np.stack([t1[cand], t2[cand]], axis=1).reshape(-1)  # (2c,) in that order
    first = np.full(len(tri), len(owner), np.int64)
    np.minimum.at(first, owner, np.arange(len(owner)))  # each triangle's largest gain
    rank = np.arange(len(cand))
    chosen = cand[(first[t1[cand]] // 2 == rank) & (first[t2[cand]] // 2 == rank)]
    tri[t1[chosen]], tri[t2[chosen]] = new1[chosen], new2[chosen]
    return np.concatenate([a[chosen], b[chosen], c[chosen], d[chosen]])


def repair(
    p: Float[np.ndarray, "n 2"], tri: Int[np.ndarray, "m 3"], tol: float = 1e-12, rtol: float = 1e-10,
    max_rounds: int = 200,
) -> Int[np.ndarray, "m 3"] | None:
    """The Delaunay triangulation of ``p`` from ``tri``, a triangulation of the same
    points made before they moved, by Lawson's flips; None where ``tri`` no longer is a
    valid triangulation of ``p`` (a triangle of area under ``rtol`` of its longest edge
    squared, or turned over) or the flips did not end in ``max_rounds`` rounds.

    After the first round only the edges at a flipped quad's vertices are tested again:
    the triangles holding such a vertex hold every edge a flip can have changed.
    """
    tri = np.array(tri, dtype=np.int64)
    if np.any(signed_areas_host(p, tri) <= rtol * _longest_squared(p, tri)):
        return None
    sub = np.arange(len(tri))
    for _ in range(max_rounds):
        local = tri[sub]
        t1, k1, t2, k2 = interior_edges(local)
        moved = _flip_round(p, local, (t1, k1, t2, k2), tol)
        if len(moved) == 0:
            return tri
        tri[sub] = local
        dirty = np.zeros(len(p), bool)
        dirty[moved] = True
        sub = np.flatnonzero(dirty[tri].any(axis=1))
    return None


def _inside_any(p, cavity, x, k: int = 10) -> np.ndarray:
    """Whether each point ``x (q, 2)`` lies inside one of the triangles ``cavity (c, 3)``
    (tested against the k whose centroids are nearest)."""
    from scipy.spatial import cKDTree

    k = min(k, len(cavity))
    _, near = cKDTree(p[cavity].mean(axis=1)).query(x, k=k)
    near = near.reshape(len(x), k)
    a, b, c = (p[cavity[near, i]] for i in range(3))  # (q, k, 2) each

    def cross(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])

    y = x[:, None, :]
    return ((cross(a, b, y) > 0) & (cross(b, c, y) > 0) & (cross(c, a, y) > 0)).any(axis=1)


def remove_vertices(
    p: Float[np.ndarray, "n 2"], tri: Int[np.ndarray, "m 3"], gone: np.ndarray
) -> Int[np.ndarray, "m2 3"] | None:
    """The Delaunay triangles of ``p`` without the vertices ``gone (n,) bool``, from the
    Delaunay triangles ``tri`` of all of them; the removed vertices are left unused.

    Only the triangles at a removed vertex change: the hole they leave is tiled by the
    Delaunay triangles of its rim vertices that lie inside it (the rim's edges stay
    Delaunay, so no such triangle crosses them). None where the new triangles do not
    cover the hole's area (the caller then asks Qhull).
    """
    hit = gone[tri].any(axis=1)
    cavity = tri[hit]  # (c, 3)
    if len(cavity) == 0:
        return tri
    rim = np.unique(cavity[~gone[cavity]])
    if len(rim) < 3:
        return None
    local = rim[triangulate(p[rim])]  # (l, 3) in the numbering of p
    new = local[_inside_any(p, cavity, p[local].mean(axis=1))]
    hole = signed_areas_host(p, cavity).sum()
    if not np.isclose(signed_areas_host(p, new).sum(), hole, rtol=1e-9, atol=0.0):
        return None
    return np.concatenate([tri[~hit], new])
