"""Delaunay triangulations compiled for the host (Numba): adjacency, Lawson's flips, insertion.

`_delaunay.repair` makes the Delaunay triangulation of points that moved a little since a
valid triangulation of them was made. In NumPy it ran rounds of independent flips, each
round sorting every edge of the mesh again: 0.8 s a repair at 1e6 triangles, ten of
them per initial mesh (0.04 s here, with the neighbours kept from the last repair). Here one pass builds each triangle's neighbours, a stack holds the
edges still to test (all of them at first, then the four outer edges of each flipped
quad), and a flip updates the two triangles and their neighbours in place (Lawson 1977:
it ends on the Delaunay triangulation of the same points, up to cocircular ties).

`insert_delaunay` triangulates from scratch by Bowyer-Watson insertion (each point's
cavity of triangles whose circumcircle holds it, found by a walk from the last one and
re-tiled as a fan), for the initial mesh's first Delaunay: 0.46 s against Qhull's 3.7 s
for 5e5 Morton-sorted random points (the 2-core AMD EPYC). Its enclosing triangle is
finite, so on a general point set a few hull triangles can be missing (37 of 1e6 there);
the initial mesh's hull is its box, and the caller checks that the triangles cover it.

Edge ``k`` of triangle ``t`` runs from corner ``k`` to corner ``k + 1``; ``nbr[t, k]`` is
the triangle across it, -1 on the hull.
"""

from __future__ import annotations

import numba
import numpy as np
from jaxtyping import Int

__all__ = ["neighbours", "all_proper", "lawson_flips", "mesh_edges", "insert_delaunay"]

# the most triangles one insertion may re-tile (a well-spaced point set needs under 20)
_CAVITY = 4096


