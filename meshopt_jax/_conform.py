"""Conforming output (host, NumPy): curve chains, snapping, layer tags and trimming.

A curve's *chain* is the path of mesh vertices nearest to its successive edge crossings
(the vertices that close the thesis's polygons, figure 5-5). Consecutive chain vertices
belong to one crossed triangle, so the chain is a path of mesh edges: the edges that
represent the curve. Snapping moves the chain vertices onto the curve; the chain edges
then cut the mesh into layers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.path import Path
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ._curves import Curve
from ._flips import interior_edges
from ._mesh import Mesh, radius_ratios_host, signed_areas_host

__all__ = [
    "curve_chains",
    "chain_edges",
    "closest_on_polyline",
    "snap_to_curves",
    "layers",
    "trim",
    "inside_domain",
    "edges_in",
    "renumber_layers",
]


def _curve_name(curve: Curve, k: int) -> str:
    return curve.name or f"curve_{k}"


def _loop_points(curve: Curve) -> np.ndarray:
    return np.vstack([curve.points, curve.points[:1]]) if curve.closed else curve.points


def curve_chains(mesh: Mesh, curves: Sequence[Curve]) -> dict[str, np.ndarray]:
    """Per curve name, the ordered mesh vertices that represent it (host).

    From the crossing walk: for every event along the curve, in curve order, the mesh
    vertex it passes through, or for an edge crossing the nearer end of that edge;
    repeats and immediate back-steps removed. Curve points inside triangles add nothing.
    """
    from ._crossings import NODE_CROSSING, NODE_POINT, NODE_VERTEX, find_crossings

    cr = find_crossings(mesh, curves)
    pts = mesh.points
    chains = {}
    # A curve point that sits exactly on a mesh vertex stands for that vertex.
    point_vertex = np.full(len(cr.kind), -1)
    is_point = np.flatnonzero(cr.kind == NODE_POINT)
    if len(is_point):
        cand = cr.cands[is_point]
        q = cr.points[cr.i[is_point]]
        d = np.where(cand >= 0, np.linalg.norm(pts[np.maximum(cand, 0)] - q[:, None], axis=2), np.inf)
        best = np.argmin(d, axis=1)
        tol = 1e-12 * float(np.ptp(pts, axis=0).max())
        hit = d[np.arange(len(best)), best] <= tol
        point_vertex[is_point[hit]] = cand[hit, best[hit]]
    for k, curve in enumerate(curves):
        usable = (cr.kind == NODE_CROSSING) | (cr.kind == NODE_VERTEX) | (point_vertex >= 0)
        sel = np.flatnonzero((cr.curve == k) & usable)
        kind, i, j = cr.kind[sel], cr.i[sel], cr.j[sel]
        i = np.where(kind == NODE_POINT, point_vertex[sel], i)
        seg = cr.seg[sel]
        a, b = cr.points[cr.seg_a[seg]], cr.points[cr.seg_b[seg]]
        x = a + cr.lam[sel, None] * (b - a)
        jj = np.where(kind == NODE_CROSSING, j, i)
        nearer_i = np.linalg.norm(pts[i] - x, axis=1) <= np.linalg.norm(pts[jj] - x, axis=1)
        verts = np.where((kind != NODE_CROSSING) | nearer_i, i, jj)
        chains[_curve_name(curve, k)] = _shortcut(_clean_path(verts, curve.closed), mesh, curve)
    return chains


def _shortcut(chain: np.ndarray, mesh: Mesh, curve: Curve) -> np.ndarray:
    """Drop b from a-b-c where (a, b, c) is a mesh triangle and the curve passes closer to
    the midpoint of edge a-c than to b: the chain then takes edge a-c.

    Otherwise snapping would put all three corners of that triangle on the curve and
    flatten it. A b on the curve (a corner of it, say) is kept.
    """
    if len(chain) < 3:
        return chain
    n = np.int64(mesh.n_points)

    def key(t):
        t = np.sort(np.asarray(t, dtype=np.int64), axis=1)
        return (t[:, 0] * n + t[:, 1]) * n + t[:, 2]

    tri_keys = np.sort(key(mesh.triangles))

    def is_triangle(k):
        at = np.minimum(np.searchsorted(tri_keys, k), len(tri_keys) - 1)
        return tri_keys[at] == k

    # Which consecutive triples are mesh triangles (vectorised; the loop below only reads).
    is_tri = is_triangle(key(np.stack([chain[:-2], chain[1:-1], chain[2:]], axis=1)))
    loop = _loop_points(curve)
    _, d_vertex = closest_on_polyline(mesh.points[chain], loop)
    mids = 0.5 * (mesh.points[chain[:-2]] + mesh.points[chain[2:]])
    _, d_mid = closest_on_polyline(mids, loop)
    out = [int(chain[0])]
    for k in range(1, len(chain) - 1):
        a, b, c = out[-1], int(chain[k]), int(chain[k + 1])
        # A dropped predecessor changes the triple; test that rare case directly.
        tri = is_tri[k - 1] if a == chain[k - 1] else bool(is_triangle(key([[a, b, c]]))[0])
        if a != c and tri and d_vertex[k] > d_mid[k - 1]:
            continue
        out.append(b)
    out.append(int(chain[-1]))
    return np.asarray(out, dtype=np.int64)


def _clean_path(verts: np.ndarray, closed: bool) -> np.ndarray:
    """Remove consecutive repeats and back-steps a-b-a from a vertex sequence."""
    out: list[int] = []
    for v in verts.tolist():
        if out and out[-1] == v:
            continue
        if len(out) >= 2 and out[-2] == v:
            out.pop()
            continue
        out.append(v)
    if closed and len(out) > 2 and out[0] != out[-1]:
        out.append(out[0])  # a closed chain ends where it starts
    return np.asarray(out, dtype=np.int64)


def chain_edges(chain: np.ndarray) -> np.ndarray:
    """Consecutive vertex pairs of a chain as ``(k, 2)`` edges (a closed chain repeats its start)."""
    if len(chain) < 2:
        return np.zeros((0, 2), np.int64)
    e = np.stack([chain[:-1], chain[1:]], axis=1)
    return e[e[:, 0] != e[:, 1]]


def _project_on_polyline(points: np.ndarray, poly: np.ndarray):
    """Closest points on a polyline ``(k, 2)`` to ``points (n, 2)``: ``(closest (n, 2),
    distance (n,), segment (n,), t (n,))``, t in [0, 1] along that segment (host).

    Vectorised over all point-segment pairs in blocks (curves have at most a few thousand
    segments).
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
    return best, dist, seg, tt


