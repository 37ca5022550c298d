"""Host crossing search: curves against triangles -> padded polygon segments (NumPy).

This is the discrete half of f3 (thesis 5-2-3, eqs. 5-11 and 5-12, figures 5-4, 5-5):
which triangles each curve crosses, through which edges, and which mesh vertices close
each polygon. JAX (``fit.py``) recomputes every coordinate that depends on the vertices.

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

The polygons (figure 5-5)
-------------------------
One polygon per visit of a curve to a triangle: entry node, the curve points inside,
exit node, then the mesh vertex nearest to the exit node and the one nearest to the
entry node (nearest among the vertices of the crossed edge; the vertex itself for a
vertex passage), back to the entry. Repeated vertices are dropped, so case 3 (both
nearest vertices are the shared one) closes through one vertex. Case 0, entry and exit
through the same edge, follows the thesis text: one vertex only, the edge vertex nearest
to the exit (the thesis's pc2). Cases are numbered here, for a piece entering through
edge e_in and leaving through another edge e_out sharing vertex s, with n_in, n_out the
nearest vertices: 1 neither is s (the thesis's example, polygon pc1 pc2 pc3 v3 v1),
2 only n_in is s, 3 both are s, 4 only n_out is s. The figure itself is not in the text
we have, so this numbering is ours. ``Polygons.case`` records it (-1 for other pieces).

Open curve ends inside a triangle: the end point acts as a crossing whose "edge" is
the whole triangle, so the polygon closes through the triangle vertex nearest to it.
A closed curve lying inside one triangle gives no polygon (it cannot be fitted, and
its area would be a constant).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence

import jax
import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.spatial import cKDTree

__all__ = [
    "Polygons",
    "Crossings",
    "curve_polygons",
    "find_crossings",
    "locate_points",
    "triangle_neighbours",
    "NODE_VERTEX",
    "NODE_POINT",
    "NODE_CROSSING",
]

NODE_VERTEX, NODE_POINT, NODE_CROSSING = 0, 1, 2

# Regions a curve piece can be in, besides a triangle index >= 0.
OUTSIDE = -1
ON_EDGE = -2
_NONE = -3  # before the start / after the end of an open curve
_UNSET = -9

# Walker states.
_TRI, _VERTEX, _EDGE_RUN, _OUT, _DONE = 0, 1, 2, 3, 4

# Point locations.
_LOC_OUT, _LOC_IN, _LOC_EDGE, _LOC_VERTEX = -1, 0, 1, 2


# --------------------------------------------------------------------------- predicates


def _side(a, d, p):
    """cross(d, p - a): > 0 when p is left of the directed line through a along d.

    The single expression used for every vertex-versus-segment decision (consistency).
    """
    return d[..., 0] * (p[..., 1] - a[..., 1]) - d[..., 1] * (p[..., 0] - a[..., 0])


def _orient_edge(points, u, w, q):
    """cross(p_w - p_u, q - p_u), evaluated in a canonical vertex order.

    Evaluating from the lower index keeps orient(u, w, q) == -orient(w, u, q) exactly,
    so the two triangles of an edge agree about which side a point is on.
    """
    lo = np.minimum(u, w)
    hi = np.maximum(u, w)
    plo = points[lo]
    phi = points[hi]
    val = (phi[..., 0] - plo[..., 0]) * (q[..., 1] - plo[..., 1]) - (phi[..., 1] - plo[..., 1]) * (
        q[..., 0] - plo[..., 0]
    )
    return np.where(u < w, val, -val)


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _edge_param(a, d, pu, pw):
    """Parameter lam along a + lam d of its intersection with the line pu -> pw (eq. 5-11)."""
    e = pw - pu
    return _cross2(pu - a, e) / _cross2(d, e)


# --------------------------------------------------------------------------- topology


def triangle_neighbours(triangles: Int[np.ndarray, "m 3"]) -> Int[np.ndarray, "m 3"]:
    """``nbr[t, k]``: the triangle across edge k of t (opposite corner k), or -1 (host).

    Edge k of triangle t runs from corner k+1 to corner k+2 (counter-clockwise in t).
    Vectorised: one sort of the 3m directed edges.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    m = len(tri)
    u = tri[:, [1, 2, 0]].ravel()
    w = tri[:, [2, 0, 1]].ravel()
    n = int(tri.max()) + 1 if m else 0
    key = np.minimum(u, w) * n + np.maximum(u, w)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    a, b = order[same], order[same + 1]
    nbr = np.full(3 * m, -1, dtype=np.int64)
    nbr[a] = b // 3
    nbr[b] = a // 3
    return nbr.reshape(m, 3)


@dataclasses.dataclass
class _Topo:
    points: np.ndarray
    tri: np.ndarray
    nbr: np.ndarray
    vt_ptr: np.ndarray
    vt_tri: np.ndarray
    bu: np.ndarray  # boundary edges u -> w, counter-clockwise in their triangle bt
    bw: np.ndarray
    bt: np.ndarray
    bv: np.ndarray  # boundary vertices
    tree: cKDTree


_CONNECTIVITY_CACHE: dict = {}


