"""Curve features below the element size (issue 20 item 2, "refine"): the size each curve
needs so that mesh edges can follow it within a tolerance. Host NumPy.

A mesh follows a curve with edges of length e = sqrt(3) d (d the inscribed diameter of a
near-equilateral triangle) whose end vertices lie on the curve and on its key points (the
corners turning more than 30 degrees, which the pipeline makes vertices). At each sample p
of a curve the window of arc length e around p, cut at the key points on either side, is
replaced by the chord between its ends; the curve's largest distance from that chord is
what an edge there would miss it by. The size at p is the largest d (a ladder of
fractions of the velocity's scl, down to ``floor``) whose chord stays within ``tolerance``
scl of the curve; and an edge is never longer than the piece of curve between two key
points (else one of them could not be a vertex): teeth of 33 m of arc under 32-47 m
elements ask for 19 m (0.4-0.6 scl) there, a domain box's corners nothing.

Except a piece shorter than the floor's edge (a / sqrt(3) below ``floor`` scl somewhere
along it): `lower_size` floors the size there anyway, so its limit only left a zone at the
floor around the piece, whose triangles crowd the piece's key points. Such a piece asks
nothing; its key points take their other pieces' limits. The sharp zigzag's two end
pieces (16 m, at a 39-degree and a 142-degree side corner): with the limit, the smallest
di/scl over seeds 0-3 was 0.166, 0.184, 0.182, 0.182 (three triangles of 0.17-0.18 round
the last tooth on seed 0, 0.19-0.20 at the other end on seeds 2, 3) and the assembled
time step 4.5-6.0 ms; without, 0.187, 0.188, 0.190, 0.185 and 7.1-7.3 ms, all at the
39-degree corner, whose one triangle has that piece and angle whatever the size
(`_corners` lengthens it).

These limits assume edges of the target's length placed anywhere along the curve; the
optimised mesh's edges spread about it (on faulted's curves the 90th percentile is 1.23
times the target, and a chord misses an arc by kappa L^2 / 8), so a rough curve can
still be missed. `miss_limits` measures the finished mesh and asks for the size that
would have followed it where it did not (the pipeline's refit).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Float

from ._curves import Curve
from ._gaps import subdivide
from ._mesh import Mesh
from ._sizing import SizeField

# the ladder of d / scl tried, largest first: each step 0.8x, so the size found is within
# 25 % of the largest that follows the curve
_LADDER = 0.8 ** np.arange(0, 14)
_CORNER = 30.0  # degrees: the key points' corner angle (`key_points`)
# a refit aims every sample at this fraction of the tolerance: the size is lowered to
# sqrt(aim tolerance / miss) of the target wherever that is below it (a chord's miss goes
# as its length squared), also at samples still within the tolerance, which the next
# mesh's edges, spread about the target, could miss (faulted at tolerance 0.05: lowering
# only the samples over the tolerance, to 0.8 sqrt(tolerance / miss), left it 0.064 and
# 0.068 scl off after one and two refits; aiming all at 0.6 met it in one, 0.049)
_REFIT_AIM = 0.6
#: a closed curve's corner sharper than this (inside, degrees) gets one triangle (`_corners`)
SHARP = 100.0


def _corner_flags(loop: Float[np.ndarray, "l 2"], closed: bool) -> np.ndarray:
    """(l,) True at the key points of one resampled curve: corners and an open curve's ends."""
    u = loop[1:-1] - loop[:-2]
    v = loop[2:] - loop[1:-1]
    cos = np.sum(u * v, axis=1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
    flags = np.zeros(len(loop), bool)
    flags[1:-1] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) > _CORNER
    if closed:  # the loop's first and last points are the same point
        w = loop[1] - loop[0]
        z = loop[-1] - loop[-2]
        c0 = np.dot(z, w) / max(np.linalg.norm(z) * np.linalg.norm(w), 1e-300)
        flags[0] = flags[-1] = np.degrees(np.arccos(np.clip(c0, -1.0, 1.0))) > _CORNER
    else:
        flags[0] = flags[-1] = True
    return flags


def _window_miss(p: Float[np.ndarray, "l 2"], lo: np.ndarray, hi: np.ndarray, reach: int) -> np.ndarray:
    """(l,) the largest distance of p[lo_i..hi_i] from the chord p[lo_i] -> p[hi_i] (host)."""
    a, b = p[lo], p[hi]
    ab = b - a
    length = np.maximum(np.linalg.norm(ab, axis=1), 1e-300)
    miss = np.zeros(len(p))
    i = np.arange(len(p))
    for o in range(-reach, reach + 1):
        j = np.clip(i + o, 0, len(p) - 1)
        inside = (j >= lo) & (j <= hi)
        cross = np.abs(ab[:, 0] * (p[j, 1] - a[:, 1]) - ab[:, 1] * (p[j, 0] - a[:, 0])) / length
        miss = np.where(inside, np.maximum(miss, cross), miss)
    return miss


