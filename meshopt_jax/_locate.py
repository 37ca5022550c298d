"""Point location in a mesh (host, NumPy): the thesis's ``tsearchn`` without Delaunay.

Exact orientation tests (``_walker.orient_edge``, evaluated in a canonical vertex order)
on the triangles of the nearest centroids; the rare misses walk there from the nearest
centroid, and a boundary parity test and a full scan settle the rest.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from ._walker import LEFT, LOC_EDGE, LOC_IN, LOC_OUT, LOC_VERTEX, OUTSIDE, SearchMesh, Walker, orient_edge, search_mesh

__all__ = ["locate", "locate_points"]


def _classify(topo: SearchMesh, t, q):
    """Exact location of points q in triangles t: (ok, kind, k) with kind in/edge/vertex."""
    v = topo.tri[t]
    o = np.stack(
        [orient_edge(topo.points, v[..., (k + 1) % 3], v[..., (k + 2) % 3], q) for k in range(3)],
        axis=-1,
    )
    ok = (o >= 0).all(axis=-1)
    zeros = o == 0
    nz = zeros.sum(axis=-1)
    kind = np.where(nz == 0, LOC_IN, np.where(nz == 1, LOC_EDGE, LOC_VERTEX))
    # On an edge: k is the zero edge; on a vertex: the corner opposite the non-zero edge.
    k = np.where(nz == 1, np.argmax(zeros, axis=-1), np.argmin(zeros, axis=-1))
    return ok, kind, k


# from this many points the parity is the compiled banded test (the same answers): the
# domain curve's 40,787 samples off model2's final 1e6 mesh took 1.5 s here
_COMPILED_PARITY = 2_000


def _inside_boundary(topo: SearchMesh, q):
    """Parity of the boundary edges crossed by a ray in +x from each point (host)."""
    pu, pw = topo.points[topo.bu], topo.points[topo.bw]
    if len(q) >= _COMPILED_PARITY:
        from ._point_in_polygon import ray_parity

        return ray_parity(pu, pw, q)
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


def locate(topo: SearchMesh, q: Float[np.ndarray, "q 2"]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(triangle, kind, k)`` of each point (each ``(q,)``): kind ``LOC_IN``, ``LOC_EDGE``
    (on edge k), ``LOC_VERTEX`` (on corner k), or triangle -1 and ``LOC_OUT`` outside.

    Candidates first: the triangles of the 8, then 48 nearest centroids; then a walk from
    the nearest centroid for the misses; then the boundary parity and a full scan.
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    nq, m = len(q), len(topo.tri)
    tri_out = np.full(nq, -1, dtype=np.int64)
    kind_out = np.full(nq, LOC_OUT, dtype=np.int64)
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
        # hull): walk from the nearest centroid to the point. A walk that leaves the mesh
        # stops there (its point is strictly outside the boundary edge it crossed: one on
        # that edge ends in the triangle); only where the boundary's parity puts the point
        # back inside (a concave boundary) is it walked again, following its segment back
        # in, which tests every boundary edge a walker. On model2's 1e5 mesh the domain
        # curve's 12,621 samples off the mesh took 1.5 s of its fit's 1.6 s that way.
        _, t0 = topo.tree.query(q[todo], k=1)
        t0 = np.asarray(t0).reshape(-1)
        start = topo.points[topo.tri[t0]].mean(axis=1)
        walk = Walker(topo, start, q[todo], stop_outside=True)
        walk.run(t0, np.full(len(todo), LOC_IN), np.zeros(len(todo), dtype=np.int64))
        te = walk.t_end
        left = np.flatnonzero(te == LEFT)
        if len(left):
            back = left[_inside_boundary(topo, q[todo[left]])]
            te[left] = OUTSIDE
            if len(back):
                again = Walker(topo, start[back], q[todo[back]])
                again.run(t0[back], np.full(len(back), LOC_IN), np.zeros(len(back), dtype=np.int64))
                te[back] = again.t_end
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
    topo = search_mesh(mesh_or_points_triangles)
    t, kind, k = locate(topo, query)
    return t, np.where(t < 0, -1, kind), k

