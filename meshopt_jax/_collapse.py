"""Edge collapses along the domain curve (host, NumPy): remove boundary vertices with too few triangles.

On a straight stretch of the domain curve an equilateral mesh puts three triangles at
each boundary vertex (180 degrees / 60). A snapped vertex with only two (two near-right
angles, q about 0.83) cannot be mended by flips, which only move such a defect along:
the mesh has one boundary vertex too many there. Collapsing the vertex into a chain
neighbour removes it and one triangle on each side of the curve; the next polish solve
spreads the boundary vertices out again. The triangles outside the domain are trimmed
off at the end, so a defect pushed out there costs nothing.
"""

from __future__ import annotations

import numpy as np

from ._mesh import angle_deficits, radius_ratios_host, signed_areas_host, vertex_triangles

__all__ = ["collapse_sparse_vertices"]

# A chain vertex is collapsed when it has at least this many triangles too few for its
# angle (2 triangles on a straight boundary: 1.0; 1 at a right-angled corner: 0.5); a
# neighbour with this many too many is left to the flips.
_DEFICIT = 0.75


def _deficit_at(points: np.ndarray, tris: np.ndarray, u: int) -> float:
    """Angle sum at vertex u over ``tris`` (all containing u) / 60 degrees minus their count."""
    k = np.argmax(tris == u, axis=1)
    r = np.arange(len(tris))
    e1 = points[tris[r, (k + 1) % 3]] - points[u]
    e2 = points[tris[r, (k + 2) % 3]] - points[u]
    cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return float(np.arctan2(np.abs(cross), np.sum(e1 * e2, axis=1)).sum() / (np.pi / 3.0) - len(tris))


def _sag(a: np.ndarray, v: np.ndarray, b: np.ndarray) -> float:
    """Distance of v from the chord a-b over the chord's length."""
    d = b - a
    return float(abs(d[0] * (v[1] - a[1]) - d[1] * (v[0] - a[0])) / (d @ d))


def collapse_sparse_vertices(
    points: np.ndarray,
    triangles: np.ndarray,
    chain: np.ndarray,
    inside: np.ndarray,
    removable: np.ndarray,
    min_quality: float = 0.7,
    outside_quality: float = 0.2,
    max_sag: float = 0.02,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collapse the chain vertices that have too few triangles inside the domain (host).

    Args:
        points: ``(n, 2)``; triangles: ``(m, 3)`` counter-clockwise.
        chain: the domain curve's vertices in order (a closed chain repeats its start).
        inside: ``(m,)`` bool, the triangles inside the domain.
        removable: ``(n,)`` bool, the vertices that may go (not corners or junctions).
        min_quality / outside_quality: the radius ratio every changed triangle inside /
            outside the domain must keep; a collapse that would break it is not done.
        max_sag: the largest distance of v from the chord between its chain neighbours,
            over that chord's length: where the curve bends more, the longer chord would
            leave it (0.02 of a chord of two edges is about 0.07 scl, which the polish
            solve then shortens; 0.03 took the built-in models' fit to 0.054 scl).

    Returns ``(triangles, chain, removed (k,))``: vertex v of ``removed`` merges into a
    chain neighbour u (the one whose own triangle count then comes nearer its angle's, then
    the better worst q; none if u would get too many), the triangles on the edge between
    them go (two, or one on the mesh boundary), and v is left unused (``points``
    unchanged, so vertex indices stay valid). Collapses are independent: no two share a
    triangle.
    """
    dtype = np.asarray(triangles).dtype  # kept: a jitted energy keys on it
    tri = np.asarray(triangles, dtype=np.int64).copy()
    n = len(points)
    closed = len(chain) > 2 and chain[0] == chain[-1]
    loop = np.asarray(chain[:-1] if closed else chain, dtype=np.int64)
    if len(loop) < 4:
        return tri.astype(dtype), np.asarray(chain), np.zeros(0, np.int64)
    deficit = angle_deficits(points, tri[inside], n)
    ks = np.arange(len(loop)) if closed else np.arange(1, len(loop) - 1)
    ks = ks[removable[loop[ks]] & (deficit[loop[ks]] >= _DEFICIT)]
    ks = ks[np.argsort(-deficit[loop[ks]], kind="stable")]  # the sparsest first
    incidence = vertex_triangles(tri, n)
    start, ids = incidence
    alive = np.ones(len(tri), bool)
    locked = np.zeros(n, bool)
    removed = []
    for k in ks.tolist():
        v = loop[k]
        ts = ids[start[v] : start[v + 1]]
        if locked[tri[ts]].any():
            continue
        a, b = loop[k - 1], loop[(k + 1) % len(loop)]
        # A neighbour with too many triangles (a 2-4-2 run) is the flips' to mend: a
        # collapse would leave it crowded beside a long chord.
        if _sag(points[a], points[v], points[b]) > max_sag or min(deficit[a], deficit[b]) < -_DEFICIT:
            continue
        best = _best_merge(points, tri, incidence, inside, v, ts, (a, b), (min_quality, outside_quality))
        if best is None:
            continue
        gone, keep, new = best
        locked[tri[ts]] = True
        tri[keep] = new
        alive[gone] = False
        removed.append(v)
    removed = np.asarray(removed, np.int64)
    rest = loop[~np.isin(loop, removed)]
    return tri[alive].astype(dtype), np.r_[rest, rest[:1]] if closed else rest, removed


def _best_merge(points, tri, incidence, inside, v, ts, neighbours, floors):
    """``(gone, keep, new)`` for merging chain vertex v into the better of its two chain
    ``neighbours``, or None if neither may take it (host).

    ``ts`` are v's triangles; ``gone`` those on the edge v-u (removed), ``keep`` the others
    and ``new`` their corners with v replaced by u. Each changed triangle must stay
    counter-clockwise with q (eq. 5-8) at least ``floors = (inside, outside)`` the domain,
    and u must not end up with too many triangles for its angle. Of the two, the one whose
    count comes nearer its angle's wins, then the better worst q inside.
    """
    start, ids = incidence
    min_quality, outside_quality = floors
    best = None
    for u in neighbours:
        gone = (tri[ts] == u).any(axis=1)
        keep = ts[~gone]
        new = tri[keep].copy()
        new[new == v] = u
        q = radius_ratios_host(points, new)
        floor = np.where(inside[keep], min_quality, outside_quality)
        if not (np.all(signed_areas_host(points, new) > 0) and np.all(q >= floor)):
            continue
        # u takes v's triangles: it must not end up with too many in turn
        tu = ids[start[u] : start[u + 1]]
        tu = tu[inside[tu] & ~np.isin(tu, ts[gone])]
        after = _deficit_at(points, np.vstack([tri[tu], new[inside[keep]]]), u)
        if after < -_DEFICIT:
            continue
        worst = float(q[inside[keep]].min()) if inside[keep].any() else 1.0
        score = (-abs(after), worst)
        if best is None or score > best[0]:
            best = (score, ts[gone], keep, new)
    return None if best is None else best[1:]
