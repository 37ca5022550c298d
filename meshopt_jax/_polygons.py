"""f3's polygons (host, NumPy): the crossing events -> padded polygon segments (a pytree).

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

import jax
import numpy as np
from jaxtyping import Bool, Float, Int

from ._walk import Crossings, find_crossings
from ._walker import NODE_CROSSING, NODE_POINT, NODE_VERTEX, cross2, search_mesh

__all__ = ["Polygons", "curve_polygons", "bucket_size", "node_positions_host"]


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


def bucket_size(n: int, minimum: int, per_octave: int = 1) -> int:
    """The padded length for ``n`` entries: the next of ``per_octave`` equal steps in the
    octave ``(2^(k-1), 2^k]`` holding n (1: the next power of two), at least ``minimum``
    (a jitted function compiles once per bucket, not once per length)."""
    k = max(int(n) - 1, 0).bit_length()  # 2^(k-1) < n <= 2^k
    step = max(1, (1 << k) // (2 * per_octave))
    return max(int(minimum), -(-int(n) // step) * step)


def node_positions_host(
    points: Float[np.ndarray, "n 2"],
    kind: Int[np.ndarray, " s"],
    i: Int[np.ndarray, " s"],
    j: Int[np.ndarray, " s"],
    a: Float[np.ndarray, "s 2"],
    b: Float[np.ndarray, "s 2"],
) -> Float[np.ndarray, "s 2"]:
    """Position of each polygon node (host): mesh vertex ``i``, the fixed point ``a``, or
    the crossing of mesh edge ``(i, j)`` with the curve segment ``a -> b`` (eq. 5-11)."""
    # Only vertex and crossing nodes index the mesh (a point node's i is a curve point).
    pos = np.where((kind == NODE_VERTEX)[:, None], points[np.where(kind == NODE_VERTEX, i, 0)], a)
    c = np.flatnonzero(kind == NODE_CROSSING)
    if len(c):
        pi, pj = points[i[c]], points[j[c]]
        d, e = b[c] - a[c], pj - pi
        # As _fit.node_positions: an edge (numerically) parallel to its curve segment (two
        # vertices sliding on one segment, stage 2) takes its midpoint, not 0 / 0.
        den = cross2(e, d)
        ok = np.abs(den) > 1e-12 * np.sqrt(np.sum(e * e, axis=-1) * np.sum(d * d, axis=-1))
        mu = np.where(ok, cross2(a[c] - pi, d) / np.where(ok, den, 1.0), 0.5)
        pos[c] = pi + mu[:, None] * e
    return pos


def curve_polygons(mesh_or_points_triangles, curves, *, min_bucket: int = 64) -> Polygons:
    """Search the curves against the mesh and build the f3 polygons (host, NumPy).

    ``mesh_or_points_triangles`` is a Mesh (whose cached connectivity the search uses) or
    ``(points, triangles)``; ``curves`` a Curve, an ``(k, 2)`` array (an open curve), or a
    sequence of either. See ``_walk`` for the search's rules and this module's text for
    the polygons'. Arrays are padded to powers of two, at least ``min_bucket``.
    """
    topo = search_mesh(mesh_or_points_triangles)
    cr = find_crossings(topo, curves)
    return _polygons(topo.points, cr, min_bucket)


def _polygons(points: np.ndarray, cr: Crossings, min_bucket: int) -> Polygons:
    """One polygon per piece of a curve in a triangle (see the module text)."""
    ea, eb, near = _event_nodes(points, cr)
    piece, k2 = _pieces(cr)
    off, npts, after, n_int = _interior_counts(cr, piece, k2)
    nx, ne, use_nx, use_ne, case = _closing(cr, near, piece, k2)
    nn = 2 + n_int + use_nx.astype(np.int64) + use_ne.astype(np.int64)
    start = np.concatenate([[0], np.cumsum(nn)])[:-1]
    pid = np.repeat(np.arange(len(piece)), nn)
    nodes = _nodes(cr, (ea, eb), (piece, k2), (off, npts, after, n_int), (nx, ne, use_nx, use_ne), start, pid)
    return _padded(cr, nodes, piece, case, start, pid, nn, min_bucket)


def _event_nodes(points: np.ndarray, cr: Crossings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a (E, 2), b (E, 2), near (E,))`` per event: its fixed coordinates (the curve
    segment of a crossing, the point of a point node, zeros for a vertex) and the
    candidate vertex nearest to its node."""
    E = len(cr.seg)
    qpt = cr.points[np.where(cr.kind == NODE_POINT, cr.i, 0)]
    ea = np.where((cr.kind == NODE_CROSSING)[:, None], cr.points[cr.seg_a[cr.seg]], qpt)
    eb = np.where((cr.kind == NODE_CROSSING)[:, None], cr.points[cr.seg_b[cr.seg]], qpt)
    ea = np.where((cr.kind == NODE_VERTEX)[:, None], 0.0, ea)
    eb = np.where((cr.kind == NODE_VERTEX)[:, None], 0.0, eb)
    epos = node_positions_host(points, cr.kind, cr.i, cr.j, ea, eb)
    valid = cr.cands >= 0
    dist = np.where(valid, np.linalg.norm(points[np.maximum(cr.cands, 0)] - epos[:, None], axis=-1), np.inf)
    near = cr.cands[np.arange(E), np.argmin(dist, axis=1)] if E else np.zeros(0, dtype=np.int64)
    return ea, eb, near


