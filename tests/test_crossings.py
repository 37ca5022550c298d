"""Tests of the host crossing search (_walker, _locate, _walk, _polygons)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshopt_jax._locate import locate_points
from meshopt_jax._mesh import triangle_neighbours
from meshopt_jax._polygons import curve_polygons
from meshopt_jax._walk import find_crossings
from meshopt_jax._walker import NODE_CROSSING, NODE_POINT, NODE_VERTEX
from meshopt_jax._mesh import Mesh

from conftest import _random_delaunay


class _C:  # a stand-in for curves.Curve
    def __init__(self, points, closed=False, name=None):
        self.points, self.closed, self.name = np.asarray(points, float), closed, name


def _grid(nx=4, nz=4, h=1.0):
    """Squares split along the (i, j)-(i+1, j+1) diagonal, dyadic coordinates (exact)."""
    x, z = np.meshgrid(np.arange(nx + 1) * h, np.arange(nz + 1) * h)
    pts = np.c_[x.ravel(), z.ravel()]
    idx = lambda i, j: j * (nx + 1) + i
    tri = []
    for j in range(nz):
        for i in range(nx):
            tri += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    return Mesh(pts, tri)


def _positions(points, P):
    kind, i, j, a, b = P.kind, P.i, P.j, P.a, P.b
    pos = np.where((kind == NODE_VERTEX)[:, None], points[i], a)
    c = kind == NODE_CROSSING
    pi, pj, d = points[i[c]], points[j[c]], b[c] - a[c]
    cr = lambda u, v: u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    pos[c] = pi + (cr(a[c] - pi, d) / cr(pj - pi, d))[:, None] * (pj - pi)
    return pos


def _areas(points, P):
    pos = _positions(points, P)
    nx = pos[P.next]
    t = np.where(P.mask, pos[:, 0] * nx[:, 1] - nx[:, 0] * pos[:, 1], 0.0)
    return 0.5 * np.bincount(P.poly, t, minlength=P.n_polygons)[: P.n_used_polygons]


def _curve_length_in_polygons(points, P):
    pos = _positions(points, P)
    seg = P.mask & P.on_curve
    return float(np.linalg.norm(pos[P.next[seg]] - pos[seg], axis=1).sum())


def _length_inside(points, triangles, curve_pts, closed):
    """Brute force: length of the polyline inside the union of the triangles (clipping)."""
    p = np.asarray(curve_pts, float)
    A = p if closed else p[:-1]
    B = np.roll(p, -1, axis=0) if closed else p[1:]
    c = points[triangles]  # (m, 3, 2)
    total = 0.0
    for a, b in zip(A, B):
        d = b - a
        lo, hi = np.zeros(len(c)), np.ones(len(c))
        for k in range(3):
            u, w = c[:, (k + 1) % 3], c[:, (k + 2) % 3]
            e = w - u
            fa = e[:, 0] * (a[1] - u[:, 1]) - e[:, 1] * (a[0] - u[:, 0])
            fd = e[:, 0] * d[1] - e[:, 1] * d[0]
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a tiny fd: t = +-inf, a bound that never binds
                t = -fa / fd
            lo = np.where(fd > 0, np.maximum(lo, t), lo)
            hi = np.where(fd < 0, np.minimum(hi, t), hi)
            bad = (fd == 0) & (fa <= 0)  # open triangles: a piece along an edge counts nowhere
            hi = np.where(bad, -1.0, hi)
        total += np.linalg.norm(d) * np.clip(hi - lo, 0, None).sum()
    return total


ONE = Mesh(np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]), np.array([[0, 1, 2]]))


@pytest.mark.parametrize(
    "curve, case, area, closing",
    [
        ([[1, -1], [2, 1], [3, -1]], 0, 0.5, [1]),  # enters and leaves through edge (0, 1)
        ([[-1, 1], [5, 1]], 1, 3.5, [1, 0]),  # the thesis's example: two far vertices
        ([[-1.5, 4], [4.5, 0]], 2, 1.5, [1, 2]),  # entry near the shared vertex 2
        ([[1.2, -0.2], [-0.2, 1.2]], 3, 0.5, [0]),  # both nearest: the shared vertex 0
        ([[4.5, 0], [-1.5, 4]], 4, 1.5, [2, 1]),  # exit near the shared vertex 2
    ],
)
def test_cases_0_to_4_single_triangle(curve, case, area, closing):
    P = curve_polygons(ONE, _C(curve))
    assert P.n_used_polygons == 1
    assert P.case[0] == case
    assert P.triangle[0] == 0
    np.testing.assert_allclose(abs(_areas(ONE.points, P)[0]), area, rtol=1e-14)
    m = P.mask
    closing_vertices = P.i[m][(P.kind[m] == NODE_VERTEX)].tolist()
    assert closing_vertices == closing
    n_cross = int((P.kind[m] == NODE_CROSSING).sum())
    assert n_cross == 2


def test_curve_on_edges_gives_zero():
    mesh = _grid()
    # along the grid line z = 2 (leaving the mesh on both sides), then down a column and a diagonal
    curve = _C([[-1.0, 2.0], [3.0, 2.0], [3.0, 1.0], [2.0, 0.0], [2.0, -1.0]])
    P = curve_polygons(mesh, curve)
    assert P.n_used_polygons == 0
    assert np.all(_areas(mesh.points, P) == 0)
    # Every vertex passed along the edges is an event, in curve order (the corner at
    # (3, 2) is a curve point).
    cr = find_crossings(mesh, curve)
    on = cr.kind == NODE_VERTEX
    path = mesh.points[cr.i[on]]
    assert path[:3].tolist() == [[0.0, 2.0], [1.0, 2.0], [2.0, 2.0]]


def test_curve_on_edges_then_into_triangles():
    mesh = _grid()
    curve = _C([[0.0, 2.0], [2.0, 2.0], [3.5, 2.5]])  # along z = 2, then off at vertex (2, 2)
    cr = find_crossings(mesh, curve)
    P = curve_polygons(mesh, curve)
    L = _curve_length_in_polygons(mesh.points, P)
    np.testing.assert_allclose(L, np.hypot(1.5, 0.5), rtol=1e-12)
    # leaves the edge at the curve point on vertex (2, 2): a fixed-point node, from "along an edge"
    e = np.flatnonzero((cr.frm == -2) & (cr.to != -2))
    assert len(e) == 1 and cr.kind[e[0]] == NODE_POINT and cr.i[e[0]] == 1 and cr.to[e[0]] >= 0


def test_curve_through_vertices_no_missing_or_doubled():
    mesh = _grid(6, 6)
    a, b = np.array([0.5, -1.0]), np.array([3.75, 5.5])  # z = 2x - 2: through (1,0), (2,2), (3,4)
    P = curve_polygons(mesh, _C([a, b]))
    tris = P.triangle[: P.n_used_polygons]
    assert len(set(tris.tolist())) == len(tris)  # no triangle twice
    # expected: triangles whose interior the line passes through, within the mesh
    c = mesh.points[mesh.triangles]
    d = b - a
    s = d[0] * (c[..., 1] - a[1]) - d[1] * (c[..., 0] - a[0])
    crossed = np.flatnonzero((s > 0).any(1) & (s < 0).any(1))
    assert sorted(tris.tolist()) == crossed.tolist()
    np.testing.assert_allclose(
        _curve_length_in_polygons(mesh.points, P),
        _length_inside(mesh.points, mesh.triangles, [a, b], False), rtol=1e-12)
    kinds = P.kind[P.mask]
    assert (kinds == NODE_VERTEX).any()


def test_curve_point_on_edge_and_vertex():
    mesh = _grid()
    # (1.5, 1.5) lies on a diagonal, (2, 1) is a vertex
    pts = [[0.25, 1.75], [1.5, 1.5], [2.0, 1.0], [3.5, 0.25]]
    P = curve_polygons(mesh, _C(pts))
    np.testing.assert_allclose(_curve_length_in_polygons(mesh.points, P),
                               _length_inside(mesh.points, mesh.triangles, pts, False), rtol=1e-12)
    tris = P.triangle[: P.n_used_polygons]
    assert len(set(tris.tolist())) == len(tris)


def test_open_end_inside_closes_through_nearest_vertex():
    P = curve_polygons(ONE, _C([[0.5, 0.25], [-1.0, 0.25]]))  # starts inside near vertex 0
    assert P.n_used_polygons == 1
    m = P.mask
    assert P.kind[m].tolist() == [NODE_POINT, NODE_CROSSING, NODE_VERTEX]
    assert P.i[m][2] == 0
    np.testing.assert_allclose(abs(_areas(ONE.points, P)[0]), 0.5 * 0.5 * 0.25)


def test_closed_curve_and_several_meeting_curves(random_mesh):
    mesh = random_mesh(200, 3)
    horizon = _C([[-50, 400], [300, 380], [700, 450], [1050, 420]], name="horizon")
    fault = _C([[500, 100], [520, 300], [300 + 400 * (520 - 300) / 400, 380 + (450 - 380) * (520 - 300) / 400]], name="fault")
    domain = _C([[100, 100], [900, 100], [900, 700], [100, 700]], closed=True, name="domain")
    curves = [horizon, fault, domain]
    P = curve_polygons(mesh, curves)
    for ci, c in enumerate(curves):
        sel = P.mask & P.on_curve & (P.curve[P.poly] == ci)
        pos = _positions(mesh.points, P)
        L = np.linalg.norm(pos[P.next[sel]] - pos[sel], axis=1).sum()
        np.testing.assert_allclose(L, _length_inside(mesh.points, mesh.triangles, c.points, c.closed), rtol=1e-9)
    # the domain curve lies inside: its polygons' curve pieces add up to its perimeter
    assert set(P.curve[: P.n_used_polygons].tolist()) == {0, 1, 2}


def test_curve_outside_is_an_error_naming_it():
    with pytest.raises(ValueError, match="'far away'"):
        curve_polygons(ONE, [_C([[0.5, 0.5], [1, 1]]), _C([[10, 10], [20, 10]], name="far away")])


def test_plain_array_and_padding():
    P = curve_polygons(ONE, np.array([[-1.0, 1.0], [5.0, 1.0]]), min_bucket=8)
    assert P.n_segments == 8 and P.n_polygons == 8
    assert P.mask.sum() == P.n_used_segments and not P.mask[P.n_used_segments:].any()


def test_signature_tracks_structure(random_mesh):
    mesh = random_mesh(300, 1)
    curve = _C([[-10, 333], [1010, 455]])
    P1 = curve_polygons(mesh, curve)
    P2 = curve_polygons((mesh.points + 1e-9, mesh.triangles), curve)
    assert P1.signature() == P2.signature()
    P3 = curve_polygons(mesh, _C([[-10, 533], [1010, 455]]))
    assert P1.signature() != P3.signature()


def test_locate_points_and_neighbours(random_mesh):
    mesh = random_mesh(400, 2)
    rng = np.random.default_rng(0)
    q = rng.uniform([-100, -100], [1100, 900], (500, 2))
    t, kind, _ = locate_points(mesh, q)
    c = mesh.points[mesh.triangles]
    for qq, tt in zip(q, t):
        e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
        # brute-force barycentric test
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        r = qq - c[:, 0]
        l1 = (r[:, 0] * e2[:, 1] - r[:, 1] * e2[:, 0]) / det
        l2 = (e1[:, 0] * r[:, 1] - e1[:, 1] * r[:, 0]) / det
        inside = np.flatnonzero((l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1))
        assert (tt in inside) if len(inside) else tt == -1
    nbr = triangle_neighbours(mesh.triangles)
    for t0 in range(len(nbr)):
        for k in range(3):
            o = nbr[t0, k]
            if o >= 0:
                e = {mesh.triangles[t0, (k + 1) % 3], mesh.triangles[t0, (k + 2) % 3]}
                assert e <= set(mesh.triangles[o].tolist())
    assert (nbr < 0).sum() == len(mesh.boundary_edges())


def test_a_point_across_a_gap_of_a_concave_mesh_is_located():
    """A U-shaped mesh: a fine left arm, a right arm of two large triangles, joined below.
    A point in the right arm near the gap is nearer to 48 centroids of the left arm than
    to its own triangle's, so it is walked to from the left: the walk leaves the mesh
    across the gap, and, the boundary's parity putting the point inside, is walked again
    into the right arm. Points in the gap and outside stay off the mesh."""
    from scipy.spatial import Delaunay

    gx, gz = np.meshgrid(np.linspace(0.0, 1.0, 6), np.linspace(0.0, 10.0, 41))
    left = np.column_stack([gx.ravel(), gz.ravel()])
    right = np.array([[2.0, 0.0], [12.0, 0.0], [12.0, 10.0], [2.0, 10.0]])
    bar = np.array([[0.0, -1.0], [12.0, -1.0]])
    pts = np.vstack([left, right, bar])
    tri = Delaunay(left).simplices.tolist()
    r0 = len(left)
    tri += [[r0, r0 + 1, r0 + 2], [r0, r0 + 2, r0 + 3]]  # the right arm
    b0, b1 = len(left) + 4, len(left) + 5
    bottom = [i for i in range(len(left)) if left[i, 1] == 0.0]  # x = 0 ... 1 along z = 0
    for i, j in zip(bottom[:-1], bottom[1:]):
        tri.append([i, j, b0])  # fans under the left arm
    tri += [[bottom[-1], r0, b0], [r0, b1, b0], [r0, r0 + 1, b1]]
    mesh = Mesh(pts, np.array(tri), orient=True)
    q = np.array([[2.05, 5.0], [2.3, 8.0], [1.5, 5.0], [0.5, 5.0], [13.0, 5.0], [6.0, -0.5]])
    t, kind, _ = locate_points(mesh, q)
    assert (t[[2, 4]] == -1).all()  # the gap, and right of the mesh
    c = mesh.points[mesh.triangles]
    for qq, tt in zip(q, t):
        if tt < 0:
            continue
        e1, e2, r = c[tt, 1] - c[tt, 0], c[tt, 2] - c[tt, 0], qq - c[tt, 0]
        det = e1[0] * e2[1] - e1[1] * e2[0]
        l1, l2 = (r[0] * e2[1] - r[1] * e2[0]) / det, (e1[0] * r[1] - e1[1] * r[0]) / det
        assert l1 >= 0 and l2 >= 0 and l1 + l2 <= 1
    assert (t[[0, 1, 3, 5]] >= 0).all()


_MESHES = {s: _random_delaunay(120, s) for s in range(3)}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2),
    curves=st.lists(
        st.tuples(
            st.lists(st.tuples(st.floats(-150, 1150), st.floats(-150, 950)), min_size=2, max_size=7),
            st.booleans(),
        ),
        min_size=1, max_size=3,
    ),
)
def test_fuzz_random_curves(seed, curves):
    mesh = _MESHES[seed]
    cs = [_C(p, closed=cl and len(p) >= 3) for p, cl in curves]
    lengths = [_length_inside(mesh.points, mesh.triangles, c.points, c.closed) for c in cs]
    try:
        cr = find_crossings(mesh, cs)
        P = curve_polygons(mesh, cs)
    except ValueError as err:
        assert "outside" in str(err) or "distinct points" in str(err)
        return
    pts = mesh.points
    # every crossing lies on its edge
    c = cr.kind == NODE_CROSSING
    pi, pj = pts[cr.i[c]], pts[cr.j[c]]
    x = cr.points[cr.seg_a[cr.seg[c]]] + cr.lam[c][:, None] * (cr.points[cr.seg_b[cr.seg[c]]] - cr.points[cr.seg_a[cr.seg[c]]])
    e = pj - pi
    L = np.linalg.norm(e, axis=1)
    dist = np.abs(e[:, 0] * (x[:, 1] - pi[:, 1]) - e[:, 1] * (x[:, 0] - pi[:, 0])) / L
    assert np.all(dist <= 1e-9 * L)
    mu = ((x - pi) * e).sum(1) / L**2
    assert np.all((mu >= -1e-9) & (mu <= 1 + 1e-9))
    # crossings ordered along each segment
    mid = cr.kind != NODE_POINT
    for s in np.unique(cr.seg[mid]):
        lam = cr.lam[mid & (cr.seg == s)]
        assert np.all(np.diff(lam) > 0)
    # every polygon closed: following next visits all its nodes and comes back
    m = P.mask
    for p in range(P.n_used_polygons):
        nodes = np.flatnonzero(m & (P.poly == p))
        s, seen = nodes[0], []
        for _ in range(len(nodes)):
            seen.append(s)
            s = P.next[s]
        assert s == nodes[0] and sorted(seen) == nodes.tolist()
    assert np.all(P.triangle[: P.n_used_polygons] >= 0)
    # curve length inside crossed triangles = curve length inside the mesh
    total = sum(lengths)
    got = _curve_length_in_polygons(pts, P)
    # a closed curve inside a single triangle has no polygon by design
    for ci, ccv in enumerate(cs):
        if ccv.closed and not (P.curve[: P.n_used_polygons] == ci).any():
            total -= lengths[ci]
    np.testing.assert_allclose(got, total, rtol=1e-9, atol=1e-9)


_GRID = _grid(4, 4)


@settings(max_examples=150, deadline=None)
@given(
    pts=st.lists(st.tuples(st.integers(-2, 10), st.integers(-2, 10)), min_size=2, max_size=7),
    closed=st.booleans(),
)
def test_fuzz_degenerate_curves_on_a_grid(pts, closed):
    """Curve points on a half-unit lattice over a unit grid: through vertices, along edges,
    points on edges, all exact in float64."""
    mesh = _GRID
    p = np.asarray(pts, float) / 2.0
    c = _C(p, closed=closed and len(p) >= 3)
    try:
        P = curve_polygons(mesh, c)
    except ValueError as err:
        assert "outside" in str(err) or "distinct points" in str(err)
        return
    tris = P.triangle[: P.n_used_polygons]
    got = _curve_length_in_polygons(mesh.points, P)
    want = _length_inside(mesh.points, mesh.triangles, c.points, c.closed)
    if c.closed and P.n_used_polygons == 0:
        return
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert np.all(tris >= 0)


def test_curve_weaving_along_the_boundary_terminates():
    # A curve that hugs the mesh's outer edge, crossing it by rounding-sized amounts at
    # boundary vertices (as a snapped domain curve does after trimming).
    mesh = _grid()
    eps = 1e-9
    curve = _C([[-1.0, eps], [1.0, -eps], [2.0, eps], [3.0, -eps], [4.0 + 1e-3, eps], [5.0, 0.5]])
    P = curve_polygons(mesh, curve)
    assert np.all(np.abs(_areas(mesh.points, P)) < 1e-6)


def test_search_mesh_is_kept_per_mesh_and_not_shared_with_a_moved_copy(random_mesh):
    from meshopt_jax._walker import search_mesh

    mesh = random_mesh(200, 4)
    assert search_mesh(mesh) is search_mesh(mesh)
    q = np.random.default_rng(2).uniform([0, 0], [1000, 800], (300, 2))
    t0, _, _ = locate_points(mesh, q)
    # the same triangles moved by (50, 0): a point's triangle there is the one of the point
    # moved back in the first mesh, not what the first mesh's (cached) tree would say
    moved = mesh.with_points(mesh.points + [50.0, 0.0])
    assert search_mesh(moved) is not search_mesh(mesh)
    t1, _, _ = locate_points(moved, q + [50.0, 0.0])
    np.testing.assert_array_equal(t1, t0)
    t2, _, _ = locate_points(moved, q)
    assert (t2 != t0).sum() > 100


def test_compiled_boundary_hits_are_numpys():
    """`Walker.reenter`'s search for where a segment outside the mesh comes back in: the
    compiled one (boxes farther than round-off skipped) gives NumPy's first edge, first
    vertex and their parameters, on random segments, segments through boundary vertices
    (the vertex test's exact zeros), along boundary edges and of zero length."""
    from meshopt_jax._boundary_hits import first_hits
    from meshopt_jax._walker import _first_hits, search_mesh

    rng = np.random.default_rng(9)
    tri = _MESHES[1]
    topo = search_mesh(tri)
    pu, pw, pv = topo.points[topo.bu], topo.points[topo.bw], topo.points[topo.bv]
    lo, hi = topo.points.min(axis=0) - 300.0, topo.points.max(axis=0) + 300.0
    a = rng.uniform(lo, hi, (3000, 2))
    b = rng.uniform(lo, hi, (3000, 2))
    through = pv[rng.integers(0, len(pv), 400)]
    a_v = rng.uniform(lo, hi, (400, 2))
    along = (pu[:50], pw[:50] - pu[:50])
    A = np.vstack([a, a_v, along[0], a[:20]])
    D = np.vstack([b - a, 2.0 * (through - a_v), along[1], np.zeros((20, 2))])
    lam0 = np.r_[np.zeros(3000), rng.uniform(0.0, 0.4, 400), np.zeros(len(along[0]) + 20)]
    want = _first_hits(A, D, lam0, pu, pw, pv)
    got = first_hits(A, D, lam0, pu, pw, pv)
    assert np.isfinite(want[1]).sum() > 500 and np.isfinite(want[3]).sum() > 100
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
