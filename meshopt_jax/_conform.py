"""Conforming output (host, NumPy): curve chains, snapping and sliding along the curves.

A curve's *chain* is the path of mesh vertices nearest to its successive edge crossings
(the vertices that close the thesis's polygons, figure 5-5). Consecutive chain vertices
belong to one crossed triangle, so the chain is a path of mesh edges: the edges that
represent the curve. Snapping moves the chain vertices onto the curve (not in the thesis:
its result only approaches the curves through f3, eq. 5-15); the chain edges then cut the
mesh into layers (`_regions`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._curves import Curve, key_points
from ._mesh import Mesh, radius_ratios_host

__all__ = ["curve_chains", "chain_edges", "snap_to_curves", "slide_parameters"]


def curve_chains(mesh: Mesh, curves: Sequence[Curve]) -> dict[str, np.ndarray]:
    """Per curve name, the ordered mesh vertices that represent it (host).

    From the crossing walk: for every event along the curve, in curve order, the mesh
    vertex it passes through, or for an edge crossing the nearer end of that edge;
    repeats and immediate back-steps removed. Curve points inside triangles add nothing.
    """
    from ._walk import find_crossings
    from ._walker import NODE_CROSSING, NODE_POINT, NODE_VERTEX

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
        # An open curve's end (a free end, a fault tip) inside a triangle stands for that
        # triangle's nearest corner: the chain reaches its key point instead of stopping at
        # the last edge crossing, up to an element short (issue 20), and that corner shares
        # an edge of the triangle with the crossing's vertex before it.
        first, last = cr.point_offset[:-1], cr.point_offset[1:] - 1
        ends = np.concatenate([first[~cr.closed], last[~cr.closed]])
        hit |= np.isin(cr.i[is_point], ends) & np.isfinite(d[np.arange(len(best)), best])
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
        chains[curve.label(k)] = _shortcut(_clean_path(verts, curve.closed), mesh, curve)
    return chains


def _shortcut(chain: np.ndarray, mesh: Mesh, curve: Curve) -> np.ndarray:
    """Drop b from a-b-c where (a, b, c) is a mesh triangle and the curve passes closer to
    the midpoint of edge a-c than to b: the chain then takes edge a-c.

    Otherwise snapping would put all three corners of that triangle on the curve and
    flatten it. A b on the curve (a corner of it, say) is kept.
    """
    if len(chain) < 3:
        return chain
    tri = mesh.triangles
    start, ids = mesh.vertex_triangles()  # the mesh's cached CSR, not rebuilt per chain

    def is_triangle(a, b, c) -> np.ndarray:
        """Whether a[i], b[i], c[i] (three distinct vertices) are the corners of a mesh
        triangle: one of b's triangles holds a and c too."""
        a, b, c = (np.atleast_1d(np.asarray(v, dtype=np.int64)) for v in (a, b, c))
        deg = start[b + 1] - start[b]
        slot = np.arange(max(int(deg.max(initial=0)), 1))
        corners = tri[ids[np.minimum(start[b][:, None] + slot, len(ids) - 1)]]  # (k, d, 3)
        holds = (corners == a[:, None, None]).any(-1) & (corners == c[:, None, None]).any(-1)
        return (holds & (slot < deg[:, None])).any(axis=1) & (a != b) & (b != c) & (a != c)

    # Which consecutive triples are mesh triangles (vectorised; the loop below only reads).
    is_tri = is_triangle(chain[:-2], chain[1:-1], chain[2:])
    d_vertex = curve.project(mesh.points[chain]).distance
    mids = 0.5 * (mesh.points[chain[:-2]] + mesh.points[chain[2:]])
    d_mid = curve.project(mids).distance
    out = [int(chain[0])]
    for k in range(1, len(chain) - 1):
        a, b, c = out[-1], int(chain[k]), int(chain[k + 1])
        # A dropped predecessor changes the triple; test that rare case directly.
        in_tri = is_tri[k - 1] if a == chain[k - 1] else bool(is_triangle(a, b, c)[0])
        if a != c and in_tri and d_vertex[k] > d_mid[k - 1]:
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
    halved until none does, then each vertex left short tries its whole move alone
    (`_finish_alone`); a vertex left off the curve stays unfixed.
    """
    pts = mesh.points.copy()
    target = np.full_like(pts, np.nan)
    for k, curve in enumerate(curves):
        chain = chains[curve.label(k)]
        if len(chain) == 0:
            continue
        proj = curve.project(pts[chain]).points
        fresh = np.isnan(target[chain, 0])
        target[chain[fresh]] = proj[fresh]
    keys = np.unique(key_points(curves), axis=0)  # a corner that is also a junction: once
    moving = np.flatnonzero(~np.isnan(target[:, 0]))
    at_key = np.zeros(len(pts), bool)
    if len(keys) and len(moving):
        # Each key point takes the nearest vertex of the chains of the curves it lies on:
        # a free curve end near the domain side must not pull the domain's vertex onto it
        # (that left the domain boundary 0.24 scl off its curve and a padding vertex
        # outside the domain with one triangle, issue 20).
        d = np.linalg.norm(pts[moving][None, :, :] - keys[:, None, :], axis=2)
        d = np.where(_on_same_curve(keys, moving, curves, chains, len(pts), pts), d, np.inf)
        key, vertex = _assign(d)
        target[moving[vertex]] = keys[key]
        at_key[moving[vertex]] = True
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
    frac = _finish_alone(pts, step, frac, moving, tri, mesh.vertex_triangles(), floor)
    snapped = np.zeros(len(pts), bool)
    snapped[moving] = frac[moving] == 1.0
    return pts + frac[:, None] * step, snapped, at_key & snapped


def _finish_alone(pts, step, frac, moving, tri, fans, floor, rounds: int = 4) -> np.ndarray:
    """The halving above shrinks the move of every corner of a bad triangle, also of a
    vertex whose own move is harmless (faulted: one 0.006 scl from its curve was left
    free, and the polish solve took it 0.1 scl off). Each vertex left short now makes its
    whole move alone, one at a time with the others where they are, if its triangles keep
    the floor. ``fans``: the CSR vertex -> triangles map (`Mesh.vertex_triangles`).
    Returns the new ``frac (n,)``."""
    start, ids = fans
    frac = frac.copy()
    now = pts + frac[:, None] * step
    for _ in range(rounds):  # a move taken can make room for a neighbour's (a few rounds, not tuned)
        moved = 0
        for v in moving[frac[moving] < 1.0]:  # the short ones are few
            fan = ids[start[v] : start[v + 1]]
            trial = now[tri[fan]]  # (f, 3, 2), a copy
            trial[tri[fan] == v] = pts[v] + step[v]
            if np.all(_ratios(trial) >= floor[fan]):
                frac[v], now[v] = 1.0, pts[v] + step[v]
                moved += 1
        if not moved:
            break
    return frac


def _ratios(corners: np.ndarray) -> np.ndarray:
    """Radius ratios of triangles given by their corners ``(m, 3, 2)``."""
    p = corners.reshape(-1, 2)
    return radius_ratios_host(p, np.arange(len(p)).reshape(-1, 3))


def _assign(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key points to vertices, one each, nearest pairs first (greedy on the ``(h, m)``
    distances; inf: not allowed). Two key points nearer each other than the chain's spacing
    (the teeth of a sharp zigzag) took the same vertex, and one tooth was cut: 32 of 204
    on the zigzag model. Each key point tries its 8 nearest allowed vertices."""
    near = np.argsort(d, axis=1, kind="stable")[:, :8]  # (h, 8): a key's candidates
    h = np.repeat(np.arange(d.shape[0]), near.shape[1])
    m = near.ravel()
    ok = np.isfinite(d[h, m])
    h, m = h[ok], m[ok]
    order = np.argsort(d[h, m], kind="stable")
    key_used, vertex_used = np.zeros(d.shape[0], bool), np.zeros(d.shape[1], bool)
    keys, verts = [], []
    for k, v in zip(h[order].tolist(), m[order].tolist()):
        if key_used[k] or vertex_used[v]:
            continue
        key_used[k] = vertex_used[v] = True
        keys.append(k)
        verts.append(v)
    return np.asarray(keys, np.int64), np.asarray(verts, np.int64)


