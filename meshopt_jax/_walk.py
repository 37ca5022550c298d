"""The crossing search over whole curves (host, NumPy): curves against triangles -> events.

This is the discrete half of f3 (thesis 5-2-3, eqs. 5-11 and 5-12, figures 5-4, 5-5):
which triangles each curve crosses, through which edges, and at which nodes. Polygons
are built from the events in ``_polygons``; JAX (``_fit``) recomputes every coordinate
that depends on the vertices.

The walk
--------
Every curve segment ``A -> B`` is walked through the triangles by edge adjacency, all
segments at once (one NumPy step moves every active walker across one edge). The side
of each mesh vertex with respect to the segment's line, ``sign(cross(B - A, p - A))``,
is always computed by the same expression, so all decisions about one (segment, vertex)
pair agree: a curve through a vertex or along an edge is handled exactly, with no
1e-12 nudge (eq. 5-12) and no missed or doubled triangle. Rules:

* a curve passing exactly through a mesh vertex moves on to the triangle that holds
  the next piece; the polygon node there is the vertex itself;
* a curve lying exactly on a mesh edge belongs to neither triangle: that piece has no
  polygon (its area is zero anyway);
* a curve point exactly on an edge or a vertex belongs to the triangle the curve goes
  on into; where the curve changes triangle at such a point, the polygon node is the
  (fixed) curve point;
* a curve leaving the mesh is clipped: the part outside contributes nothing and the
  walk resumes where the segment re-enters through a boundary edge or vertex;
* a curve with no point and no piece inside the mesh is an error naming it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._errors import MeshoptError
from ._locate import locate
from ._walker import (
    BEYOND,
    LOC_EDGE,
    LOC_IN,
    LOC_VERTEX,
    NODE_CROSSING,
    NODE_POINT,
    NODE_VERTEX,
    ON_EDGE,
    OUTSIDE,
    SearchMesh,
    Walker,
    search_mesh,
)

__all__ = ["Crossings", "find_crossings"]

_FIELDS = ("seg", "step", "kind", "i", "j", "lam", "frm", "to")  # one event's columns


def _curve_list(curves) -> list[tuple[np.ndarray, bool, str]]:
    """``(points (k, 2), closed, label)`` per curve, validated; repeated points dropped (a
    closed curve's repeated start too)."""
    if hasattr(curves, "points") or (isinstance(curves, np.ndarray) and curves.ndim == 2):
        curves = [curves]
    out = []
    for ci, c in enumerate(curves):
        if hasattr(c, "points"):
            p, closed, name = c.points, bool(getattr(c, "closed", False)), getattr(c, "name", None)
        else:
            p, closed, name = c, False, None
        p = np.asarray(p, dtype=np.float64)
        label = repr(name) if name is not None else f"curve {ci}"
        if p.ndim != 2 or p.shape[1] != 2:
            raise MeshoptError(f"{label}: points must have shape (k, 2), got {p.shape}")
        if not np.isfinite(p).all():
            raise MeshoptError(f"{label}: points must be finite")
        keep = np.ones(len(p), dtype=bool)
        keep[1:] = (np.diff(p, axis=0) != 0).any(axis=1)
        p = p[keep]
        if closed and len(p) > 1 and (p[-1] == p[0]).all():
            p = p[:-1]
        need = 3 if closed else 2
        if len(p) < need:
            raise MeshoptError(f"{label}: needs at least {need} distinct points, got {len(p)}")
        out.append((p, closed, label))
    if not out:
        raise MeshoptError("no curves given")
    return out


@dataclasses.dataclass(frozen=True)
class Crossings:
    """The raw result of the walk (host), before polygons are built.

    Events are sorted along each curve. Event e changes the curve's region from
    ``frm[e]`` to ``to[e]`` (a triangle index, -1 outside, -2 along an edge, -3 before
    the start / after the end of an open curve) at a node: ``kind`` 0 mesh vertex ``i``,
    1 curve point ``i`` (global index into ``points``), 2 crossing of mesh edge
    ``(i, j)`` with curve segment ``seg`` at ``lam`` in (0, 1) along it.
    """

    points: np.ndarray  # (K, 2) all curve points, curves concatenated
    point_curve: np.ndarray
    point_offset: np.ndarray  # (C + 1,)
    closed: np.ndarray  # (C,) bool
    labels: tuple
    seg_a: np.ndarray  # (S,) global point index of each segment's start / end
    seg_b: np.ndarray
    seg_curve: np.ndarray
    curve: np.ndarray  # events
    seg: np.ndarray
    kind: np.ndarray
    i: np.ndarray
    j: np.ndarray
    lam: np.ndarray
    frm: np.ndarray
    to: np.ndarray
    cands: np.ndarray  # (E, 3) vertices the closing vertex is chosen from, -1 padded
    point_loc: tuple  # (triangle, kind, k) of every curve point

    @property
    def n_crossings(self) -> int:
        return int(np.count_nonzero(self.kind == NODE_CROSSING))


def find_crossings(mesh_or_points_triangles, curves) -> Crossings:
    """Walk the curves through the mesh (host): the sorted region-change events.

    ``mesh_or_points_triangles`` is a Mesh (whose cached connectivity the walk uses), a
    ``(points, triangles)`` pair or a ``SearchMesh``; ``curves`` a Curve, an ``(k, 2)``
    array (an open curve), or a sequence of either. See the module text for the rules.
    """
    topo = search_mesh(mesh_or_points_triangles)
    cl = _curve_list(curves)
    seg = _segments(cl)
    P, seg_a, seg_b = seg["points"], seg["seg_a"], seg["seg_b"]
    loc = locate(topo, P)
    walk = Walker(topo, P[seg_a], P[seg_b])
    walk.run(loc[0][seg_a], loc[1][seg_a], loc[2][seg_a])
    ev = _joint_events(_walk_events(walk, seg_a), walk, seg)
    curve_of = seg["seg_curve"][ev["seg"]]
    order = np.lexsort((ev["step"], ev["seg"], curve_of))
    ev = {f: v[order] for f, v in ev.items()}
    curve_of = curve_of[order]
    _check_inside(walk, ev, curve_of, seg)
    return Crossings(
        points=P, point_curve=seg["point_curve"], point_offset=seg["offset"], closed=seg["closed"],
        labels=seg["labels"], seg_a=seg_a, seg_b=seg_b, seg_curve=seg["seg_curve"], curve=curve_of,
        seg=ev["seg"], kind=ev["kind"], i=ev["i"], j=ev["j"], lam=ev["lam"], frm=ev["frm"], to=ev["to"],
        cands=_closing_candidates(topo, ev, loc), point_loc=loc,
    )


def _segments(cl) -> dict:
    """The curves' points concatenated and their segments (global point indices), with
    each curve's first and last segment."""
    P = np.concatenate([p for p, _, _ in cl])
    counts = np.array([len(p) for p, _, _ in cl])
    off = np.concatenate([[0], np.cumsum(counts)])
    closed = np.array([cz for _, cz, _ in cl], dtype=bool)
    sa, sb, sc = [], [], []
    for ci, (p, cz, _) in enumerate(cl):
        k = len(p)
        a = np.arange(k if cz else k - 1)
        sa.append(off[ci] + a)
        sb.append(off[ci] + (a + 1) % k)
        sc.append(np.full(len(a), ci))
    seg_a, seg_b, seg_curve = (np.concatenate(x) for x in (sa, sb, sc))
    first_seg = np.concatenate([[0], np.cumsum([len(s) for s in sa])])[:-1]
    last_seg = first_seg + np.array([len(s) for s in sa]) - 1
    return dict(
        points=P, offset=off, closed=closed, labels=tuple(lb for _, _, lb in cl),
        point_curve=np.repeat(np.arange(len(cl)), counts), seg_a=seg_a, seg_b=seg_b,
        seg_curve=seg_curve, first_seg=first_seg, last_seg=last_seg,
    )


def _walk_events(walk: Walker, seg_a: np.ndarray) -> dict:
    """The walker's batched and scalar events as flat arrays, one per field."""
    cols = {f: [e[f] for e in walk.ev] for f in _FIELDS}
    if walk.slow:
        sl = list(zip(*walk.slow))
        for f, col in zip(_FIELDS, sl):
            cols[f].append(np.asarray(col))
    ev = {f: (np.concatenate(cols[f]) if cols[f] else np.zeros(0)) for f in _FIELDS}
    ev["lam"] = ev["lam"].astype(np.float64)
    for f in _FIELDS:
        if f != "lam":
            ev[f] = ev[f].astype(np.int64)
    # Slow-path point nodes (segment start on an edge) are curve point seg_a.
    isp = ev["kind"] == NODE_POINT
    ev["i"][isp] = seg_a[ev["seg"][isp]]
    ev["j"][isp] = ev["i"][isp]
    return ev


def _joint_events(ev: dict, walk: Walker, seg: dict) -> dict:
    """``ev`` with the point events between segments: where one segment ends in a region
    and the next starts in another (or along an edge), and at open curves' ends."""
    extra = {f: [] for f in _FIELDS}

    def add(s, step, kind, i, lam, frm, to):
        for f, x in zip(_FIELDS, (s, step, kind, i, i, lam, frm, to)):
            extra[f].append(np.atleast_1d(np.asarray(x)))

    seg_a, seg_b, closed = seg["seg_a"], seg["seg_b"], seg["closed"]
    first_seg, last_seg = seg["first_seg"], seg["last_seg"]
    prev = np.arange(len(seg_a)) - 1
    for ci in range(len(closed)):
        prev[first_seg[ci]] = last_seg[ci] if closed[ci] else -1
    cur = np.flatnonzero(prev >= 0)
    # (also between two runs along edges: the joint is a node of the curve's mesh path)
    mism = cur[(walk.t_end[prev[cur]] != walk.t_start[cur]) | (walk.t_start[cur] == ON_EDGE)]
    add(mism, np.full(len(mism), -1), np.full(len(mism), NODE_POINT), seg_a[mism], np.zeros(len(mism)),
        walk.t_end[prev[mism]], walk.t_start[mism])
    for ci in np.flatnonzero(~closed):
        s0, s1 = first_seg[ci], last_seg[ci]
        add(s0, -2, NODE_POINT, seg_a[s0], 0.0, BEYOND, walk.t_start[s0])
        add(s1, 1 << 40, NODE_POINT, seg_b[s1], 1.0, walk.t_end[s1], BEYOND)
    for f in _FIELDS:
        ev[f] = np.concatenate([ev[f]] + extra[f]).astype(ev[f].dtype)
    ev["j"] = np.where(ev["kind"] == NODE_POINT, ev["i"], ev["j"])
    return ev


def _check_inside(walk: Walker, ev: dict, curve_of: np.ndarray, seg: dict) -> None:
    """Refuse a curve with no point and no piece inside the mesh, naming it."""
    for ci in range(len(seg["labels"])):
        segs = np.arange(seg["first_seg"][ci], seg["last_seg"][ci] + 1)
        regions = np.concatenate([walk.t_start[segs], walk.t_end[segs], ev["to"][curve_of == ci],
                                  ev["frm"][curve_of == ci]])
        regions = regions[regions != BEYOND]
        if (regions == OUTSIDE).all():
            raise MeshoptError(f"{seg['labels'][ci]} lies entirely outside the mesh")


def _closing_candidates(topo: SearchMesh, ev: dict, loc: tuple) -> np.ndarray:
    """``(E, 3)`` per event, the mesh vertices its polygons' closing vertex is chosen from
    (the crossed edge's two, the passed vertex, or those of the curve point's triangle,
    edge or corner), -1 padded."""
    E = len(ev["seg"])
    cands = np.full((E, 3), -1, dtype=np.int64)
    kc = ev["kind"] == NODE_CROSSING
    cands[kc, 0], cands[kc, 1] = ev["i"][kc], ev["j"][kc]
    kv = ev["kind"] == NODE_VERTEX
    cands[kv, 0] = ev["i"][kv]
    kp = np.flatnonzero(ev["kind"] == NODE_POINT)
    q = ev["i"][kp]
    lt, lk, lkk = loc[0][q], loc[1][q], loc[2][q]
    tv = topo.tri[np.maximum(lt, 0)]
    r = np.arange(len(kp))
    on_edge = (lt >= 0) & (lk == LOC_EDGE)
    on_vert = (lt >= 0) & (lk == LOC_VERTEX)
    inside = (lt >= 0) & (lk == LOC_IN)
    cands[kp[inside]] = tv[inside]
    cands[kp[on_edge], 0] = tv[r[on_edge], (lkk[on_edge] + 1) % 3]
    cands[kp[on_edge], 1] = tv[r[on_edge], (lkk[on_edge] + 2) % 3]
    cands[kp[on_vert], 0] = tv[r[on_vert], lkk[on_vert]]
    # A point event between two triangles that its location calls "inside" (rounding):
    # close through the vertices the two triangles share.
    for e in kp[inside]:
        a, b = ev["frm"][e], ev["to"][e]
        if a >= 0 and b >= 0 and a != b:
            sh = np.intersect1d(topo.tri[a], topo.tri[b])
            cands[e] = -1
            cands[e, : len(sh)] = sh[:3]
    return cands
