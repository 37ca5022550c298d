"""Interior topology changes that remove valence defects (host, NumPy; issue 21).

Flips keep the vertex count, so a 5-7 pair (a dislocation) can only glide along the mesh;
removing or adding a vertex next to it lets it climb and meet another one. Two moves:

* `collapse_defects`: an interior edge (a, b) with opposite corners c, d merges into one
  vertex at its midpoint. The merged vertex has val(a) + val(b) - 4 triangles and c, d one
  fewer each, so an edge between two "5"s with "7"s opposite becomes all "6"s. An edge is
  taken where sum (count - target)^2 over a, b, c, d falls by ``min_gain`` or more.
* `split_edges`: a new vertex at an edge's midpoint (4 triangles, one more at c and d),
  taken on the longest edges (over the size field's edge length) whose c and d have
  valence excesses summing to at most ``max_excess`` (the pipeline's ``SPLIT_EXCESS`` = 0:
  two "5"s, a "5" beside a "7", or two "6"s, which the split turns into "7"s: a -2 bound
  left too few splits to keep the vertex count); the valence flips after it pull the new
  "4" to 6. A split reuses a vertex slot that a
  collapse left unused, and adds the two triangles the collapse took, so collapses and
  splits in pairs keep the vertex and triangle counts, and the size field's density.

Neither move touches a chain edge, a fixed vertex or the mesh boundary, and every changed
triangle stays counter-clockwise with q (eq. 5-8) at least ``min_quality``. `remove_defects`
drives both on a pipeline state (between the polish solves, ``PolishOptions.defect_rounds``).

Measured on model2 (``defect_rounds=2``, 1e4 / 1e5 triangles): q mean 0.9835 -> 0.9851 /
0.9847 -> 0.9865, defects 17 -> 14 % of the vertices, but f1 0.061 -> 0.065 / 0.059 -> 0.061
and q min at 1e5 0.742 -> 0.711: off by default. The moves shift the f1 / q mean trade of
the weights: with ``weights=(1.5, 15, 1)`` as well, q mean 0.9846 / 0.9860 and f1 0.060 /
0.056, both better than the defaults' (q min 0.76 / 0.71 against 0.80 / 0.74).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Float, Int

from . import _regions as regions
from ._mesh import Mesh, interior_edges, radius_ratios_host, signed_areas_host, vertex_triangles
from ._transitions import chain_edges, flip
from ._valence import valence_excess

__all__ = ["collapse_defects", "split_edges", "smooth", "remove_defects"]

# The moves' settings, measured on model2 at 1e4 / 1e5 triangles (PolishOptions.defect_rounds
# 2; q mean, f1 against 0.9835 / 0.9847, 0.061 / 0.059 without the moves):
# - a collapse must lower sum (count - target)^2 at its quad by MIN_GAIN (4 alone: 0.9841);
# - every triangle a collapse changes keeps q >= MIN_QUALITY, a split's >= SPLIT_QUALITY
#   (0.6 for splits too: 0.9844 at 1e4);
# - splits on edges at least SPLIT_RATIO long over sqrt(3) scl, with their opposite corners'
#   excesses summing to <= SPLIT_EXCESS (-2, both "5"s, left too few splits to keep the
#   vertex count: 1e4 f1 0.0707, 0.9851);
# - PASSES passes, smoothed between (1 pass: 0.9852 / 0.9862, f1 0.065 / 0.061; 3: 0.9851 /
#   0.9865, f1 0.065 / 0.061, 2x more moves).
MIN_GAIN, MIN_QUALITY, SPLIT_QUALITY, SPLIT_RATIO, SPLIT_EXCESS, PASSES = 2.0, 0.6, 0.3, 1.0, 0.0, 3



def _quads(tri: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each interior edge once: ``(t1, t2, a, b, c, d)``, t1 = (a, b, c), t2 = (b, a, d)."""
    t1, k1, t2, k2 = interior_edges(tri)
    return t1, t2, tri[t1, k1], tri[t1, (k1 + 1) % 3], tri[t1, (k1 + 2) % 3], tri[t2, (k2 + 2) % 3]


