"""Near-junctions (host, NumPy): open-curve ends that stop just short of, or run just
past, another curve are joined to it (issue 20 item 1).

Digitised horizons usually end a few metres inside the model's side. Left free, such an
end is a key point a little off the domain curve: the snap step gives it the nearest chain
vertex, which is the domain's, and pulls the domain boundary off its curve (0.24 scl at
an end 0.3 scl short on model2). Joined, the end lies on the other curve, so it is a
junction (``_curves.key_points``): the initial mesh seeds a vertex there and the snap
keeps it, on both curves.

An end within ``tolerance * scl`` (scl at the end) of another curve is joined by the
smallest move: trimmed back to where it last crosses that curve, extended along its
tangent until it meets it, or, when the tangent misses, extended straight to the nearest
point of it (if that does not turn the curve back). An end farther away (a fault tip in
the domain) stays free. A join whose new segment would cross another curve, or the curve
itself, is refused with a ``MeshoptError``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ._curves import Curve
from ._errors import MeshoptError

__all__ = ["Join", "join_curves"]


@dataclasses.dataclass(frozen=True)
class Join:
    """One end of an open curve moved onto another curve.

    Attributes:
        curve: the joined curve's label; ``end``: "start" (its first point) or "end".
        target: the label of the curve it now ends on.
        kind: "extended" (a segment added) or "trimmed" (an overshoot cut off).
        distance: metres the end moved (the length added or cut off).
        scl: the target size at the old end (metres), so ``distance / scl`` is the move in
            units of the tolerance's scale.
        point: (x, z) where the curve now ends.
    """

    curve: str
    end: str
    target: str
    kind: str
    distance: float
    scl: float
    point: tuple[float, float]

    def __str__(self) -> str:
        return (f"{self.curve} {self.end} {self.kind} to {self.target} by {self.distance:.3g} m "
                f"({self.distance / self.scl:.2f} scl)")


def _hits(a0, a1, b0, b1, tol: float = 1e-9):
    """Where segments a0-a1 (m) meet segments b0-b1 (n): index pairs (ia, ib) and their
    parameters ta, tb in [0, 1] (within ``tol``); parallel segments never meet."""
    r, s = (a1 - a0)[:, None, :], (b1 - b0)[None, :, :]
    den = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qa = b0[None, :, :] - a0[:, None, :]
    ok = np.abs(den) > 1e-300
    safe = np.where(ok, den, 1.0)
    t = (qa[..., 0] * s[..., 1] - qa[..., 1] * s[..., 0]) / safe
    u = (qa[..., 0] * r[..., 1] - qa[..., 1] * r[..., 0]) / safe
    hit = ok & (t >= -tol) & (t <= 1 + tol) & (u >= -tol) & (u <= 1 + tol)
    ia, ib = np.nonzero(hit)
    return ia, ib, np.clip(t[ia, ib], 0.0, 1.0), np.clip(u[ia, ib], 0.0, 1.0)


def _distance_to(point: np.ndarray, curve: Curve) -> tuple[float, np.ndarray]:
    proj = curve.project(point[None, :])
    return float(proj.distance[0]), proj.points[0]


def _back_point(pts: np.ndarray, back: float) -> np.ndarray:
    """The point of the polyline ``pts`` at arc length ``back`` before its last point."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    at = max(s[-1] - back, 0.0)
    return np.array([np.interp(at, s, pts[:, 0]), np.interp(at, s, pts[:, 1])])