def _on_same_curve(keys, moving, curves, chains, n: int, pts) -> np.ndarray:
    """``(h, m)`` bool: whether key point h lies on a curve whose chain holds vertex moving[m]."""
    tol = 1e-9 * float(np.ptp(pts, axis=0).max())
    on = np.zeros((len(keys), len(curves)), bool)
    member = np.zeros((n, len(curves)), bool)
    for k, curve in enumerate(curves):
        on[:, k] = curve.project(keys).distance <= tol
        member[chains[curve.label(k)], k] = True
    return (on.astype(np.int64) @ member[moving].T.astype(np.int64)) > 0


def slide_parameters(
    points: np.ndarray, curves: Sequence[Curve], chains: dict[str, np.ndarray], sliding: np.ndarray
) -> dict[str, np.ndarray]:
    """Arc-length coordinates that let snapped vertices slide along their curves (host).

    The curves' polylines are laid end to end on one arc-length axis (``knots``,
    ``knot_xy``); vertex ``index[k]`` sits at ``s[k]`` and may move within ``[lo[k],
    hi[k]]``, its own curve ``curve[k]``. A traced function maps s back to (x, z) by linear
    interpolation, so the vertex stays exactly on the polyline while the optimiser moves it.
    """
    knots, knot_xy, index, s, lo, hi, which = [], [], [], [], [], [], []
    offset = 0.0
    taken = np.zeros(len(points), bool)
    for k, curve in enumerate(curves):
        arc = curve.arc_lengths()
        knots.append(offset + arc)
        knot_xy.append(curve.loop_points())
        chain = chains.get(curve.label(k), np.zeros(0, np.int64))
        mine = np.unique(chain[sliding[chain] & ~taken[chain]])
        taken[mine] = True
        if len(mine):
            sv = curve.project(points[mine]).arc
            index.append(mine)
            s.append(offset + sv)
            lo.append(np.full(len(mine), offset))
            hi.append(np.full(len(mine), offset + arc[-1]))
            which.append(np.full(len(mine), k))
        offset += arc[-1] * 1.01 + 1.0  # a gap, so curves never share a knot value
    cat = lambda parts, dt=float: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)
    return {
        "knots": cat(knots),
        "knot_xy": np.vstack(knot_xy),
        "index": cat(index, np.int64),
        "s": cat(s),
        "lo": cat(lo),
        "hi": cat(hi),
        "curve": cat(which, np.int64),
    }
