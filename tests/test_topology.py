import numpy as np
import pytest

from meshopt_jax._mesh import interior_edges, radius_ratios_host, signed_areas_host
from meshopt_jax._topology import collapse_defects, split_edges
from meshopt_jax._valence import valence_excess
from test_valence import _lattice  # the shared equilateral lattice


def _hexagon(tri, w):
    """The ring of vertex w, counter-clockwise."""
    step = {}
    for t in tri[np.isin(tri, w).any(axis=1)]:
        k = int(np.flatnonzero(t == w)[0])
        step[int(t[(k + 1) % 3])] = int(t[(k + 2) % 3])
    h = [min(step)]
    while len(h) < 6:
        h.append(step[h[-1]])
    return h


def _vertex_split():
    """The lattice with its middle vertex w split into two, u (= w) and v (new): u keeps
    ring vertices h0..h3, v h3..h0, so u and v have 5 triangles, h0 and h3 have 7 (the
    inverse of a collapse). Returns (points, triangles, u, v, (h0, h3), lattice triangles)."""
    pts, tri = _lattice()
    w = int(np.argmin(np.linalg.norm(pts - pts.mean(0), axis=1)))
    h = _hexagon(tri, w)
    off = 0.25 * (pts[h[1]] + pts[h[2]] - pts[h[4]] - pts[h[5]]) / 2
    v = len(pts)
    pts2 = np.vstack([pts, pts[w] - off])
    pts2[w] = pts[w] + off
    new = [[w, h[0], h[1]], [w, h[1], h[2]], [w, h[2], h[3]], [v, h[3], h[4]], [v, h[4], h[5]], [v, h[5], h[0]],
           [w, h[3], v], [v, h[0], w]]
    t = np.vstack([tri[~np.isin(tri, w).any(axis=1)], new])
    assert np.all(signed_areas_host(pts2, t) > 0)
    return pts2, t, w, v, (h[0], h[3]), tri


def _inner(pts):
    lo, hi = pts.min(0) + 0.1, pts.max(0) - 0.1
    return np.flatnonzero(np.all((pts > lo) & (pts < hi), axis=1))


def test_the_vertex_split_is_two_fives_and_two_sevens():
    pts, t, u, v, (c, d), _ = _vertex_split()
    ex = valence_excess(pts, t)
    assert ex[[u, v]].tolist() == [-1, -1] and ex[[c, d]].tolist() == [1, 1] and np.count_nonzero(ex) == 4


def test_a_five_five_edge_with_sevens_opposite_collapses_to_the_lattice():
    pts, t, u, v, (c, d), lattice = _vertex_split()
    p2, t2, removed = collapse_defects(pts, t, np.zeros(len(pts), bool), min_quality=0.9)
    assert removed.tolist() in ([v], [u])
    assert len(t2) == len(t) - 2 and len(np.unique(t2)) == len(pts) - 1
    assert not valence_excess(p2, t2).any()
    assert np.all(signed_areas_host(p2, t2) > 0)
    np.testing.assert_allclose(signed_areas_host(p2, t2).sum(), signed_areas_host(pts, t).sum())
    # the merged vertex is back at the lattice point: every triangle equilateral again
    np.testing.assert_allclose(radius_ratios_host(p2, t2), 1.0, atol=1e-12)
    keep = removed[0] ^ u ^ v
    assert {tuple(sorted(x)) for x in t2.tolist()} == {
        tuple(sorted(x)) for x in np.where(lattice == u, keep, lattice).tolist()}


def test_frozen_vertices_and_the_quality_floor_stop_the_collapse():
    pts, t, u, v, (c, d), _ = _vertex_split()
    for frozen in ([u], [v], [c], [d]):  # an end, or an opposite corner (a chain vertex)
        mask = np.zeros(len(pts), bool)
        mask[frozen] = True
        p2, t2, removed = collapse_defects(pts, t, mask)
        assert len(removed) == 0 and np.array_equal(t2, t) and np.array_equal(p2, pts)
    # the collapse makes every changed triangle equilateral (q = 1): a floor just above
    # that stops it, one just below lets it through
    _, _, removed = collapse_defects(pts, t, np.zeros(len(pts), bool), min_quality=1.0 + 1e-9)
    assert len(removed) == 0
    _, _, removed = collapse_defects(pts, t, np.zeros(len(pts), bool), min_quality=1.0 - 1e-9)
    assert len(removed) == 1
    # only edges at most max_ratio long over the size field's go
    t1, _, _, _ = interior_edges(t)
    _, _, removed = collapse_defects(pts, t, np.zeros(len(pts), bool), length_ratio=np.ones(len(t1)), max_ratio=0.5)
    assert len(removed) == 0


