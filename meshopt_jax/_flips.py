"""Edge flips (host, NumPy): repair the connectivity after the vertices moved.

The optimiser moves vertices but keeps the connectivity, so triangles that the curve
fitting stretched stay stretched, and vertices with too many or too few triangles keep
their badly shaped fans. Flipping interior edges (by the Delaunay test, by shape, or by
valence) repairs both; edges that represent a curve are never flipped. Flips are done in
rounds of independent edges, vectorised.
"""

from __future__ import annotations

import numpy as np

from ._errors import MeshoptError
from ._options import Stage2Options
from ._mesh import Mesh, angle_deficits, interior_edges, radius_ratios_host, signed_areas_host

__all__ = ["flip_edges", "VALENCE_TRADE"]

# The "valence" criterion's default trade (q floor, kept fraction of q, q weight), the one
# documented and measured at ``Stage2Options.flip_trade``.
VALENCE_TRADE = Stage2Options.flip_trade


def _opposite_angle(p: np.ndarray, tri: np.ndarray, t: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Angle at the corner opposite edge k of triangle t (radians)."""
    o = tri[t, (k + 2) % 3]
    u = p[tri[t, k]] - p[o]
    v = p[tri[t, (k + 1) % 3]] - p[o]
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return np.arctan2(np.abs(cross), np.sum(u * v, axis=1))


def flip_edges(
    mesh: Mesh,
    protected: np.ndarray | None = None,
    max_rounds: int = 50,
    tol: float = 1e-9,
    criterion: str = "delaunay",
    trade: tuple[float, float, float] = VALENCE_TRADE,
) -> tuple[Mesh, int]:
    """Flip interior edges until no flip helps; return ``(mesh, n_flips)``.

    ``criterion="delaunay"`` flips an edge whose opposite angles sum to more than pi;
    ``"quality"`` flips where the smaller radius ratio q (eq. 5-8) of the two triangles
    grows; ``"valence"`` flips where the triangle counts at the four vertices come closer
    to those of an equilateral mesh (6 around an inner vertex, 3 on each side of a straight
    curve), with the change of q as a secondary term and a floor on q: ``trade = (floor,
    keep, weight)``, a flip may leave the pair's worse q no lower than ``max(floor, keep *
    q)`` and a gain of ``1 / weight`` in q counts as one unit of valence (see
    ``_valence_gain``). ``protected`` is a ``(k, 2)`` array of edges (vertex pairs) that
    must stay. The number of triangles does not change, so a jitted energy keyed on shapes
    is reused.
    """
    if criterion not in ("delaunay", "quality", "valence"):
        raise MeshoptError(f"criterion must be 'delaunay', 'quality' or 'valence', got {criterion!r}")
    p = mesh.points
    tri = np.array(mesh.triangles, dtype=np.int64)
    n = len(p)
    keep = _protected_keys(protected, n)
    total = 0
    region = dev = None
    # An edge's gain depends only on its two triangles and (valence) on the triangles at
    # its four quad vertices; a flip changes these only around its own four vertices, so
    # after the first round only edges with a vertex of the last round's flips are tested.
    dirty = np.ones(n, bool)
    edges = mesh.interior_edges()  # the mesh's cached table serves the first round
    # Each triangle's q, kept up to date through the flips (the points do not move): the
    # edges' q before a flip is read, not computed twice an edge. On the 1e6 start
    # (1.4e6 triangles, vertices jiggled by 0.08 h) "valence" 4.8 -> 3.7 s, "quality"
    # 2.4 -> 1.6 s, the same triangles.
    q_tri = radius_ratios_host(p, tri) if criterion != "delaunay" else None
    for _ in range(max_rounds):
        if criterion == "valence" and region is None:
            region = _regions(tri, edges, keep, n)
            # count - target per vertex and region; a flip changes only the counts (its
            # quad's angle sums stay), so it is updated below, not recomputed.
            dev = -angle_deficits(p, tri, n, region, int(region.max()) + 1)
        t1, k1, t2, k2 = edges
        a, b = tri[t1, k1], tri[t1, (k1 + 1) % 3]
        c, d = tri[t1, (k1 + 2) % 3], tri[t2, (k2 + 2) % 3]
        near = dirty[a] | dirty[b] | dirty[c] | dirty[d]
        pair = tuple(v[near] for v in (t1, k1, t2, k2))
        quad = tuple(v[near] for v in (a, b, c, d))
        gain, cand, new1, new2, q_new = _gains(p, tri, pair, quad, criterion, region, dev, trade, tol, keep, n, q_tri)
        idx = np.flatnonzero(cand)
        if len(idx) == 0:
            break
        chosen = _independent(idx, gain, pair, quad, len(tri), n, criterion == "valence")
        t1, _, t2, _ = pair
        a, b, c, d = quad
        tri[t1[chosen]] = new1[chosen]
        tri[t2[chosen]] = new2[chosen]
        if q_tri is not None:
            q_tri[t1[chosen]] = q_new[0][chosen]
            q_tri[t2[chosen]] = q_new[1][chosen]
        if criterion == "valence":
            r = region[t1[chosen]]
            for v, step in ((a, -1.0), (b, -1.0), (c, 1.0), (d, 1.0)):
                np.add.at(dev, (v[chosen], r), step)
        total += len(chosen)
        dirty[:] = False
        dirty[np.concatenate([a[chosen], b[chosen], c[chosen], d[chosen]])] = True
        edges = interior_edges(tri)
    return Mesh(p, tri, mesh.fixed), total


def _protected_keys(protected: np.ndarray | None, n: int) -> set:
    """The protected edges as keys ``min * n + max``."""
    if protected is None or not len(protected):
        return set()
    pe = np.sort(np.asarray(protected, dtype=np.int64), axis=1)
    return set((pe[:, 0] * n + pe[:, 1]).tolist())


def _gains(p, tri, pair, quad, criterion, region, dev, trade, tol, keep, n, q_tri):
    """``(gain, cand, new1, new2, q_new)`` of each tested edge: its gain, whether it may
    flip (a gain over ``tol``, not protected, a convex quad), the flipped pair ``(a, d, c),
    (d, b, c)`` of the edge (a, b) with opposite corners c, d, and the pair's q
    ``(q1, q2)`` (None for "delaunay"); ``q_tri`` is each triangle's q now (host)."""
    t1, k1, t2, k2 = pair
    a, b, c, d = quad
    new1 = np.stack([a, d, c], axis=1)
    new2 = np.stack([d, b, c], axis=1)
    q_new = None
    if criterion == "delaunay":
        gain = _opposite_angle(p, tri, t1, k1) + _opposite_angle(p, tri, t2, k2) - np.pi
        # The flipped pair must be counter-clockwise (a convex quad).
        convex = (signed_areas_host(p, new1) > 0) & (signed_areas_host(p, new2) > 0)
    else:
        # the worse q of each pair, flipped and as it is
        q_new = (radius_ratios_host(p, new1), radius_ratios_host(p, new2))
        after = np.minimum(*q_new)
        before = np.minimum(q_tri[t1], q_tri[t2])
        gain = after - before
        convex = after > 0  # q has the sign of the area
    if criterion == "valence":
        gain = _valence_gain(dev, region[t1], quad, after, before, trade)
    cand = (gain > tol) & convex
    if keep:
        key = np.minimum(a, b) * n + np.maximum(a, b)
        cand &= ~np.isin(key, np.fromiter(keep, np.int64))
    return gain, cand, new1, new2, q_new


