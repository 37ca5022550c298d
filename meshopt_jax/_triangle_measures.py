"""Signed areas and radius ratios of large triangle arrays, compiled for the host (Numba).

The same expressions as `_mesh.signed_areas_host` and `_mesh.radius_ratios_host`, in the
same order of operations, so the same doubles (tested); one pass over the triangles
instead of NumPy's dozen temporaries. At 1e6 triangles the host stages ask for q 270
times and for the areas 241 times (a cProfile of model2's end-to-end run: 5.2 s and
1.5 s in NumPy). `_mesh` keeps NumPy below 2e4 triangles: small runs never compile these.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from jaxtyping import Float, Int

__all__ = ["signed_areas", "radius_ratios"]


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