def closest_on_polyline(points: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points on a polyline ``(k, 2)`` to ``points (n, 2)`` and their distances (host)."""
    best, dist, _, _ = _project_on_polyline(points, poly)
    return best, dist


def _key_points(curves: Sequence[Curve], angle: float = 30.0) -> np.ndarray:
    """Corners of the curves and the points where two curves meet or cross (host)."""
    keys = [c.points[c.corners(angle)] for c in curves if len(c.points) > 2]
    for i in range(len(curves)):
        for j in range(i + 1, len(curves)):
            keys.append(_intersections(_loop_points(curves[i]), _loop_points(curves[j])))
    for c in curves:
        if not c.closed:
            keys.append(c.points[[0, -1]])
    keys = [k.reshape(-1, 2) for k in keys if len(k)]
    return np.vstack(keys) if keys else np.zeros((0, 2))


def _intersections(p: np.ndarray, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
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


def snap_to_curves(
    mesh: Mesh,
    curves: Sequence[Curve],
    chains: dict[str, np.ndarray],
    max_halvings: int = 12,
    min_quality: float = 0.2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move every chain vertex onto its curve.

    Returns ``(points (n, 2), snapped (n,), at_key (n,))``: the new positions, the vertices
    that reached their curve, and those of them placed on a key point.

    A vertex near a curve corner, a curve end or a junction of two curves goes to that key
    point; the others to the closest point of their curve. Moves that would invert a
    triangle or bring its radius ratio below ``min_quality`` (where it was above) are
    halved until none does; a vertex left off the curve stays unfixed.
    """
    pts = mesh.points.copy()
    target = np.full_like(pts, np.nan)
    for k, curve in enumerate(curves):
        chain = chains[_curve_name(curve, k)]
        if len(chain) == 0:
            continue
        proj, _ = closest_on_polyline(pts[chain], _loop_points(curve))
        fresh = np.isnan(target[chain, 0])
        target[chain[fresh]] = proj[fresh]
    keys = _key_points(curves)
    moving = np.flatnonzero(~np.isnan(target[:, 0]))
    at_key = np.zeros(len(pts), bool)
    if len(keys) and len(moving):
        # Each key point takes the nearest chain vertex.
        d = np.linalg.norm(pts[moving][None, :, :] - keys[:, None, :], axis=2)
        nearest = moving[np.argmin(d, axis=1)]
        target[nearest] = keys
        at_key[nearest] = True
    step = np.zeros_like(pts)
    step[moving] = target[moving] - pts[moving]
    frac = np.ones(len(pts))
    tri = mesh.triangles
    floor = np.minimum(radius_ratios_host(pts, tri), min_quality)
    for _ in range(max_halvings):
        bad = radius_ratios_host(pts + frac[:, None] * step, tri) < floor
        if not bad.any():
            break
        frac[np.unique(tri[bad])] *= 0.5
    else:
        frac[np.unique(tri[radius_ratios_host(pts + frac[:, None] * step, tri) < floor])] = 0.0
    snapped = np.zeros(len(pts), bool)
    snapped[moving] = frac[moving] == 1.0
    return pts + frac[:, None] * step, snapped, at_key & snapped


def slide_parameters(
    points: np.ndarray, curves: Sequence[Curve], chains: dict[str, np.ndarray], sliding: np.ndarray
) -> dict[str, np.ndarray]:
    """Arc-length coordinates that let snapped vertices slide along their curves (host).

    The curves' polylines are laid end to end on one arc-length axis (``knots``,
    ``knot_xy``); vertex ``index[k]`` sits at ``s[k]`` and may move within ``[lo[k],
    hi[k]]``, its own curve. A traced function maps s back to (x, z) by linear
    interpolation, so the vertex stays exactly on the polyline while the optimiser moves it.
    """
    knots, knot_xy, index, s, lo, hi = [], [], [], [], [], []
    offset = 0.0
    taken = np.zeros(len(points), bool)
    for k, curve in enumerate(curves):
        loop = _loop_points(curve)
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))]
        knots.append(offset + arc)
        knot_xy.append(loop)
        chain = chains.get(_curve_name(curve, k), np.zeros(0, np.int64))
        mine = np.unique(chain[sliding[chain] & ~taken[chain]])
        taken[mine] = True
        if len(mine):
            _, sv = _arc_position(points[mine], loop, arc)
            index.append(mine)
            s.append(offset + sv)
            lo.append(np.full(len(mine), offset))
            hi.append(np.full(len(mine), offset + arc[-1]))
        offset += arc[-1] * 1.01 + 1.0  # a gap, so curves never share a knot value
    cat = lambda parts, dt=float: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)
    return {
        "knots": cat(knots),
        "knot_xy": np.vstack(knot_xy),
        "index": cat(index, np.int64),
        "s": cat(s),
        "lo": cat(lo),
        "hi": cat(hi),
    }


