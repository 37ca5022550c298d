"""The thesis's hand-written gradients in vectorised NumPy (host).

They are the independent check of autodiff and the baseline of the benchmarks. Per-vertex
sums use ``np.bincount``. All functions assume valid (counter-clockwise, s > 0) triangles,
as the thesis does; the thesis's ± in eq. 5-2 is then +.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

__all__ = ["triangle_terms", "f1_g1", "f2_g2", "f12_g12", "f3_g3_thesis"]


def _scatter(
    per_corner: Float[np.ndarray, "m 3 2"], triangles: Int[np.ndarray, "m 3"], n: int
) -> Float[np.ndarray, "n 2"]:
    """Sum per-corner derivatives into per-vertex gradients (the assembly after eq. 5-6)."""
    idx = triangles.ravel()
    g = np.empty((n, 2))
    g[:, 0] = np.bincount(idx, per_corner[:, :, 0].ravel(), minlength=n)
    g[:, 1] = np.bincount(idx, per_corner[:, :, 1].ravel(), minlength=n)
    return g


def triangle_terms(points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]) -> dict:
    """s, h, di, do and their derivatives w.r.t. each corner, per triangle.

    Returns a dict of arrays: ``s (m,)`` (eq. 5-2), ``di`` (5-3), ``do`` (5-7), and
    ``gi``, ``go`` ``(m, 3, 2)``: d di / d v_k and d do / d v_k for corners k = 1, 2, 3.
    """
    p = points[triangles]  # (m, 3, 2)
    x, z = p[..., 0], p[..., 1]
    x1, x2, x3 = x.T
    z1, z2, z3 = z.T
    s = 0.5 * ((x2 - x1) * (z3 - z1) - (x3 - x1) * (z2 - z1))
    # ds/dv_k = 0.5 * (z_{k+1} - z_{k+2}, x_{k+2} - x_{k+1}) (cyclic), from eq. 5-2.
    gs = 0.5 * np.stack(
        [np.roll(z, -1, axis=1) - np.roll(z, -2, axis=1), np.roll(x, -2, axis=1) - np.roll(x, -1, axis=1)],
        axis=-1,
    )
    # Edges (eq. 5-4): h21 = |v2 - v1|, h32 = |v3 - v2|, h13 = |v1 - v3|.
    d21, d32, d13 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 1], p[:, 0] - p[:, 2]
    h21, h32, h13 = (np.hypot(d[:, 0], d[:, 1]) for d in (d21, d32, d13))
    u21, u32, u13 = d21 / h21[:, None], d32 / h32[:, None], d13 / h13[:, None]
    zero = np.zeros_like(u21)
    # d h / d v_k for each edge, corners stacked along axis 1.
    gh21 = np.stack([-u21, u21, zero], axis=1)
    gh32 = np.stack([zero, -u32, u32], axis=1)
    gh13 = np.stack([u13, zero, -u13], axis=1)
    perim = h21 + h32 + h13
    gperim = gh21 + gh32 + gh13
    di = 4.0 * s / perim  # eq. 5-3
    gi = 4.0 * (gs * perim[:, None, None] - s[:, None, None] * gperim) / perim[:, None, None] ** 2
    prod = h21 * h32 * h13
    gprod = (
        gh21 * (h32 * h13)[:, None, None]
        + gh32 * (h21 * h13)[:, None, None]
        + gh13 * (h21 * h32)[:, None, None]
    )
    do = prod / (2.0 * s)  # eq. 5-7
    go = (gprod * s[:, None, None] - prod[:, None, None] * gs) / (2.0 * s[:, None, None] ** 2)
    return {"s": s, "di": di, "do": do, "gi": gi, "go": go}


def f1_g1(
    points: Float[np.ndarray, "n 2"],
    triangles: Int[np.ndarray, "m 3"],
    scl: Float[np.ndarray, " m"],
    terms: dict | None = None,
) -> tuple[float, Float[np.ndarray, "n 2"]]:
    """f1 (eq. 5-5) and its gradient g1 (eq. 5-6), scl constant within each triangle.

    Eq. 5-6 as printed multiplies gi by scl and takes |di/scl - 1|; the derivative of
    eq. 5-5 divides by scl and keeps the sign: g1 = sum_t gi_t (di_t/scl_t - 1) / scl_t
    / sqrt(n_t sum_t (di_t/scl_t - 1)^2). We implement the latter.
    """
    t = triangle_terms(points, triangles) if terms is None else terms
    r = t["di"] / scl - 1.0
    ssq = np.sum(r * r)
    f1 = np.sqrt(ssq / len(r))
    coef = r / scl / np.sqrt(len(r) * ssq)
    return float(f1), _scatter(t["gi"] * coef[:, None, None], triangles, len(points))


def f2_g2(
    points: Float[np.ndarray, "n 2"],
    triangles: Int[np.ndarray, "m 3"],
    terms: dict | None = None,
) -> tuple[float, Float[np.ndarray, "n 2"]]:
    """f2 (eq. 5-8) and its gradient g2 (eqs. 5-9, 5-10): gg = 2 (di go - do gi) / do^2."""
    t = triangle_terms(points, triangles) if terms is None else terms
    di, do = t["di"], t["do"]
    r = 1.0 - 2.0 * di / do
    ssq = np.sum(r * r)
    f2 = np.sqrt(ssq / len(r))
    gg = 2.0 * (di[:, None, None] * t["go"] - do[:, None, None] * t["gi"]) / do[:, None, None] ** 2
    coef = r / np.sqrt(len(r) * ssq)
    return float(f2), _scatter(gg * coef[:, None, None], triangles, len(points))


def f12_g12(points, triangles, scl, w1: float = 1.0, w2: float = 1.0):
    """w1 f1 + w2 f2 and w1 g1 + w2 g2 (eq. 5-18) sharing one evaluation of the terms."""
    t = triangle_terms(points, triangles)
    f1, g1 = f1_g1(points, triangles, scl, t)
    f2, g2 = f2_g2(points, triangles, t)
    return w1 * f1 + w2 * f2, w1 * g1 + w2 * g2


def f3_g3_thesis(points: Float[np.ndarray, "n 2"], polygons) -> tuple[float, Float[np.ndarray, "n 2"]]:
    """The thesis's f3 (eq. 5-15) and its partial g3 (eqs. 5-14, 5-16, 5-17), host.

    ``polygons`` is a ``_polygons.Polygons``. Crossing points come from eq. 5-11 solved as
    a 2x2 linear system, and are constants for the derivative: only polygon nodes that
    are mesh vertices get g_i = pa * 0.5 (z_{i+1} - z_{i-1}, x_{i-1} - x_{i+1}).
    """
    pts = np.asarray(points, dtype=np.float64)
    m = np.asarray(polygons.mask)
    kind = np.asarray(polygons.kind)[m]
    i, j = np.asarray(polygons.i)[m], np.asarray(polygons.j)[m]
    a, b = np.asarray(polygons.a)[m], np.asarray(polygons.b)[m]
    poly = np.asarray(polygons.poly)[m]
    nxt = np.asarray(polygons.next)[m]  # used nodes come first, so indices are unchanged
    prv = np.empty_like(nxt)
    prv[nxt] = np.arange(len(nxt))
    pos = np.where((kind == 0)[:, None], pts[i], a)
    c = np.flatnonzero(kind == 2)
    if len(c):
        # (1 - mu) xv1 + mu xv2 = (1 - la) xlast + la xcurr  ->  [xv2 - xv1, xlast - xcurr] [mu, la] = xlast - xv1
        M = np.stack([pts[j[c]] - pts[i[c]], a[c] - b[c]], axis=-1)
        sol = np.linalg.solve(M, (a[c] - pts[i[c]])[..., None])[..., 0]
        pos[c] = pts[i[c]] + sol[:, :1] * (pts[j[c]] - pts[i[c]])
    x, z = pos[:, 0], pos[:, 1]
    npoly = int(polygons.n_polygons)
    pa = 0.5 * np.bincount(poly, x * z[nxt] - x[nxt] * z, minlength=npoly)  # eq. 5-13
    f3 = 0.5 * float(np.sum(pa**2))  # eq. 5-15
    gp = 0.5 * np.stack([z[nxt] - z[prv], x[prv] - x[nxt]], axis=-1)  # eqs. 5-14, 5-16
    per = pa[poly][:, None] * gp  # eq. 5-17, per node
    v = kind == 0
    g = np.zeros_like(pts)
    g[:, 0] = np.bincount(i[v], per[v, 0], minlength=len(pts))
    g[:, 1] = np.bincount(i[v], per[v, 1], minlength=len(pts))
    return f3, g
