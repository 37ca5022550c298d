"""Interfaces from the velocity model: iso-velocity contours as `Curve`s (host, NumPy; issue 20 item 4).

A layered model sampled on a grid carries its interfaces as jumps of vp between
neighbouring nodes. ``curves_from_velocity`` finds them and returns each one as a
`Curve` that `mesh_model` can take beside the domain curve:

1. levels: given, or one per group of jumps. A grid edge (two neighbouring nodes) jumps
   when |v1 - v2| / min(v1, v2) > ``jump``; every jump edge is an interval [lo, hi] of
   velocity, and the fewest levels that lie inside every such interval are found by
   greedy interval stabbing, each level at the middle of its group's common part. For a
   piecewise-constant model that is the midpoint of the two velocities, so the contour
   crosses each jump edge half way: within a grid spacing of the true interface.
2. contours: ``contourpy`` (matplotlib's contourer) on the bilinear grid. With automatic
   levels a contour is kept only where it crosses jump edges that the level owns (the
   level nearest the edge's mid velocity), so a level that a smooth gradient also
   passes gives no curve there, and where a layer pinches out the two levels of its top
   and bottom do not both follow the boundary beyond it: one of them stops there.
3. finishing: pieces shorter than ``min_length`` are dropped; each is smoothed with a
   Gaussian of ``smoothing`` metres of arc length (2 grid spacings) (`Curve.smooth_gaussian`, ends fixed),
   which rounds the 45-degree staircase a blocky grid gives, then resampled every
   ``spacing`` metres; ends within half a grid cell of the model's edge are put on it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._curves import Curve
from ._errors import MeshoptError
from ._sizing import VelocityModel

__all__ = ["curves_from_velocity", "jump_levels"]

#: relative jump between neighbouring nodes that marks an interface. Measured on the
#: built-in models (8 m grid): their smooth gradients change vp by at most 0.2 % a cell
#: and their interfaces jump by 15 % (model2's 2700 over ~2330 m/s) to 47 %; a 1 km/s per
#: km gradient on a 10 m grid is 0.5 %. 5 % is 10 x the steep gradient, 1/3 of the weakest jump.
DEFAULT_JUMP = 0.05
#: pieces shorter than this many grid cells are dropped by default (speckle, cut corners)
MIN_LENGTH_CELLS = 5.0
#: Gaussian smoothing, in grid spacings. Measured on the sinusoidal interface of
#: tests/test_contours.py (10 m grid): the raw contour turns by 3262 degrees in all (the
#: exact curve 140), at 1 / 2 / 3 grid spacings 1026 / 224 / 155; its rms distance to the
#: exact curve is 2.60 m raw, 1.95 / 1.77 / 1.86 m smoothed (least at 2); it moves by at
#: most 2.4 / 3.9 / 4.8 m, under the h/2 the staircase is off by.
SMOOTHING_CELLS = 2.0
#: with scaleref, points this fraction of the smallest scl next to the curve apart (the
#: built-in curves are 0.6 scl apart and mesh well)
SCL_FRACTION = 0.5


def _axes(model: VelocityModel) -> tuple[np.ndarray, np.ndarray]:
    """Node coordinates x (nx,), z (nz,)."""
    nz, nx = model.shape
    (dx, dz), (x0, z0) = model.spacing, model.origin
    return x0 + dx * np.arange(nx), z0 + dz * np.arange(nz)


def _edges(vp: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(lo, hi) of the velocity on every grid edge: along x (nz, nx-1), then along z (nz-1, nx)."""
    a, b = vp[:, :-1], vp[:, 1:]
    c, d = vp[:-1, :], vp[1:, :]
    return (np.minimum(a, b), np.maximum(a, b)), (np.minimum(c, d), np.maximum(c, d))


def _jumps(lo: np.ndarray, hi: np.ndarray, jump: float) -> np.ndarray:
    """Where an edge's relative jump exceeds ``jump`` (bool, the edges' shape)."""
    return (hi - lo) > jump * lo


