"""Signed areas, radius ratios and interior edges of large triangle arrays, compiled for
the host (Numba).

The same expressions as `_mesh.signed_areas_host` and `_mesh.radius_ratios_host`, in the
same order of operations, so the same doubles (tested); one pass over the triangles
instead of NumPy's dozen temporaries. At 1e6 triangles the host stages ask for q 270
times and for the areas 241 times (a cProfile of model2's end-to-end run: 5.2 s and
1.5 s in NumPy). `_mesh` keeps NumPy below 2e4 triangles: small runs never compile these. The interior
edges come in `_mesh.interior_edges`'s order (a stable sort of the directed edges by
(min, max) vertex), by two counting sorts instead of NumPy's argsort of 3m keys; the
repeated-triangle check of every `Mesh` by one; the valence flips' angle deficits with
NumPy's own arctan2 between two loops.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from jaxtyping import Float, Int

__all__ = ["signed_areas", "radius_ratios", "interior_edges", "any_repeated", "angle_deficits"]


@numba.njit(cache=True, parallel=True)
def _areas(x, z, tri):  # pragma: no cover - compiled
    out = np.empty(len(tri))
    for t in numba.prange(len(tri)):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        out[t] = 0.5 * ((x[i1] - x[i0]) * (z[i2] - z[i0]) - (z[i1] - z[i0]) * (x[i2] - x[i0]))
    return out


@numba.njit(cache=True, parallel=True)
def _ratios(x, z, tri):  # pragma: no cover - compiled
    out = np.empty(len(tri))
    for t in numba.prange(len(tri)):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        x0, x1, x2, z0, z1, z2 = x[i0], x[i1], x[i2], z[i0], z[i1], z[i2]
        s = 0.5 * ((x1 - x0) * (z2 - z0) - (z1 - z0) * (x2 - x0))
        h1 = math.hypot(x1 - x0, z1 - z0)
        h2 = math.hypot(x2 - x1, z2 - z1)
        h3 = math.hypot(x0 - x2, z0 - z2)
        out[t] = 16.0 * s * abs(s) / max((h1 + h2 + h3) * (h1 * h2 * h3), 1e-300)
    return out


def _columns(points, triangles):
    p = np.asarray(points, dtype=np.float64)
    return np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), np.ascontiguousarray(triangles)


def signed_areas(points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]) -> Float[np.ndarray, " m"]:
    """`_mesh.signed_areas_host`, compiled (host)."""
    return _areas(*_columns(points, triangles))


def radius_ratios(points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]) -> Float[np.ndarray, " m"]:
    """`_mesh.radius_ratios_host`, compiled (host)."""
    return _ratios(*_columns(points, triangles))


@numba.njit(cache=True)
def _counting_sort(keys, src, n):  # pragma: no cover - compiled
    """``src`` (indices into ``keys``, values in [0, n)) stably reordered by their keys, and
    each key's first position in that order (``(n + 1,)``)."""
    start = np.zeros(n + 1, np.int64)
    for i in range(len(keys)):
        start[keys[i] + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    dst = np.empty(len(src), np.int64)
    for j in range(len(src)):
        i = src[j]
        dst[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return dst, start


@numba.njit(cache=True)
def _edge_pairs(tri, n):  # pragma: no cover - compiled
    """Directed edges 3 t + k stably sorted by (lo, hi) (a counting sort by hi, then a stable
    one by lo), and each two neighbours in that order with the same (lo, hi)."""
    e = 3 * len(tri)
    lo = np.empty(e, np.int64)
    hi = np.empty(e, np.int64)
    for t in range(len(tri)):
        for k in range(3):
            a, b = tri[t, k], tri[t, (k + 1) % 3]
            lo[3 * t + k], hi[3 * t + k] = min(a, b), max(a, b)
    by_hi = _counting_sort(hi, np.arange(e), n)[0]
    order = _counting_sort(lo, by_hi, n)[0]
    count = 0
    for j in range(e - 1):
        if lo[order[j]] == lo[order[j + 1]] and hi[order[j]] == hi[order[j + 1]]:
            count += 1
    h1 = np.empty(count, np.int64)
    h2 = np.empty(count, np.int64)
    c = 0
    for j in range(e - 1):
        if lo[order[j]] == lo[order[j + 1]] and hi[order[j]] == hi[order[j + 1]]:
            h1[c], h2[c] = order[j], order[j + 1]
            c += 1
    return h1, h2


def interior_edges(triangles: Int[np.ndarray, "m 3"]):
    """`_mesh.interior_edges`, compiled (host): the same ``(t1, k1, t2, k2)`` in the same order."""
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    h1, h2 = _edge_pairs(tri, int(tri.max()) + 1)
    return h1 // 3, h1 % 3, h2 // 3, h2 % 3


@numba.njit(cache=True)
def _any_repeated(tri, n):  # pragma: no cover - compiled
    """True where two triangles have the same three vertices: the triangles bucketed by
    their smallest vertex (a counting sort), the other two compared within each bucket."""
    m = len(tri)
    a = np.empty(m, np.int64)
    b = np.empty(m, np.int64)
    c = np.empty(m, np.int64)
    for t in range(m):
        x, y, z = tri[t, 0], tri[t, 1], tri[t, 2]
        lo, hi = min(x, y, z), max(x, y, z)
        a[t], b[t], c[t] = lo, x + y + z - lo - hi, hi
    order, start = _counting_sort(a, np.arange(m), n)
    for v in range(n):
        for i in range(start[v], start[v + 1]):
            for j in range(i + 1, start[v + 1]):
                if b[order[i]] == b[order[j]] and c[order[i]] == c[order[j]]:
                    return True
    return False


def any_repeated(triangles: Int[np.ndarray, "m 3"], n_points: int) -> bool:
    """Whether two triangles have the same three vertices (host, compiled; `Mesh` checks it
    at every construction: 1.4e6 triangles took 0.5 s by NumPy's sort of one key each)."""
    return bool(_any_repeated(np.ascontiguousarray(triangles, dtype=np.int64), int(n_points)))


@numba.njit(cache=True, parallel=True)
def _corner_terms(x, z, tri):  # pragma: no cover - compiled
    """(3, m) |u x v| and u . v at each corner k of each triangle (u, v: its two edges)."""
    m = len(tri)
    cross = np.empty((3, m))
    dot = np.empty((3, m))
    for t in numba.prange(m):
        for k in range(3):
            i0, i1, i2 = tri[t, k], tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]
            ux, uz, vx, vz = x[i1] - x[i0], z[i1] - z[i0], x[i2] - x[i0], z[i2] - z[i0]
            cross[k, t] = math.fabs(ux * vz - uz * vx)  # np.abs: +0.0 for -0.0
            dot[k, t] = (0.0 + ux * vx) + uz * vz  # np.sum starts from +0.0: -0.0 + -0.0 would give atan2 pi, not 0
    return cross, dot


@numba.njit(cache=True)
def _deficit_sums(key, ang, slots):  # pragma: no cover - compiled
    """NumPy's bincounts in their order: each corner's angles summed per slot in triangle
    order, the three corners' sums added from zero; minus the triangle counts."""
    count = np.zeros(slots)
    total = np.zeros(slots)
    for k in range(3):
        part = np.zeros(slots)
        for t in range(len(key)):
            part[key[t, k]] += ang[k, t]
            count[key[t, k]] += 1.0
        total += part
    return total / (np.pi / 3.0) - count


def angle_deficits(points, triangles, n: int, region=None, n_regions: int = 1) -> np.ndarray:
    """`_mesh.angle_deficits`, compiled around NumPy's arctan2 (Numba's atan2 differs from
    it in the last bit of 30,335 of 2e6 angles): the same doubles (host)."""
    n_reg = 1 if region is None else n_regions
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    key = tri * n_reg + (0 if region is None else np.asarray(region, dtype=np.int64)[:, None])
    cross, dot = _corner_terms(*_columns(points, tri))
    out = _deficit_sums(np.ascontiguousarray(key), np.arctan2(cross, dot), n * n_reg)
    return out if region is None else out.reshape(n, n_reg)
