"""Where segments outside a mesh come back in, compiled for the host (Numba).

`_walker.Walker.reenter` finds, for each walker outside the mesh, the first boundary edge
its segment crosses inward after ``lam0`` and the first boundary vertex it passes through,
by testing every boundary edge and vertex (NumPy, chunked). On model2's final 1e6 mesh
the domain curve's fit sends 8,605 samples there (within round-off of the boundary, where
the parity says inside and the walk says outside) against 5,600 boundary edges: 2.4 s.
Here each segment skips the edges and vertices whose bounding box is farther than a
round-off margin from its own (they cannot meet it), and tests the rest with
`_walker`'s expressions (`side`, `edge_param`) in the same order, so the same parameters
and the same first edge and vertex (tested).
"""

from __future__ import annotations

import numba
import numpy as np
from jaxtyping import Float, Int

__all__ = ["first_hits"]


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _hits(ax, az, dx, dz, l0, ux, uz, wx, wz, vx, vz, margin):  # pragma: no cover - compiled
    nc, ne, nv = len(ax), len(ux), len(vx)
    ke = np.zeros(nc, np.int64)
    le = np.full(nc, np.inf)
    kv = np.zeros(nc, np.int64)
    lv = np.full(nc, np.inf)
    for c in numba.prange(nc):
        a0, a1, d0, d1, lo = ax[c], az[c], dx[c], dz[c], l0[c]
        x0, x1 = min(a0, a0 + d0) - margin, max(a0, a0 + d0) + margin
        z0, z1 = min(a1, a1 + d1) - margin, max(a1, a1 + d1) + margin
        best, which = np.inf, 0
        for e in range(ne):
            if max(ux[e], wx[e]) < x0 or min(ux[e], wx[e]) > x1 or max(uz[e], wz[e]) < z0 or min(uz[e], wz[e]) > z1:
                continue
            su = d0 * (uz[e] - a1) - d1 * (ux[e] - a0)
            sw = d0 * (wz[e] - a1) - d1 * (wx[e] - a0)
            e0, e1 = wx[e] - ux[e], wz[e] - uz[e]
            lam = ((ux[e] - a0) * e1 - (uz[e] - a1) * e0) / (d0 * e1 - d1 * e0)
            if su > 0 and sw < 0 and lam > lo and lam < 1 and lam < best:
                best, which = lam, e
        ke[c], le[c] = which, best
        best, which = np.inf, 0
        dd = (0.0 + d0 * d0) + d1 * d1  # np.sum's order: from +0.0
        for v in range(nv):
            if vx[v] < x0 or vx[v] > x1 or vz[v] < z0 or vz[v] > z1:
                continue
            sv = d0 * (vz[v] - a1) - d1 * (vx[v] - a0)
            lam = ((0.0 + (vx[v] - a0) * d0) + (vz[v] - a1) * d1) / dd
            if sv == 0 and lam > lo and lam < 1 and lam < best:
                best, which = lam, v
        kv[c], lv[c] = which, best
    return ke, le, kv, lv


def first_hits(
    a: Float[np.ndarray, "c 2"],
    d: Float[np.ndarray, "c 2"],
    lam0: Float[np.ndarray, " c"],
    pu: Float[np.ndarray, "b 2"],
    pw: Float[np.ndarray, "b 2"],
    pv: Float[np.ndarray, "v 2"],
) -> tuple[Int[np.ndarray, " c"], Float[np.ndarray, " c"], Int[np.ndarray, " c"], Float[np.ndarray, " c"]]:
    """``(ke, le, kv, lv)``: for each segment ``a + lam d``, the first boundary edge
    ``pu -> pw`` it crosses from outside (``su > 0 > sw``) at ``lam0 < lam < 1`` and that
    lam (inf: none; ke then 0), and the first boundary vertex ``pv`` on it (``side == 0``)
    in that range and its lam (host, compiled; `Walker.reenter`'s NumPy argmins)."""
    scale = max([1.0] + [float(np.max(np.abs(v))) for v in (pu, pv, a, d) if v.size])
    margin = 2e-9 * scale  # a bounding box this far from the segment's cannot meet it, round-off included
    col = [np.ascontiguousarray(v, dtype=np.float64) for v in (a[:, 0], a[:, 1], d[:, 0], d[:, 1], lam0)]
    ends = [np.ascontiguousarray(v, dtype=np.float64) for v in (pu[:, 0], pu[:, 1], pw[:, 0], pw[:, 1], pv[:, 0], pv[:, 1])]
    return _hits(*col, *ends, margin)
