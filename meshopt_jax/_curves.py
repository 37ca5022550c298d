"""Curves the mesh should follow: open interfaces and the closed domain curve (host, NumPy).

Smoothing follows chapter 6 and section 5-4: features much smaller than the elements
(a zigzag topography, figure 5-14) cannot be followed and are smoothed away first,
on the whole curve or on an arc-length section of it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import NamedTuple

import jax
import numpy as np
from jaxtyping import Float, Int

from ._errors import MeshoptError

__all__ = [
    "Curve",
    "Projection",
    "as_curves",
    "closest_on_polyline",
    "domain_curve",
    "intersections",
    "junctions",
    "key_points",
    "project_on_polyline",
]


def _arc_length(points: np.ndarray, closed: bool) -> np.ndarray:
    """Arc length at each vertex, from 0 at the first one."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _crossing_pair(points: np.ndarray) -> tuple[int, int] | None:
    """First pair (i, j) of non-adjacent segments of a closed polyline that meet, or None.

    Orientation tests, vectorised over all pairs (O(k^2) memory in chunks of rows).
    Touching and collinear overlap count as meeting.
    """
    a = points
    b = np.roll(points, -1, axis=0)
    k = len(a)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    chunk = max(1, 2_000_000 // max(k, 1))
    j = np.arange(k)
    for start in range(0, k, chunk):
        i = np.arange(start, min(k, start + chunk))[:, None]
        ai, bi = a[i], b[i]
        aj, bj = a[None, :], b[None, :]
        o1 = orient(ai, bi, aj)
        o2 = orient(ai, bi, bj)
        o3 = orient(aj, bj, ai)
        o4 = orient(aj, bj, bi)
        box = np.all((lo[i] <= hi[None, :]) & (lo[None, :] <= hi[i]), axis=-1)
        meet = (o1 * o2 <= 0) & (o3 * o4 <= 0) & box
        # only pairs j > i + 1 that are not the wrap-around neighbours (0, k-1)
        valid = (j[None, :] > i + 1) & ~((i == 0) & (j[None, :] == k - 1))
        hit = np.argwhere(meet & valid)
        if len(hit):
            return int(hit[0, 0] + start), int(hit[0, 1])
    return None


def _moving_average(y: np.ndarray, span: int, closed: bool) -> np.ndarray:
    """MATLAB's smooth(y, span) moving average, per column; periodic for a closed curve.

    An even span is reduced by one. Near the ends of an open curve the span shrinks so
    the window stays centred (1, 3, 5, ...), which keeps the end points fixed.
    """
    n = len(y)
    if span % 2 == 0:
        span -= 1
    half = (span - 1) // 2
    if closed:
        half = min(half, (n - 1) // 2)
        ext = np.concatenate([y[n - half :], y, y[:half]]) if half else y
        c = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(ext, axis=0)])
        return (c[2 * half + 1 :] - c[: n]) / (2 * half + 1)
    idx = np.arange(n)
    h = np.minimum(np.minimum(idx, n - 1 - idx), half)
    c = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0)])
    return (c[idx + h + 1] - c[idx - h]) / (2 * h + 1)[:, None]


