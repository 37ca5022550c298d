"""Where the initial mesh's vertices start (host, NumPy): thesis 5-1's size-adapted points.

The points `size_adapted_mesh` smooths and triangulates, in three groups:

1. interior points: a hexagonal lattice at the finest spacing, thinned to the target
   density ``1 / h(x)^2`` by ordered dithering (a Bayer threshold matrix on the lattice
   indices, shifted by the seed), which keeps the survivors locally regular instead of
   random; points within half a spacing of the box are dropped;
2. box-boundary points on the four sides at the local spacing (equal steps of
   ``integral ds / h``), corners included;
3. optionally points along the curves at the local spacing, one on every corner and on
   every junction with another curve (held still while the others settle).

``h = sqrt(3) * scl`` is the edge length of an equilateral triangle whose inscribed
diameter is scl (eq. 5-1); ``hfun(points (n, 2)) -> (n,)`` gives it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from jaxtyping import Float, Int
from scipy.spatial import cKDTree

from ._curves import Curve, junctions
from ._errors import MeshoptError

__all__ = ["SQRT3", "seed_points"]

SQRT3 = float(np.sqrt(3.0))

Box = tuple[float, float, float, float]
HFun = Callable[[np.ndarray], np.ndarray]


def _bayer(k: int) -> Float[np.ndarray, "K K"]:
    """The 2^k x 2^k Bayer ordered-dither matrix, thresholds in (0, 1)."""
    m = np.zeros((1, 1), dtype=np.int64)
    for _ in range(k):
        m = np.block([[4 * m, 4 * m + 2], [4 * m + 3, 4 * m + 1]])
    return (m + 0.5) / m.size


def _hex_lattice(box: Box, h: float, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points ``(n, 2)`` of a hexagonal lattice of spacing h strictly inside box, with
    their integer lattice indices i, j ``(n,)``."""
    xmin, xmax, zmin, zmax = box
    dz = h * SQRT3 / 2
    nj = int(np.ceil((zmax - zmin) / dz)) + 2
    ni = int(np.ceil((xmax - xmin) / h)) + 2
    j = np.arange(-1, nj)
    i = np.arange(-1, ni)
    I, J = np.meshgrid(i, j)
    x = xmin + (I + 0.5 * (J % 2) + shift[0]) * h
    z = zmin + (J + shift[1]) * dz
    keep = (x > xmin) & (x < xmax) & (z > zmin) & (z < zmax)
    return np.column_stack([x[keep], z[keep]]), I[keep], J[keep]


def _side_points(a: np.ndarray, b: np.ndarray, hfun: HFun, nsamp: int = 4097) -> Float[np.ndarray, "s 2"]:
    """Points from a to b (both included) spaced by the local h, in equal steps of integral ds/h."""
    t = np.linspace(0.0, 1.0, nsamp)
    pts = a[None, :] + t[:, None] * (b - a)[None, :]
    length = float(np.linalg.norm(b - a))
    w = 1.0 / hfun(pts)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t) * length)])
    nseg = max(1, int(round(cum[-1])))
    ts = np.interp(np.linspace(0.0, cum[-1], nseg + 1), cum, t)
    ts[0], ts[-1] = 0.0, 1.0
    return a[None, :] + ts[:, None] * (b - a)[None, :]


def _boundary_points(box: Box, hfun: HFun) -> Float[np.ndarray, "b 2"]:
    """Box-boundary points on the four sides, corners once each, counter-clockwise."""
    xmin, xmax, zmin, zmax = box
    c = np.array([[xmin, zmin], [xmax, zmin], [xmax, zmax], [xmin, zmax]], dtype=np.float64)
    sides = [_side_points(c[k], c[(k + 1) % 4], hfun)[:-1] for k in range(4)]
    return np.concatenate(sides)