@numba.njit(cache=True, parallel=True)
def neighbours(tri, n):  # pragma: no cover - compiled
    """``nbr (m, 3)``: the triangle across each edge of ``tri (m, 3)`` (vertices < n), -1 on the hull."""
    m = len(tri)
    start = np.zeros(n + 1, np.int64)
    for t in range(m):
        for k in range(3):
            start[tri[t, k] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    around = np.empty(3 * m, np.int64)  # the triangles at each vertex, CSR by start
    for t in range(m):
        for k in range(3):
            v = tri[t, k]
            around[fill[v]] = t
            fill[v] += 1
    nbr = np.full((m, 3), -1, np.int64)
    for t in numba.prange(m):
        for k in range(3):
            a, b = tri[t, k], tri[t, (k + 1) % 3]
            for s in range(start[b], start[b + 1]):  # a triangle at b with the edge b -> a
                u = around[s]
                if u == t:
                    continue
                j = 0 if tri[u, 0] == b else (1 if tri[u, 1] == b else 2)
                if tri[u, (j + 1) % 3] == a:
                    nbr[t, k] = u
    return nbr


@numba.njit(cache=True)
def _incircle(x, z, a, b, c, d):  # pragma: no cover - compiled
    """`_delaunay._incircle` for one quad: > 0 where d is inside the circle through a, b, c."""
    adx, adz = x[a] - x[d], z[a] - z[d]
    bdx, bdz = x[b] - x[d], z[b] - z[d]
    cdx, cdz = x[c] - x[d], z[c] - z[d]
    la, lb, lc = adx * adx + adz * adz, bdx * bdx + bdz * bdz, cdx * cdx + cdz * cdz
    det = la * (bdx * cdz - bdz * cdx) - lb * (adx * cdz - adz * cdx) + lc * (adx * bdz - adz * bdx)
    return det / max(la + lb + lc, 1e-300) ** 2


@numba.njit(cache=True)
def _area2(x, z, a, b, c):  # pragma: no cover - compiled
    return (x[b] - x[a]) * (z[c] - z[a]) - (z[b] - z[a]) * (x[c] - x[a])


@numba.njit(cache=True)
def all_proper(x, z, tri, rtol):  # pragma: no cover - compiled
    """Whether every triangle is counter-clockwise with twice its area above ``2 rtol``
    times its longest edge squared (`_delaunay._orient_clean`'s test, on the signed area)."""
    bad = 0
    for t in range(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        longest = 0.0
        for u, v in ((a, b), (b, c), (c, a)):
            longest = max(longest, (x[v] - x[u]) ** 2 + (z[v] - z[u]) ** 2)
        if 0.5 * _area2(x, z, a, b, c) <= rtol * longest:
            bad += 1
    return bad == 0


@numba.njit(cache=True)
def _repoint(nbr, w, old, new):  # pragma: no cover - compiled
    if w >= 0:
        for j in range(3):
            if nbr[w, j] == old:
                nbr[w, j] = new


@numba.njit(cache=True)
def lawson_flips(x, z, tri, nbr, tol, max_flips):  # pragma: no cover - compiled
    """Flip ``tri``/``nbr`` in place until every edge is Delaunay (gain <= ``tol``); the
    number of flips, or -1 after ``max_flips`` (the caller then asks Qhull)."""
    m = len(tri)
    st_t = np.empty(3 * m + 64, np.int64)
    st_k = np.empty(3 * m + 64, np.int64)
    top = 0
    for t in range(m):
        for k in range(3):
            if nbr[t, k] > t:  # each interior edge once
                st_t[top] = t
                st_k[top] = k
                top += 1
    flips = 0
    while top > 0:
        top -= 1
        t, k = st_t[top], st_k[top]
        u = nbr[t, k]
        if u < 0:
            continue
        a, b, c = tri[t, k], tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]
        j = 0
        while j < 3 and not (tri[u, j] == b and tri[u, (j + 1) % 3] == a):
            j += 1
        d = tri[u, (j + 2) % 3]
        if _incircle(x, z, a, b, c, d) <= tol or _area2(x, z, a, d, c) <= 0 or _area2(x, z, d, b, c) <= 0:
            continue
        n_bc, n_ca = nbr[t, (k + 1) % 3], nbr[t, (k + 2) % 3]
        n_ad, n_db = nbr[u, (j + 1) % 3], nbr[u, (j + 2) % 3]
        tri[t, 0], tri[t, 1], tri[t, 2] = a, d, c
        nbr[t, 0], nbr[t, 1], nbr[t, 2] = n_ad, u, n_ca
        tri[u, 0], tri[u, 1], tri[u, 2] = d, b, c
        nbr[u, 0], nbr[u, 1], nbr[u, 2] = n_db, n_bc, t
        _repoint(nbr, n_ad, u, t)
        _repoint(nbr, n_bc, t, u)
        flips += 1
        if flips > max_flips:
            return -1
        if top + 4 > len(st_t):  # grow the stack
            st_t = np.concatenate((st_t, np.empty(len(st_t), np.int64)))
            st_k = np.concatenate((st_k, np.empty(len(st_k), np.int64)))
        for tt, kk in ((t, 0), (t, 2), (u, 0), (u, 1)):  # the quad's four outer edges
            st_t[top] = tt
            st_k[top] = kk
            top += 1
    return flips


@numba.njit(cache=True)
def _edges(tri, nbr):  # pragma: no cover - compiled
    m = len(tri)
    count = 0
    for t in range(m):
        for k in range(3):
            if nbr[t, k] < 0 or nbr[t, k] > t:
                count += 1
    out = np.empty((count, 2), np.int64)
    i = 0
    for t in range(m):
        for k in range(3):
            if nbr[t, k] < 0 or nbr[t, k] > t:
                a, b = tri[t, k], tri[t, (k + 1) % 3]
                out[i, 0], out[i, 1] = min(a, b), max(a, b)
                i += 1
    return out


def mesh_edges(tri: Int[np.ndarray, "m 3"], nbr: Int[np.ndarray, "m 3"]) -> Int[np.ndarray, "e 2"]:
    """Host: each edge of a triangulation once, (lower, higher) vertex, from its neighbours."""
    return _edges(np.ascontiguousarray(tri, np.int64), np.ascontiguousarray(nbr, np.int64))


@numba.njit(cache=True)
def _walk(x, z, tri, nbr, t, v):  # pragma: no cover - compiled
    """The triangle holding point v, walking from t across edges that have v on their
    right; -1 if the walk does not end."""
    for _ in range(100000):
        moved = False
        for k in range(3):
            if _area2(x, z, tri[t, k], tri[t, (k + 1) % 3], v) < 0 and nbr[t, k] >= 0:
                t = nbr[t, k]
                moved = True
                break
        if not moved:
            return t
    return -1


@numba.njit(cache=True)
def _cavity(x, z, tri, nbr, stamp, mark, t, v, cav):  # pragma: no cover - compiled
    """How many triangles connected to t have a circumcircle that holds v (stamped
    ``mark``, listed in ``cav``); -1 if more than ``cav`` holds."""
    stamp[t] = mark
    cav[0] = t
    nc = 1
    i = 0
    while i < nc:
        s = cav[i]
        i += 1
        for k in range(3):
            u = nbr[s, k]
            if u >= 0 and stamp[u] != mark and _incircle(x, z, tri[u, 0], tri[u, 1], tri[u, 2], v) > 0:
                if nc == len(cav):
                    return -1
                stamp[u] = mark
                cav[nc] = u
                nc += 1
    return nc


@numba.njit(cache=True)
def _rim(tri, nbr, stamp, mark, cav, nc, rim):  # pragma: no cover - compiled
    """The cavity's boundary edges (a, b) with the triangle outside each, as rows of
    ``rim``: their count, -1 if more than ``rim`` holds."""
    ne = 0
    for i in range(nc):
        s = cav[i]
        for k in range(3):
            u = nbr[s, k]
            if u < 0 or stamp[u] != mark:
                if ne == len(rim):
                    return -1
                rim[ne, 0], rim[ne, 1], rim[ne, 2] = tri[s, k], tri[s, (k + 1) % 3], u
                ne += 1
    return ne


@numba.njit(cache=True)
def _fan(x, z, tri, nbr, stamp, rim, ne, v, slots, made):  # pragma: no cover - compiled
    """Tile the cavity with triangles (a, b, v) over its rim, in ``slots`` (its own
    triangles, then new ones); False where one would not be counter-clockwise."""
    for i in range(ne):
        a, b, u = rim[i, 0], rim[i, 1], rim[i, 2]
        if _area2(x, z, a, b, v) <= 0:
            return False
        w = slots[i]
        made[i] = w
        tri[w, 0], tri[w, 1], tri[w, 2] = a, b, v
        nbr[w, 0], nbr[w, 1], nbr[w, 2] = u, -1, -1
        stamp[w] = 0
        if u >= 0:
            for j in range(3):
                if tri[u, j] == b and tri[u, (j + 1) % 3] == a:
                    nbr[u, j] = w
    for i in range(ne):  # (b, v) of one fan triangle is (v, b) of the one starting at b
        for j in range(ne):
            if rim[j, 0] == rim[i, 1]:
                nbr[made[i], 1] = made[j]
                nbr[made[j], 2] = made[i]
    return True


@numba.njit(cache=True)
def _insert_all(x, z):  # pragma: no cover - compiled
    """Bowyer-Watson: the Delaunay triangles of x, z (n points; the last three are the
    enclosing triangle's, counter-clockwise), inserted in their order; ``(tri, count)``,
    count -1 where a degenerate case stopped it (a walk that did not end, a new triangle
    not counter-clockwise: the caller then asks Qhull)."""
    n = len(x)
    tri = np.empty((2 * n + 8, 3), np.int64)
    nbr = np.full((2 * n + 8, 3), -1, np.int64)
    stamp = np.zeros(2 * n + 8, np.int64)
    tri[0, 0], tri[0, 1], tri[0, 2] = n - 3, n - 2, n - 1
    count = 1
    # a cavity holds a handful of triangles; a bigger one means a degenerate point set
    cav, rim = np.empty(_CAVITY, np.int64), np.empty((_CAVITY + 2, 3), np.int64)
    slots, made = np.empty(_CAVITY + 2, np.int64), np.empty(_CAVITY + 2, np.int64)
    last = 0
    for v in range(n - 3):
        t = _walk(x, z, tri, nbr, last, v)
        if t < 0:
            return tri, -1
        nc = _cavity(x, z, tri, nbr, stamp, v + 1, t, v, cav)
        ne = -1 if nc < 0 else _rim(tri, nbr, stamp, v + 1, cav, nc, rim)
        if ne != nc + 2:  # too big, or not a disc (rounding): let Qhull do it
            return tri, -1
        for i in range(ne):  # a fan has two triangles more than its cavity
            slots[i] = cav[i] if i < nc else count + i - nc
        if not _fan(x, z, tri, nbr, stamp, rim, ne, v, slots, made):
            return tri, -1
        count += 2
        last = made[0]
    keep = 0
    for t in range(count):
        if tri[t, 0] < n - 3 and tri[t, 1] < n - 3 and tri[t, 2] < n - 3:
            tri[keep] = tri[t]
            keep += 1
    return tri, keep


def insert_delaunay(p) -> Int[np.ndarray, "m 3"] | None:
    """Host: the Delaunay triangles of ``p (n, 2)``, counter-clockwise, by Bowyer-Watson
    insertion in the given order (a spatially sorted ``p`` keeps the walks short); None
    where a degenerate case stopped it."""
    lo, hi = p.min(axis=0), p.max(axis=0)
    c, span = 0.5 * (lo + hi), float(max(hi - lo)) or 1.0
    big = np.array([[c[0] - 100 * span, c[1] - 100 * span], [c[0] + 100 * span, c[1] - 100 * span], [c[0], c[1] + 100 * span]])
    q = np.concatenate([np.asarray(p, np.float64), big])
    tri, keep = _insert_all(np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1]))
    return None if keep < 0 else tri[:keep].copy()
