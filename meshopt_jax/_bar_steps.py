"""DistMesh's smoothing step compiled for the host (Numba): bar forces, sliding, the move test.

One step of Persson & Strang (2004) on a vertex's bars ``idx[indptr[i]:indptr[i + 1]]``
(directed: an edge appears once from each end, so each end feels its own half of the
pair of equal and opposite forces), written as loops over the vertices. In NumPy the
same step is some twenty passes over (n, k) temporaries and gathers of every bar's far
end: 82 ms at 5e5 vertices and 6 bars each, against 12 ms here (and 35 ms as a jitted
XLA loop, whose CPU gathers cost about 5 ns a bar: measured on the 2-core AMD EPYC).

The global sums of the bar lengths run over a fixed number of chunks, each summed in
order, so the result does not depend on how many threads run them.
"""

from __future__ import annotations

import numba
import numpy as np
from jaxtyping import Bool, Float, Int

__all__ = ["bar_step", "bilinear", "edge_csr"]

# Persson & Strang's bar factor: the bars aim at 1.2 of their share of the size, and a
# step moves by 0.2 of the force (their DistMesh defaults, kept by every earlier version here)
FSCALE = 1.2
DELTAT = 0.2
# chunks of the global sums: a fixed count, so that the sums (and the mesh) are the same
# on any number of threads
_CHUNKS = 64


@numba.njit(cache=True, parallel=True)
def _length_scale(p, h, indptr, idx):  # pragma: no cover - compiled
    """sqrt(sum L^2 / sum hb^2) over all bars, hb the mean h of the two ends."""
    n = len(p)
    part = np.zeros((_CHUNKS, 2))
    for c in numba.prange(_CHUNKS):
        lo, hi = c * n // _CHUNKS, (c + 1) * n // _CHUNKS
        s1 = 0.0
        s2 = 0.0
        for i in range(lo, hi):
            for b in range(indptr[i], indptr[i + 1]):
                j = idx[b]
                ex, ez = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
                hb = 0.5 * (h[i] + h[j])
                s1 += ex * ex + ez * ez
                s2 += hb * hb
        part[c, 0] = s1
        part[c, 1] = s2
    s1 = 0.0
    s2 = 0.0
    for c in range(_CHUNKS):
        s1 += part[c, 0]
        s2 += part[c, 1]
    return np.sqrt(s1 / s2)


@numba.njit(cache=True, parallel=True)
def _step(p, h, indptr, idx, pinned, box, tol, scale, deltat, plast, ttol, out):  # pragma: no cover
    n = len(p)
    xmin, xmax, zmin, zmax = box[0], box[1], box[2], box[3]
    worst = np.zeros(_CHUNKS)
    far = np.zeros(_CHUNKS, np.int64)
    for c in numba.prange(_CHUNKS):
        lo, hi = c * n // _CHUNKS, (c + 1) * n // _CHUNKS
        w = 0.0
        f = 0
        for i in range(lo, hi):
            x, z = p[i, 0], p[i, 1]
            dx = 0.0
            dz = 0.0
            for b in range(indptr[i], indptr[i + 1]):
                j = idx[b]
                ex, ez = x - p[j, 0], z - p[j, 1]
                L = np.sqrt(ex * ex + ez * ez)
                push = deltat * max(0.5 * (h[i] + h[j]) * scale - L, 0.0) / L
                dx += push * ex
                dz += push * ez
            if pinned[i] or abs(x - xmin) < tol or abs(x - xmax) < tol:
                dx = 0.0  # on a vertical side it slides along it; pinned: still
            if pinned[i] or abs(z - zmin) < tol or abs(z - zmax) < tol:
                dz = 0.0
            out[i, 0] = min(max(x + dx, xmin), xmax)
            out[i, 1] = min(max(z + dz, zmin), zmax)
            ux, uz = out[i, 0] - plast[i, 0], out[i, 1] - plast[i, 1]
            if ux * ux + uz * uz > (ttol * h[i]) ** 2:
                f += 1
            w = max(w, (dx * dx + dz * dz) / (h[i] * h[i]))
        worst[c] = w
        far[c] = f
    return np.sqrt(worst.max()), far.sum()


