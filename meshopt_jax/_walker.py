"""The segment walker of the crossing search (host, NumPy): the search's codes, its exact
predicates, its view of the mesh and the walk of curve segments through the triangles.

This is the discrete half of f3 (thesis 5-2-3, eqs. 5-11 and 5-12, figures 5-4, 5-5).
``_walk`` runs the walker over whole curves (the rules are in its text), ``_locate``
finds the triangle of a point, ``_polygons`` turns the events into polygons.

Every curve segment ``A -> B`` is walked through the triangles by edge adjacency, all
segments at once (one NumPy step moves every active walker across one edge). The side
of each mesh vertex with respect to the segment's line is always computed by one
expression (:func:`side`), so all decisions about one (segment, vertex) pair agree.
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np
from scipy.spatial import cKDTree

from ._errors import MeshoptError
from ._mesh import Mesh, triangle_neighbours, vertex_triangles

__all__ = [
    "NODE_VERTEX",
    "NODE_POINT",
    "NODE_CROSSING",
    "OUTSIDE",
    "ON_EDGE",
    "BEYOND",
    "LOC_OUT",
    "LOC_IN",
    "LOC_EDGE",
    "LOC_VERTEX",
    "side",
    "orient_edge",
    "cross2",
    "edge_param",
    "SearchMesh",
    "search_mesh",
    "Walker",
]

# Polygon / event node kinds: a mesh vertex, a (fixed) curve point, an edge crossing.
NODE_VERTEX, NODE_POINT, NODE_CROSSING = 0, 1, 2

# Regions a curve piece can be in, besides a triangle index >= 0.
OUTSIDE = -1
ON_EDGE = -2
BEYOND = -3  # before the start / after the end of an open curve
LEFT = -4  # t_end of a walker that left the mesh and was stopped there (stop_outside)
_UNSET = -9
# from this many walker x boundary-edge tests the re-entry search is compiled
# (`_boundary_hits`, the same hits): 8,605 walkers x 5,600 edges took 2.4 s in NumPy
_COMPILED_HITS = 2_000_000

# Walker states.
_TRI, _VERTEX, _EDGE_RUN, _OUT, _DONE = 0, 1, 2, 3, 4

# Point locations.
LOC_OUT, LOC_IN, LOC_EDGE, LOC_VERTEX = -1, 0, 1, 2


# --------------------------------------------------------------------------- predicates


def side(a, d, p):
    """cross(d, p - a): > 0 when p is left of the directed line through a along d.

    The single expression used for every vertex-versus-segment decision (consistency).
    """
    return d[..., 0] * (p[..., 1] - a[..., 1]) - d[..., 1] * (p[..., 0] - a[..., 0])


def orient_edge(points, u, w, q):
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


def cross2(a, b):
    """The z component of a x b over the last axis."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def edge_param(a, d, pu, pw):
    """Parameter lam along a + lam d of its intersection with the line pu -> pw (eq. 5-11)."""
    e = pw - pu
    return cross2(pu - a, e) / cross2(d, e)


# --------------------------------------------------------------------------- the search's mesh


@dataclasses.dataclass(frozen=True, eq=False)
class SearchMesh:
    """What the walk reads of a mesh (host): the connectivity comes from the Mesh's cache,
    the centroid tree is built per search (the vertices move between searches)."""

    points: np.ndarray  # (n, 2) float64
    tri: np.ndarray  # (m, 3) int64, counter-clockwise
    nbr: np.ndarray  # (m, 3) triangle across edge k (opposite corner k), -1 on the boundary
    vt_ptr: np.ndarray  # (n + 1,) vertex -> triangles CSR
    vt_tri: np.ndarray  # (3m,)
    bu: np.ndarray  # (b,) boundary edges u -> w, counter-clockwise in their triangle bt
    bw: np.ndarray
    bt: np.ndarray
    bv: np.ndarray  # boundary vertices
    tree: cKDTree  # over the triangle centroids