def _pieces(cr: Crossings) -> tuple[np.ndarray, np.ndarray]:
    """``(piece, k2)``: the events that enter a triangle, and the event that leaves it."""
    E = len(cr.seg)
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
    return piece, k2


def _interior_counts(cr: Crossings, piece: np.ndarray, k2: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(off, npts, after, n_int)``: per event its curve's first point and point count and
    the local index of the first curve point after it; per piece the number of curve
    points strictly inside it (a closed curve's last piece wraps round)."""
    npts = np.diff(cr.point_offset)[cr.curve]
    off = cr.point_offset[cr.curve]
    loc_seg = cr.seg - np.searchsorted(cr.seg_curve, cr.seg_curve[cr.seg], side="left")
    isp = cr.kind == NODE_POINT
    q_local = cr.i - off
    before = np.where(isp, q_local - 1, loc_seg)
    after = np.where(isp, q_local + 1, loc_seg + 1)
    wrap = k2 <= piece
    nb = before[k2] + np.where(wrap, npts[piece], 0)
    return off, npts, after, np.maximum(nb - after[piece] + 1, 0)


def _closing(cr: Crossings, near: np.ndarray, piece: np.ndarray, k2: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(nx, ne, use_nx, use_ne, case)`` per piece: the vertices nearest to the exit and
    the entry node, whether each closes the polygon (not a passed vertex, not repeated,
    case 0 one only) and the case of figure 5-5 (numbering: see the module text)."""
    ent, ext = piece, k2
    nx, ne = near[ext], near[ent]
    same_edge = (
        (cr.cands[ent, 2] < 0) & (cr.cands[ext, 2] < 0) & (cr.cands[ent, 1] >= 0) & (cr.cands[ext, 1] >= 0)
        & (np.sort(cr.cands[ent, :2], axis=1) == np.sort(cr.cands[ext, :2], axis=1)).all(axis=1)
    )
    use_nx = ~((cr.kind[ext] == NODE_VERTEX) & (cr.i[ext] == nx))
    use_ne = ~(same_edge | ((cr.kind[ent] == NODE_VERTEX) & (cr.i[ent] == ne)) | (ne == nx))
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
    return nx, ne, use_nx, use_ne, case


def _nodes(cr: Crossings, fixed, pieces, counts, closing, start, pid) -> dict:
    """The unpadded node arrays, polygon by polygon: entry node, interior curve points,
    exit node, then the closing vertices (nearest the exit, nearest the entry)."""
    ea, eb = fixed
    ent, ext = pieces
    off, npts, after, n_int = counts
    nx, ne, use_nx, use_ne = closing
    Ntot = len(pid)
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

    put_event(start, ent)
    on_curve[start] = True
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
    return dict(kind=kind, i=ii, j=jj, a=a, b=b, segment=segment, on_curve=on_curve)


def _padded(cr: Crossings, nodes: dict, piece, case, start, pid, nn, min_bucket: int) -> Polygons:
    """The Polygons, padded to the buckets (padding nodes point to themselves)."""
    Ntot, Np = len(pid), len(piece)
    nextn = np.arange(Ntot) + 1
    nextn[start + nn - 1] = start
    S = bucket_size(Ntot, min_bucket)
    Pb = bucket_size(Np, min_bucket)

    def pad(x, n, fill):
        out = np.full((n,) + x.shape[1:], fill, dtype=x.dtype)
        out[: len(x)] = x
        return out

    i32 = np.int32
    padnext = np.arange(S)
    padnext[:Ntot] = nextn
    return Polygons(
        kind=pad(nodes["kind"], S, NODE_POINT).astype(i32),
        i=pad(nodes["i"], S, 0).astype(i32),
        j=pad(nodes["j"], S, 0).astype(i32),
        a=pad(nodes["a"], S, 0.0),
        b=pad(nodes["b"], S, 0.0),
        next=padnext.astype(i32),
        poly=pad(pid, S, Pb - 1).astype(i32),
        first=np.where(np.arange(S) < Ntot, pad(start[pid], S, 0), np.arange(S)).astype(i32),
        mask=pad(np.ones(Ntot, dtype=bool), S, False),
        on_curve=pad(nodes["on_curve"], S, False),
        segment=pad(nodes["segment"], S, -1).astype(i32),
        triangle=pad(cr.to[piece], Pb, -1).astype(i32),
        curve=pad(cr.curve[piece], Pb, -1).astype(i32),
        case=pad(case, Pb, -1).astype(i32),
        poly_mask=pad(np.ones(Np, dtype=bool), Pb, False),
        n_polygons=Pb,
        n_segments=S,
    )