def _stab(lo: np.ndarray, hi: np.ndarray) -> list[float]:
    """Fewest levels such that each interval [lo_i, hi_i] holds one (greedy by right end),
    each at the middle of its group's common part (host, (n,) inputs)."""
    levels = []
    order = np.argsort(hi, kind="stable")
    lo, hi = lo[order], hi[order]
    i, n = 0, len(lo)
    while i < n:
        right, left = hi[i], lo[i]
        j = i + 1
        # hi is sorted, so the group's common part is [max lo, hi[i]] while lo < hi[i]
        while j < n and lo[j] < right:
            left = max(left, lo[j])
            j += 1
        levels.append(0.5 * (left + right))
        i = j
    return levels


def jump_levels(model: VelocityModel, jump: float = DEFAULT_JUMP) -> tuple[float, ...]:
    """The iso-velocity levels `curves_from_velocity` takes by default, ascending (host).

    One level per group of grid edges whose relative jump |v1 - v2| / min(v1, v2) exceeds
    ``jump``: the fewest levels that lie inside every jump edge's velocity interval, each
    in the middle of its group's common part (the midpoint of the two velocities of a
    piecewise-constant model). An empty tuple where nothing jumps.
    """
    _check_model(model)
    _check_positive(jump, "jump", "a relative velocity jump such as 0.05")
    (lx, hx), (lz, hz) = _edges(model.vp)
    jx, jz = _jumps(lx, hx, jump), _jumps(lz, hz, jump)
    lo = np.concatenate([lx[jx], lz[jz]])
    hi = np.concatenate([hx[jx], hz[jz]])
    return tuple(float(v) for v in sorted(_stab(lo, hi)))