def test_a_regular_lattice_is_left_as_it_is():
    pts, tri = _lattice()
    p2, t2, removed = collapse_defects(pts, tri, np.zeros(len(pts), bool), min_gain=1.0)
    assert len(removed) == 0 and np.array_equal(t2, tri) and np.array_equal(p2, pts)
    e = len(interior_edges(tri)[0])
    slot = np.array([len(pts)])
    p3, t3, used = split_edges(np.vstack([pts, [[50.0, 50.0]]]), tri, slot, None, np.full(e, 2.0))
    assert len(used) == 0 and np.array_equal(t3, tri)  # no edge has two "5"s opposite


def test_a_split_puts_a_four_at_the_midpoint_and_keeps_the_chains():
    pts, tri = _lattice()
    t1, k1, t2, k2 = interior_edges(tri)
    a, b = tri[t1, k1], tri[t1, (k1 + 1) % 3]
    mid = 0.5 * (pts[a] + pts[b])
    ratio = 2.0 - np.linalg.norm(mid - pts.mean(0), axis=1)  # the middle edge is the "longest"
    e = int(np.argmax(ratio))
    c, d = tri[t1[e], (k1[e] + 2) % 3], tri[t2[e], (k2[e] + 2) % 3]
    slot = len(pts)
    p0 = np.vstack([pts, [[50.0, 50.0]]])
    ex0 = valence_excess(p0, tri)
    p2, t2_, used = split_edges(p0, tri, np.array([slot]), None, ratio, max_excess=0.0)
    assert used.tolist() == [slot] and len(t2_) == len(tri) + 2
    np.testing.assert_allclose(p2[slot], mid[e])
    ex = valence_excess(p2, t2_)
    assert ex[slot] == -2 and ex[[c, d]].tolist() == [ex0[c] + 1, ex0[d] + 1] and ex[[a[e], b[e]]].tolist() == [0, 0]
    assert np.all(signed_areas_host(p2, t2_) > 0)
    np.testing.assert_allclose(signed_areas_host(p2, t2_).sum(), signed_areas_host(pts, tri).sum())
    # that edge on a chain: the next longest goes instead, and the chain edge stays
    p3, t3, used = split_edges(p0, tri, np.array([slot]), np.array([[a[e], b[e]]]), ratio, max_excess=0.0)
    assert len(used) == 1
    assert np.isin(t3, [a[e], b[e]]).sum(axis=1).max() == 2 and not np.allclose(p3[slot], mid[e])
    # a frozen quad corner (on a chain) stops it too
    frozen = np.zeros(len(p0), bool)
    frozen[c] = True
    _, _, used = split_edges(p0, tri, np.array([slot]), None, ratio, frozen=frozen, max_excess=0.0)
    assert len(used) == 1
    _, t5, _ = split_edges(p0, tri, np.array([slot]), None, ratio, frozen=frozen, max_excess=0.0)
    assert not np.isin(t5[np.isin(t5, slot).any(axis=1)], c).any()
    # no slot, no split
    _, t4, used = split_edges(p0, tri, np.zeros(0, np.int64), None, ratio, max_excess=0.0)
    assert len(used) == 0 and np.array_equal(t4, tri)


@pytest.mark.parametrize("n_slots", [1, 3])
def test_splits_use_at_most_the_slots_and_only_long_edges(n_slots):
    pts, tri = _lattice()
    e = len(interior_edges(tri)[0])
    p0 = np.vstack([pts, np.full((n_slots, 2), 50.0)])
    slots = np.arange(len(pts), len(p0))
    _, t2, used = split_edges(p0, tri, slots, None, np.linspace(0.5, 1.5, e), max_excess=0.0)
    assert len(used) == n_slots and len(t2) == len(tri) + 2 * n_slots
    _, _, used = split_edges(p0, tri, slots, None, np.full(e, 0.9), max_excess=0.0)
    assert len(used) == 0


def _valid(pts, tri):
    """Counter-clockwise, no triangle twice, every edge in one or two triangles."""
    a = tri.reshape(-1)
    b = np.roll(tri, -1, axis=1).reshape(-1)
    directed = a.astype(np.int64) * len(pts) + b
    undirected = np.minimum(a, b).astype(np.int64) * len(pts) + np.maximum(a, b)
    return (np.all(signed_areas_host(pts, tri) > 0) and len(np.unique(directed)) == len(directed)
            and np.bincount(np.unique(undirected, return_inverse=True)[1]).max() <= 2)