def collapse_defects(
    points: Float[np.ndarray, "n 2"],
    triangles: Int[np.ndarray, "m 3"],
    frozen: Bool[np.ndarray, " n"],
    *,
    min_gain: float = MIN_GAIN,
    min_quality: float = MIN_QUALITY,
    length_ratio: Float[np.ndarray, " e"] | None = None,
    max_ratio: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collapse interior edges whose collapse brings the triangle counts of their four
    quad vertices nearer an equilateral mesh's (host).

    Args:
        points: ``(n, 2)``; triangles: ``(m, 3)`` counter-clockwise.
        frozen: ``(n,)`` vertices that must stay where they are (chain and fixed ones);
            vertices on the mesh boundary are frozen too.
        min_gain: the least fall of sum (count - target)^2 over a, b, c, d (``valence_excess``:
            target = angle sum / 60 degrees); 4 for a 5-5 edge with 7-7 opposite, 2 for
            5-5 / 6-7 or 5-6 / 7-7.
        min_quality: q every changed triangle must keep.
        length_ratio, max_ratio: ``(e,)`` per interior edge (in `interior_edges` order)
            its length over the size field's; only edges at most ``max_ratio`` go (where
            the mesh has a vertex to spare).

    Returns ``(points, triangles, removed (k,))``: b of each collapsed edge is left unused
    (its point unchanged), a moves to the edge's midpoint and takes b's triangles, the two
    triangles on the edge go. Collapses are independent: none shares a vertex of another's
    triangles, so the counts read at the start stay exact for each.
    """
    dtype = np.asarray(triangles).dtype
    p = np.array(points, dtype=np.float64)
    tri = np.array(triangles, dtype=np.int64)
    n = len(p)
    ex = valence_excess(p, tri).astype(np.float64)  # (n,)
    t1, t2, a, b, c, d = _quads(tri)
    ea, eb, ec, ed = ex[a], ex[b], ex[c], ex[d]
    gain = ea**2 + eb**2 + ec**2 + ed**2 - ((ea + eb + 2) ** 2 + (ec - 1) ** 2 + (ed - 1) ** 2)
    still = np.asarray(frozen, bool) | Mesh(p, tri).boundary_vertices()
    # c and d frozen too: a collapse beside a chain moved its fit (faulted: 0.094 -> 0.102 scl,
    # over the tolerance) and its count there is per side of the curve, not this total
    ok = (gain >= min_gain) & ~still[a] & ~still[b] & ~still[c] & ~still[d]
    if length_ratio is not None:
        ok &= np.asarray(length_ratio) <= max_ratio
    idx = np.flatnonzero(ok)
    length = np.linalg.norm(p[a[idx]] - p[b[idx]], axis=1)
    idx = idx[np.lexsort((length, -gain[idx]))]  # largest gain, then shortest edge first
    start, ids = vertex_triangles(tri, n)
    alive = np.ones(len(tri), bool)
    locked = np.zeros(n, bool)
    removed = []
    for e in idx.tolist():
        u, v = int(a[e]), int(b[e])
        ts = np.union1d(ids[start[u] : start[u + 1]], ids[start[v] : start[v + 1]])
        ring = np.unique(tri[ts])
        if locked[ring].any():
            continue
        # No link test: where u and v share a neighbour beside c and d, the triangles
        # inside that cycle would flatten with it, so one fails the area test below.
        keep = ts[(ts != t1[e]) & (ts != t2[e])]
        new = tri[keep].copy()
        new[new == v] = u
        trial = p.copy()
        trial[u] = 0.5 * (p[u] + p[v])
        if not (np.all(signed_areas_host(trial, new) > 0) and np.all(radius_ratios_host(trial, new) >= min_quality)):
            continue
        p[u] = trial[u]
        tri[keep] = new
        alive[[t1[e], t2[e]]] = False
        locked[ring] = True
        removed.append(v)
    return p, tri[alive].astype(dtype), np.asarray(removed, np.int64)


def split_edges(
    points: Float[np.ndarray, "n 2"],
    triangles: Int[np.ndarray, "m 3"],
    slots: Int[np.ndarray, " s"],
    protected: Int[np.ndarray, "k 2"] | None,
    length_ratio: Float[np.ndarray, " e"],
    *,
    allowed: Bool[np.ndarray, " m"] | None = None,
    frozen: Bool[np.ndarray, " n"] | None = None,
    min_ratio: float = 1.0,
    max_excess: float = -2.0,
    min_quality: float = 0.3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split up to ``len(slots)`` interior edges at their midpoints (host).

    Args:
        slots: unused vertex indices the new vertices take, in order.
        protected: ``(k, 2)`` edges never split (the chains).
        length_ratio: ``(e,)`` per interior edge (`interior_edges` order) its length over
            the size field's; only edges of at least ``min_ratio`` are split, longest first.
        allowed: ``(m,)`` triangles whose edges may be split (both of the edge's); None: all.
        max_excess: the split adds a triangle at each opposite corner c, d: taken only where
            their excesses sum to at most this (-2: both "5"s, which it makes regular; the
            pipeline passes ``SPLIT_EXCESS`` = 0, which also takes a "5" with a "7" and two
            "6"s, see the module's notes).
        min_quality: q each of the four new triangles must keep (a midpoint split of q
            halves it at worst; the flips and the next solve mend them).

    Returns ``(points, triangles, used (j,))``: edge (a, b) with triangles (a, b, c) and
    (b, a, d) becomes (a, s, c), (s, b, c), (b, s, d), (s, a, d) for its slot s (placed at
    the midpoint); the new triangles are appended. Splits share no triangle or quad vertex.
    """
    dtype = np.asarray(triangles).dtype
    p = np.array(points, dtype=np.float64)
    tri = np.array(triangles, dtype=np.int64)
    n = len(p)
    slots = np.asarray(slots, np.int64)
    if not len(slots):
        return p, tri.astype(dtype), slots
    ex = valence_excess(p, tri).astype(np.float64)
    t1, t2, a, b, c, d = _quads(tri)
    ok = (np.asarray(length_ratio) >= min_ratio) & (ex[c] + ex[d] <= max_excess)
    if allowed is not None:
        ok &= allowed[t1] & allowed[t2]
    if frozen is not None:
        ok &= ~frozen[a] & ~frozen[b] & ~frozen[c] & ~frozen[d]
    if protected is not None and len(protected):
        pe = np.sort(np.asarray(protected, np.int64), axis=1)
        ok &= ~np.isin(np.minimum(a, b) * n + np.maximum(a, b), pe[:, 0] * n + pe[:, 1])
    idx = np.flatnonzero(ok)
    idx = idx[np.argsort(-np.asarray(length_ratio)[idx], kind="stable")]
    used_v = np.zeros(n, bool)
    added, used = [], []
    for e in idx.tolist():
        if len(used) == len(slots):
            break
        quad = [a[e], b[e], c[e], d[e]]
        if used_v[quad].any():
            continue
        s = slots[len(used)]
        q4 = np.array([[a[e], s, c[e]], [s, b[e], c[e]], [b[e], s, d[e]], [s, a[e], d[e]]])
        trial = p.copy()
        trial[s] = 0.5 * (p[a[e]] + p[b[e]])
        if not (np.all(signed_areas_host(trial, q4) > 0) and np.all(radius_ratios_host(trial, q4) >= min_quality)):
            continue
        p[s] = trial[s]
        tri[t1[e]], tri[t2[e]] = q4[0], q4[2]
        added += [q4[1], q4[3]]
        used_v[quad] = True
        used.append(s)
    if added:
        tri = np.vstack([tri, np.asarray(added, np.int64)])
    return p, tri.astype(dtype), np.asarray(used, np.int64)


