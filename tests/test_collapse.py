import numpy as np
import pytest
from scipy.spatial import Delaunay

from meshopt_jax._collapse import collapse_sparse_vertices
from meshopt_jax._mesh import interior_edges
from meshopt_jax._mesh import Mesh, angle_deficits, signed_areas_host


def strip(extra_x=None, bend=0.0):
    """An equilateral lattice across the line z = 0 (the 'domain curve', inside below it),
    with an optional extra vertex on the line at x = extra_x (it gets two triangles below).
    ``bend`` lifts the extra vertex off the line. Returns (points, triangles, chain, inside)."""
    h = np.sqrt(3.0) / 2.0
    rows = []
    for r in range(-4, 5):
        x = np.arange(0.0, 11.0) + (0.5 if r % 2 else 0.0)
        rows.append(np.c_[x, np.full_like(x, r * h)])
    pts = np.vstack(rows)
    if extra_x is not None:
        pts = np.vstack([pts, [extra_x, bend]])
    tri = Mesh(pts, Delaunay(pts).simplices, orient=True).triangles.astype(np.int64)
    on = np.flatnonzero(np.abs(pts[:, 1]) < 1e-9)
    if extra_x is not None:
        on = np.union1d(on, [len(pts) - 1])
    chain = on[np.argsort(pts[on, 0])]
    inside = pts[tri].mean(axis=1)[:, 1] < 0
    return pts, tri, chain, inside


def test_a_regular_lattice_has_no_deficit_inside_or_on_the_line():
    pts, tri, chain, inside = strip()
    d = angle_deficits(pts, tri[inside], len(pts))
    np.testing.assert_allclose(d[chain[1:-1]], 0.0, atol=1e-9)  # 3 triangles, 180 degrees
    inner = np.flatnonzero((pts[:, 1] < -1) & (pts[:, 1] > -3) & (pts[:, 0] > 1) & (pts[:, 0] < 9))
    np.testing.assert_allclose(d[inner], 0.0, atol=1e-9)  # 6 triangles, 360 degrees
    # per side of the line: three triangles in 180 degrees on each
    sides = angle_deficits(pts, tri, len(pts), inside.astype(np.int64), 2)
    np.testing.assert_allclose(sides[chain[1:-1]], 0.0, atol=1e-9)
    np.testing.assert_allclose(sides[inner, 1], 0.0, atol=1e-9)  # below the line: region 1
    out = collapse_sparse_vertices(pts, tri.astype(np.int32), chain, inside, np.ones(len(pts), bool))
    assert len(out[2]) == 0 and len(out[0]) == len(tri)
    assert out[0].dtype == np.int32  # a jitted energy keys on the dtype: a change would recompile


def test_a_vertex_with_two_triangles_is_collapsed_into_a_neighbour():
    pts, tri, chain, inside = strip(extra_x=4.25)
    v = len(pts) - 1
    assert np.isclose(angle_deficits(pts, tri[inside], len(pts))[v], 1.0)  # two triangles, 180 degrees
    new, new_chain, removed = collapse_sparse_vertices(pts, tri, chain, inside, np.ones(len(pts), bool))
    assert removed.tolist() == [v]
    assert len(new) == len(tri) - 2 and v not in new
    assert new_chain.tolist() == [c for c in chain.tolist() if c != v]
    # still a valid, conforming triangulation of the same region (v lay on the line)
    assert (signed_areas_host(pts, new) > 0).all()
    np.testing.assert_allclose(signed_areas_host(pts, new).sum(), signed_areas_host(pts, tri).sum())
    e = np.sort(np.c_[new.reshape(-1), np.roll(new, -1, axis=1).reshape(-1)], axis=1)
    assert np.unique(e, axis=0, return_counts=True)[1].max() <= 2
    # the chain is still made of mesh edges, and every chain vertex now has its three triangles
    t1, k1, _, _ = interior_edges(new)
    inner_edges = {tuple(sorted(p)) for p in zip(new[t1, k1].tolist(), new[t1, (k1 + 1) % 3].tolist())}
    assert all(tuple(sorted(p)) in inner_edges for p in zip(new_chain[:-1].tolist(), new_chain[1:].tolist()))
    inside_new = pts[new].mean(axis=1)[:, 1] < 0
    np.testing.assert_allclose(angle_deficits(pts, new[inside_new], len(pts))[new_chain[1:-1]], 0.0, atol=1e-9)


@pytest.mark.parametrize("why", ["fixed", "bent"])
def test_no_collapse_of_a_fixed_vertex_or_where_the_curve_bends(why):
    pts, tri, chain, inside = strip(extra_x=4.25, bend=-0.15 if why == "bent" else 0.0)
    removable = np.ones(len(pts), bool)
    if why == "fixed":
        removable[-1] = False
    new, new_chain, removed = collapse_sparse_vertices(pts, tri, chain, inside, removable)
    assert len(removed) == 0
    np.testing.assert_array_equal(new, tri)
    np.testing.assert_array_equal(new_chain, chain)


def test_a_closed_chain_stays_closed():
    # A hexagon fan around a centre plus one extra vertex on an edge: 7 boundary vertices.
    ang = np.arange(6) * np.pi / 3
    ring = np.c_[np.cos(ang), np.sin(ang)]
    extra = 0.5 * (ring[0] + ring[1])
    pts = np.vstack([ring, extra, [0.0, 0.0]])
    tri = Mesh(pts, Delaunay(pts).simplices, orient=True).triangles.astype(np.int64)
    chain = np.array([0, 6, 1, 2, 3, 4, 5, 0])
    inside = np.ones(len(tri), bool)
    removable = np.ones(len(pts), bool)
    new, new_chain, removed = collapse_sparse_vertices(pts, tri, chain, inside, removable, min_quality=0.3)
    assert removed.tolist() == [6]
    assert new_chain[0] == new_chain[-1] and len(new_chain) == 7 and 6 not in new_chain
    assert len(new) == len(tri) - 1  # the outside of a closed chain has no triangle to lose
