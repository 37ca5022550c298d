"""Host structure of ``relax`` (issue 19): which vertex slides on which curve segment,
which follow key points, and the active-set step that moves a sliding vertex on to the
next segment or fixes it on the curve point between two (host, NumPy).

Why segments: the sliding path is the curve polyline, so the energy has a kink in s at
every curve point (measured on model2 at 1e3 triangles: 31 of 183 sliding vertices end
on one, the curve points being 0.3 element apart). A kink stalls L-BFGS's line search (it
stopped after 4270 steps with |dE/dy| 1e-4 at interior vertices) and leaves Newton a
Hessian that does not describe the energy. Holding each vertex on one segment (s clipped
to it) keeps every solve smooth; between solves a vertex pressing on its segment's end
moves on to the next segment when the energy falls that way, and is fixed on the point
otherwise (a kink minimum: not differentiable in s, it follows the curve point).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Float, Int

from . import _conform as conform
from ._curves import Curve, key_points
from ._polygons import Polygons
from ._walker import NODE_VERTEX

__all__ = ["sliding", "key_sources", "node_points", "knot_layout", "segment_of", "advance_segments"]


def sliding(mesh, curves: Sequence[Curve], tol: float):
    """Per the pipeline's snap step and ``slide_parameters``: chain vertices on their curve
    are snapped, those on a key point fixed, the others slide on the first curve whose
    chain holds them. Returns ``(index, curve, arc (metres), at_key)``."""
    chains = conform.curve_chains(mesh, curves)
    keys = key_points(curves)
    n = mesh.n_points
    at_key, taken = np.zeros(n, bool), np.zeros(n, bool)
    index, which, arc = [], [], []
    for k, c in enumerate(curves):
        chain = np.unique(chains.get(c.label(k), np.zeros(0, np.int64)))
        proj = c.project(mesh.points[chain])
        on = chain[proj.distance <= tol]
        near_key = np.min(np.linalg.norm(mesh.points[on][:, None] - keys[None], axis=2), axis=1, initial=np.inf) <= tol
        at_key[on[near_key]] = True
        mine = on[~near_key & ~taken[on] & ~at_key[on]]
        taken[mine] = True
        index.append(mine)
        which.append(np.full(len(mine), k))
        arc.append(proj.arc[np.isin(chain, mine)])
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)
    return cat(index, np.int64), cat(which, np.int64), cat(arc, float), at_key


def key_sources(points, key_index, curves: Sequence[Curve], tol: float):
    """For each key vertex, the curve point it sits on (open curves first: their ends are
    what one moves), else the two crossing segments ``(a, b, c, d)`` (global point indices)."""
    offsets = np.cumsum([0] + [len(c.points) for c in curves])
    point = np.full(len(key_index), -1)
    junction = np.full((len(key_index), 4), -1)
    order = sorted(range(len(curves)), key=lambda k: curves[k].closed)
    for h, v in enumerate(key_index):
        p = points[v]
        for k in order:
            d = np.linalg.norm(curves[k].points - p, axis=1)
            if d.min() <= tol:
                point[h] = offsets[k] + int(np.argmin(d))
                break
        else:
            junction[h] = _junction(p, curves, offsets, tol)
    return point, junction


def _junction(p, curves: Sequence[Curve], offsets, tol: float) -> np.ndarray:
    """The first pair of segments of two curves passing within ``tol`` of ``p`` (or -1s)."""
    segs = []
    for k, c in enumerate(curves):
        n = len(c.points)
        a = np.arange(n if c.closed else n - 1)
        ab = c.segments()
        t = np.clip(np.sum((p - ab[:, 0]) * (ab[:, 1] - ab[:, 0]), 1) / np.sum((ab[:, 1] - ab[:, 0]) ** 2, 1), 0, 1)
        d = np.linalg.norm(ab[:, 0] + t[:, None] * (ab[:, 1] - ab[:, 0]) - p, axis=1)
        for s in a[d <= tol][:1]:
            segs.append((offsets[k] + s, offsets[k] + (s + 1) % n))
    return np.array([*segs[0], *segs[1]]) if len(segs) >= 2 else np.full(4, -1)


def node_points(polys: Polygons, curves: Sequence[Curve]) -> tuple[np.ndarray, np.ndarray]:
    """Per polygon node, the global curve point its fixed coordinates ``a`` and ``b`` are
    (found by exact match within the node's own curve; -1 for mesh-vertex nodes)."""
    offsets = np.cumsum([0] + [len(c.points) for c in curves])
    lookup = [{tuple(q): offsets[k] + i for i, q in enumerate(c.points.tolist())} for k, c in enumerate(curves)]
    kind, mask, poly = np.asarray(polys.kind), np.asarray(polys.mask), np.asarray(polys.poly)
    owner = np.asarray(polys.curve)[poly]
    node_a, node_b = np.full(len(kind), -1), np.full(len(kind), -1)
    for s in np.flatnonzero(mask & (kind != NODE_VERTEX)):
        table = lookup[owner[s]]
        node_a[s] = table.get(tuple(np.asarray(polys.a)[s].tolist()), -1)
        node_b[s] = table.get(tuple(np.asarray(polys.b)[s].tolist()), -1)
        if node_a[s] < 0 or node_b[s] < 0:
            raise RuntimeError(f"polygon node {s}: its coordinates are no point of curve {owner[s]}")
    return node_a, node_b


def knot_layout(curves: Sequence[Curve]) -> tuple[Int[np.ndarray, " c"], Int[np.ndarray, " K"]]:
    """Where each curve's knots start on the end-to-end knot axis of ``curve_knots``
    (a closed curve repeats its first point), and each knot's global curve point."""
    counts = [len(c.points) + c.closed for c in curves]
    start = np.cumsum([0] + counts)[:-1]
    offsets = np.cumsum([0] + [len(c.points) for c in curves])
    point = np.concatenate([offsets[k] + np.arange(counts[k]) % len(c.points) for k, c in enumerate(curves)])
    return start, point


def segment_of(s: Float[np.ndarray, " k"], curve: Int[np.ndarray, " k"], knots, start, counts):
    """The knot segment ``j`` (knots[j] <= s <= knots[j + 1]) of each s within its own
    curve, and the fraction ``t`` along it."""
    j = np.clip(np.searchsorted(knots, s, side="right") - 1, start[curve], start[curve] + counts[curve] - 2)
    return j, np.clip((s - knots[j]) / (knots[j + 1] - knots[j]), 0.0, 1.0)


def advance_segments(t_raw, seg, curve, grad_p, knot_xy, start, counts, closed, eps: float = 1e-9):
    """One active-set step: each sliding vertex at an end of its segment (``t_raw`` beyond
    ``[eps, 1 - eps]``) moves to the next segment if the energy falls that way (``grad_p``
    (k, 2) the gradient in its position; the direction is along the next segment), else
    it stays on the knot (stuck). Returns ``(seg, t, stuck_knot (k,) or -1, moved)``."""
    seg, t = seg.copy(), np.clip(t_raw, 0.0, 1.0)
    stuck = np.full(len(seg), -1)
    first, last = start[curve], start[curve] + counts[curve] - 2
    moved = 0
    for end, knot, step in ((t_raw <= eps, seg, -1), (t_raw >= 1 - eps, seg + 1, 1)):
        for i in np.flatnonzero(end):
            nxt = seg[i] + step
            if nxt < first[i] or nxt > last[i]:
                if not closed[curve[i]]:
                    stuck[i] = knot[i]
                    continue
                nxt = last[i] if step < 0 else first[i]
            a, b = (nxt + 1, nxt) if step < 0 else (nxt, nxt + 1)
            direction = knot_xy[b] - knot_xy[a]
            if float(grad_p[i] @ direction) < 0:  # downhill into the next segment
                seg[i], t[i] = nxt, (1.0 if step < 0 else 0.0)
                moved += 1
            else:
                stuck[i] = knot[i]
    return seg, t, stuck, moved
