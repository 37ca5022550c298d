"""Tests for the conforming step (meshopt_jax/_conform.py): chains, snapping, sliding."""

import numpy as np
from scipy.spatial import Delaunay

from meshopt_jax import _conform as conform
from meshopt_jax._curves import Curve
from meshopt_jax._mesh import Mesh, signed_areas_host


def _grid_mesh(n=11, size=100.0, jitter=0.0, seed=0):
    g = np.linspace(0, size, n)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    rng = np.random.default_rng(seed)
    inner = (pts > 0).all(1) & (pts < size).all(1)
    pts[inner] += rng.uniform(-jitter, jitter, (inner.sum(), 2))
    return Mesh(pts, Delaunay(pts).simplices, orient=True)


def test_clean_path_removes_repeats_and_backsteps():
    assert conform._clean_path(np.array([1, 1, 2, 3, 2, 4, 4]), closed=False).tolist() == [1, 2, 4]
    assert conform._clean_path(np.array([1, 2, 3]), closed=True).tolist() == [1, 2, 3, 1]


def test_snap_moves_chain_vertices_onto_the_curve_without_inverting():
    mesh = _grid_mesh(jitter=3.0, seed=1)
    curve = Curve(np.c_[np.linspace(0, 100, 50), 43.0 + 2.0 * np.sin(np.linspace(0, 6, 50))], name="h")
    # Chain: the vertices nearest the curve in each grid column.
    cols = []
    for x in np.linspace(0, 100, 11):
        col = np.flatnonzero(np.abs(mesh.points[:, 0] - x) < 4)
        zc = np.interp(mesh.points[col, 0], curve.points[:, 0], curve.points[:, 1])
        cols.append(col[np.argmin(np.abs(mesh.points[col, 1] - zc))])
    chain = np.array(cols)
    pts, snapped, at_key = conform.snap_to_curves(mesh, [curve], {"h": chain})
    d = curve.project(pts[chain[snapped[chain]]]).distance
    assert snapped[chain].mean() > 0.8
    assert d.max() < 1e-9
    assert (signed_areas_host(pts, mesh.triangles) > 0).all()
    moved = np.linalg.norm(pts - mesh.points, axis=1) > 0
    assert not moved[~np.isin(np.arange(mesh.n_points), chain)].any()
    # The curve's end points are key points: the end vertices land on them exactly.
    np.testing.assert_allclose(pts[chain[0]], curve.points[0], atol=1e-12)
    np.testing.assert_allclose(pts[chain[-1]], curve.points[-1], atol=1e-12)
    assert at_key[chain[0]] and at_key[chain[-1]] and at_key.sum() == 2


def test_slide_parameters_map_back_to_the_snapped_positions():
    curve_a = Curve(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), name="a")
    curve_b = Curve(np.array([[0.0, 5.0], [5.0, 5.0], [5.0, 0.0]]), closed=True, name="b")
    pts = np.array([[3.0, 0.0], [10.0, 4.0], [5.0, 3.0], [2.5, 2.5], [99.0, 99.0]])
    chains = {"a": np.array([0, 1]), "b": np.array([2, 3, 2])}
    sliding = np.array([True, True, True, True, False])
    sp = conform.slide_parameters(pts, [curve_a, curve_b], chains, sliding)
    assert sp["index"].tolist() == [0, 1, 2, 3]
    back = np.c_[np.interp(sp["s"], sp["knots"], sp["knot_xy"][:, 0]), np.interp(sp["s"], sp["knots"], sp["knot_xy"][:, 1])]
    np.testing.assert_allclose(back, pts[:4], atol=1e-12)
    np.testing.assert_allclose(sp["s"][:2], [3.0, 14.0])
    assert (sp["lo"] <= sp["s"]).all() and (sp["s"] <= sp["hi"]).all()
    assert sp["hi"][0] == 20.0 and sp["lo"][2] > 20.0


def test_chain_of_a_curve_along_grid_edges_is_the_vertex_path():
    mesh = _grid_mesh(n=5, size=4.0)  # unit grid 0..4
    curve = Curve(np.array([[-1.0, 2.0], [3.0, 2.0], [3.0, 1.0]]), name="c")
    chain = conform.curve_chains(mesh, [curve])["c"]
    assert mesh.points[chain].tolist() == [[0.0, 2.0], [1.0, 2.0], [2.0, 2.0], [3.0, 2.0], [3.0, 1.0]]


def test_chain_follows_a_curve_across_triangles_through_adjacent_vertices():
    mesh = _grid_mesh(n=11, size=100.0, jitter=2.0, seed=3)
    curve = Curve(np.c_[np.linspace(-5, 105, 60), 47.0 + 3 * np.sin(np.linspace(0, 5, 60))], name="w")
    chain = conform.curve_chains(mesh, [curve])["w"]
    edges = set(map(tuple, mesh.edges().tolist()))
    pairs = conform.chain_edges(chain)
    assert all(tuple(sorted(p)) in edges for p in pairs.tolist())
    # The chain runs left to right and stays within one cell of the curve.
    x = mesh.points[chain, 0]
    assert x[0] == 0.0 and x[-1] == 100.0
    d = curve.project(mesh.points[chain]).distance
    assert d.max() < 10.0


def test_a_vertex_whose_neighbour_cannot_snap_still_snaps_alone():
    # A chain A, B on the row z = 0 below a straight curve z = 0.5. C sits 1 above A, so
    # any move of A up shrinks the sliver (A, B, C) below its own q: A cannot snap, and the
    # halving shortens the move of every corner of its triangles, B's too; but B's move
    # alone keeps that sliver's area (its base AC is vertical) and harms nothing.
    pts = np.array([[0, 0], [10, 0], [0, 1], [10, 10], [5, -8], [-10, 0], [-10, 10],
                    [20, 0], [20, 10], [-10, -8], [20, -8], [0, 10]], float)
    mesh = Mesh(pts, Delaunay(pts).simplices, orient=True)
    curve = Curve(np.array([[-10.0, 0.5], [20.0, 0.5]]), name="h")
    chain = np.array([5, 0, 1, 7])  # F, A, B, H along the row
    q0 = conform.radius_ratios_host(mesh.points, mesh.triangles)
    new, snapped, _ = conform.snap_to_curves(mesh, [curve], {"h": chain})
    assert not snapped[0]
    assert snapped[[5, 1, 7]].all()
    np.testing.assert_allclose(new[[5, 1, 7], 1], 0.5, atol=1e-12)
    q = conform.radius_ratios_host(new, mesh.triangles)
    assert np.all(q >= np.minimum(q0, 0.2) - 1e-12)
