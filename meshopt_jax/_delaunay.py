"""Delaunay triangulations on the host: Qhull's (SciPy), and a compiled flip repair.

`triangulate` is ``scipy.spatial.Delaunay`` (Qhull) with every triangle turned
counter-clockwise and the (near) zero-area ones dropped. `repair` makes the Delaunay
triangulation of points that moved a little since a valid triangulation of them was
made: Lawson's flips (an edge whose opposite vertex lies inside the circumcircle of the
other triangle is flipped; compiled, `_lawson`), which end on a locally, hence globally,
Delaunay triangulation of the same points (Lawson 1977; the same triangles as Qhull's up
to cocircular ties). It returns None where a triangle turned over or flattened, and the
caller then triangulates afresh (`_initial`: a compiled insertion, or Qhull).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int
from scipy.spatial import Delaunay

from ._lawson import all_proper, lawson_flips, neighbours
from ._mesh import signed_areas_host

__all__ = ["triangulate", "repair"]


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


def repair(
    p: Float[np.ndarray, "n 2"], tri: Int[np.ndarray, "m 3"], tol: float = 1e-12, rtol: float = 1e-10,
    max_flips: int | None = None, with_neighbours: bool = False, nbr: Int[np.ndarray, "m 3"] | None = None,
):
    """The Delaunay triangulation of ``p`` from ``tri``, a triangulation of the same
    points made before they moved, by Lawson's flips (`_lawson`, compiled); None where
    ``tri`` no longer is a valid triangulation of ``p`` (a triangle of area under ``rtol``
    of its longest edge squared, or turned over) or the flips did not end within
    ``max_flips`` (default ten per triangle). With ``with_neighbours``, ``(triangles,
    neighbours)`` (`_lawson`'s table, edge k from corner k to k + 1) or None; ``nbr``, that
    table of ``tri`` if the caller has it (it is not changed).

    An edge flips where the far vertex lies inside the other triangle's circumcircle by
    more than ``tol`` (scaled by the fourth power of the local length, so that one
    tolerance fits every size) and both new triangles are counter-clockwise.
    """
    tri = np.array(tri, dtype=np.int64)
    x, z = np.ascontiguousarray(p[:, 0], np.float64), np.ascontiguousarray(p[:, 1], np.float64)
    if not all_proper(x, z, tri, rtol):
        return None
    nbr = neighbours(tri, len(p)) if nbr is None else np.array(nbr, dtype=np.int64)
    limit = 10 * len(tri) if max_flips is None else int(max_flips)
    if lawson_flips(x, z, tri, nbr, tol, limit) < 0:
        return None
    return (tri, nbr) if with_neighbours else tri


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
