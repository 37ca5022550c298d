"""Tests for the regions of the mesh (meshopt_jax/_regions.py): layers and trimming."""

import numpy as np
import pytest

from meshopt_jax import _regions as regions
from meshopt_jax._curves import Curve
from meshopt_jax._mesh import Mesh, signed_areas_host
from scipy.spatial import Delaunay

from test_conform import _grid_mesh


def test_trim_keeps_the_triangles_inside_the_domain():
    mesh = _grid_mesh()
    domain = Curve(np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0]]), closed=True)
    trimmed, kept, vmap = regions.trim(mesh, domain)
    # The square [20, 80]^2 holds 6 x 6 grid cells of 2 triangles each.
    assert trimmed.n_triangles == 72
    assert trimmed.n_points == 49
    np.testing.assert_allclose(signed_areas_host(trimmed.points, trimmed.triangles).sum(), 3600.0)
    assert (vmap[np.unique(mesh.triangles[kept])] >= 0).all()
    with pytest.raises(ValueError, match="no triangle lies inside"):
        regions.trim(mesh, Curve(np.array([[500.0, 500], [600, 500], [600, 600]]), closed=True, name="far"))


def test_layers_are_cut_by_a_chain_and_numbered_top_down():
    mesh = _grid_mesh()
    # The grid row at z = 40 as a chain of vertices.
    row = np.flatnonzero(np.isclose(mesh.points[:, 1], 40.0))
    row = row[np.argsort(mesh.points[row, 0])]
    lab = regions.layers(mesh, {"h": row})
    zc = mesh.points[mesh.triangles, 1].mean(1)
    assert set(lab.tolist()) == {0, 1}
    assert (lab[zc < 40] == 0).all() and (lab[zc > 40] == 1).all()
    assert (regions.layers(mesh, {}) == 0).all()


def test_inside_domain_is_the_centroid_test():
    mesh = _grid_mesh()
    domain = Curve(np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0]]), closed=True)
    inside = regions.inside_domain(mesh, domain)
    c = mesh.points[mesh.triangles].mean(axis=1)
    np.testing.assert_array_equal(inside, ((c > 20) & (c < 80)).all(axis=1))


def test_renumber_layers_merges_a_small_region_into_its_neighbour():
    mesh = _grid_mesh()
    zc = mesh.points[mesh.triangles, 1].mean(1)
    xc = mesh.points[mesh.triangles, 0].mean(1)
    layer = np.where(zc < 50, 0, 2).astype(np.int32)
    # Two triangles of one grid cell at the bottom get a layer of their own.
    cell = (xc > 40) & (xc < 50) & (zc > 90)
    assert cell.sum() == 2
    layer[cell] = 1
    out = regions.renumber_layers(layer, mesh)
    assert out.dtype == np.int32
    np.testing.assert_array_equal(out, np.where(zc < 50, 0, 1))
    # min_triangles=2 keeps it, and the labels become consecutive top down.
    kept = regions.renumber_layers(layer, mesh, min_triangles=2)
    assert sorted(set(kept.tolist())) == [0, 1, 2] and (kept[cell] == 2).all()


def test_edges_in_renumbers_and_drops_edges_that_lost_a_vertex():
    vmap = np.array([-1, 0, 1, 2, -1])
    out = regions.edges_in({"a": np.array([0, 1, 2, 3, 4])}, vmap)
    assert out["a"].dtype == np.int32
    np.testing.assert_array_equal(out["a"], [[0, 1], [1, 2]])


def test_boundary_vertices_just_outside_the_domain_go_onto_it():
    """onto_domain (issue 20: no output vertex outside the domain): a boundary vertex 0.2 m
    outside a 10 m grid's side goes onto the side; one 3 m out (more than 5 % of an edge)
    stays for the status to report; the triangles are the same."""
    from meshopt_jax._regions import onto_domain

    x, z = np.meshgrid(np.arange(0.0, 101.0, 10.0), np.arange(0.0, 101.0, 10.0))
    pts = np.c_[x.ravel(), z.ravel()]
    tri = Delaunay(pts).simplices
    box = Curve([[0, 0], [100, 0], [100, 100], [0, 100]], closed=True, name="domain")
    moved = pts.copy()
    moved[5 * 11 + 0, 0] = -0.2  # (0, 50) pushed 0.2 m out of the left side
    moved[7 * 11 + 10, 0] = 103.0  # (100, 70) pushed 3 m out of the right side
    out = onto_domain(Mesh(moved, tri), box)
    assert np.array_equal(out.triangles, Mesh(moved, tri).triangles)
    assert out.points[55, 0] == 0.0 and out.points[55, 1] == 50.0
    assert out.points[87, 0] == 103.0
    keep = np.ones(len(pts), bool)
    keep[[55, 87]] = False
    assert np.array_equal(out.points[keep], moved[keep])