def test_forced_collapses_and_splits_keep_a_valid_mesh():
    """Every edge a candidate (no valence gain asked, no q floor): the link condition and the
    orientation test alone must keep the mesh a triangulation of the same area."""
    rng = np.random.default_rng(3)
    pts, tri = _lattice(10)
    inner = _inner(pts)
    pts[inner] += 0.15 * rng.standard_normal((len(inner), 2))
    # a vertex of three triangles, whose neighbours share it beside their quad corners
    t0 = int(np.argmin(np.linalg.norm(pts[tri].mean(1) - pts.mean(0), axis=1)))
    g = len(pts)
    pts = np.vstack([pts, pts[tri[t0]].mean(0)])
    x, y, z = tri[t0]
    tri = np.vstack([np.delete(tri, t0, axis=0), [[x, y, g], [y, z, g], [z, x, g]]])
    assert _valid(pts, tri)
    p2, t2, removed = collapse_defects(pts, tri, np.zeros(len(pts), bool), min_gain=-np.inf, min_quality=0.0)
    assert len(removed) > 5 and _valid(p2, t2)
    np.testing.assert_allclose(signed_areas_host(p2, t2).sum(), signed_areas_host(pts, tri).sum())
    e = len(interior_edges(t2)[0])
    p3, t3, used = split_edges(p2, t2, removed, None, np.full(e, 2.0), max_excess=np.inf, min_quality=0.0)
    assert len(used) == len(removed) and len(t3) == len(tri) and _valid(p3, t3)
    np.testing.assert_allclose(signed_areas_host(p3, t3).sum(), signed_areas_host(pts, tri).sum())


def test_smoothing_keeps_a_lattice_and_pulls_a_moved_vertex_back():
    from meshopt_jax._mesh import Mesh
    from meshopt_jax._topology import smooth

    pts, tri = _lattice()
    inner = ~Mesh(pts, tri).boundary_vertices()
    np.testing.assert_allclose(smooth(pts, tri, inner), pts, atol=1e-12)
    w = int(np.argmin(np.linalg.norm(pts - pts.mean(0), axis=1)))
    moved = pts.copy()
    moved[w] += [0.3, 0.1]
    only = np.zeros(len(pts), bool)
    only[w] = True
    np.testing.assert_allclose(smooth(moved, tri, only, iterations=1), pts, atol=1e-12)
    # a step that would turn a triangle over is not taken: a fan round w whose ring has a
    # notch at (-0.05, 0), where the neighbours' mean (-0.675, 0) lies outside the kernel
    ring = np.array([[1, 0], [0.5, 0.87], [-3, 0.87], [-0.05, 0], [-3, -0.87], [0.5, -0.87]])
    fan_p = np.vstack([[0.0, 0.0], ring])
    fan_t = np.array([[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)])
    assert np.all(signed_areas_host(fan_p, fan_t) > 0)
    raw = fan_p.copy()
    raw[0] = ring.mean(0)
    assert np.any(signed_areas_host(raw, fan_t) < 0)  # the plain umbrella step inverts
    hub = np.r_[True, np.zeros(6, bool)]
    np.testing.assert_array_equal(smooth(fan_p, fan_t, hub, iterations=1), fan_p)


@pytest.mark.slow
def test_the_moves_in_the_polish_keep_the_curves_and_remove_defects_on_model2():
    from meshopt_jax import Options, examples, mesh_model, quality_report
    from meshopt_jax._valence import defect_census

    ex = examples.load("model2")
    base = mesh_model(ex.model, ex.curves, scaleref=ex.scaleref)
    moved = mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=Options().replace(defect_rounds=2))
    assert moved.status == "ok" and set(moved.curve_edges) == set(base.curve_edges)
    assert np.all(signed_areas_host(moved.mesh.points, moved.mesh.triangles) > 0)
    c0, c1 = (defect_census(r.mesh.points, r.mesh.triangles) for r in (base, moved))
    assert c1["fraction"] < c0["fraction"]  # measured: 0.165 -> 0.155
    q0, q1 = (quality_report(r.mesh, ex.model, ex.curves, scaleref=ex.scaleref)["q"] for r in (base, moved))
    assert q1["mean"] > q0["mean"] and q1["min"] >= q0["min"] - 1e-9  # 0.9795 -> 0.9800, 0.753 both