def _length_ratio(problem, points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Per interior edge (`interior_edges` order) its length over sqrt(3) scl at its
    midpoint: the equilateral edge whose di (eq. 5-3) is scl. (The mean di / scl of the
    triangles at its two vertices instead, collapsing under 0.97-0.98 and splitting over
    1.0-1.02, measured worse on model2 at 1e4: q mean 0.9834-0.9837, against 0.9852.)"""
    _, _, a, b, _, _ = _quads(tri)
    mid = 0.5 * (points[a] + points[b])
    return np.linalg.norm(points[a] - points[b], axis=1) / (np.sqrt(3.0) * problem.size.sample(mid))


def smooth(points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"], movable: Bool[np.ndarray, " n"],
           iterations: int = 3) -> np.ndarray:
    """Umbrella smoothing (each movable vertex to the mean of its neighbours, Jacobi) of
    ``movable`` vertices; an iteration that would turn a triangle over is not taken (host).
    Only to give the moves' midpoints a shape the next pass's q floors can judge; the
    solve after them does the real work."""
    p = np.array(points, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    n = len(p)
    e = np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])  # each interior edge twice
    count = np.bincount(e[:, 0], minlength=n) + np.bincount(e[:, 1], minlength=n)
    for _ in range(iterations):
        mean = np.stack([np.bincount(e[:, 0], p[e[:, 1], k], n) + np.bincount(e[:, 1], p[e[:, 0], k], n) for k in (0, 1)], 1)
        trial = np.where(movable[:, None] & (count[:, None] > 0), mean / np.maximum(count, 1)[:, None], p)
        if not np.all(signed_areas_host(trial, tri) > 0):
            break
        p = trial
    return p


def remove_defects(problem, state, trade=None, passes: int | None = None):
    """``passes`` (None: ``PASSES``) passes of `collapse_defects` then `split_edges` (into
    the slots the collapses and the boundary collapses freed, as many as the triangle count
    allows) on the state's mesh, then valence flips (``trade``, None: ``polish_trade``;
    `_stages.polish` passes ``polish_trade`` after round 0, ``stage2.flip_trade`` later),
    and between passes `smooth` on the moved vertices and their neighbours; returns
    ``(state, moves)`` (host driver).

    Chain vertices, fixed vertices and the padding outside the domain are left alone; the
    removed vertices are left unused and fixed, the reused slots free and unsnapped.
    """
    total = 0
    for i in range(PASSES if passes is None else passes):
        if i:
            state = _smooth_moved(problem, state, moved)
        state, moved, count = _one_pass(problem, state, trade)
        total += count
        if not count:
            break
    return state, total


def _frozen(problem, state) -> np.ndarray:
    """``(n,)`` the vertices the moves leave alone: fixed, on a chain, or at the padding."""
    tri = np.asarray(state.triangles)
    inside = regions.inside_domain(state.mesh, problem.domain)
    out = np.array(state.fixed)
    for ch in state.chains.values():
        out[np.asarray(ch)] = True
    out[tri[~inside].ravel()] = True  # a vertex of any padding triangle stays
    return out


def _smooth_moved(problem, state, moved):
    tri = np.asarray(state.triangles)
    near = np.zeros(len(state.points), bool)
    near[moved] = True
    near[tri[near[tri].any(axis=1)].ravel()] = True
    p = smooth(state.points, tri, near & ~_frozen(problem, state))
    return state.replace(points=p)


def _one_pass(problem, state, trade):
    """One pass of collapses, splits and flips; ``(state, moved vertices, moves)``."""
    opt = problem.options.polish
    p, tri = np.asarray(state.points), np.asarray(state.triangles)
    n = len(p)
    protected = chain_edges(state.chains)
    frozen = _frozen(problem, state)
    fixed = np.array(state.fixed)
    p, tri, removed = collapse_defects(p, tri, frozen, min_gain=MIN_GAIN, min_quality=MIN_QUALITY)
    fixed[removed] = True
    present = np.zeros(n, bool)
    present[tri.ravel()] = True
    slots = np.flatnonzero(~present & fixed & ~problem.corners & ~problem.key_fixed)
    room = (problem.n_triangles - len(tri)) // 2
    slots = slots[: max(room, 0)]
    inside_now = regions.inside_domain(Mesh(p, tri), problem.domain)
    p, tri, used = split_edges(p, tri, slots, protected, _length_ratio(problem, p, tri), allowed=inside_now,
                               frozen=frozen, min_ratio=SPLIT_RATIO, max_excess=SPLIT_EXCESS, min_quality=SPLIT_QUALITY)
    fixed[used] = False
    moved = np.flatnonzero(np.any(p != np.asarray(state.points), axis=1))  # merged vertices and used slots
    if not len(removed) + len(used):
        return state, moved, 0
    snapped, at_key = np.array(state.snapped), np.array(state.at_key)
    snapped[used], at_key[used] = False, False
    state = state.replace(points=p, triangles=tri, fixed=fixed, snapped=snapped, at_key=at_key)
    state = flip(problem, state, protected, "valence", opt.polish_trade if trade is None else trade)
    return state, moved, len(removed) + len(used)

