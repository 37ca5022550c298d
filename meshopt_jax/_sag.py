"""Chord sag along the curves (host, NumPy): where a chain edge misses its curve by more
than the tolerance, slide one of its ends along the curve to where both of that vertex's
chain edges miss it least (issue 21: the curves within 0.05 scl).

After the snap every chain vertex lies on its curve, so a chain edge's miss is its sag:
the largest distance of the piece of curve between its two ends from the edge. The polish
places the sliding vertices by size and shape (f1, f2) and the chord areas (f3), none of
which bounds that largest distance: on faulted at tolerance 0.05 the chains were 0.047-0.067
scl off after the snap and 0.039-0.064 after the polish (the seeds' own chords 0.047-0.054),
so the result was remade twice on a lower size (`_pipeline._refit`) and still missed
(0.051 scl, 1614 evaluations). With this slide and one more solve: the sea floor 0.060 ->
0.050, two horizons 0.054 / 0.051 -> 0.047 / 0.046 in the first run; the one miss left is
the pinch-out's tip, where the size is at its floor and the vertex the snap left off the
curve cannot slide; the refits then meet it: 0.048 scl, status ok, in 813 evaluations.
At the default tolerance (0.1) no built-in model has a chain edge to slide.

A polyline piece is farthest from a segment at one of its own vertices, so the sag is
exact over the curve's points. A move is taken only if every triangle round the vertex
stays counter-clockwise with its radius ratio q and its di/scl at least the lower of its
own before and the worst in the domain before (inside triangles; outside ones only stay
counter-clockwise with q at least 0.1): the slide never lowers the mesh's q min or
smallest di/scl.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Bool, Float, Int

from ._curves import Curve
from ._mesh import radius_ratios_host, signed_areas_host, vertex_triangles
from ._quality import segment_distance
from ._sizing import SizeField

__all__ = ["chain_sags", "slide_to_fit"]

#: an outside triangle (trimmed off at the end) only has to stay valid
_OUTSIDE_Q = 0.1
#: candidate positions tried between a vertex's chain neighbours, besides the curve's points
_SAMPLES = 16


def _piece_sag(loop: Float[np.ndarray, "l 2"], arc: Float[np.ndarray, " l"], scl: Float[np.ndarray, " l"],
               a: Float[np.ndarray, "2"], b: Float[np.ndarray, "2"], s0: float, s1: float, closed: bool) -> float:
    """The largest distance of the curve's points with arc length in (s0, s1) from the
    segment a-b, over scl at each point (0 if none); a closed curve's piece may wrap."""
    if s1 >= s0:
        k = np.arange(np.searchsorted(arc, s0, "right"), np.searchsorted(arc, s1, "left"))
    elif closed:  # the piece runs through the curve's start (loop[-1] is loop[0])
        k = np.r_[np.arange(np.searchsorted(arc, s0, "right"), len(arc) - 1),
                  np.arange(0, np.searchsorted(arc, s1, "left"))]
    else:
        return _piece_sag(loop, arc, scl, b, a, s1, s0, closed)
    if len(k) == 0:
        return 0.0
    return float(np.max(segment_distance(loop[k], a, b) / scl[k]))


def _curve_frame(curve: Curve, size: SizeField):
    loop = curve.loop_points()
    return loop, curve.arc_lengths(), np.asarray(size.sample(loop), float)


def chain_sags(points: Float[np.ndarray, "n 2"], chain: Int[np.ndarray, " c"], curve: Curve,
               size: SizeField) -> Float[np.ndarray, " c1"]:
    """``(c - 1,)`` each chain edge's sag over scl: the largest distance of the piece of
    ``curve`` between the edge's ends (their closest points on it) from the edge (host)."""
    chain = np.asarray(chain, np.int64)
    if len(chain) < 2:
        return np.zeros(0)
    return _edge_sags(_curve_frame(curve, size), points, chain, curve.project(points[chain]).arc, curve.closed)


def _edge_sags(frame, points, chain, s, closed: bool) -> np.ndarray:
    """(c - 1,) `_piece_sag` of each chain edge, ``s`` the chain's arc lengths: the edges
    that run forwards at once, over their pieces' points laid end to end (a few thousand
    edges a curve at 1e6 triangles), the others (through a closed curve's start) alone."""
    loop, arc, scl = frame
    a, b, s0, s1 = points[chain[:-1]], points[chain[1:]], s[:-1], s[1:]
    out = np.zeros(len(a))
    fwd = np.flatnonzero(s1 >= s0)
    lo = np.searchsorted(arc, s0[fwd], "right")
    n = np.maximum(np.searchsorted(arc, s1[fwd], "left") - lo, 0)
    if n.sum():
        e = np.repeat(fwd, n)  # (t,) the edge of each piece point
        k = np.repeat(lo - np.r_[0, np.cumsum(n)[:-1]], n) + np.arange(n.sum())  # (t,) its index on the curve
        np.maximum.at(out, e, segment_distance(loop[k], a[e], b[e]) / scl[k])
    for i in np.flatnonzero(s1 < s0):
        out[i] = _piece_sag(loop, arc, scl, a[i], b[i], s0[i], s1[i], closed)
    return out