def _owners(lo: np.ndarray, hi: np.ndarray, mask: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Index of the level that owns each jump edge (-1 elsewhere): among the levels inside
    [lo, hi], the one nearest the edge's mid velocity (int, the edges' shape)."""
    out = np.full(lo.shape, -1, np.int64)
    if not len(levels) or not mask.any():
        return out
    l, h = lo[mask][:, None], hi[mask][:, None]  # (e, 1)
    inside = (levels[None, :] > l) & (levels[None, :] < h)  # (e, L)
    dist = np.where(inside, np.abs(levels[None, :] - 0.5 * (l + h)), np.inf)
    best = np.argmin(dist, axis=1)
    out[mask] = np.where(np.isfinite(dist[np.arange(len(best)), best]), best, -1)
    return out


def _vertex_owner(line: np.ndarray, model: VelocityModel, own_x: np.ndarray, own_z: np.ndarray) -> np.ndarray:
    """The owner (`_owners`) of the grid edge each contour vertex lies on ((k,) int).

    contourpy puts every vertex on a cell edge: x on a grid column (an edge along z) or
    z on a grid row (an edge along x).
    """
    nz, nx = model.shape
    (dx, dz), (x0, z0) = model.spacing, model.origin
    fx, fz = (line[:, 0] - x0) / dx, (line[:, 1] - z0) / dz  # (k,) fractional indices
    on_column = np.abs(fx - np.round(fx)) < 1e-6
    ix_col = np.clip(np.round(fx).astype(np.int64), 0, nx - 1)
    iz_col = np.clip(np.floor(fz).astype(np.int64), 0, nz - 2)
    iz_row = np.clip(np.round(fz).astype(np.int64), 0, nz - 1)
    ix_row = np.clip(np.floor(fx).astype(np.int64), 0, nx - 2)
    return np.where(on_column, own_z[iz_col, ix_col], own_x[iz_row, ix_row])


def _runs(line: np.ndarray, keep: np.ndarray, closed: bool) -> list[tuple[np.ndarray, bool]]:
    """The runs of consecutive kept vertices of a contour line, as (points, closed) pieces.

    A closed line (contourpy repeats its first vertex at the end) kept whole stays closed.
    """
    if closed:
        line, keep = line[:-1], keep[:-1]
        if keep.all():
            return [(line, True)]
        start = int(np.argmin(keep))  # begin at a dropped vertex so no run wraps around
        line, keep = np.roll(line, -start, axis=0), np.roll(keep, -start)
    pieces = []
    edges = np.diff(np.concatenate([[0], keep.astype(np.int8), [0]]))
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if b - a >= 2:
            pieces.append((line[a:b], False))
    return pieces


def _dedupe(points: np.ndarray, closed: bool) -> np.ndarray:
    """Drop consecutive repeated points (and a closed curve's repeat of its first)."""
    keep = np.r_[True, np.any(np.diff(points, axis=0) != 0, axis=1)]
    points = points[keep]
    if closed and len(points) > 1 and np.array_equal(points[0], points[-1]):
        points = points[:-1]
    return points


def _length(points: np.ndarray, closed: bool) -> float:
    loop = np.vstack([points, points[:1]]) if closed else points
    return float(np.sum(np.linalg.norm(np.diff(loop, axis=0), axis=1)))


def _on_edges(points: np.ndarray, model: VelocityModel, closed: bool) -> np.ndarray:
    """Points clipped into the model's extent; an open curve's ends within half a grid
    cell of an edge put exactly on it."""
    xmin, xmax, zmin, zmax = model.extent
    out = np.column_stack([np.clip(points[:, 0], xmin, xmax), np.clip(points[:, 1], zmin, zmax)])
    if not closed:
        dx, dz = model.spacing
        for k in (0, -1):
            for axis, (lo, hi, h) in enumerate(((xmin, xmax, dx), (zmin, zmax, dz))):
                if out[k, axis] - lo < 0.5 * h:
                    out[k, axis] = lo
                elif hi - out[k, axis] < 0.5 * h:
                    out[k, axis] = hi
    return out


def _spacing(points: np.ndarray, model: VelocityModel, scaleref: float | None, h: float) -> float:
    """Resampling spacing: the grid spacing, or SCL_FRACTION of the smallest scl (eq. 5-1)
    within a grid cell of the curve when scaleref is given (never below the grid spacing)."""
    if scaleref is None:
        return h
    probe = np.vstack([points + off for off in ((h, 0.0), (-h, 0.0), (0.0, h), (0.0, -h))])  # (4k, 2)
    vmin = float(np.min(model.sample(probe)))
    return max(h, SCL_FRACTION * scaleref * vmin / 1500.0)


def _finish(points, closed, name, model, *, smoothing, spacing, scaleref) -> Curve:
    """Smooth, resample and put on the model's edges one contour piece (host)."""
    h = max(model.spacing)
    curve = Curve(points, closed=closed, name=name)
    if smoothing > 0 and len(points) > 2:
        curve = curve.smooth_gaussian(smoothing)
    step = spacing if spacing is not None else _spacing(curve.points, model, scaleref, h)
    curve = curve.resample(step, corner_angle=None)
    pts = _dedupe(_on_edges(curve.points, model, closed), closed)
    if len(pts) < (3 if closed else 2):
        pts = _dedupe(_on_edges(np.asarray(points), model, closed), closed)
    return Curve(pts, closed=closed, name=name)


def _contour_pieces(model: VelocityModel, levels: Sequence[float], jump: float | None) -> list:
    """(level, points, closed) of every contour piece; with ``jump`` only the parts on
    the jump edges each level owns (host)."""
    import contourpy  # matplotlib's contourer, installed with it

    x, z = _axes(model)
    gen = contourpy.contour_generator(x, z, model.vp, line_type="Separate")
    if jump is not None:
        (lx, hx), (lz, hz) = _edges(model.vp)
        arr = np.asarray(levels, dtype=np.float64)
        own_x, own_z = _owners(lx, hx, _jumps(lx, hx, jump), arr), _owners(lz, hz, _jumps(lz, hz, jump), arr)
    out = []
    for k, level in enumerate(levels):
        for line in gen.lines(float(level)):
            line = np.asarray(line, dtype=np.float64)  # (k, 2)
            closed = len(line) > 3 and np.array_equal(line[0], line[-1])
            keep = np.ones(len(line), bool) if jump is None else _vertex_owner(line, model, own_x, own_z) == k
            out += [(float(level), p, c) for p, c in _runs(line, keep, closed)]
    return out


def _check_model(model) -> None:
    if not isinstance(model, VelocityModel):
        raise MeshoptError(f"model must be a VelocityModel, got {type(model).__name__}")


def _check_positive(value, name: str, what: str, zero_ok: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and np.isfinite(value) and (value >= 0 if zero_ok else value > 0)
    if not ok:
        bound = ">= 0" if zero_ok else "> 0"
        raise MeshoptError(f"{name} must be a number {bound} ({what}), got {value!r}")
    return float(value)


def _check_levels(levels, model: VelocityModel) -> tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(levels, dtype=object))
    vals = []
    for v in arr:
        _check_positive(v, "levels", "iso-velocity levels in m/s")
        vals.append(float(v))
    lo, hi = float(model.vp.min()), float(model.vp.max())
    out = [v for v in vals if not (lo < v < hi)]
    if out:
        raise MeshoptError(f"levels: {out[0]:g} m/s lies outside the model's velocities ({lo:g}, {hi:g}) "
                           "and would give no curve; give levels between them")
    if not vals:
        raise MeshoptError("levels is empty; give iso-velocity levels in m/s, or levels=None for the jumps")
    return tuple(sorted(set(vals)))


def _names(pieces: list) -> list[str]:
    """'vp=2250' for a level's longest piece, 'vp=2250_2', ... for the others: unique
    labels, the level rounded to whole m/s (to 3 digits under 100 m/s)."""
    seen: dict[str, int] = {}
    out = []
    for level, _, _ in pieces:
        base = f"vp={level:.0f}" if level >= 100.0 else f"vp={level:.3g}"
        seen[base] = seen.get(base, 0) + 1
        out.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return out


def curves_from_velocity(
    model: VelocityModel,
    levels: Sequence[float] | float | None = None,
    *,
    jump: float = DEFAULT_JUMP,
    min_length: float | None = None,
    spacing: float | None = None,
    scaleref: float | None = None,
    smoothing: float | None = None,
) -> tuple[Curve, ...]:
    """Interfaces of a velocity model as open or closed `Curve`s, ready for `mesh_model` (host).

    Args:
        model: the velocity grid.
        levels: iso-velocity levels (m/s) to contour, whole; None (default) takes the
            jumps: the levels of `jump_levels` (``jump``), each contour kept only where
            it crosses grid edges that jump (see the module docstring).
        jump: relative jump |v1 - v2| / min(v1, v2) between neighbouring nodes that marks
            an interface (automatic levels only; default 0.05, measured in DEFAULT_JUMP).
        min_length: pieces shorter than this (metres) are dropped; default 5 grid cells.
        spacing: the curves' point spacing (metres); default the grid spacing, or with
            ``scaleref`` half the smallest scl (eq. 5-1) next to each curve.
        scaleref: the mesh's scaleref, for the default spacing only.
        smoothing: standard deviation (metres of arc length) of the Gaussian that rounds
            the grid's staircase; default 2 grid spacings (of max(dx, dz)), 0 for none.
            On the sinusoidal interface of tests/test_contours.py (10 m grid) it moves the
            contour by at most 3.9 m (the staircase is h/2 = 5 m off) and takes its rms
            distance to the exact curve from 2.6 to 1.8 m (SMOOTHING_CELLS).

    Returns the curves by ascending level, each level's pieces longest first, named
    ``"vp=2250"`` (the level to whole m/s; ``"vp=2250_2"``, ... for more pieces on one). A model without
    jumps gives an empty tuple. The curves' ends on the model's edges lie exactly on them;
    a piece that stops inside (a pinch-out, a fault) ends within a grid cell of the curve
    it meets, which `mesh_model`'s join step (``CurveOptions.join_tolerance``) closes.
    """
    _check_model(model)
    h = max(model.spacing)
    jump = _check_positive(jump, "jump", "a relative velocity jump such as 0.05")
    min_length = MIN_LENGTH_CELLS * h if min_length is None else _check_positive(
        min_length, "min_length", "metres", zero_ok=True)
    smoothing = SMOOTHING_CELLS * h if smoothing is None else _check_positive(smoothing, "smoothing", "metres, 0 for none", zero_ok=True)
    if spacing is not None:
        spacing = _check_positive(spacing, "spacing", "metres between the curves' points")
    if scaleref is not None:
        scaleref = _check_positive(scaleref, "scaleref", "metres, as for mesh_model")
    if levels is None:
        pieces = _contour_pieces(model, jump_levels(model, jump), jump)
    else:
        pieces = _contour_pieces(model, _check_levels(levels, model), None)
    pieces = [p for p in pieces if len(_dedupe(p[1], p[2])) >= (3 if p[2] else 2)
              and _length(_dedupe(p[1], p[2]), p[2]) >= max(min_length, 1e-12)]
    pieces.sort(key=lambda p: (p[0], -_length(p[1], p[2])))
    return tuple(
        _finish(_dedupe(pts, closed), closed, name, model, smoothing=smoothing, spacing=spacing, scaleref=scaleref)
        for (level, pts, closed), name in zip(pieces, _names(pieces))
    )