def _with_stops(
    pts: Float[np.ndarray, "l 2"], extra: Float[np.ndarray, "e 2"], tol: float
) -> tuple[Float[np.ndarray, "l2 2"], Int[np.ndarray, " s"]]:
    """Insert the points ``extra`` that lie on the polyline ``pts`` (within tol) as vertices.
    Returns the new polyline and the indices of the inserted (or matched) vertices."""
    out, idx = pts, []
    for q in np.asarray(extra).reshape(-1, 2):
        a, b = out[:-1], out[1:]
        ab = b - a
        t = np.clip(np.sum((q - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0.0, 1.0)
        d = np.linalg.norm(a + t[:, None] * ab - q, axis=1)
        k = int(np.argmin(d))
        if d[k] > tol:
            continue
        if t[k] <= 0.0 or np.linalg.norm(out[k] - q) <= tol:
            idx.append(k)
        elif t[k] >= 1.0 or np.linalg.norm(out[k + 1] - q) <= tol:
            idx.append(k + 1)
        else:
            out = np.insert(out, k + 1, q, axis=0)
            idx = [i + 1 if i > k else i for i in idx] + [k + 1]
    return out, np.asarray(idx, dtype=np.int64)


def _curve_points(curve: Curve, hfun: HFun, box: Box, junction_points=None) -> Float[np.ndarray, "c 2"]:
    """Points along a curve at the local spacing h, strictly inside the box: equal steps
    of integral ds/h between its corners and the ``junction_points`` on it (where other
    curves meet it), so a vertex lands on each. A closed curve is walked round once."""
    pts = curve.loop_points()
    # Curve.corners gives vertex indices (not a mask): every corner is a stop, so a vertex
    # is seeded on it.
    keep = curve.corners() if len(curve.points) > 2 else np.zeros(0, np.int64)
    if junction_points is not None and len(junction_points):
        # Indices shift as junction vertices go in: mark the corners by position first.
        corner_xy = pts[keep]
        pts, at_junction = _with_stops(pts, junction_points, 1e-9 * float(np.ptp(pts, axis=0).max() + 1.0))
        keep = np.r_[_with_stops(pts, corner_xy, 0.0)[1], at_junction].astype(np.int64)
    stops = np.unique(np.r_[0, keep, len(pts) - 1])
    out = []
    for a, b in zip(stops[:-1], stops[1:]):
        piece = pts[a : b + 1]
        seg = np.linalg.norm(np.diff(piece, axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(seg)]
        dense_s = np.linspace(0.0, arc[-1], max(64, 8 * len(piece)))
        dense = np.c_[np.interp(dense_s, arc, piece[:, 0]), np.interp(dense_s, arc, piece[:, 1])]
        w = 1.0 / hfun(dense)
        cum = np.r_[0.0, np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(dense_s))]
        nseg = max(1, int(round(cum[-1])))
        s = np.interp(np.linspace(0.0, cum[-1], nseg + 1), cum, dense_s)
        out.append(np.c_[np.interp(s, arc, piece[:, 0]), np.interp(s, arc, piece[:, 1])][:-1])
    if not curve.closed:
        out.append(pts[-1:])
    q = np.concatenate(out)
    xmin, xmax, zmin, zmax = box
    inside = (q[:, 0] > xmin) & (q[:, 0] < xmax) & (q[:, 1] > zmin) & (q[:, 1] < zmax)
    return q[inside]


def _interior_points(box: Box, hfun: HFun, rng: np.random.Generator) -> Float[np.ndarray, "i 2"]:
    """The dithered lattice (group 1): density 1 / h^2, none within ~h/2 of the box."""
    xmin, xmax, zmin, zmax = box
    # the finest spacing: a grid sample, then refined on the lattice itself
    g = np.stack(np.meshgrid(np.linspace(xmin, xmax, 257), np.linspace(zmin, zmax, 257)), -1).reshape(-1, 2)
    hg = hfun(g)
    if not np.all(np.isfinite(hg)) or np.any(hg <= 0):
        raise MeshoptError("size_fn must return finite positive sizes over the box")
    shift = rng.random(2)
    hl = float(hg.min())
    for _ in range(4):
        lat, I, J = _hex_lattice(box, hl, shift)
        hp = hfun(lat)
        if hp.min() >= hl * 0.999:
            break
        hl = float(hp.min())
    k = 4
    bay = _bayer(k)
    off = rng.integers(0, 2**k, size=2)
    thr = bay[(I + off[0]) % 2**k, (J + off[1]) % 2**k]
    keep = thr < (hl / hp) ** 2
    pin, hin = lat[keep], hp[keep]
    # keep interior points off the box by about half a lattice row
    dist = np.minimum.reduce([pin[:, 0] - xmin, xmax - pin[:, 0], pin[:, 1] - zmin, zmax - pin[:, 1]])
    return pin[dist > 0.45 * hin]


def seed_points(
    box: Box, hfun: HFun, rng: np.random.Generator, curves: Sequence[Curve] = ()
) -> tuple[Float[np.ndarray, "b 2"], Float[np.ndarray, "c 2"], Float[np.ndarray, "i 2"]]:
    """The three groups of starting points: (box sides, curves, interior).

    Curve points too close to the box or to each other (where curves meet) go, and so do
    interior points within h/2 of a curve point, so nothing crowds the curves.
    """
    xmin, xmax, zmin, zmax = box
    pin = _interior_points(box, hfun, rng)
    pb = _boundary_points(box, hfun)
    pc = (
        np.concatenate([_curve_points(c, hfun, box, junctions(curves, i)) for i, c in enumerate(curves)])
        if len(curves)
        else np.zeros((0, 2))
    )
    if len(pc):
        hc = hfun(pc)
        dbox = np.minimum.reduce([pc[:, 0] - xmin, xmax - pc[:, 0], pc[:, 1] - zmin, zmax - pc[:, 1]])
        pc, hc = pc[dbox > 0.45 * hc], hc[dbox > 0.45 * hc]
        keep_c = np.ones(len(pc), bool)
        for i, j in sorted(cKDTree(pc).query_pairs(0.3 * float(hc.min()))):
            if keep_c[i] and np.linalg.norm(pc[i] - pc[j]) < 0.3 * min(hc[i], hc[j]):
                keep_c[j] = False
        pc = pc[keep_c]
        near, _ = cKDTree(pc).query(pin, k=1)
        pin = pin[near > 0.5 * hfun(pin)]
    return pb, pc, pin
