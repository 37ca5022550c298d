"""Pinch-outs and close curves (issue 20 item 3): a size limit across narrow gaps. Host NumPy.

Where two curves (two interfaces, or an interface and the domain boundary) run closer
than about one layer of elements, no mesh of the velocity-driven size can have its edges on both:
the triangles between them span the gap and the curves are missed by a good part of an
element (the property test of issue 22 found 0.3-0.6 scl). The limit here lowers the
target inscribed diameter to ``gap / (1.5 * across)``, so that ``across`` layers of
near-equilateral triangles (height 1.5 d for inscribed diameter d) fit, and grades it back
to the velocity-driven size away from the gap (`limit_gradation`).

A gap is measured from each sample point p of a curve to the nearest point q of any other
curve, and counts only where the two curves face each other: the direction p -> q is
within ``_FACING`` of p's normal. Curves that meet at a junction at a wide angle (a horizon
ending on the side, at any angle above 30 degrees) are thus not refined at the junction,
while a wedge narrower than 30 degrees (a pinch-out) is, down to ``floor`` of the size.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Float
from scipy.spatial import cKDTree

from ._curves import Curve
from ._errors import MeshoptError
from ._sizing import SizeField, limit_gradation

# p -> q within 60 degrees of p's normal: |cos(angle to the tangent)| < 0.5. A junction at
# 30 degrees or wider counts as a corner (a horizon ending on a side); a narrower wedge as
# a pinch-out (a 9.5-degree wedge: q min 0.42 without the limit, 0.72 with it).
_FACING = 0.5
# nearest segment midpoints tried per sample (see _nearest_on): against a straight curve at
# gap g the rivals of the nearest segment have midpoints within sqrt(g s) along it, about
# 5 of them at the widest gap that is limited (1.5 across scl = 6 samples at across 1);
# 16 leaves a margin up to across 4
_NEAREST = 16


def split_segments(loop: Float[np.ndarray, "m 2"], n: np.ndarray):
    """Each segment of the path ``loop`` cut into ``n[i]`` equal pieces (host): the points
    ``(l, 2)`` (each segment's start and inner points; the path's last point left out), the
    segment each lies on and its fraction along it."""
    a, b = loop[:-1], loop[1:]
    seg = np.repeat(np.arange(len(a)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return a[seg] + t[:, None] * (b - a)[seg], seg, t


def subdivide(loop: Float[np.ndarray, "m 2"], spacing: float) -> Float[np.ndarray, "l 2"]:
    """A path with every segment cut into pieces at most ``spacing`` long, its own points
    (a curve's corners) all kept, its last point included (host). Not `Curve.resample`:
    that validates the new curve (an O(l^2) self-crossing test: 10 s at 1e5 triangles,
    ~100 s at 1e6)."""
    n = np.maximum(1, np.ceil(np.linalg.norm(np.diff(loop, axis=0), axis=1) / spacing).astype(np.int64))
    return np.vstack([split_segments(loop, n)[0], loop[-1:]])


def _pieces(curves: Sequence[Curve], spacing: float):
    """Each curve cut every ``spacing`` metres (corners kept): its segments' end points (host)."""
    loops = [subdivide(c.loop_points(), spacing) for c in curves]  # (l_i, 2) each
    return [(lp[:-1], lp[1:]) for lp in loops]


def _nearest_on(p: Float[np.ndarray, "k 2"], a, b) -> tuple[Float[np.ndarray, "k 2"], Float[np.ndarray, " k"]]:
    """Nearest points to ``p`` on the segments (a, b), none longer than the sampling (host).

    A segment of length at most s has all its points within s / 2 of its midpoint, so the
    nearest segment's midpoint is among the nearest ones (``_NEAREST``).
    """
    _, nbr = cKDTree(0.5 * (a + b)).query(p, k=min(len(a), _NEAREST))
    nbr = nbr.reshape(len(p), -1)  # (k, j)
    best = np.full(len(p), np.inf)
    foot = np.zeros_like(p)
    for s in nbr.T:
        ab = b[s] - a[s]
        u = np.clip(np.sum((p - a[s]) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0.0, 1.0)
        q = a[s] + u[:, None] * ab
        dist = np.linalg.norm(q - p, axis=1)
        better = dist < best
        best = np.where(better, dist, best)
        foot[better] = q[better]
    return foot, best


def curve_gaps(
    curves: Sequence[Curve], spacing: float
) -> tuple[Float[np.ndarray, "k 2"], Float[np.ndarray, "k 2"], Float[np.ndarray, " k"]]:
    """Sample points p on the curves where another curve faces them, the nearest points q
    on it, and the gap |q - p| (metres).

    For each sample p (the segment midpoints of each curve cut every ``spacing``
    metres) the nearest point q on any *other* curve; kept where p -> q is within 60 degrees
    of the normal at p.
    """
    pieces = _pieces(curves, spacing)
    touch = 1e-9 * float(np.ptp(np.vstack([c.points for c in curves]), axis=0).max())
    out_p, out_q, out_g = [np.zeros((0, 2))], [np.zeros((0, 2))], [np.zeros(0)]
    for i, (a, b) in enumerate(pieces):
        others = [pc for j, pc in enumerate(pieces) if j != i]
        if not others:
            continue
        p = 0.5 * (a + b)  # (k, 2)
        t = (b - a) / np.maximum(np.linalg.norm(b - a, axis=1, keepdims=True), 1e-300)
        q, gap = _nearest_on(p, np.vstack([o[0] for o in others]), np.vstack([o[1] for o in others]))
        # a zero gap is a junction (a horizon ending on the side), not a narrow gap: counted,
        # it floored the size there (the small test model's smallest di/scl 0.163, not 0.770)
        facing = (np.abs(np.sum((q - p) * t, axis=1)) < _FACING * gap) & (gap > touch)
        out_p.append(p[facing])
        out_q.append(q[facing])
        out_g.append(gap[facing])
    return np.vstack(out_p), np.vstack(out_q), np.concatenate(out_g)


def gap_limits(
    size: SizeField, curves: Sequence[Curve], across: float
) -> tuple[Float[np.ndarray, "k 2"], Float[np.ndarray, " k"]]:
    """Points across each narrow gap and the inscribed diameter ``gap / (1.5 across)`` they
    need, where that is below ``size`` (host); none for ``across`` 0."""
    if not (np.isfinite(across) and across >= 0):
        raise MeshoptError(f"across must be a number of elements >= 0, got {across!r}")
    if across == 0:
        return np.zeros((0, 2)), np.zeros(0)
    # half a grid cell along the curves, so that every grid node beside a gap gets its limit
    spacing = min(0.25 * float(np.min(size.sample(np.vstack([c.points for c in curves])))), 0.5 * min(size.spacing))
    p, q, gap = curve_gaps(curves, spacing)
    want = gap / (1.5 * across)  # (k,)
    narrow = want < size.sample(p)
    p, q, want = p[narrow], q[narrow], want[narrow]
    if not len(p):
        return np.zeros((0, 2)), np.zeros(0)
    # the whole segment p -> q, every half grid cell, carries the limit
    n = int(np.ceil(np.max(np.linalg.norm(q - p, axis=1)) / (0.5 * min(size.spacing)))) + 1
    s = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    return (p[:, None, :] + s * (q - p)[:, None, :]).reshape(-1, 2), np.repeat(want, n + 1)


def lower_size(
    size: SizeField, points: Float[np.ndarray, "k 2"], want: Float[np.ndarray, " k"], *, grade: float, floor: float
) -> SizeField:
    """``size`` lowered to ``want`` on the grid nodes around each point, graded at ``grade``
    (metres of size per metre), never below ``floor`` times ``size``; ``size`` itself when
    no point asks for less (host)."""
    h = size.values
    low = want < size.sample(points) if len(points) else np.zeros(0, bool)
    if not low.any():
        return size
    points, want = points[low], want[low]
    limit = np.full(h.shape, np.inf)
    dx, dz = size.spacing
    nz, nx = h.shape
    fx = np.floor((points[:, 0] - size.origin[0]) / dx).astype(int)
    fz = np.floor((points[:, 1] - size.origin[1]) / dz).astype(int)
    for ox in (0, 1):  # the four grid nodes around each point
        for oz in (0, 1):
            np.minimum.at(limit, (np.clip(fz + oz, 0, nz - 1), np.clip(fx + ox, 0, nx - 1)), want)
    limit = limit_gradation(np.minimum(limit, np.max(h)), size.spacing, grade)
    return SizeField(np.maximum(np.minimum(h, limit), floor * h), size.spacing, size.origin)


def limit_gaps(
    size: SizeField, curves: Sequence[Curve], *, across: float, grade: float, floor: float
) -> SizeField:
    """``size`` lowered so that ``across`` elements fit across every gap between curves (host).

    The limit ``gap / (1.5 across)`` is put on the grid nodes along each gap, graded at
    ``grade`` and taken where it is smaller than ``size``, but never below ``floor`` times
    ``size`` (a pinch-out's tip would otherwise ask for nothing). ``across`` 0 returns
    ``size`` itself; so does a set of curves without a narrow gap.
    """
    return lower_size(size, *gap_limits(size, curves, across), grade=grade, floor=floor)