def _trim(pts: np.ndarray, other: Curve, reach: float):
    """The last crossing of ``other`` within arc length ``reach`` of the end of ``pts``:
    (length cut off, segment index, crossing point), or None."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    from_end = np.r_[np.cumsum(seg[::-1])[::-1], 0.0]  # arc length from each vertex to the end
    first = max(int(np.searchsorted(-from_end, -reach, side="left")) - 1, 0)
    loop = other.loop_points()
    ia, _, ta, _ = _hits(pts[first:-1], pts[first + 1:], loop[:-1], loop[1:])
    if not len(ia):
        return None
    k = first + ia
    cut = from_end[k + 1] + (1.0 - ta) * seg[k]
    best = int(np.argmin(cut))
    if cut[best] > reach or cut[best] <= 0.0:
        return None
    kb = int(k[best])
    return float(cut[best]), kb, pts[kb] + ta[best] * (pts[kb + 1] - pts[kb])


def _extend(pts: np.ndarray, other: Curve, reach: float, scl: float):
    """Where the end of ``pts`` meets ``other`` within ``reach``: along its tangent (taken
    over the last half scl), else straight to the nearest point of ``other`` unless that
    turns the curve back. (length added, end point), or None."""
    p = pts[-1]
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    d = p - _back_point(pts, min(0.5 * scl, 0.5 * length))
    d = d / np.linalg.norm(d)
    loop = other.loop_points()
    _, ib, t, u = _hits(p[None, :], (p + reach * d)[None, :], loop[:-1], loop[1:], tol=0.0)
    if len(t) and float(t.min()) * reach > 0.0:
        k = int(np.argmin(t))  # the point on the other curve's segment: exactly on it
        return float(t[k]) * reach, loop[ib[k]] + u[k] * (loop[ib[k] + 1] - loop[ib[k]])
    dist, q = _distance_to(p, other)
    if dist <= reach and dist > 0.0 and float(np.dot(q - p, d)) > 0.0:
        return dist, q
    return None


def _check_segment(curves, i: int, j: int, pts: np.ndarray, q: np.ndarray, what: str) -> None:
    """Refuse the new segment p-q of curve i (``pts``, ending at p; joined to curve j at q)
    where it crosses any curve except at q on j, or curve i itself away from p."""
    eps = 1e-9
    p = pts[-1]
    for k, c in enumerate(curves):
        loop = c.loop_points()
        if k == i:
            loop = pts[:-1]  # the segment ending at p is p-q's neighbour, not a crossing
            if len(loop) < 2:
                continue
        _, _, t, _ = _hits(p[None, :], q[None, :], loop[:-1], loop[1:])
        if k == j:
            t = t[t < 1.0 - eps]
        if len(t):
            x = p + float(t.min()) * (q - p)
            whom = "itself" if k == i else f"curve {c.label(k)!r}"
            raise MeshoptError(
                f"{what} would make it cross {whom} near (x, z) = ({x[0]:.6g}, {x[1]:.6g}); move that end "
                "or turn joining off with Options().replace(join_tolerance=0)"
            )


def _join_end(curves: list[Curve], i: int, at_start: bool, scl: float, tolerance: float, eps: float):
    """Join one end of open curve i, if it is near another curve: (new points, Join) or None."""
    curve = curves[i]
    pts = curve.points[::-1] if at_start else curve.points
    p = pts[-1]
    others = [j for j in range(len(curves)) if j != i]
    if any(_distance_to(p, curves[j])[0] <= eps for j in others):
        return None  # already a junction
    reach = tolerance * scl
    best = None
    for j in others:
        trim = _trim(pts, curves[j], reach)
        if trim is not None and (best is None or trim[0] < best[0]):
            best = (trim[0], j, "trimmed", trim)
        ext = _extend(pts, curves[j], reach, scl)
        if ext is not None and (best is None or ext[0] < best[0]):
            best = (ext[0], j, "extended", ext)
    if best is None:
        return None
    dist, j, kind, move = best
    end = "start" if at_start else "end"
    if kind == "trimmed":
        _, k, x = move
        new = np.vstack([pts[: k + 1], x[None, :]])
        if np.linalg.norm(new[-1] - new[-2]) <= eps:
            new = np.delete(new, -2, axis=0)
    else:
        x = move[1]
        what = (f"joining the {end} of curve {curve.label(i)!r} to curve {curves[j].label(j)!r} "
                f"({dist:.3g} m = {dist / scl:.2f} scl away)")
        _check_segment(curves, i, j, pts, x, what)
        new = np.vstack([pts, x[None, :]])
    if len(new) < 2:
        return None
    join = Join(curve.label(i), end, curves[j].label(j), kind, dist, scl, (float(x[0]), float(x[1])))
    return (new[::-1] if at_start else new), join


def join_curves(curves: Sequence[Curve], size, tolerance: float) -> tuple[list[Curve], tuple[Join, ...]]:
    """The curves with every open end within ``tolerance`` (a fraction of scl there) of
    another curve joined to it, and the joins made (host).

    Ends are taken in order (curve by curve, start before end), each against the curves
    as joined so far. Unchanged curves are returned as the same objects; ``tolerance`` 0
    changes nothing. Raises ``MeshoptError`` for a join that would cross a curve.
    """
    curves = list(curves)
    if tolerance <= 0 or not curves:
        return curves, ()
    extent = np.ptp(np.vstack([c.points for c in curves]), axis=0).max()
    eps = 1e-9 * float(extent)
    joins = []
    for i, curve in enumerate(curves):
        if curve.closed:
            continue
        for at_start in (True, False):
            p = curves[i].points[0 if at_start else -1]
            done = _join_end(curves, i, at_start, float(size.sample(p[None, :])[0]), tolerance, eps)
            if done is not None:
                curves[i] = Curve(done[0], closed=False, name=curve.name)
                joins.append(done[1])
    return curves, tuple(joins)