def _di_over_scl(points: np.ndarray, tris: np.ndarray, size: SizeField) -> np.ndarray:
    """(t,) inscribed diameter 4 A / perimeter over scl at the centroid."""
    p = points[tris]  # (t, 3, 2)
    per = np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2).sum(axis=1)
    return 4.0 * signed_areas_host(points, tris) / np.maximum(per, 1e-300) / size.sample(p.mean(axis=1))


class _Fan:
    """The triangles round each vertex and the floors a move must keep them above."""

    def __init__(self, points, triangles, inside, size):
        self.tri, self.size = triangles, size
        self.start, self.ids = vertex_triangles(triangles, len(points))
        q = radius_ratios_host(points, triangles)
        di = _di_over_scl(points, triangles, size)
        q_floor = float(q[inside].min()) if inside.any() else 0.0
        di_floor = float(di[inside].min()) if inside.any() else 0.0
        self.q_min = np.where(inside, np.minimum(q, q_floor), _OUTSIDE_Q)
        self.di_min = np.where(inside, np.minimum(di, di_floor), -np.inf)

    def allows(self, points: np.ndarray, v: int, at: np.ndarray) -> bool:
        """Whether v may move to ``at``: its triangles' corners, v's replaced, as a local mesh."""
        ts = self.ids[self.start[v] : self.start[v + 1]]
        t = self.tri[ts]
        local = points[t]  # (k, 3, 2)
        local[t == v] = at
        local = local.reshape(-1, 2)
        idx = np.arange(len(local)).reshape(-1, 3)
        if not np.all(signed_areas_host(local, idx) > 0):
            return False
        return bool(np.all(radius_ratios_host(local, idx) >= self.q_min[ts])
                    and np.all(_di_over_scl(local, idx, self.size) >= self.di_min[ts]))


def slide_to_fit(
    points: Float[np.ndarray, "n 2"],
    triangles: Int[np.ndarray, "m 3"],
    chains: Mapping[str, np.ndarray],
    curves: Sequence[Curve],
    size: SizeField,
    movable: Bool[np.ndarray, " n"],
    inside: Bool[np.ndarray, " m"],
    tolerance: float,
    sweeps: int = 3,
) -> tuple[Float[np.ndarray, "n 2"], Bool[np.ndarray, " n"]]:
    """Move chain vertices along their curves until no chain edge's sag (`chain_sags`, scl
    of ``size``) is over ``tolerance``, where a move can do it (host).

    For each edge over the tolerance, worst first, each ``movable`` end not moved yet is
    tried at the curve's points between its two chain neighbours and at `_SAMPLES` even
    steps of arc length there; it goes to the one where the larger sag of its two edges is
    least, if that is lower than now and the triangles round it allow it (the module's
    docstring). Up to ``sweeps`` passes. Returns the new points and the vertices moved.
    """
    points0, points = points, np.array(points, float)
    moved = np.zeros(len(points), bool)
    fan = None  # built at the first edge over the tolerance: most meshes have none
    for k, curve in enumerate(curves):
        chain = np.asarray(chains.get(curve.label(k), ()), np.int64)
        if len(chain) < 3:
            continue
        loop, arc, scl = _curve_frame(curve, size)
        closed = curve.closed and chain[0] == chain[-1]
        for _ in range(sweeps):
            s = curve.project(points[chain]).arc
            sag = _edge_sags((loop, arc, scl), points, chain, s, curve.closed)
            changed = False
            n_e = len(chain) - 1
            for e in np.argsort(-sag):
                if sag[e] <= tolerance:
                    break
                if fan is None:  # the floors are the mesh's before any move
                    fan = _Fan(np.asarray(points0, float), np.asarray(triangles, np.int64),
                               np.asarray(inside, bool), size)
                for i in (e, e + 1):
                    i = 0 if closed and i == n_e else i
                    v = chain[i]
                    if moved[v] or not movable[v] or (not closed and i in (0, n_e)):
                        continue
                    left = (i - 1) % n_e if closed else i - 1  # the edges left, i right
                    t, w, st, sw = chain[left], chain[i + 1], s[left], s[i + 1]
                    span = (sw - st) % arc[-1] if closed else sw - st
                    if span <= 0:
                        continue
                    inner = (arc - st) % arc[-1] if closed else arc - st
                    offs = np.r_[inner[(inner > 0) & (inner < span)], span * np.arange(1, _SAMPLES) / _SAMPLES]
                    best, best_at = max(sag[left], sag[i]), None
                    for off in np.sort(offs):
                        sc = (st + off) % arc[-1] if closed else st + off
                        c = np.array([np.interp(sc, arc, loop[:, 0]), np.interp(sc, arc, loop[:, 1])])
                        worst = max(_piece_sag(loop, arc, scl, points[t], c, st, sc, curve.closed),
                                    _piece_sag(loop, arc, scl, c, points[w], sc, sw, curve.closed))
                        if worst < best - 1e-12 and fan.allows(points, v, c):
                            best, best_at = worst, (c, sc)
                    if best_at is not None:
                        points[v], s[i] = best_at
                        if closed and i == 0:
                            s[n_e] = s[0]
                        moved[v] = changed = True
                        sag[left] = _piece_sag(loop, arc, scl, points[t], points[v], st, s[i], curve.closed)
                        sag[i] = _piece_sag(loop, arc, scl, points[v], points[w], s[i], sw, curve.closed)
                        break
            if not changed:
                break
    return points, moved