def _connectivity(tri, n_points):
    """Neighbour table, vertex-to-triangle CSR and boundary edges; cached on the triangles.

    The connectivity stays fixed while the vertices move, so the outer loop builds it once
    (a few recent triangle arrays are kept, keyed by a digest of their bytes).
    """
    key = (tri.shape, n_points, hashlib.sha1(np.ascontiguousarray(tri).tobytes()).hexdigest())
    hit = _CONNECTIVITY_CACHE.get(key)
    if hit is not None:
        return hit
    nbr = triangle_neighbours(tri)
    flat = tri.ravel()
    order = np.argsort(flat, kind="stable")
    vt_tri = order // 3
    vt_ptr = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n_points))])
    bt, bk = np.nonzero(nbr < 0)
    bu = tri[bt, (bk + 1) % 3]
    bw = tri[bt, (bk + 2) % 3]
    bv = np.unique(np.concatenate([bu, bw]))
    out = (nbr, vt_ptr, vt_tri, bu, bw, bt, bv)
    for x in out:
        x.setflags(write=False)
    if len(_CONNECTIVITY_CACHE) >= 4:
        _CONNECTIVITY_CACHE.pop(next(iter(_CONNECTIVITY_CACHE)))
    _CONNECTIVITY_CACHE[key] = out
    return out