def _curve_limits(curve: Curve, size: SizeField, spacing: float, tolerance: float, floor: float):
    """Sample points of one curve and the inscribed diameter each needs (inf: no limit)."""
    loop = subdivide(curve.loop_points(), spacing)  # (l, 2)
    flags = _corner_flags(loop, curve.closed)
    idx = np.arange(len(loop))
    prev_key = np.maximum.accumulate(np.where(flags, idx, 0))
    next_key = np.minimum.accumulate(np.where(flags, idx, len(loop) - 1)[::-1])[::-1]
    scl = size.sample(loop)  # (l,)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))]  # (l,)
    want = np.full(len(loop), np.inf)
    settled = np.zeros(len(loop), bool)
    for f in _LADDER[_LADDER >= floor]:
        half = 0.5 * np.sqrt(3.0) * f * scl  # (l,) half an edge, metres of arc
        lo = np.maximum(np.searchsorted(arc, arc - half, side="left"), prev_key)
        hi = np.minimum(np.searchsorted(arc, arc + half, side="right") - 1, next_key)
        reach = int(max(np.max(idx - lo), np.max(hi - idx)))
        ok = _window_miss(loop, lo, hi, reach) <= tolerance * scl
        fresh = ok & ~settled
        want[fresh] = np.where(f < 1.0, f * scl[fresh], np.inf)
        settled |= ok
    want[~settled] = floor * scl[~settled]
    pieces = _piece_limits(arc, flags, np.sqrt(3.0) * floor * scl)
    return loop, np.minimum(want, pieces / np.sqrt(3.0))


def _piece_limits(arc: Float[np.ndarray, " l"], flags: np.ndarray, short: np.ndarray | None = None) -> np.ndarray:
    """(l,) the arc length of the piece between the key points around each sample (a key
    point: the shorter of its two pieces). An edge longer than that cannot have both key
    points as vertices: the teeth of a sharp zigzag would be cut. ``arc``: the samples'
    arc lengths. A piece shorter than ``short`` (the floor's edge, (l,)) at any of its
    samples counts as no limit (the module's docstring)."""
    keys = np.flatnonzero(flags)
    if len(keys) < 2:
        return np.full(len(arc), np.inf)
    pieces = np.diff(arc[keys])  # (K-1,)
    if short is not None:
        longest = np.maximum.reduceat(short[: keys[-1] + 1], keys[:-1])  # (K-1,) each piece's largest
        pieces = np.where(pieces < longest, np.inf, pieces)
    which = np.clip(np.searchsorted(keys, np.arange(len(arc)), side="right") - 1, 0, len(pieces) - 1)
    out = pieces[which]
    at = keys[1:-1]
    out[at] = np.minimum(pieces[:-1], pieces[1:])
    return out


def feature_limits(
    curves: Sequence[Curve], size: SizeField, *, tolerance: float, floor: float
) -> tuple[Float[np.ndarray, "k 2"], Float[np.ndarray, " k"]]:
    """Points on the curves where the velocity's size is too coarse to follow them within
    ``tolerance`` scl, and the inscribed diameter each needs (metres)."""
    spacing = min(0.1 * float(np.min(size.sample(np.vstack([c.points for c in curves])))), 0.5 * min(size.spacing))
    pts, want = [np.zeros((0, 2))], [np.zeros(0)]
    for c in curves:
        p, w = _curve_limits(c, size, spacing, tolerance, floor)
        keep = w < size.sample(p)
        pts.append(p[keep])
        want.append(w[keep])
    return np.vstack(pts), np.concatenate(want)


def miss_limits(
    mesh: Mesh, curves: Sequence[Curve], size: SizeField, target: SizeField, *, tolerance: float, floor: float
) -> tuple[Float[np.ndarray, "k 2"], Float[np.ndarray, " k"], float]:
    """Where the finished ``mesh`` comes near to missing a curve (the distance
    `quality_report` gives, over the velocity's ``size``, above ``_REFIT_AIM`` of
    ``tolerance`` scl): those sample points, the inscribed diameter each needs (``target``
    there times sqrt(aim tolerance / miss), never below ``floor`` times ``size``), and the
    largest miss (scl). Host."""
    from ._quality import curve_samples

    pts, want, worst = [np.zeros((0, 2))], [np.zeros(0)], 0.0
    for c in curves:
        p, _, rel = curve_samples(mesh, c, size)
        if not len(rel):
            continue
        worst = max(worst, float(np.max(rel)))
        off = rel > _REFIT_AIM * tolerance
        p, rel = p[off], rel[off]
        d = target.sample(p) * np.sqrt(_REFIT_AIM * tolerance / rel)
        pts.append(p)
        want.append(np.maximum(d, floor * size.sample(p)))
    return np.vstack(pts), np.concatenate(want), worst
