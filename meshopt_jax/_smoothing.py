"""Curves smoothed at the element scale (issue 20 item 2, ``follow="smooth"``): the
thesis's way with features below the element size (section 5-4, figure 5-15), for users
who would rather keep the time step than follow every tooth. Host NumPy.

Each curve is smoothed by a Gaussian along its arc length of standard deviation
``smoothing`` times the median target size along it (the thesis smooths its zigzag by
40 m under 32-47 m elements: about one scl). A vertex of a segment longer than two
standard deviations stays where it is (a corner of the domain box, where a topography
meets the model's side), and so do an open curve's ends: only the features shorter than
the element are rounded.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._curves import Curve
from ._gaps import split_segments
from ._sizing import SizeField


def smooth_curve(curve: Curve, length: float) -> Curve:
    """``curve`` smoothed by a Gaussian of ``length`` metres; the segments longer than two
    lengths (and their end vertices) kept as they are, the rest cut every ``length / 2``
    first, so that the Gaussian's arc-length weights are even (a long side's corner,
    weighted by its half side, pulled the topography's first vertices 40 m onto it)."""
    loop = curve.loop_points()  # (l, 2)
    seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)  # (l-1,)
    long = seg > 2.0 * length
    if long.all() or len(seg) < 2:
        return curve
    n = np.where(long, 1, np.maximum(1, np.ceil(seg / (0.5 * length)).astype(np.int64)))
    dense, idx, t = split_segments(loop, n)  # each segment's points, its end left out
    # a point stays if it starts a long segment or ends one (the next segment's first point)
    keep = long[idx] & (t == 0)
    keep |= (t == 0) & np.r_[long[-1] if curve.closed else False, long[:-1]][idx]
    if not curve.closed:
        dense, keep = np.vstack([dense, loop[-1:]]), np.r_[keep, True]
        keep[0] = True
    smoothed = Curve(dense, closed=curve.closed, name=curve.name).smooth_gaussian(length).points
    return Curve(np.where(keep[:, None], dense, smoothed), closed=curve.closed, name=curve.name)


def smooth_curves(curves: Sequence[Curve], size: SizeField, smoothing: float) -> list[Curve]:
    """Every curve smoothed at ``smoothing`` times its median scl (host); unchanged where
    nothing on it is shorter than two standard deviations (the built-in smooth models)."""
    return [smooth_curve(c, smoothing * float(np.median(size.sample(c.points)))) for c in curves]
