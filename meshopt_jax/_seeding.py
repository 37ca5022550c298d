"""Where the initial mesh's vertices start (host, NumPy): thesis 5-1's size-adapted points.

The points `size_adapted_mesh` smooths and triangulates, in three groups:

1. interior points: banded hexagonal lattices. The range of h is cut into bands of
   ratio ``BAND_RATIO``; each band gets its own lattice, at the band's middle spacing,
   kept where h falls in the band, so the start is a perfect lattice (no valence defect)
   inside each band and has defects only along the seams between bands, where the size
   changes and an equilateral mesh needs them. A point within ``SEAM_GAP`` h of a point
   kept before it is dropped; points within half a spacing of the box are dropped;
2. box-boundary points on the four sides at the local spacing (equal steps of
   ``integral ds / h``), corners included;
3. optionally points along the curves at the local spacing, one on every corner and on
   every junction with another curve (held still while the others settle).

``h = sqrt(3) * scl`` is the edge length of an equilateral triangle whose inscribed
diameter is scl (eq. 5-1); ``hfun(points (n, 2)) -> (n,)`` gives it.

Why bands (issue 21): the optimiser keeps the start's valence defects (model2 at 1e5
triangles: 18.8 % of the vertices after stage 1, 18.1 % at the end), and they hold three
quarters of the shape loss. A size that grows by g per unit length needs dislocations at
a density of about g / h^2 only, a few percent of the vertices at these sizes; the former
start (one lattice at the finest spacing, thinned by ordered dithering) left 19 % after
the DistMesh steps, scattered. The bands put 3.0 % (Gmsh's Frontal-Delaunay: 8 %).
Measured on model2 with the default pipeline, bands against dithering:

| triangles | defects at the end | q min | q mean | f1 | smallest di/scl | dt assembled |
|---|---:|---:|---:|---:|---:|---:|
| 1e4 | 7.8 % / 17.2 % | 0.774 / 0.799 | 0.9891 / 0.9835 | 0.056 / 0.061 | 0.644 / 0.725 | 6.38 / 7.18 ms |
| 1e5 | 3.0 % / 18.1 % | 0.776 / 0.742 | 0.9953 / 0.9847 | 0.039 / 0.059 | 0.666 / 0.711 | 2.09 / 2.30 ms |

At the built-in sizes (about 1,600 triangles) a band is two or three rows wide and the
seams are everywhere: model1 q mean 0.9861 / 0.9805, f1 0.058 / 0.068; zigzag_smooth
0.9861 / 0.9806, 0.053 / 0.069; but model2 0.9792 / 0.9795, f1 0.081 / 0.073.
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

# Size ratio of one lattice band: h is within sqrt(1.1) of the lattice's spacing, which
# the DistMesh steps and the solves even out. On model2 at 1e4 triangles 1.05 (twice the
# seams) ended at q mean 0.9890 and f1 0.051 against 0.9897 and 0.048 (a first version
# of the bands, the same pipeline).
BAND_RATIO = 1.1
# Closest two seeded interior points may come, in h: a lattice neighbour is 1 h away, a
# seam point nearer than this would make a sliver the smoother must first undo.
SEAM_GAP = 0.6

Box = tuple[float, float, float, float]
HFun = Callable[[np.ndarray], np.ndarray]


def _hex_lattice(box: Box, h: float, shift: np.ndarray) -> Float[np.ndarray, "n 2"]:
    """Points of a hexagonal lattice of spacing h strictly inside box, rows along x,
    shifted by ``shift (2,)`` of a spacing and of a row."""
    xmin, xmax, zmin, zmax = box
    dz = h * SQRT3 / 2
    j = np.arange(-1, int(np.ceil((zmax - zmin) / dz)) + 2)
    i = np.arange(-1, int(np.ceil((xmax - xmin) / h)) + 2)
    I, J = np.meshgrid(i, j)
    x = xmin + (I + 0.5 * (J % 2) + shift[0]) * h
    z = zmin + (J + shift[1]) * dz
    keep = (x > xmin) & (x < xmax) & (z > zmin) & (z < zmax)
    return np.column_stack([x[keep], z[keep]])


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
    """The banded lattices (group 1): density about 1 / h^2, none within ~h/2 of the box.

    Band k holds the points where ``lo * BAND_RATIO^k <= h < lo * BAND_RATIO^(k + 1)`` of a
    lattice of spacing ``lo * BAND_RATIO^(k + 1/2)`` (so h is within a factor
    ``sqrt(BAND_RATIO)`` of the spacing, but in the two outermost bands, which also take
    the sizes the 257 x 257 grid sample missed); all lattices share the seed's shift.
    Where two bands meet, the thinning leaves the seam a little short of points (3-7 %
    of the density across a seam parallel to the rows, measured on a graded box), which
    the DistMesh steps then close."""
    xmin, xmax, zmin, zmax = box
    g = np.stack(np.meshgrid(np.linspace(xmin, xmax, 257), np.linspace(zmin, zmax, 257)), -1).reshape(-1, 2)
    hg = hfun(g)
    if not np.all(np.isfinite(hg)) or np.any(hg <= 0):
        raise MeshoptError("size_fn must return finite positive sizes over the box")
    # band 0's spacing is the smallest h on the grid; the outermost bands take the sizes
    # the grid's nodes miss
    lo = float(hg.min()) / np.sqrt(BAND_RATIO)
    nband = max(1, int(np.ceil(np.log(float(hg.max()) / lo) / np.log(BAND_RATIO))))
    edges = lo * BAND_RATIO ** np.arange(nband + 1, dtype=np.float64)
    edges[0], edges[-1] = 0.0, np.inf
    shift = rng.random(2)
    cell = np.array([(xmax - xmin) / 256, (zmax - zmin) / 256])
    parts = []
    for k in range(nband):
        near = g[(hg >= edges[k] / BAND_RATIO) & (hg < edges[k + 1] * BAND_RATIO)]
        if not len(near):
            continue
        # the lattice only over the band's part of the box (a grid cell more on each side)
        a, b = np.maximum(near.min(0) - cell, (xmin, zmin)), np.minimum(near.max(0) + cell, (xmax, zmax))
        lat = _hex_lattice((a[0], b[0], a[1], b[1]), lo * BAND_RATIO ** (k + 0.5), shift)
        hp = hfun(lat)
        inband = (hp >= edges[k]) & (hp < edges[k + 1])
        parts.append((lat[inband], hp[inband]))
    pin, hin = _thinned(np.concatenate([q for q, _ in parts]), np.concatenate([h for _, h in parts]), SEAM_GAP)
    # keep interior points off the box by about half a lattice row
    dist = np.minimum.reduce([pin[:, 0] - xmin, xmax - pin[:, 0], pin[:, 1] - zmin, zmax - pin[:, 1]])
    return pin[dist > 0.45 * hin]


def _thinned(p: Float[np.ndarray, "n 2"], h: Float[np.ndarray, " n"], gap: float):
    """``(p, h)`` without the points closer than ``gap * h`` (the smaller h of the pair) to
    a point kept before them (greedy in index order). Only points on different lattices
    come that close: one lattice's points are a spacing apart."""
    # a close pair is nearer than gap * (the smaller h): at most a few such neighbours, so
    # the 8 nearest suffice (one radius for all would pair a fine point with every point
    # within gap * max h: 17 M pairs for a size ratio of 20)
    if len(p) < 2:
        return p, h
    # the 2nd to 9th nearest (the 1st is the point itself); a missing one has index len(p)
    d, j = cKDTree(p).query(p, k=np.arange(2, 10), distance_upper_bound=gap * float(h.max()))  # (n, 8)
    i = np.broadcast_to(np.arange(len(p))[:, None], j.shape)
    ok = (j < len(p)) & (j > i)
    i, j, d = i[ok], j[ok], d[ok]
    close = d < gap * np.minimum(h[i], h[j])
    pairs = np.column_stack([i[close], j[close]])
    if not len(pairs):
        return p, h
    drop = np.zeros(len(p), bool)
    for a, b in pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]:  # a few per seam point
        if not drop[a]:
            drop[b] = True
    return p[~drop], h[~drop]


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
