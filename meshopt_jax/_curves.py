"""Curves the mesh should follow: open interfaces and the closed domain curve (host, NumPy).

Smoothing follows chapter 6 and section 5-4: features much smaller than the elements
(a zigzag topography, figure 5-14) cannot be followed and are smoothed away first,
on the whole curve or on an arc-length section of it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

__all__ = ["Curve"]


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
        label = self._label()
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"{label}: points must have shape (k, 2), got {pts.shape}")
        need = 3 if self.closed else 2
        if len(pts) < need:
            kind = "a closed" if self.closed else "an open"
            raise ValueError(f"{label}: {kind} curve needs at least {need} points, got {len(pts)}")
        bad = ~np.all(np.isfinite(pts), axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{label}: {int(bad.sum())} points have NaN/inf coordinates, first is point {i}")
        same = np.all(np.diff(pts, axis=0) == 0, axis=1)
        if same.any():
            i = int(np.argmax(same))
            raise ValueError(
                f"{label}: points {i} and {i + 1} are the same, {tuple(pts[i].tolist())}; drop the repeat"
            )
        if self.closed:
            if np.array_equal(pts[0], pts[-1]):
                raise ValueError(
                    f"{label}: a closed curve must not repeat its first point at the end; drop the last point"
                )
            hit = _crossing_pair(pts)
            if hit is not None:
                i, j = hit
                raise ValueError(
                    f"{label}: the closed curve crosses itself: segment {i} "
                    f"(points {i}-{(i + 1) % len(pts)}) meets segment {j} (points {j}-{(j + 1) % len(pts)}) "
                    f"near {tuple(np.round(pts[j], 6).tolist())}"
                )
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "closed", bool(self.closed))

    def _label(self) -> str:
        return f"curve {self.name!r}" if self.name is not None else "curve"

    def _with(self, points) -> Curve:
        return Curve(points, self.closed, self.name)

    def _loop(self) -> np.ndarray:
        """The vertices with the first one repeated at the end for a closed curve."""
        return np.vstack([self.points, self.points[:1]]) if self.closed else self.points

    @property
    def length(self) -> float:
        """Total arc length in metres (with the closing segment of a closed curve)."""
        return float(np.sum(np.linalg.norm(np.diff(self._loop(), axis=0), axis=1)))

    @property
    def signed_area(self) -> float:
        """Shoelace area in (x, z) of a closed curve; > 0 counterclockwise in x-right, z-up axes."""
        if not self.closed:
            raise ValueError(f"{self._label()}: an open curve has no area")
        x, z = self.points[:, 0], self.points[:, 1]
        return float(0.5 * np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))

    def segments(self) -> Float[np.ndarray, "m 2 2"]:
        """Segments as (start, end) pairs: k of them for a closed curve, k - 1 for an open one."""
        loop = self._loop()
        return np.stack([loop[:-1], loop[1:]], axis=1)

    def check_inside(self, model) -> None:
        """Raise ValueError if any point lies outside the velocity model's extent."""
        out = ~model.contains(self.points)
        if out.any():
            i = int(np.argmax(out))
            xmin, xmax, zmin, zmax = model.extent
            raise ValueError(
                f"{self._label()}: {int(out.sum())} points lie outside the velocity model "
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
            raise ValueError(f"{self._label()}: resample spacing must be a positive number of metres, got {spacing!r}")
        loop = self._loop()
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
            raise ValueError(f"{self._label()}: section must be an arc-length interval (start, end) with start < end, got {section!r}")
        mask = (s >= s0) & (s <= s1)
        if not mask.any():
            raise ValueError(
                f"{self._label()}: section {section!r} holds no vertex (arc length runs from 0 to {s[-1]:g} m)"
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
            raise ValueError(f"{self._label()}: span must be a positive integer, got {span!r}")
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
            raise ValueError(f"{self._label()}: smoothing length must be a positive number of metres, got {length!r}")
        p = self.points
        if self.closed:
            loop = self._loop()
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