def search_mesh(mesh_or_points_triangles) -> SearchMesh:
    """The search's view of a Mesh, a ``(points, triangles)`` pair (or a SearchMesh, as is).

    A Mesh supplies its cached neighbours and vertex-triangle CSR, so repeated searches on
    one mesh (or on its ``with_points`` copies) build them once, and the whole view is
    kept per Mesh object; a pair builds it anew. Refuses triangles that are not
    counter-clockwise with positive area.
    """
    m = mesh_or_points_triangles
    if isinstance(m, SearchMesh):
        return m
    if isinstance(m, Mesh):
        # One per Mesh (immutable): the crossing search, the curve fit and point location
        # on one mesh share it. At 1e6 triangles each build took 0.7 s (the centroid
        # tree and the checks), 18 builds in a run of model2.
        cached = _SEARCH_MESHES.get(m)
        if cached is None:
            cached = _search_mesh(m)
            _SEARCH_MESHES[m] = cached
        return cached
    return _search_mesh(m)


_SEARCH_MESHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def clear_caches() -> None:
    """Forget the search meshes (they also go with their meshes)."""
    _SEARCH_MESHES.clear()


def _search_mesh(m) -> SearchMesh:
    """`search_mesh`, built anew."""
    if hasattr(m, "points") and hasattr(m, "triangles"):
        pts, tri = np.asarray(m.points, dtype=np.float64), np.asarray(m.triangles, dtype=np.int64)
    else:
        pts, tri = np.asarray(m[0], dtype=np.float64), np.asarray(m[1], dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3 or len(tri) == 0:
        raise MeshoptError(f"triangles must have shape (m, 3) with m > 0, got {tri.shape}")
    c = pts[tri]
    area = cross2(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    if not (area > 0).all():
        t = int(np.flatnonzero(~(area > 0))[0])
        raise MeshoptError(
            f"{int((~(area > 0)).sum())} triangles are not counter-clockwise with positive area; "
            f"first is triangle {t} {tri[t].tolist()}: the crossing search needs a valid mesh"
        )
    if isinstance(m, Mesh):
        nbr, (vt_ptr, vt_tri) = m.neighbours(), m.vertex_triangles()
    else:
        nbr, (vt_ptr, vt_tri) = triangle_neighbours(tri), vertex_triangles(tri, len(pts))
    bt, bk = np.nonzero(nbr < 0)
    bu = tri[bt, (bk + 1) % 3]
    bw = tri[bt, (bk + 2) % 3]
    bv = np.unique(np.concatenate([bu, bw]))
    return SearchMesh(pts, tri, nbr, vt_ptr, vt_tri, bu, bw, bt, bv, cKDTree(c.mean(axis=1)))


# --------------------------------------------------------------------------- the walker


class Walker:
    """Segments ``A[c] -> B[c]`` walked through the triangles, all at once (host).

    ``run`` moves every walker from its start location to the end of its segment;
    afterwards ``ev`` (batched edge crossings), ``slow`` (scalar events) hold the region
    changes and ``t_start`` / ``t_end`` each segment's first and last region.
    """

    def __init__(self, topo: SearchMesh, A, B, stop_outside: bool = False):
        """``stop_outside``: a walker that leaves the mesh ends there (``t_end`` LEFT)
        instead of looking for where its segment comes back in (`reenter`, which tests
        every boundary edge: point location uses the boundary's parity instead)."""
        self.topo = topo
        self.stop_outside = stop_outside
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
    def side_of(self, c, verts):
        """Side of vertices ``verts`` to segment c's line (the one predicate)."""
        return side(self.A[c], self.d[c], self.topo.points[verts])

    def depart(self, c, v, lam):
        """The curve of segment c is at vertex v (parameter lam): where does it go on?"""
        topo = self.topo
        ts = topo.vt_tri[topo.vt_ptr[v] : topo.vt_ptr[v + 1]]
        tv = topo.tri[ts]
        k = np.argmax(tv == v, axis=1)
        r = np.arange(len(ts))
        nxt, prv = tv[r, (k + 1) % 3], tv[r, (k + 2) % 3]
        sn, sp = self.side_of(c, nxt), self.side_of(c, prv)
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
        su, sw = self.side_of(c, u), self.side_of(c, w)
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
            if not cand:  # located on the edge but both ends strictly on one side: A is at a corner
                pu, pw = topo.points[u] - self.A[c], topo.points[w] - self.A[c]
                cand = [u if pu @ pu <= pw @ pw else w]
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
        s = side(A[:, None, :], d[:, None, :], P)
        s1, s2 = s[:, [1, 2, 0]], s[:, [2, 0, 1]]
        exit_edge = (s1 < 0) & (s2 > 0)
        has_edge = exit_edge.any(axis=1)
        exit_vert = (s == 0) & (s2 < 0) & (s1 > 0)
        has_vert = exit_vert.any(axis=1) & ~has_edge
        r = np.arange(len(c))
        k = np.argmax(exit_edge, axis=1)
        u, w = V[r, (k + 1) % 3], V[r, (k + 2) % 3]
        o = orient_edge(topo.points, u, w, B)
        done = (has_edge & (o >= 0)) | ~(has_edge | has_vert)
        self.state[c[done]] = _DONE
        self.t_end[c[done]] = t[done]
        go = has_edge & (o < 0)
        if go.any():
            cg, ug, wg = c[go], u[go], w[go]
            nxt = topo.nbr[t[go], k[go]]
            lam = edge_param(A[go], d[go], topo.points[ug], topo.points[wg])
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
        if len(c) * len(pu) >= _COMPILED_HITS:
            from ._boundary_hits import first_hits as hits

            chunk = len(c)  # no (walkers, edges) temporaries to bound
        else:
            hits, chunk = _first_hits, max(1, 2_000_000 // max(len(pu), 1))
        for s0 in range(0, len(c), chunk):
            cc = c[s0 : s0 + chunk]
            ke, le, kv, lvv = hits(self.A[cc], self.d[cc], self.lam0[cc], pu, pw, pv)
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
        inside = loc_kind == LOC_IN
        c = np.flatnonzero(inside & (loc_t >= 0))
        self.state[c], self.t[c], self.region[c], self.t_start[c] = _TRI, loc_t[c], loc_t[c], loc_t[c]
        c = np.flatnonzero(loc_t < 0)
        self.state[c], self.lam0[c], self.region[c], self.t_start[c] = _OUT, 0.0, OUTSIDE, OUTSIDE
        for ci in np.flatnonzero((loc_t >= 0) & (loc_kind == LOC_EDGE)):
            self.start_on_edge(ci, loc_t[ci], loc_k[ci])
        for ci in np.flatnonzero((loc_t >= 0) & (loc_kind == LOC_VERTEX)):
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
            if len(c) and self.stop_outside:
                self.state[c], self.t_end[c] = _DONE, LEFT
            elif len(c):
                self.reenter(c)


def _first_hits(a, d, lam0, pu, pw, pv):
    """`_boundary_hits.first_hits` in NumPy: every segment against every boundary edge
    and vertex (host)."""
    A, d, l0 = a[:, None, :], d[:, None, :], lam0[:, None]
    su, sw = side(A, d, pu[None]), side(A, d, pw[None])
    sv = side(A, d, pv[None])
    # A zero-length segment gives inf / nan here, which the masks below drop.
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = edge_param(A, d, pu[None], pw[None])
        lv = ((pv[None] - A) * d).sum(-1) / (d * d).sum(-1)
    lam = np.where((su > 0) & (sw < 0) & (lam > l0) & (lam < 1), lam, np.inf)
    lv = np.where((sv == 0) & (lv > l0) & (lv < 1), lv, np.inf)
    ke, kv = np.argmin(lam, axis=1), np.argmin(lv, axis=1)
    r = np.arange(len(a))
    return ke, lam[r, ke], kv, lv[r, kv]