def bar_step(
    p: Float[np.ndarray, "n 2"], h: Float[np.ndarray, " n"], indptr: Int[np.ndarray, " n1"],
    idx: Int[np.ndarray, " b"], pinned: Bool[np.ndarray, " n"], box, tol: float,
    plast: Float[np.ndarray, "n 2"], ttol: float,
) -> tuple[Float[np.ndarray, "n 2"], float, int]:
    """Host: one DistMesh step of the points ``p (n, 2)`` on the bars of each vertex (CSR
    ``indptr``, ``idx``): the push ``DELTAT * max(L0 - L, 0) / L`` along each bar, with
    ``L0 = hb * FSCALE * sqrt(sum L^2 / sum hb^2)`` and ``hb`` the mean of the ends' ``h``;
    vertices on a box side slide along it, corners and ``pinned`` stay, the moves are
    clipped to the box.

    Returns the moved points, the largest move over its vertex's ``h`` and how many
    moved vertices lie more than ``ttol * h`` from ``plast`` (the re-build test).
    """
    p = np.ascontiguousarray(p, dtype=np.float64)  # rows: a bar's far end is one cache line
    h = np.ascontiguousarray(h, dtype=np.float64)
    scale = FSCALE * _length_scale(p, h, indptr, idx)
    out = np.empty_like(p)
    move, far = _step(p, h, indptr, idx, pinned, np.asarray(box, np.float64), tol, scale, DELTAT, np.ascontiguousarray(plast), ttol, out)
    return out, float(move), int(far)


@numba.njit(cache=True, parallel=True)
def _bilinear(flat, nz, nx, x0, z0, dx, dz, p, out):  # pragma: no cover - compiled
    for i in numba.prange(len(p)):
        fx = min(max((p[i, 0] - x0) / dx, 0.0), nx - 1.0)
        fz = min(max((p[i, 1] - z0) / dz, 0.0), nz - 1.0)
        ix = min(int(fx), nx - 2)
        iz = min(int(fz), nz - 2)
        tx, tz = fx - ix, fz - iz
        sx, sz = 1 - tx, 1 - tz
        k = iz * nx + ix
        out[i] = flat[k] * sx * sz + flat[k + 1] * tx * sz + flat[k + nx] * sx * tz + flat[k + nx + 1] * tx * tz


def bilinear(values: Float[np.ndarray, "nz nx"], origin, spacing, points: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, " n"]:
    """Host: `_grid.bilinear_host` compiled (the same formula in the same order, so the
    same doubles): clamped bilinear interpolation of ``values`` at ``points (n, 2)``."""
    nz, nx = values.shape
    out = np.empty(len(points))
    _bilinear(
        np.ascontiguousarray(values, np.float64).reshape(-1), nz, nx, float(origin[0]), float(origin[1]),
        float(spacing[0]), float(spacing[1]), np.ascontiguousarray(points, np.float64), out,
    )
    return out


@numba.njit(cache=True)
def _edge_csr(edges, n, indptr, idx):  # pragma: no cover - compiled
    for e in range(len(edges)):
        indptr[edges[e, 0] + 1] += 1
        indptr[edges[e, 1] + 1] += 1
    for i in range(n):
        indptr[i + 1] += indptr[i]
    fill = indptr[:-1].copy()
    for e in range(len(edges)):  # a counting sort: each vertex's bars in edge order
        a, b = edges[e, 0], edges[e, 1]
        idx[fill[a]] = b
        fill[a] += 1
        idx[fill[b]] = a
        fill[b] += 1


def edge_csr(edges: Int[np.ndarray, "e 2"], n: int) -> tuple[Int[np.ndarray, " n1"], Int[np.ndarray, " b"]]:
    """Host: the bars of each of ``n`` vertices along the undirected ``edges``, both
    directions, as CSR (indptr, idx); a counting sort (a third of a second of NumPy
    sorts a rebuild at 1.5e6 edges)."""
    indptr = np.zeros(n + 1, np.int64)
    idx = np.empty(2 * len(edges), np.int64)
    _edge_csr(np.ascontiguousarray(edges, np.int64), n, indptr, idx)
    return indptr, idx