def _arc_position(points: np.ndarray, loop: np.ndarray, arc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points on the polyline and their arc-length positions (host)."""
    best, _, seg, t = _project_on_polyline(points, loop)
    return best, arc[seg] + t * (arc[seg + 1] - arc[seg])


def layers(mesh: Mesh, chains: dict[str, np.ndarray]) -> np.ndarray:
    """Region label per triangle: connected components of the triangles with every chain
    edge cut, numbered by mean depth of their centroids (host)."""
    tri = mesh.triangles
    m = len(tri)
    e = np.sort(tri[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(m), 3)
    key = e[:, 0].astype(np.int64) * mesh.n_points + e[:, 1]
    cut = set()
    for name, chain in chains.items():
        for a, b in chain_edges(chain).tolist():
            cut.add(min(a, b) * mesh.n_points + max(a, b))
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = ks[1:] == ks[:-1]
    if cut:
        same &= ~np.isin(ks[1:], np.fromiter(cut, np.int64))
    a, b = owner[order][:-1][same], owner[order][1:][same]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    return _by_depth(labels, mesh)


def _by_depth(labels: np.ndarray, mesh: Mesh) -> np.ndarray:
    zc = mesh.points[mesh.triangles, 1].mean(axis=1)
    uniq, inv = np.unique(labels, return_inverse=True)
    depth = np.bincount(inv, zc) / np.bincount(inv)
    rank = np.empty(len(uniq), np.int32)
    rank[np.argsort(depth, kind="stable")] = np.arange(len(uniq))
    return rank[inv].astype(np.int32)


def renumber_layers(layer: np.ndarray, mesh: Mesh, min_triangles: int = 3) -> np.ndarray:
    """Consecutive layer numbers, top down, after triangles were removed (host).

    A region of fewer than ``min_triangles`` triangles (a corner cut off where two chains
    meet, below the mesh's resolution) joins the neighbouring layer it shares most edges with.
    """
    if not len(layer):
        return layer.astype(np.int32)
    layer = np.asarray(layer).copy()
    t1, k1, t2, k2 = interior_edges(mesh.triangles)
    for _ in range(4):
        counts = np.bincount(layer)
        small = np.flatnonzero((counts > 0) & (counts < min_triangles))
        if len(small) == 0 or len(small) == np.count_nonzero(counts):
            break
        for lab in small.tolist():
            mine = layer == lab
            a = np.r_[layer[t2][mine[t1]], layer[t1][mine[t2]]]
            a = a[a != lab]
            if len(a):
                layer[mine] = np.bincount(a).argmax()
    return _by_depth(layer, mesh)


def inside_domain(mesh: Mesh, domain: Curve) -> np.ndarray:
    """``(m,)`` bool: the triangles whose centroid lies inside the closed domain curve (host)."""
    return Path(_loop_points(domain)).contains_points(mesh.points[mesh.triangles].mean(axis=1))


def trim(mesh: Mesh, domain: Curve) -> tuple[Mesh, np.ndarray, np.ndarray]:
    """Remove the triangles whose centroid lies outside the closed domain curve (figure 5-9).

    Returns ``(mesh, kept_triangles, vertex_map)``; ``vertex_map[old]`` is the new index
    or -1 for a dropped vertex.
    """
    kept = np.flatnonzero(inside_domain(mesh, domain))
    if len(kept) == 0:
        raise ValueError(f"no triangle lies inside the domain curve {domain.name!r}")
    used = np.unique(mesh.triangles[kept])
    vmap = np.full(mesh.n_points, -1, np.int64)
    vmap[used] = np.arange(len(used))
    return Mesh(mesh.points[used], vmap[mesh.triangles[kept]]), kept, vmap


def edges_in(chains: dict[str, np.ndarray], vertex_map: np.ndarray) -> dict[str, np.ndarray]:
    """Chain edges renumbered by ``vertex_map``, dropping edges that lost a vertex."""
    out = {}
    for name, chain in chains.items():
        e = vertex_map[chain_edges(chain)]
        out[name] = e[(e >= 0).all(axis=1)].astype(np.int32)
    return out
