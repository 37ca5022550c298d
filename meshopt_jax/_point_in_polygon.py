"""Which points lie inside a closed polygon, compiled for the host (Numba).

matplotlib's ``Path.contains_points`` (radius 0) tests every point against every edge:
0.92 s for the 1.4e6 triangle centroids of model2's 1e6 start against its 204-point
domain curve, and the trim and the stages ask for it 9 times at 1e6. Here the edges are
first put into horizontal bands (one per polygon vertex over its height), so each point
tests only the edges of its band, with matplotlib's own crossing test (`_path.h`,
``point_in_path_impl``: the even-odd rule, an edge counted where exactly one of its ends
is at or above the point, by the same expression), so the same answer on every point,
including those on an edge (tested). `ray_parity` is the point location's boundary
parity (`_locate._inside_boundary`) on the same bands.
"""

from __future__ import annotations

import numba
import numpy as np
from jaxtyping import Bool, Float, Int

__all__ = ["contains_points", "contains_centroids", "ray_parity"]


def _bands(za: np.ndarray, zb: np.ndarray, n_bands: int) -> tuple[np.ndarray, np.ndarray, float, float]:
    """CSR ``(start (n_bands + 1,), edge (k,))`` of the edges (ends at heights ``za``,
    ``zb``) whose height range meets each band, the bands' base and height."""
    z0, z1 = float(min(np.min(za), np.min(zb))), float(max(np.max(za), np.max(zb)))
    dz = (z1 - z0) / n_bands if z1 > z0 else 1.0
    lo = np.clip(np.floor((np.minimum(za, zb) - z0) / dz).astype(np.int64), 0, n_bands - 1)
    hi = np.clip(np.floor((np.maximum(za, zb) - z0) / dz).astype(np.int64), 0, n_bands - 1)
    count = hi - lo + 1
    edge = np.repeat(np.arange(len(za)), count)
    band = np.repeat(lo - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    order = np.argsort(band, kind="stable")
    start = np.searchsorted(band[order], np.arange(n_bands + 1))
    return start, edge[order], z0, dz


@numba.njit(cache=True, inline="always")
def _band(pz, z0, dz, start):  # pragma: no cover - compiled
    """The band holding height pz, clipped to the bands (`_bands`'s rule)."""
    return min(max(int(np.floor((pz - z0) / dz)), 0), len(start) - 2)


@numba.njit(cache=True, inline="always")
def _inside(x, z, start, edge, z0, dz, px, pz):  # pragma: no cover - compiled
    n = len(x)
    b = _band(pz, z0, dz, start)
    inside = False
    for k in range(start[b], start[b + 1]):
        i = edge[k]
        j = i + 1 if i + 1 < n else 0
        vtx0, vty0, vtx1, vty1 = x[i], z[i], x[j], z[j]
        yflag0 = vty0 >= pz
        yflag1 = vty1 >= pz
        if yflag0 != yflag1:
            if ((vty1 - pz) * (vtx0 - vtx1) >= (vtx1 - px) * (vty0 - vty1)) == yflag1:
                inside = not inside
    return inside


@numba.njit(cache=True, parallel=True)
def _parity(ax, az, bx, bz, start, edge, z0, dz, tx, tz):  # pragma: no cover - compiled
    out = np.zeros(len(tx), dtype=np.bool_)
    for p in numba.prange(len(tx)):
        px, pz = tx[p], tz[p]
        b = _band(pz, z0, dz, start)
        odd = False
        for k in range(start[b], start[b + 1]):
            i = edge[k]
            if (az[i] > pz) != (bz[i] > pz):
                # `_locate._inside_boundary`'s expression, in its order
                if ax[i] + (pz - az[i]) * (bx[i] - ax[i]) / (bz[i] - az[i]) > px:
                    odd = not odd
        out[p] = odd
    return out


@numba.njit(cache=True, parallel=True)
def _contains(x, z, start, edge, z0, dz, tx, tz):  # pragma: no cover - compiled
    out = np.zeros(len(tx), dtype=np.bool_)
    for p in numba.prange(len(tx)):
        out[p] = _inside(x, z, start, edge, z0, dz, tx[p], tz[p])
    return out


@numba.njit(cache=True, parallel=True)
def _contains_centroids(x, z, start, edge, z0, dz, vx, vz, tri):  # pragma: no cover - compiled
    out = np.zeros(len(tri), dtype=np.bool_)
    for t in numba.prange(len(tri)):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        # NumPy's points[triangles].mean(axis=1): (a + b + c) / 3 in that order
        px = (vx[i0] + vx[i1] + vx[i2]) / 3.0
        pz = (vz[i0] + vz[i1] + vz[i2]) / 3.0
        out[t] = _inside(x, z, start, edge, z0, dz, px, pz)
    return out


def _polygon(loop):
    loop = np.asarray(loop, dtype=np.float64)
    x, z = np.ascontiguousarray(loop[:, 0]), np.ascontiguousarray(loop[:, 1])
    return (x, z, *_bands(z, np.roll(z, -1), len(loop)))


def contains_points(loop: Float[np.ndarray, "l 2"], points: Float[np.ndarray, "k 2"]) -> Bool[np.ndarray, " k"]:
    """``(k,)`` True where a point lies inside the closed polygon ``loop`` (its last point
    may repeat its first), as ``matplotlib.path.Path(loop).contains_points`` (host)."""
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(loop) < 3 or len(q) == 0:
        return np.zeros(len(q), dtype=bool)
    return _contains(*_polygon(loop), np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1]))


def contains_centroids(
    loop: Float[np.ndarray, "l 2"], points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]
) -> Bool[np.ndarray, " m"]:
    """``(m,)`` `contains_points` of the triangles' centroids, the same doubles as NumPy's
    ``points[triangles].mean(axis=1)`` computed in the loop (0.15 s of gathers at 1.4e6
    triangles saved; host)."""
    if len(loop) < 3 or len(triangles) == 0:
        return np.zeros(len(triangles), dtype=bool)
    p = np.asarray(points, dtype=np.float64)
    return _contains_centroids(*_polygon(loop), np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
                               np.ascontiguousarray(triangles))


def ray_parity(
    a: Float[np.ndarray, "b 2"], b: Float[np.ndarray, "b 2"], points: Float[np.ndarray, "k 2"]
) -> Bool[np.ndarray, " k"]:
    """``(k,)`` True where a ray in +x from a point crosses an odd number of the segments
    ``a -> b``: `_locate._inside_boundary`'s test, the same answers (host, compiled)."""
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(a) == 0 or len(q) == 0:
        return np.zeros(len(q), dtype=bool)
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ax, az, bx, bz = (np.ascontiguousarray(v) for v in (a[:, 0], a[:, 1], b[:, 0], b[:, 1]))
    start, edge, z0, dz = _bands(az, bz, max(len(a), 1))
    return _parity(ax, az, bx, bz, start, edge, z0, dz, np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1]))