def _topology(points, triangles) -> _Topo:
    tri = np.asarray(triangles, dtype=np.int64)
    pts = np.asarray(points, dtype=np.float64)
    if tri.ndim != 2 or tri.shape[1] != 3 or len(tri) == 0:
        raise ValueError(f"triangles must have shape (m, 3) with m > 0, got {tri.shape}")
    c = pts[tri]
    area = _cross2(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    if not (area > 0).all():
        t = int(np.flatnonzero(~(area > 0))[0])
        raise ValueError(
            f"{int((~(area > 0)).sum())} triangles are not counter-clockwise with positive area; "
            f"first is triangle {t} {tri[t].tolist()}: the crossing search needs a valid mesh"
        )
    nbr, vt_ptr, vt_tri, bu, bw, bt, bv = _connectivity(tri, len(pts))
    tree = cKDTree(c.mean(axis=1))
    return _Topo(pts, tri, nbr, vt_ptr, vt_tri, bu, bw, bt, bv, tree)


def _as_points_triangles(mesh_or_points_triangles):
    m = mesh_or_points_triangles
    if hasattr(m, "points") and hasattr(m, "triangles"):
        return np.asarray(m.points, dtype=np.float64), np.asarray(m.triangles)
    points, triangles = m
    return np.asarray(points, dtype=np.float64), np.asarray(triangles)


# --------------------------------------------------------------------------- point location


def _classify(topo: _Topo, t, q):
    """Exact location of points q in triangles t: (ok, kind, k) with kind in/edge/vertex."""
    v = topo.tri[t]
    o = np.stack(
        [_orient_edge(topo.points, v[..., (k + 1) % 3], v[..., (k + 2) % 3], q) for k in range(3)],
        axis=-1,
    )
    ok = (o >= 0).all(axis=-1)
    zeros = o == 0
    nz = zeros.sum(axis=-1)
    kind = np.where(nz == 0, _LOC_IN, np.where(nz == 1, _LOC_EDGE, _LOC_VERTEX))
    # On an edge: k is the zero edge; on a vertex: the corner opposite the non-zero edge.
    k = np.where(nz == 1, np.argmax(zeros, axis=-1), np.argmin(zeros, axis=-1))
    return ok, kind, k


def _inside_boundary(topo: _Topo, q):
    """Parity of the boundary edges crossed by a ray in +x from each point (host)."""
    pu, pw = topo.points[topo.bu], topo.points[topo.bw]
    out = np.zeros(len(q), dtype=bool)
    chunk = max(1, 4_000_000 // max(len(pu), 1))
    for s in range(0, len(q), chunk):
        qq = q[s : s + chunk, None, :]
        straddle = (pu[None, :, 1] > qq[..., 1]) != (pw[None, :, 1] > qq[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            x = pu[None, :, 0] + (qq[..., 1] - pu[None, :, 1]) * (pw[None, :, 0] - pu[None, :, 0]) / (
                pw[None, :, 1] - pu[None, :, 1]
            )
        out[s : s + chunk] = ((straddle & (x > qq[..., 0])).sum(axis=1) % 2) == 1
    return out


def _locate(topo: _Topo, q):
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    nq, m = len(q), len(topo.tri)
    tri_out = np.full(nq, -1, dtype=np.int64)
    kind_out = np.full(nq, _LOC_OUT, dtype=np.int64)
    k_out = np.zeros(nq, dtype=np.int64)
    todo = np.arange(nq)
    for kk in (min(8, m), min(48, m)):
        if len(todo) == 0:
            break
        _, cand = topo.tree.query(q[todo], k=kk)
        cand = np.asarray(cand).reshape(len(todo), -1)
        ok, kind, k = _classify(topo, cand, q[todo][:, None, :])
        hit = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        r = np.flatnonzero(hit)
        sel = todo[r]
        tri_out[sel] = cand[r, first[r]]
        kind_out[sel] = kind[r, first[r]]
        k_out[sel] = k[r, first[r]]
        todo = todo[~hit]
    if len(todo):
        # Misses (outside, or in slivers far from their centroid, e.g. along a convex
        # hull): walk from the nearest centroid to the point; the walk clips at the boundary.
        _, t0 = topo.tree.query(q[todo], k=1)
        t0 = np.asarray(t0).reshape(-1)
        start = topo.points[topo.tri[t0]].mean(axis=1)
        walk = _Walk(topo, start, q[todo])
        walk.run(t0, np.full(len(todo), _LOC_IN), np.zeros(len(todo), dtype=np.int64))
        te = walk.t_end
        r = np.flatnonzero(te >= 0)
        ok, kind, k = _classify(topo, te[r], q[todo[r]])
        r, kind, k = r[ok], kind[ok], k[ok]
        tri_out[todo[r]], kind_out[todo[r]], k_out[todo[r]] = te[r], kind, k
        hit = np.zeros(len(todo), dtype=bool)
        hit[r] = True
        hit |= te == OUTSIDE
        todo = todo[~hit]
    if len(todo):
        inside = _inside_boundary(topo, q[todo])
        for qi in todo[inside]:  # rare: the walk ended along an edge
            ok, kind, k = _classify(topo, np.arange(m), np.broadcast_to(q[qi], (m, 2)))
            hit = np.flatnonzero(ok)
            if len(hit):
                tri_out[qi], kind_out[qi], k_out[qi] = hit[0], kind[hit[0]], k[hit[0]]
    return tri_out, kind_out, k_out


def locate_points(mesh_or_points_triangles, query: Float[np.ndarray, "q 2"]):
    """The thesis's ``tsearchn`` without Delaunay (host): triangle holding each point.

    KD-tree over the centroids, exact orientation tests on the nearest candidates, a
    boundary parity test and a full scan for the rare misses. Returns
    ``(triangle, kind, k)``: triangle -1 outside; kind 0 inside, 1 on edge k, 2 on corner k.
    """
    topo = _topology(*_as_points_triangles(mesh_or_points_triangles))
    t, kind, k = _locate(topo, query)
    return t, np.where(t < 0, -1, kind), k


# --------------------------------------------------------------------------- curves


def _curve_list(curves):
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
            raise ValueError(f"{label}: points must have shape (k, 2), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError(f"{label}: points must be finite")
        keep = np.ones(len(p), dtype=bool)
        keep[1:] = (np.diff(p, axis=0) != 0).any(axis=1)
        p = p[keep]
        if closed and len(p) > 1 and (p[-1] == p[0]).all():
            p = p[:-1]
        need = 3 if closed else 2
        if len(p) < need:
            raise ValueError(f"{label}: needs at least {need} distinct points, got {len(p)}")
        out.append((p, closed, label))
    if not out:
        raise ValueError("no curves given")
    return out


# --------------------------------------------------------------------------- the walk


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


class _Walk:
    def __init__(self, topo: _Topo, A, B):
        self.topo = topo
        self.A, self.B = A, B
        self.d = B - A
        n = len(A)
        self.state = np.full(n, _DONE, dtype=np.int64)
        self.t = np.full(n, -1, dtype=np.int64)
        self.v = np.full(n, -1, dtype=np.int64)  # vertex (VERTEX) / target vertex (EDGE_RUN)
        self.lam0 = np.zeros(n)
        # Furthest parameter reached so far: a walker never re-enters behind it, which
        # rounding could otherwise make it do forever at a boundary vertex on the curve.
        self.lam_in = np.zeros(n)
        self.region = np.full(n, _UNSET, dtype=np.int64)
        self.t_start = np.full(n, _UNSET, dtype=np.int64)
        self.t_end = np.full(n, _UNSET, dtype=np.int64)
        self.step = np.zeros(n, dtype=np.int64)
        self.ev = []  # list of dicts of arrays
        self.slow = []  # scalar events: (seg, step, kind, i, j, lam, frm, to)

    # events ---------------------------------------------------------------
    def emit(self, c, kind, i, j, lam, to):
        frm = self.region[c]
        if frm == _UNSET:
            self.t_start[c] = to
        elif frm != to or (kind != NODE_CROSSING and to == ON_EDGE):
            # Vertices and curve points passed along an edge run are kept too: they trace the curve's mesh path.
            self.slow.append((c, self.step[c], kind, i, j, lam, frm, to))
            self.step[c] += 1
        self.region[c] = to

    def emit_many(self, c, i, j, lam, to):
        """Edge crossings of walkers c (whose region is always set)."""
        self.ev.append(
            dict(seg=c, step=self.step[c].copy(), kind=np.full(len(c), NODE_CROSSING), i=i, j=j,
                 lam=lam, frm=self.region[c].copy(), to=to)
        )
        self.step[c] += 1
        self.region[c] = to

    # scalar pieces ----------------------------------------------------------
    def side(self, c, verts):
        return _side(self.A[c], self.d[c], self.topo.points[verts])

    def depart(self, c, v, lam):
        """The curve of segment c is at vertex v (parameter lam): where does it go on?"""
        topo = self.topo
        ts = topo.vt_tri[topo.vt_ptr[v] : topo.vt_ptr[v + 1]]
        tv = topo.tri[ts]
        k = np.argmax(tv == v, axis=1)
        r = np.arange(len(ts))
        nxt, prv = tv[r, (k + 1) % 3], tv[r, (k + 2) % 3]
        sn, sp = self.side(c, nxt), self.side(c, prv)
        hit = np.flatnonzero((sp > 0) & (sn < 0))
        if len(hit):
            if len(hit) > 1:  # only from rounding in near-degenerate fans
                cen = topo.points[tv[hit]].mean(axis=1) - topo.points[v]
                hit = hit[[int(np.argmax(cen @ self.d[c]))]]
            self.emit(c, NODE_VERTEX, v, v, lam, ts[hit[0]])
            self.state[c], self.t[c] = _TRI, ts[hit[0]]
            return
        nb = np.concatenate([nxt[sn == 0], prv[sp == 0]])
        ahead = nb[(topo.points[nb] - topo.points[v]) @ self.d[c] > 0]
        if len(ahead):
            self.emit(c, NODE_VERTEX, v, v, lam, ON_EDGE)
            self.state[c], self.v[c] = _EDGE_RUN, ahead[0]
            return
        self.emit(c, NODE_VERTEX, v, v, lam, OUTSIDE)
        self.state[c], self.lam0[c] = _OUT, max(lam, self.lam_in[c])

    def edge_run(self, c):
        w = self.v[c]
        pw = self.topo.points[w]
        if (pw - self.B[c]) @ self.d[c] >= 0:  # B on this edge, or at w
            self.state[c], self.t_end[c] = _DONE, ON_EDGE
            return
        lam = ((pw - self.A[c]) @ self.d[c]) / (self.d[c] @ self.d[c])
        self.depart(c, w, lam)

    def vertex_exit(self, c, v):
        """The walker leaves its triangle through corner v."""
        q = (self.topo.points[v] - self.B[c]) @ self.d[c]
        if q >= 0:  # B before v, or at v
            self.state[c], self.t_end[c] = _DONE, self.t[c]
            return
        lam = ((self.topo.points[v] - self.A[c]) @ self.d[c]) / (self.d[c] @ self.d[c])
        self.depart(c, v, lam)

    def start_on_edge(self, c, t, k):
        topo = self.topo
        u, w = topo.tri[t, (k + 1) % 3], topo.tri[t, (k + 2) % 3]
        su, sw = self.side(c, u), self.side(c, w)
        if su > 0 > sw:
            self.emit(c, NODE_POINT, -1, -1, 0.0, t)
            self.state[c], self.t[c] = _TRI, t
        elif su < 0 < sw:
            o = topo.nbr[t, k]
            self.emit(c, NODE_POINT, -1, -1, 0.0, o if o >= 0 else OUTSIDE)
            if o >= 0:
                self.state[c], self.t[c] = _TRI, o
            else:
                self.state[c], self.lam0[c] = _OUT, 0.0
        else:  # along the edge (or rounding put one end on the line): leave via a vertex
            cand = [x for x, s in ((u, su), (w, sw)) if s == 0]
            ahead = [x for x in cand if (topo.points[x] - self.A[c]) @ self.d[c] > 0]
            if ahead:
                self.emit(c, NODE_POINT, -1, -1, 0.0, ON_EDGE)
                self.state[c], self.v[c] = _EDGE_RUN, ahead[0]
            else:
                self.depart(c, cand[0], 0.0)

    # batched pieces ------------------------------------------------------------
    def tri_step(self, c):
        topo = self.topo
        t = self.t[c]
        V = topo.tri[t]
        P = topo.points[V]
        A, d, B = self.A[c], self.d[c], self.B[c]
        s = _side(A[:, None, :], d[:, None, :], P)
        s1, s2 = s[:, [1, 2, 0]], s[:, [2, 0, 1]]
        exit_edge = (s1 < 0) & (s2 > 0)
        has_edge = exit_edge.any(axis=1)
        exit_vert = (s == 0) & (s2 < 0) & (s1 > 0)
        has_vert = exit_vert.any(axis=1) & ~has_edge
        r = np.arange(len(c))
        k = np.argmax(exit_edge, axis=1)
        u, w = V[r, (k + 1) % 3], V[r, (k + 2) % 3]
        o = _orient_edge(topo.points, u, w, B)
        done = (has_edge & (o >= 0)) | ~(has_edge | has_vert)
        self.state[c[done]] = _DONE
        self.t_end[c[done]] = t[done]
        go = has_edge & (o < 0)
        if go.any():
            cg, ug, wg = c[go], u[go], w[go]
            nxt = topo.nbr[t[go], k[go]]
            lam = _edge_param(A[go], d[go], topo.points[ug], topo.points[wg])
            self.emit_many(cg, ug, wg, lam, np.where(nxt >= 0, nxt, OUTSIDE))
            self.t[cg] = nxt
            out = nxt < 0
            self.state[cg[out]] = _OUT
            self.lam0[cg[out]] = np.maximum(lam[out], self.lam_in[cg[out]])
        kv = np.argmax(exit_vert, axis=1)
        for ci, vi in zip(c[has_vert], V[r[has_vert], kv[has_vert]]):
            self.vertex_exit(ci, vi)

    def reenter(self, c):
        """Walkers outside the mesh: next entry through a boundary edge or vertex, if any."""
        topo = self.topo
        pu, pw, pv = topo.points[topo.bu], topo.points[topo.bw], topo.points[topo.bv]
        chunk = max(1, 2_000_000 // max(len(pu), 1))
        for s0 in range(0, len(c), chunk):
            cc = c[s0 : s0 + chunk]
            A, d, l0 = self.A[cc, None, :], self.d[cc, None, :], self.lam0[cc, None]
            su, sw = _side(A, d, pu[None]), _side(A, d, pw[None])
            sv = _side(A, d, pv[None])
            # A zero-length segment gives inf / nan here, which the masks below drop.
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = _edge_param(A, d, pu[None], pw[None])
                lv = ((pv[None] - A) * d).sum(-1) / (d * d).sum(-1)
            lam = np.where((su > 0) & (sw < 0) & (lam > l0) & (lam < 1), lam, np.inf)
            lv = np.where((sv == 0) & (lv > l0) & (lv < 1), lv, np.inf)
            ke, kv = np.argmin(lam, axis=1), np.argmin(lv, axis=1)
            r = np.arange(len(cc))
            le, lvv = lam[r, ke], lv[r, kv]
            for x in range(len(cc)):
                ci = cc[x]
                if not np.isfinite(min(le[x], lvv[x])):
                    self.state[ci], self.t_end[ci] = _DONE, OUTSIDE
                elif le[x] <= lvv[x]:
                    e = ke[x]
                    self.emit(ci, NODE_CROSSING, topo.bu[e], topo.bw[e], le[x], topo.bt[e])
                    self.state[ci], self.t[ci] = _TRI, topo.bt[e]
                    self.lam_in[ci] = le[x]
                else:
                    self.lam_in[ci] = lvv[x]
                    self.depart(ci, topo.bv[kv[x]], lvv[x])

    def run(self, loc_t, loc_kind, loc_k):
        """Walk every segment from its start location (of point A)."""
        inside = loc_kind == _LOC_IN
        c = np.flatnonzero(inside & (loc_t >= 0))
        self.state[c], self.t[c], self.region[c], self.t_start[c] = _TRI, loc_t[c], loc_t[c], loc_t[c]
        c = np.flatnonzero(loc_t < 0)
        self.state[c], self.lam0[c], self.region[c], self.t_start[c] = _OUT, 0.0, OUTSIDE, OUTSIDE
        for ci in np.flatnonzero((loc_t >= 0) & (loc_kind == _LOC_EDGE)):
            self.start_on_edge(ci, loc_t[ci], loc_k[ci])
        for ci in np.flatnonzero((loc_t >= 0) & (loc_kind == _LOC_VERTEX)):
            self.depart(ci, self.topo.tri[loc_t[ci], loc_k[ci]], 0.0)
        guard = 0
        while True:
            act = self.state != _DONE
            if not act.any():
                break
            guard += 1
            if guard > 10 * len(self.topo.tri) + 100:
                raise RuntimeError("crossing search did not terminate (inconsistent mesh?)")
            c = np.flatnonzero(self.state == _TRI)
            if len(c):
                self.tri_step(c)
            for ci in np.flatnonzero(self.state == _EDGE_RUN):
                self.edge_run(ci)
            c = np.flatnonzero(self.state == _OUT)
            if len(c):
                self.reenter(c)


def find_crossings(mesh_or_points_triangles, curves) -> Crossings:
    """Walk the curves through the mesh (host): the sorted region-change events."""
    pts, tris = _as_points_triangles(mesh_or_points_triangles)
    topo = _topology(pts, tris)
    return _find(topo, curves)


def _find(topo: _Topo, curves) -> Crossings:
    cl = _curve_list(curves)
    P = np.concatenate([p for p, _, _ in cl])
    counts = np.array([len(p) for p, _, _ in cl])
    off = np.concatenate([[0], np.cumsum(counts)])
    closed = np.array([cz for _, cz, _ in cl], dtype=bool)
    labels = tuple(lb for _, _, lb in cl)
    pcurve = np.repeat(np.arange(len(cl)), counts)
    sa, sb, sc = [], [], []
    for ci, (p, cz, _) in enumerate(cl):
        k = len(p)
        a = np.arange(k if cz else k - 1)
        sa.append(off[ci] + a)
        sb.append(off[ci] + (a + 1) % k)
        sc.append(np.full(len(a), ci))
    seg_a, seg_b, seg_curve = (np.concatenate(x) for x in (sa, sb, sc))
    loc = _locate(topo, P)
    walk = _Walk(topo, P[seg_a], P[seg_b])
    walk.run(loc[0][seg_a], loc[1][seg_a], loc[2][seg_a])

    # Events as flat arrays.
    fields = ("seg", "step", "kind", "i", "j", "lam", "frm", "to")
    cols = {f: [e[f] for e in walk.ev] for f in fields}
    if walk.slow:
        sl = list(zip(*walk.slow))
        for f, col in zip(fields, sl):
            cols[f].append(np.asarray(col))
    ev = {f: (np.concatenate(cols[f]) if cols[f] else np.zeros(0)) for f in fields}
    ev["lam"] = ev["lam"].astype(np.float64)
    for f in fields:
        if f != "lam":
            ev[f] = ev[f].astype(np.int64)
    # Slow-path point nodes (segment start on an edge) are curve point seg_a.
    isp = ev["kind"] == NODE_POINT
    ev["i"][isp] = seg_a[ev["seg"][isp]]
    ev["j"][isp] = ev["i"][isp]

    # Point events where one segment ends in a region and the next starts in another.
    extra = {f: [] for f in fields}

    def add(seg, step, kind, i, lam, frm, to):
        for f, x in zip(fields, (seg, step, kind, i, i, lam, frm, to)):
            extra[f].append(np.atleast_1d(np.asarray(x)))

    nseg = len(seg_a)
    prev = np.arange(nseg) - 1
    first_seg = np.concatenate([[0], np.cumsum([len(s) for s in sa])])[:-1]
    last_seg = first_seg + np.array([len(s) for s in sa]) - 1
    for ci in range(len(cl)):
        if closed[ci]:
            prev[first_seg[ci]] = last_seg[ci]
        else:
            prev[first_seg[ci]] = -1
    has_prev = prev >= 0
    cur = np.flatnonzero(has_prev)
    # (also between two runs along edges: the joint is a node of the curve's mesh path)
    mism = cur[(walk.t_end[prev[cur]] != walk.t_start[cur]) | (walk.t_start[cur] == ON_EDGE)]
    add(mism, np.full(len(mism), -1), np.full(len(mism), NODE_POINT), seg_a[mism], np.zeros(len(mism)),
        walk.t_end[prev[mism]], walk.t_start[mism])
    for ci in np.flatnonzero(~closed):
        s0, s1 = first_seg[ci], last_seg[ci]
        add(s0, -2, NODE_POINT, seg_a[s0], 0.0, _NONE, walk.t_start[s0])
        add(s1, 1 << 40, NODE_POINT, seg_b[s1], 1.0, walk.t_end[s1], _NONE)
    for f in fields:
        ev[f] = np.concatenate([ev[f]] + extra[f]).astype(ev[f].dtype)
    ev["i"][ev["kind"] == NODE_POINT] = ev["i"][ev["kind"] == NODE_POINT]
    ev["j"] = np.where(ev["kind"] == NODE_POINT, ev["i"], ev["j"])
    curve_of = seg_curve[ev["seg"]]
    order = np.lexsort((ev["step"], ev["seg"], curve_of))
    ev = {f: v[order] for f, v in ev.items()}
    curve_of = curve_of[order]

    # Curves entirely outside.
    for ci in range(len(cl)):
        segs = np.arange(first_seg[ci], last_seg[ci] + 1)
        regions = np.concatenate([walk.t_start[segs], walk.t_end[segs], ev["to"][curve_of == ci],
                                  ev["frm"][curve_of == ci]])
        regions = regions[regions != _NONE]
        if (regions == OUTSIDE).all():
            raise ValueError(f"{labels[ci]} lies entirely outside the mesh")

    # Candidate closing vertices per event.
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
    on_edge = (lt >= 0) & (lk == _LOC_EDGE)
    on_vert = (lt >= 0) & (lk == _LOC_VERTEX)
    inside = (lt >= 0) & (lk == _LOC_IN)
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
    return Crossings(
        points=P, point_curve=pcurve, point_offset=off, closed=closed, labels=labels,
        seg_a=seg_a, seg_b=seg_b, seg_curve=seg_curve, curve=curve_of, seg=ev["seg"],
        kind=ev["kind"], i=ev["i"], j=ev["j"], lam=ev["lam"], frm=ev["frm"], to=ev["to"],
        cands=cands, point_loc=loc,
    )


# --------------------------------------------------------------------------- polygons


@dataclasses.dataclass(frozen=True)
class Polygons:
    """Polygons between curves and triangle edges as padded flat arrays (a JAX pytree).

    Node (= directed segment) s, for s < n_segments: polygon ``poly[s]``; the segment
    runs from node s to node ``next[s]``; ``mask[s]`` is False for padding. Node s is
    ``kind[s]`` 0: mesh vertex ``i[s]``; 1: the fixed point ``a[s]``; 2: the crossing of
    mesh edge ``(i[s], j[s])`` with the curve segment ``a[s] -> b[s]``. ``first[s]`` is the
    first node of s's polygon (a local origin for the shoelace sum); ``on_curve[s]`` says
    the segment s -> next[s] is a piece of the curve; ``segment[s]`` is the global curve
    segment index of a crossing (-1 otherwise). Per polygon p < n_polygons: ``triangle``,
    ``curve`` (indices, -1 padding), ``case`` (0-4 of figure 5-5, -1 other), ``poly_mask``.

    Only the two bucket sizes are static, so a jitted f3 compiles once per bucket pair.
    """

    kind: Int[np.ndarray, " s"]
    i: Int[np.ndarray, " s"]
    j: Int[np.ndarray, " s"]
    a: Float[np.ndarray, "s 2"]
    b: Float[np.ndarray, "s 2"]
    next: Int[np.ndarray, " s"]
    poly: Int[np.ndarray, " s"]
    first: Int[np.ndarray, " s"]
    mask: Bool[np.ndarray, " s"]
    on_curve: Bool[np.ndarray, " s"]
    segment: Int[np.ndarray, " s"]
    triangle: Int[np.ndarray, " p"]
    curve: Int[np.ndarray, " p"]
    case: Int[np.ndarray, " p"]
    poly_mask: Bool[np.ndarray, " p"]
    n_polygons: int = dataclasses.field(metadata=dict(static=True), default=0)
    n_segments: int = dataclasses.field(metadata=dict(static=True), default=0)

    @property
    def n_used_polygons(self) -> int:
        return int(np.count_nonzero(np.asarray(self.poly_mask)))

    @property
    def n_used_segments(self) -> int:
        return int(np.count_nonzero(np.asarray(self.mask)))

    @property
    def n_crossings(self) -> int:
        return int(np.count_nonzero(np.asarray(self.mask) & (np.asarray(self.kind) == NODE_CROSSING)))

    def scaled(self, factor: float) -> "Polygons":
        """The same polygons with the fixed coordinates (curve points) multiplied by
        ``factor``, for an energy evaluated in scaled coordinates (host)."""
        return dataclasses.replace(self, a=np.asarray(self.a) * factor, b=np.asarray(self.b) * factor)

    def signature(self) -> str:
        """A digest of the discrete structure (host): triangles crossed, edges, closing vertices.

        Equal signatures mean the same polygons up to the positions of the mesh vertices.
        """
        h = hashlib.sha256()
        m, pm = np.asarray(self.mask), np.asarray(self.poly_mask)
        for x in (self.kind, self.i, self.j, self.next, self.poly, self.segment):
            h.update(np.ascontiguousarray(np.asarray(x)[m], dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(np.asarray(self.a)[m]).tobytes())
        for x in (self.triangle, self.curve):
            h.update(np.ascontiguousarray(np.asarray(x)[pm], dtype=np.int64).tobytes())
        return h.hexdigest()


jax.tree_util.register_dataclass(
    Polygons,
    data_fields=[f.name for f in dataclasses.fields(Polygons) if not f.metadata.get("static")],
    meta_fields=["n_polygons", "n_segments"],
)


def _bucket(n: int, minimum: int) -> int:
    return max(int(minimum), 1 << max(int(n) - 1, 0).bit_length())


def _node_positions_host(points, kind, i, j, a, b):
    # Only vertex and crossing nodes index the mesh (a point node's i is a curve point).
    pos = np.where((kind == NODE_VERTEX)[:, None], points[np.where(kind == NODE_VERTEX, i, 0)], a)
    c = np.flatnonzero(kind == NODE_CROSSING)
    if len(c):
        pi, pj = points[i[c]], points[j[c]]
        d = b[c] - a[c]
        mu = _cross2(a[c] - pi, d) / _cross2(pj - pi, d)
        pos[c] = pi + mu[:, None] * (pj - pi)
    return pos


def curve_polygons(mesh_or_points_triangles, curves, *, min_bucket: int = 64) -> Polygons:
    """Search the curves against the mesh and build the f3 polygons (host, NumPy).

    ``mesh_or_points_triangles`` is a Mesh or ``(points, triangles)``; ``curves`` a Curve,
    an ``(k, 2)`` array (an open curve), or a sequence of either. See the module text for
    the rules. Arrays are padded to powers of two, at least ``min_bucket``.
    """
    pts, tris = _as_points_triangles(mesh_or_points_triangles)
    topo = _topology(pts, tris)
    cr = _find(topo, curves)
    return _polygons(topo, cr, min_bucket)


def _polygons(topo: _Topo, cr: Crossings, min_bucket: int) -> Polygons:
    points = topo.points
    E = len(cr.seg)
    qpt = cr.points[np.where(cr.kind == NODE_POINT, cr.i, 0)]
    ea = np.where((cr.kind == NODE_CROSSING)[:, None], cr.points[cr.seg_a[cr.seg]], qpt)
    eb = np.where((cr.kind == NODE_CROSSING)[:, None], cr.points[cr.seg_b[cr.seg]], qpt)
    ea = np.where((cr.kind == NODE_VERTEX)[:, None], 0.0, ea)
    eb = np.where((cr.kind == NODE_VERTEX)[:, None], 0.0, eb)
    epos = _node_positions_host(points, cr.kind, cr.i, cr.j, ea, eb)
    # Nearest candidate vertex of each event node.
    valid = cr.cands >= 0
    dist = np.where(valid, np.linalg.norm(points[np.maximum(cr.cands, 0)] - epos[:, None], axis=-1), np.inf)
    near = cr.cands[np.arange(E), np.argmin(dist, axis=1)] if E else np.zeros(0, dtype=np.int64)

    # Next event along the curve.
    idx = np.arange(E)
    nxt = idx + 1
    last_of_curve = np.ones(E, dtype=bool)
    if E:
        last_of_curve[:-1] = cr.curve[1:] != cr.curve[:-1]
        first_idx = np.searchsorted(cr.curve, cr.curve, side="left")
        nxt = np.where(last_of_curve, np.where(cr.closed[cr.curve], first_idx, -1), nxt)
    piece = np.flatnonzero((cr.to >= 0) & (nxt >= 0))
    k2 = nxt[piece]
    bad = cr.frm[k2] != cr.to[piece]
    if bad.any():
        e = piece[np.flatnonzero(bad)[0]]
        raise RuntimeError(
            f"crossing search inconsistent on {cr.labels[cr.curve[e]]}: entered triangle {cr.to[e]} "
            f"but left {cr.frm[nxt[e]]}"
        )
    # Curve points strictly inside each piece.
    npts = np.diff(cr.point_offset)[cr.curve]
    off = cr.point_offset[cr.curve]
    loc_seg = cr.seg - np.searchsorted(cr.seg_curve, cr.seg_curve[cr.seg], side="left")
    isp = cr.kind == NODE_POINT
    q_local = cr.i - off
    before = np.where(isp, q_local - 1, loc_seg)
    after = np.where(isp, q_local + 1, loc_seg + 1)
    wrap = k2 <= piece
    nb = before[k2] + np.where(wrap, npts[piece], 0)
    n_int = np.maximum(nb - after[piece] + 1, 0)

    # Closing vertices.
    ent, ext = piece, k2
    nx, ne = near[ext], near[ent]
    same_edge = (
        (cr.cands[ent, 2] < 0) & (cr.cands[ext, 2] < 0) & (cr.cands[ent, 1] >= 0) & (cr.cands[ext, 1] >= 0)
        & (np.sort(cr.cands[ent, :2], axis=1) == np.sort(cr.cands[ext, :2], axis=1)).all(axis=1)
    )
    use_nx = ~((cr.kind[ext] == NODE_VERTEX) & (cr.i[ext] == nx))
    use_ne = ~(same_edge | ((cr.kind[ent] == NODE_VERTEX) & (cr.i[ent] == ne)) | (ne == nx))
    # Cases of figure 5-5 (numbering: see module docstring).
    edge_ent = (cr.kind[ent] == NODE_CROSSING) & (cr.kind[ext] == NODE_CROSSING)
    case = np.full(len(piece), -1, dtype=np.int64)
    ci_, cj_ = cr.cands[ent, :2], cr.cands[ext, :2]
    shared = np.where((ci_[:, 0] == cj_[:, 0]) | (ci_[:, 0] == cj_[:, 1]), ci_[:, 0], ci_[:, 1])
    case = np.where(edge_ent & same_edge, 0, case)
    de = edge_ent & ~same_edge
    case = np.where(de & (ne != shared) & (nx != shared), 1, case)
    case = np.where(de & (ne == shared) & (nx != shared), 2, case)
    case = np.where(de & (ne == shared) & (nx == shared), 3, case)
    case = np.where(de & (ne != shared) & (nx == shared), 4, case)

    nn = 2 + n_int + use_nx.astype(np.int64) + use_ne.astype(np.int64)
    Np = len(piece)
    Ntot = int(nn.sum())
    start = np.concatenate([[0], np.cumsum(nn)])[:-1]
    pid = np.repeat(np.arange(Np), nn)
    r = np.arange(Ntot) - start[pid]  # rank within polygon
    kind = np.full(Ntot, NODE_POINT, dtype=np.int64)
    ii = np.zeros(Ntot, dtype=np.int64)
    jj = np.zeros(Ntot, dtype=np.int64)
    a = np.zeros((Ntot, 2))
    b = np.zeros((Ntot, 2))
    segment = np.full(Ntot, -1, dtype=np.int64)
    on_curve = np.zeros(Ntot, dtype=bool)

    def put_event(sel, e):
        kind[sel] = cr.kind[e]
        ii[sel] = np.where(cr.kind[e] == NODE_POINT, 0, cr.i[e])
        jj[sel] = np.where(cr.kind[e] == NODE_POINT, 0, cr.j[e])
        a[sel] = ea[e]
        b[sel] = eb[e]
        segment[sel] = np.where(cr.kind[e] == NODE_CROSSING, cr.seg[e], -1)

    s_ent = start
    put_event(s_ent, ent)
    on_curve[s_ent] = True
    # interior points
    is_int = (r >= 1) & (r <= n_int[pid])
    pi_ = pid[is_int]
    qi = off[ent[pi_]] + (after[ent[pi_]] + r[is_int] - 1) % npts[ent[pi_]]
    a[is_int] = cr.points[qi]
    b[is_int] = cr.points[qi]
    on_curve[is_int] = True
    s_ext = start + 1 + n_int
    put_event(s_ext, ext)
    s_c1 = s_ext + 1
    sel = np.flatnonzero(use_nx)
    kind[s_c1[sel]], ii[s_c1[sel]], jj[s_c1[sel]] = NODE_VERTEX, nx[sel], nx[sel]
    s_c2 = s_c1 + use_nx
    sel = np.flatnonzero(use_ne)
    kind[s_c2[sel]], ii[s_c2[sel]], jj[s_c2[sel]] = NODE_VERTEX, ne[sel], ne[sel]
    nextn = np.arange(Ntot) + 1
    ends = start + nn - 1
    nextn[ends] = start

    S = _bucket(Ntot, min_bucket)
    Pb = _bucket(Np, min_bucket)

    def pad(x, n, fill):
        out = np.full((n,) + x.shape[1:], fill, dtype=x.dtype)
        out[: len(x)] = x
        return out

    i32 = np.int32
    padnext = np.arange(S)
    padnext[:Ntot] = nextn
    return Polygons(
        kind=pad(kind, S, NODE_POINT).astype(i32),
        i=pad(ii, S, 0).astype(i32),
        j=pad(jj, S, 0).astype(i32),
        a=pad(a, S, 0.0),
        b=pad(b, S, 0.0),
        next=padnext.astype(i32),
        poly=pad(pid, S, Pb - 1).astype(i32),
        first=np.where(np.arange(S) < Ntot, pad(start[pid], S, 0), np.arange(S)).astype(i32),
        mask=pad(np.ones(Ntot, dtype=bool), S, False),
        on_curve=pad(on_curve, S, False),
        segment=pad(segment, S, -1).astype(i32),
        triangle=pad(cr.to[piece], Pb, -1).astype(i32),
        curve=pad(cr.curve[piece], Pb, -1).astype(i32),
        case=pad(case, Pb, -1).astype(i32),
        poly_mask=pad(np.ones(Np, dtype=bool), Pb, False),
        n_polygons=Pb,
        n_segments=S,
    )