def _independent(idx, gain, pair, quad, m: int, n: int, apart: bool) -> np.ndarray:
    """The edges of ``idx`` to flip this round: worst violations first, each triangle used
    once; with ``apart`` (valence: the gain counts each vertex's triangles) no two share a
    quad vertex either."""
    t1, _, t2, _ = pair
    a, b, c, d = quad
    idx = idx[np.argsort(-gain[idx], kind="stable")]
    used = np.zeros(m, bool)
    vused = np.zeros(n, bool)
    chosen = []
    for e in idx.tolist():
        if not used[t1[e]] and not used[t2[e]]:
            if apart:
                corners = [a[e], b[e], c[e], d[e]]
                if vused[corners].any():
                    continue
                vused[corners] = True
            used[t1[e]] = used[t2[e]] = True
            chosen.append(e)
    return np.asarray(chosen, dtype=np.int64)


def _regions(tri: np.ndarray, edges: tuple[np.ndarray, ...], keep: set, n: int) -> np.ndarray:
    """Region per triangle: connected components across the interior ``edges`` that are
    not protected (host). A flip never crosses a protected edge, so the labels stay valid."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    t1, k1, t2, _ = edges
    a, b = tri[t1, k1], tri[t1, (k1 + 1) % 3]
    open_ = np.ones(len(t1), bool)
    if keep:
        open_ = ~np.isin(np.minimum(a, b) * n + np.maximum(a, b), np.fromiter(keep, np.int64))
    m = len(tri)
    graph = coo_matrix((np.ones(int(open_.sum())), (t1[open_], t2[open_])), shape=(m, m))
    return connected_components(graph, directed=False)[1]


def _valence_gain(dev, r, quad, q_after, q_before, trade) -> np.ndarray:
    """Decrease of sum (count - target)^2 over the quad's four vertices if the edge is
    flipped, plus the weighted change of the pair's worse q; -inf where the flip would
    cost too much shape (host).

    count: triangles at a vertex on the flipped edge's side of the protected (curve) edges;
    target: their angle sum over 60 degrees (6 inside, 3 on each side of a straight curve
    or on a straight boundary), the count of an equilateral mesh; ``dev`` (n, regions)
    holds count - target, ``r`` is each edge's region. Flipping (a, b) to (c, d) takes one
    triangle from a and b and gives one to c and d.
    """
    da, db, dc, dd = (dev[v, r] for v in quad)
    before = da**2 + db**2 + dc**2 + dd**2
    after = (da - 1) ** 2 + (db - 1) ** 2 + (dc + 1) ** 2 + (dd + 1) ** 2
    floor, keep, weight = trade
    ok = q_after >= np.maximum(floor, keep * q_before)
    return np.where(ok, before - after + weight * (q_after - q_before), -np.inf)