@pytest.mark.slow
def test_a_meshed_small_model_stays_in_its_domain():
    """Issue 20's boundary target on a small model with a 53-degree corner and a horizon
    ending on the slanted side: no vertex outside the domain curve, no boundary vertex with
    one triangle but at that corner (where there is one: counted under a 50-degree bound)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import meshopt_jax as mj
    from meshopt_jax._boundary_check import boundary_check

    W, H, d = 1200.0, 400.0, 10.0
    X, Z = np.meshgrid(np.arange(0, W + d, d), np.arange(0, H + d, d))
    model = mj.VelocityModel(np.where(Z < 200, 1500.0, 2500.0), (d, d))
    dom = mj.Curve([[0, 0], [800, 0], [1100, 400], [0, 400]], closed=True, name="domain")
    h = mj.Curve(np.c_[np.linspace(0, 950, 39), np.full(39, 200.0)], name="h")
    res = mj.mesh_model(model, [dom, h], scaleref=25.0)
    b = boundary_check(res.mesh, dom)
    assert res.status == "ok" and b["outside"] == 0 and b["single"] == 0, b
    assert b["single_at_corners"] == 1 and boundary_check(res.mesh, dom, sharp=50.0)["single"] == 1


def _star(n=37, r0=300.0, r1=120.0):
    """A non-convex closed polygon (a star of n tips), its first point repeated."""
    a = np.linspace(0.0, 2 * np.pi, 2 * n + 1)
    r = np.where(np.arange(2 * n + 1) % 2 == 0, r0, r1)
    return np.c_[500.0 + r * np.cos(a), 400.0 + r * np.sin(a)]


def test_compiled_point_in_polygon_gives_matplotlibs_answers():
    """The banded compiled test against matplotlib's Path.contains_points on a star and a
    staircase, with random points and points on the vertices, on edge midpoints and on
    the vertices' heights (where the even-odd rule's ties lie)."""
    from matplotlib.path import Path

    from meshopt_jax._point_in_polygon import contains_points

    rng = np.random.default_rng(3)
    stairs = np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 100.0], [300.0, 100.0], [300.0, 200.0],
                       [200.0, 200.0], [200.0, 300.0], [0.0, 300.0]])
    for loop in (_star(), stairs, stairs[::-1]):
        lo, hi = loop.min(axis=0) - 20.0, loop.max(axis=0) + 20.0
        level = np.c_[rng.uniform(lo[0], hi[0], len(loop)), loop[:, 1]]
        q = np.vstack([rng.uniform(lo, hi, (50_000, 2)), loop, 0.5 * (loop + np.roll(loop, 1, axis=0)), level])
        want = Path(loop).contains_points(q)
        assert 0 < want.sum() < len(q)
        np.testing.assert_array_equal(contains_points(loop, q), want)


def test_inside_domain_of_a_large_mesh_is_matplotlibs_centroid_test():
    """From 2e4 triangles the compiled centroid test: the same answers as matplotlib on
    the centroids (NumPy's mean) of a Delaunay mesh of 3e4 points over the star."""
    from matplotlib.path import Path

    pts = np.random.default_rng(4).uniform([150.0, 50.0], [850.0, 750.0], (30_000, 2))
    tri = Delaunay(pts).simplices
    tri = np.where((signed_areas_host(pts, tri) < 0)[:, None], tri[:, [0, 2, 1]], tri)
    mesh = Mesh(pts, tri)
    assert mesh.n_triangles >= regions._COMPILED_CENTROIDS
    loop = _star()
    got = regions.inside_domain(mesh, Curve(loop[:-1], closed=True, name="star"))
    np.testing.assert_array_equal(got, Path(loop).contains_points(pts[tri].mean(axis=1)))


def test_compiled_boundary_parity_gives_the_numpy_answers(monkeypatch, random_mesh):
    """The point location's boundary parity (a ray in +x crossing the boundary edges an
    odd number of times) from the banded compiled test: the NumPy answers on random
    points, the boundary's vertices, its edges' midpoints and points at its vertices'
    heights, for a convex mesh and for one with a notch cut out."""
    from meshopt_jax import _locate
    from meshopt_jax._walker import search_mesh

    rng = np.random.default_rng(8)
    mesh = random_mesh(300, seed=4)
    c = mesh.points[mesh.triangles].mean(axis=1)
    notch = (np.abs(c[:, 0] - np.median(c[:, 0])) < 150.0) & (c[:, 1] > np.median(c[:, 1]))
    kept = Mesh(mesh.points, mesh.triangles[~notch])
    for m in (mesh, kept):
        topo = search_mesh(m)
        b = m.points[np.unique(m.boundary_edges())]
        lo, hi = m.points.min(axis=0) - 50.0, m.points.max(axis=0) + 50.0
        mid = 0.5 * (m.points[m.boundary_edges()[:, 0]] + m.points[m.boundary_edges()[:, 1]])
        level = np.c_[rng.uniform(lo[0], hi[0], len(b)), b[:, 1]]
        q = np.vstack([rng.uniform(lo, hi, (20_000, 2)), b, mid, level])
        monkeypatch.setattr(_locate, "_COMPILED_PARITY", 10**12)
        want = _locate._inside_boundary(topo, q)
        monkeypatch.setattr(_locate, "_COMPILED_PARITY", 1)
        got = _locate._inside_boundary(topo, q)
        assert 0 < want.sum() < len(q)
        np.testing.assert_array_equal(got, want)
