"""Edge flips (host, NumPy): restore the Delaunay property after the vertices moved.

The optimiser moves vertices but keeps the connectivity, so triangles that the curve
fitting stretched stay stretched. Flipping each interior edge whose two opposite angles
sum to more than pi (the Delaunay test) recovers their shape; edges that represent a
curve are never flipped. Flips are done in rounds of independent edges, vectorised.
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh, radius_ratios_host, signed_areas_host

__all__ = ["interior_edges", "flip_edges"]


def interior_edges(triangles: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each interior edge once: ``(t1, k1, t2, k2)``, triangle t1's edge k1 (from corner k1
    to k1 + 1) is triangle t2's edge k2 (host)."""
    a = triangles.reshape(-1)
    b = np.roll(triangles, -1, axis=1).reshape(-1)
    key = np.minimum(a, b).astype(np.int64) * (int(triangles.max()) + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pair = np.flatnonzero(ks[1:] == ks[:-1])
    h1, h2 = order[pair], order[pair + 1]
    return h1 // 3, h1 % 3, h2 // 3, h2 % 3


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
) -> tuple[Mesh, int]:
    """Flip interior edges until no flip helps; return ``(mesh, n_flips)``.

    ``criterion="delaunay"`` flips an edge whose opposite angles sum to more than pi;
    ``"quality"`` flips where the smaller radius ratio q of the two triangles grows.
    ``protected`` is a ``(k, 2)`` array of edges (vertex pairs) that must stay. The number
    of triangles does not change, so a jitted energy keyed on shapes is reused.
    """
    if criterion not in ("delaunay", "quality"):
        raise ValueError(f"criterion must be 'delaunay' or 'quality', got {criterion!r}")
    p = mesh.points
    tri = np.array(mesh.triangles, dtype=np.int64)
    n = len(p)
    keep = set()
    if protected is not None and len(protected):
        pe = np.sort(np.asarray(protected, dtype=np.int64), axis=1)
        keep = set((pe[:, 0] * n + pe[:, 1]).tolist())
    total = 0
    for _ in range(max_rounds):
        t1, k1, t2, k2 = interior_edges(tri)
        angle = _opposite_angle(p, tri, t1, k1) + _opposite_angle(p, tri, t2, k2)
        a, b = tri[t1, k1], tri[t1, (k1 + 1) % 3]
        c, d = tri[t1, (k1 + 2) % 3], tri[t2, (k2 + 2) % 3]
        new1 = np.stack([a, d, c], axis=1)
        new2 = np.stack([d, b, c], axis=1)
        if criterion == "delaunay":
            gain = angle - np.pi
        else:
            after = np.minimum(radius_ratios_host(p, new1), radius_ratios_host(p, new2))
            gain = after - np.minimum(radius_ratios_host(p, tri[t1]), radius_ratios_host(p, tri[t2]))
        cand = gain > tol
        if keep:
            key = np.minimum(a, b) * n + np.maximum(a, b)
            cand &= ~np.isin(key, np.fromiter(keep, np.int64))
        # The flipped pair (a, d, c), (d, b, c) must be counter-clockwise (convex quad).
        cand &= (signed_areas_host(p, new1) > 0) & (signed_areas_host(p, new2) > 0)
        idx = np.flatnonzero(cand)
        if len(idx) == 0:
            break
        # Independent set: worst violations first, each triangle used once per round.
        idx = idx[np.argsort(-gain[idx], kind="stable")]
        used = np.zeros(len(tri), bool)
        chosen = []
        for e in idx.tolist():
            if not used[t1[e]] and not used[t2[e]]:
                used[t1[e]] = used[t2[e]] = True
                chosen.append(e)
        chosen = np.asarray(chosen)
        tri[t1[chosen]] = new1[chosen]
        tri[t2[chosen]] = new2[chosen]
        total += len(chosen)
    return Mesh(p, tri, mesh.fixed), total