@dataclasses.dataclass(frozen=True, eq=False)
class Curve:
    """An open or closed polyline in metres, points[k] = (x, z) (host data, NumPy).

    A closed curve does not repeat its first point; the closing segment is implied.
    Validated on construction; the points are copied and made read-only. Compared by
    identity (eq=False).
    """

    points: Float[np.ndarray, "k 2"]
    closed: bool = False
    name: str | None = None

    def __post_init__(self):
        pts = np.array(self.points, dtype=np.float64)
        label = self._what()
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise MeshoptError(f"{label}: points must have shape (k, 2), got {pts.shape}")
        need = 3 if self.closed else 2
        if len(pts) < need:
            kind = "a closed" if self.closed else "an open"
            raise MeshoptError(f"{label}: {kind} curve needs at least {need} points, got {len(pts)}")
        bad = ~np.all(np.isfinite(pts), axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise MeshoptError(f"{label}: {int(bad.sum())} points have NaN/inf coordinates, first is point {i}")
        same = np.all(np.diff(pts, axis=0) == 0, axis=1)
        if same.any():
            i = int(np.argmax(same))
            raise MeshoptError(
                f"{label}: points {i} and {i + 1} are the same, {tuple(pts[i].tolist())}; drop the repeat"
            )
        if self.closed:
            if np.array_equal(pts[0], pts[-1]):
                raise MeshoptError(
                    f"{label}: a closed curve must not repeat its first point at the end; drop the last point"
                )
            hit = _crossing_pair(pts)
            if hit is not None:
                i, j = hit
                at = intersections(pts[[i, (i + 1) % len(pts)]], pts[[j, (j + 1) % len(pts)]])  # the crossing itself
                raise MeshoptError(
                    f"{label}: the closed curve crosses itself: segment {i} "
                    f"(points {i}-{(i + 1) % len(pts)}) meets segment {j} (points {j}-{(j + 1) % len(pts)}) "
                    f"at {tuple(np.round(at[0] if len(at) else pts[j], 6).tolist())}")
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "closed", bool(self.closed))

    def _what(self) -> str:
        return f"curve {self.name!r}" if self.name is not None else "curve"

    def _with(self, points) -> Curve:
        return Curve(points, self.closed, self.name)

    def loop_points(self) -> Float[np.ndarray, "l 2"]:
        """The polyline as a path: the vertices, with the first one repeated at the end
        for a closed curve (l = k + 1 closed, l = k open)."""
        return np.vstack([self.points, self.points[:1]]) if self.closed else self.points

    def label(self, k: int) -> str:
        """The curve's key in chains and result dicts: its name, or ``curve_{k}`` for the
        k-th curve given without one."""
        return self.name or f"curve_{k}"

    def arc_lengths(self) -> Float[np.ndarray, " l"]:
        """Arc length (metres) at each point of `loop_points`, from 0 at the first."""
        return _arc_length(self.loop_points(), self.closed)

    def project(self, points: Float[np.ndarray, "n 2"]) -> Projection:
        """The closest points of the polyline (closing segment included) to ``points``,
        with their distances and arc-length positions (host; see `Projection`)."""
        return project_on_polyline(np.asarray(points, dtype=np.float64), self.loop_points())

    @property
    def length(self) -> float:
        """Total arc length in metres (with the closing segment of a closed curve)."""
        return float(np.sum(np.linalg.norm(np.diff(self.loop_points(), axis=0), axis=1)))

    @property
    def signed_area(self) -> float:
        """Shoelace area in (x, z) of a closed curve; > 0 counterclockwise in x-right, z-up axes."""
        if not self.closed:
            raise MeshoptError(f"{self._what()}: an open curve has no area")
        x, z = self.points[:, 0], self.points[:, 1]
        return float(0.5 * np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))

    def segments(self) -> Float[np.ndarray, "m 2 2"]:
        """Segments as (start, end) pairs: k of them for a closed curve, k - 1 for an open one."""
        loop = self.loop_points()
        return np.stack([loop[:-1], loop[1:]], axis=1)

    def check_inside(self, model) -> None:
        """Raise MeshoptError if any point lies outside the velocity model's extent."""
        out = ~model.contains(self.points)
        if out.any():
            i = int(np.argmax(out))
            xmin, xmax, zmin, zmax = model.extent
            raise MeshoptError(
                f"{self._what()}: {int(out.sum())} points lie outside the velocity model "
                f"(x in [{xmin:g}, {xmax:g}], z in [{zmin:g}, {zmax:g}]), first is point {i} "
                f"at (x, z) = ({self.points[i, 0]:g}, {self.points[i, 1]:g})"
            )

    def corners(self, angle: float = 30.0) -> np.ndarray:
        """Indices of vertices where the curve turns by more than `angle` degrees (ends of open curves excluded)."""
        loop = self.points
        if self.closed:
            prev = np.roll(loop, 1, axis=0)
            nxt = np.roll(loop, -1, axis=0)
            idx = np.arange(len(loop))
        else:
            prev, nxt, loop, idx = loop[:-2], loop[2:], loop[1:-1], np.arange(1, len(loop) - 1)
        u = loop - prev
        v = nxt - loop
        cos = np.sum(u * v, axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        turn = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        return idx[turn > angle]

    def resample(self, spacing: float, corner_angle: float | None = 30.0) -> Curve:
        """Points evenly spaced in arc length, about `spacing` metres apart.

        Keeps the ends of an open curve and, unless `corner_angle` is None, every vertex
        where the curve turns by more than `corner_angle` degrees (the corners of a domain
        box stay sharp); each piece between kept vertices gets round(length / spacing)
        equal segments (at least one).
        """
        if not (np.isfinite(spacing) and spacing > 0):
            raise MeshoptError(f"{self._what()}: resample spacing must be a positive number of metres, got {spacing!r}")
        loop = self.loop_points()
        s = _arc_length(loop, self.closed)
        keep = list(self.corners(corner_angle)) if corner_angle is not None else []
        if self.closed:
            if not keep:
                keep = [0]
            # start at the first kept vertex so each piece runs between kept vertices
            k0 = keep[0]
            n = len(self.points)
            order = np.r_[np.arange(k0, n), np.arange(0, k0 + 1)]
            loop = self.points[order]
            s = _arc_length(loop, False)
            knots = sorted({0, len(loop) - 1, *((np.asarray(keep) - k0) % n).tolist()})
        else:
            knots = sorted({0, len(loop) - 1, *keep})
        pieces = []
        for a, b in zip(knots[:-1], knots[1:]):
            m = max(1, int(round((s[b] - s[a]) / spacing)))
            t = np.linspace(s[a], s[b], m + 1)[:-1]
            pieces.append(np.column_stack([np.interp(t, s[a : b + 1], loop[a : b + 1, 0]),
                                           np.interp(t, s[a : b + 1], loop[a : b + 1, 1])]))
        out = np.vstack(pieces)
        if not self.closed:
            out = np.vstack([out, loop[-1:]])
        return self._with(out)

    def _section_mask(self, section) -> np.ndarray:
        s = _arc_length(self.points, False)
        if section is None:
            return np.ones(len(s), dtype=bool)
        s0, s1 = section
        if not (s0 < s1):
            raise MeshoptError(f"{self._what()}: section must be an arc-length interval (start, end) with start < end, got {section!r}")
        mask = (s >= s0) & (s <= s1)
        if not mask.any():
            raise MeshoptError(
                f"{self._what()}: section {section!r} holds no vertex (arc length runs from 0 to {s[-1]:g} m)"
            )
        return mask

    def _apply(self, smoothed: np.ndarray, section) -> Curve:
        mask = self._section_mask(section)
        out = np.where(mask[:, None], smoothed, self.points)
        if not self.closed:
            out[0], out[-1] = self.points[0], self.points[-1]
        return self._with(out)

    def smooth_moving_average(self, span: int = 5, section: tuple[float, float] | None = None) -> Curve:
        """Moving average of the coordinates over `span` vertices, like MATLAB's smooth (section 5-4).

        Works on vertex index, so resample the curve first if its spacing is uneven. Only
        vertices whose arc length (from the first vertex) lies in `section` change
        (chapter 6); the ends of an open curve stay fixed.
        """
        if int(span) != span or span < 1:
            raise MeshoptError(f"{self._what()}: span must be a positive integer, got {span!r}")
        return self._apply(_moving_average(self.points, int(span), self.closed), section)

    def smooth_gaussian(self, length: float, section: tuple[float, float] | None = None) -> Curve:
        """Gaussian smoothing along arc length, standard deviation `length` metres.

        Each vertex becomes the Gaussian-weighted mean of the vertices (weighted also by
        their share of arc length, so uneven spacing does not bias it). An open curve is
        continued past each end by point reflection (2 p_end - p), which keeps the ends
        fixed and straight lines straight; a closed curve is periodic. `section` as in
        `smooth_moving_average`.
        """
        if not (np.isfinite(length) and length > 0):
            raise MeshoptError(f"{self._what()}: smoothing length must be a positive number of metres, got {length!r}")
        p = self.points
        if self.closed:
            loop = self.loop_points()
            s = _arc_length(loop, False)
            L = s[-1]
            seg = np.diff(s)
            w = 0.5 * (seg + np.roll(seg, 1))  # vertex shares of arc length
            sv = s[:-1]
            reps = int(np.ceil(4 * length / L))
            ext_s = np.concatenate([sv + r * L for r in range(-reps, reps + 1)])
            ext_p = np.tile(p, (2 * reps + 1, 1))
            ext_w = np.tile(w, 2 * reps + 1)
        else:
            s = _arc_length(p, False)
            L = s[-1]
            seg = np.diff(s)
            w = np.concatenate([[seg[0] / 2], 0.5 * (seg[:-1] + seg[1:]), [seg[-1] / 2]])
            # reflect about the ends: s -> -s around the start, s -> 2L - s around the end
            left_s, left_p = -s[:0:-1], 2 * p[0] - p[:0:-1]
            right_s, right_p = 2 * L - s[-2::-1], 2 * p[-1] - p[-2::-1]
            ext_s = np.concatenate([left_s, s, right_s])
            ext_p = np.vstack([left_p, p, right_p])
            ext_w = np.concatenate([w[:0:-1], w, w[-2::-1]])
            # the end weights are halves of a vertex shared with its mirror: count it once
            ext_w[len(s) - 1] *= 2
            ext_w[2 * len(s) - 2] *= 2
            sv = s
        d = sv[:, None] - ext_s[None, :]
        k = np.exp(-0.5 * (d / length) ** 2) * ext_w[None, :]
        smoothed = (k @ ext_p) / np.sum(k, axis=1)[:, None]
        return self._apply(smoothed, section)


# A pytree (relax, issue 19): the points are the differentiable leaf, closed and name static.
# Unflattening skips validation (as Mesh's does): under a transformation leaves are tracers.
jax.tree_util.register_pytree_node(
    Curve, lambda c: ((c.points,), (c.closed, c.name)),
    lambda aux, leaves: (c := object.__new__(Curve)).__dict__.update(points=leaves[0], closed=aux[0], name=aux[1]) or c)


# ----------------------------------------------------------------------------- projection


class Projection(NamedTuple):
    """Closest points of a polyline to n query points (host)."""

    points: Float[np.ndarray, "n 2"]  # the closest points
    distance: Float[np.ndarray, " n"]
    segment: Int[np.ndarray, " n"]  # the polyline segment each lies on
    t: Float[np.ndarray, " n"]  # in [0, 1] along that segment
    arc: Float[np.ndarray, " n"]  # arc-length position along the polyline, metres


def project_on_polyline(points: Float[np.ndarray, "n 2"], poly: Float[np.ndarray, "l 2"]) -> Projection:
    """Closest points on the polyline ``poly`` (a path, `Curve.loop_points`) to ``points``.

    Vectorised over all point-segment pairs in blocks of 2048 points (curves have at most
    a few thousand segments), so memory stays bounded.
    """
    a, b = poly[:-1], poly[1:]
    ab = b - a
    ll = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    best = np.empty_like(points)
    dist = np.full(len(points), np.inf)
    seg = np.zeros(len(points), np.int64)
    tt = np.zeros(len(points))
    for s in range(0, len(points), 2048):
        p = points[s : s + 2048, None, :]
        t = np.clip(np.sum((p - a) * ab, axis=2) / ll, 0.0, 1.0)
        c = a + t[..., None] * ab
        d = np.linalg.norm(p - c, axis=2)
        k = np.argmin(d, axis=1)
        rows = np.arange(len(k))
        best[s : s + 2048] = c[rows, k]
        dist[s : s + 2048] = d[rows, k]
        seg[s : s + 2048] = k
        tt[s : s + 2048] = t[rows, k]
    arc = _arc_length(poly, False)
    return Projection(best, dist, seg, tt, arc[seg] + tt * (arc[seg + 1] - arc[seg]))


def closest_on_polyline(
    points: Float[np.ndarray, "n 2"], poly: Float[np.ndarray, "l 2"]
) -> tuple[Float[np.ndarray, "n 2"], Float[np.ndarray, " n"]]:
    """Closest points on a polyline to ``points`` and their distances (host)."""
    proj = project_on_polyline(points, poly)
    return proj.points, proj.distance


# ----------------------------------------------------------------------------- sets of curves


def as_curves(curves: Curve | Iterable[Curve]) -> tuple[Curve, ...]:
    """A `Curve` or a sequence of them as a tuple, each checked to be a `Curve`."""
    if isinstance(curves, Curve):
        curves = (curves,)
    curves = tuple(curves)
    for c in curves:
        if not isinstance(c, Curve):
            raise MeshoptError(f"curves must be Curve objects, got {type(c).__name__}")
    return curves


def domain_curve(curves: Curve | Iterable[Curve]) -> Curve:
    """The domain among the curves: the first closed one (thesis 5-1, the curve the
    result is trimmed to, figure 5-9)."""
    curves = as_curves(curves)
    for c in curves:
        if c.closed:
            return c
    raise MeshoptError(
        f"no closed domain curve among the {len(curves)} curves given; the first closed curve "
        "(Curve(points, closed=True)) bounds the domain the mesh must cover: add one to curves"
    )


def intersections(
    p: Float[np.ndarray, "k 2"], q: Float[np.ndarray, "l 2"], tol: float = 1e-9
) -> Float[np.ndarray, "h 2"]:
    """Where the polylines (paths) p and q meet or cross, once per segment pair (host).

    Touching within ``tol`` (in segment parameter) counts; parallel segments never do.
    """
    a, b = p[:-1, None, :], p[1:, None, :]
    c, d = q[None, :-1, :], q[None, 1:, :]
    r, s = b - a, d - c
    den = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qa = c - a
    ok = np.abs(den) > 0
    safe = np.where(ok, den, 1.0)  # parallel segments never count as crossing
    t = (qa[..., 0] * s[..., 1] - qa[..., 1] * s[..., 0]) / safe
    u = (qa[..., 0] * r[..., 1] - qa[..., 1] * r[..., 0]) / safe
    hit = ok & (t >= -tol) & (t <= 1 + tol) & (u >= -tol) & (u <= 1 + tol)
    pts = (a + t[..., None] * r)[hit]
    return pts.reshape(-1, 2)


def junctions(curves: tuple[Curve, ...] | list[Curve], i: int) -> Float[np.ndarray, "h 2"]:
    """Where the other curves cross or end on curve ``i`` (host)."""
    mine = curves[i].loop_points()
    out = [intersections(mine, c.loop_points()) for j, c in enumerate(curves) if j != i]
    return np.vstack(out) if out else np.zeros((0, 2))


def key_points(curves: tuple[Curve, ...] | list[Curve], angle: float = 30.0) -> Float[np.ndarray, "h 2"]:
    """The points a mesh vertex should sit on exactly (host): the curves' corners (turns
    above ``angle`` degrees), the points where two curves meet or cross, and the ends of
    open curves. Repeats are kept (a corner that is also a junction appears twice)."""
    keys = [c.points[c.corners(angle)] for c in curves if len(c.points) > 2]
    for i in range(len(curves)):
        for j in range(i + 1, len(curves)):
            keys.append(intersections(curves[i].loop_points(), curves[j].loop_points()))
    for c in curves:
        if not c.closed:
            keys.append(c.points[[0, -1]])
    keys = [k.reshape(-1, 2) for k in keys if len(k)]
    return np.vstack(keys) if keys else np.zeros((0, 2))
