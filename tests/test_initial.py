"""Tests for the initial size-adapted mesh (meshopt_jax/_initial.py, _seeding.py).

``OFF`` is the thesis's start (no vertices seeded on the curves), which most tests here
check; `initial_mesh`'s default, like the main job's, seeds them.
"""

import logging

import numpy as np
import pytest

from meshopt_jax import examples, _geometry as geometry
from meshopt_jax._curves import Curve
from meshopt_jax._initial import initial_mesh, size_adapted_mesh
from meshopt_jax._errors import MeshoptError
from meshopt_jax._mesh import Mesh, signed_areas_host
from meshopt_jax._options import InitialMeshOptions
from meshopt_jax._sizing import VelocityModel, expected_triangles, size_field

OFF = InitialMeshOptions(on_curves=False)


def host_quality(points, triangles, scl_fn):
    """q = 2 di / do and di / scl (scl at the centroid), NumPy, per triangle."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    s = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
    l1, l2, l3 = (np.linalg.norm(u - v, axis=1) for u, v in ((b, a), (c, b), (a, c)))
    di = 4 * s / (l1 + l2 + l3)
    do = l1 * l2 * l3 / (2 * s)
    return s, 2 * di / do, di / scl_fn((a + b + c) / 3)


def box_polygon(box):
    return np.array([[box[0], box[2]], [box[1], box[2]], [box[1], box[3]], [box[0], box[3]]])


@pytest.fixture(scope="module", params=examples.names())
def built(request):
    ex = examples.load(request.param)
    mesh = initial_mesh(
        ex.model, ex.curves, scaleref=ex.scaleref, options=InitialMeshOptions(padding=ex.padding, on_curves=False)
    )
    return ex, mesh


def test_quality_bars_on_builtin_models(built):
    ex, mesh = built
    field = size_field(ex.model, scaleref=ex.scaleref)
    area, q, ratio = host_quality(mesh.points, mesh.triangles, field.sample)
    assert area.min() > 0, "inverted or zero-area triangles"
    assert q.min() >= 0.5
    assert q.mean() >= 0.95
    assert 0.9 <= np.median(ratio) <= 1.1
    assert np.mean((ratio >= 0.75) & (ratio <= 1.25)) >= 0.9
    expected = expected_triangles(field, box_polygon(ex.box))
    assert abs(len(mesh.triangles) / expected - 1) <= 0.15


def test_covers_padded_box_and_fixes_its_sides(built):
    ex, mesh = built
    xmin, xmax, zmin, zmax = ex.box
    p = mesh.points
    np.testing.assert_allclose([p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()], ex.box, atol=1e-9)
    # Every triangle counter-clockwise with a positive area: Mesh() re-validates (indices,
    # repeats, zero areas) and with orient=True would flip any clockwise one.
    assert (signed_areas_host(p, mesh.triangles) > 0).all()
    np.testing.assert_array_equal(Mesh(p, mesh.triangles, orient=True).triangles, mesh.triangles)
    assert len(np.unique(mesh.triangles)) == len(p)  # every vertex used
    s, _, _ = host_quality(p, mesh.triangles, lambda x: np.ones(len(x)))
    np.testing.assert_allclose(s.sum(), (xmax - xmin) * (zmax - zmin), rtol=1e-9)
    assert mesh.fixed is not None
    np.testing.assert_array_equal(mesh.fixed, mesh.boundary_vertices())
    on_side = np.isclose(p[:, 0], xmin) | np.isclose(p[:, 0], xmax) | np.isclose(p[:, 1], zmin) | np.isclose(p[:, 1], zmax)
    np.testing.assert_array_equal(mesh.fixed, on_side)
    for corner in box_polygon(ex.box):
        assert np.any(np.all(p == corner, axis=1)), f"corner {corner} missing"


def test_deterministic_for_a_seed():
    ex = examples.load("model1")
    a = initial_mesh(ex.model, ex.curves, scaleref=2 * ex.scaleref, options=InitialMeshOptions(seed=3, on_curves=False))
    b = initial_mesh(ex.model, ex.curves, scaleref=2 * ex.scaleref, options=InitialMeshOptions(seed=3, on_curves=False))
    c = initial_mesh(ex.model, ex.curves, scaleref=2 * ex.scaleref, options=InitialMeshOptions(seed=4, on_curves=False))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.triangles, b.triangles)
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_meshio_round_trip(tmp_path):
    ex = examples.load("model1")
    mesh = initial_mesh(ex.model, ex.curves, scaleref=2 * ex.scaleref, options=OFF)
    path = tmp_path / "initial.vtu"
    mesh.to_meshio().write(path)
    back = Mesh.from_file(path)
    np.testing.assert_allclose(back.points, mesh.points)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    # a clockwise copy comes back counter-clockwise through orient=True
    flipped = Mesh(mesh.points, mesh.triangles[:, ::-1], orient=True)
    area, _, _ = host_quality(flipped.points, flipped.triangles, lambda x: np.ones(len(x)))
    assert area.min() > 0


def test_core_on_a_synthetic_contrast():
    # 1500 m/s above a sine curve, 2000-3500 m/s below: a size jump of 4/3 at the curve
    def scl(p):
        zs = 1500 + 300 * np.sin(2 * np.pi * p[:, 0] / 4000)
        vp = np.where(p[:, 1] > zs, 2000 + 1500 * np.clip((p[:, 1] - zs) / (4000 - zs), 0, 1), 1500.0)
        return 42.0 * vp / 1500

    box = (0.0, 10000.0, 0.0, 4000.0)
    events = []
    p, t = size_adapted_mesh(scl, box, seed=1, progress=lambda *a: events.append(a))
    assert p.dtype == np.float64 and t.dtype == np.int32
    area, q, ratio = host_quality(p, t, scl)
    assert area.min() > 0 and q.min() >= 0.5 and q.mean() >= 0.95
    assert 0.9 <= np.median(ratio) <= 1.1
    assert {e[0] for e in events} == {"points", "smooth", "done"}
    assert len(np.unique(t)) == len(p)  # every vertex used


def test_logger_progress(caplog):
    ex = examples.load("model1")
    log = logging.getLogger("meshopt_jax.test_initial")
    with caplog.at_level(logging.INFO, logger=log.name):
        initial_mesh(ex.model, ex.curves, scaleref=3 * ex.scaleref, options=OFF, progress=log)
    assert any("initial mesh: done" in r.getMessage() for r in caplog.records)


def test_quiet_by_default(caplog, capsys):
    ex = examples.load("model1")
    with caplog.at_level(logging.DEBUG):
        initial_mesh(ex.model, ex.curves, scaleref=3 * ex.scaleref, options=OFF)
    assert not caplog.records
    assert capsys.readouterr().out == ""


def _model():
    return VelocityModel(np.full((11, 21), 2000.0), (100.0, 100.0))


def _square(lo=200.0, hi=800.0):
    return Curve(np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]]), closed=True, name="domain")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(scaleref=0.0), "scaleref must be a positive"),
        (dict(scaleref=-5.0), "scaleref must be a positive"),
        (dict(scaleref=float("nan")), "scaleref must be a positive"),
        (dict(scaleref=50.0, padding=-1.0), "padding must be a finite number >= 0"),
        (dict(scaleref=50.0, seed=-1), "seed must be an integer >= 0"),
        (dict(scaleref=50.0, options="fast"), "options must be an InitialMeshOptions"),
        (dict(), "exactly one of scaleref"),
        (dict(scaleref=0.2), "triangles, more than the limit"),
        (dict(scaleref=50.0, size=1.0), "exactly one of scaleref"),
    ],
)
def test_bad_inputs(kwargs, match):
    kwargs = dict(kwargs)
    opts = {k: kwargs.pop(k) for k in ("padding", "seed") if k in kwargs}
    with pytest.raises(MeshoptError, match=match):
        kwargs.setdefault("options", InitialMeshOptions(on_curves=False, **opts))
        initial_mesh(_model(), [_square()], **kwargs)


def test_curve_outside_model():
    outside = Curve(np.array([[100.0, 100.0], [2500.0, 100.0], [2500.0, 800.0]]), closed=True, name="domain")
    with pytest.raises(ValueError, match="outside the velocity model"):
        initial_mesh(_model(), [outside], scaleref=50.0)
    horizon = Curve(np.array([[100.0, 500.0], [1900.0, 1500.0]]), name="horizon")
    with pytest.raises(ValueError, match="'horizon'.*outside the velocity model"):
        initial_mesh(_model(), [_square(), horizon], scaleref=50.0)


def test_no_closed_domain_curve():
    horizon = Curve(np.array([[100.0, 500.0], [1900.0, 500.0]]), name="horizon")
    with pytest.raises(MeshoptError, match="no closed domain curve"):
        initial_mesh(_model(), [horizon], scaleref=50.0)


def test_size_field_instead_of_scaleref():
    field = size_field(_model(), scaleref=60.0)
    mesh = initial_mesh(_model(), _square(), size=field, options=InitialMeshOptions(padding=0.0, on_curves=False))
    np.testing.assert_allclose(np.ptp(mesh.points, axis=0), [600.0, 600.0])
    _, q, ratio = host_quality(mesh.points, mesh.triangles, field.sample)
    assert q.min() >= 0.5 and 0.9 <= np.median(ratio) <= 1.1


def test_large_count_allowed_only_on_request():
    with pytest.raises(MeshoptError, match="allow_large"):
        initial_mesh(_model(), [_square()], scaleref=50.0, options=InitialMeshOptions(max_triangles=10, on_curves=False))
    large = InitialMeshOptions(max_triangles=10, allow_large=True, on_curves=False)
    mesh = initial_mesh(_model(), [_square()], scaleref=50.0, options=large)
    assert len(mesh.triangles) > 10


def test_on_curves_puts_fixed_vertices_on_every_curve():
    from meshopt_jax import _sizing as sizing

    ex = examples.load("model2")
    size = sizing.size_field(ex.model, scaleref=ex.scaleref)
    mesh = initial_mesh(ex.model, ex.curves, size=size)  # the default seeds the curves
    plain = initial_mesh(ex.model, ex.curves, size=size, options=OFF)
    for c in ex.curves:
        d = c.project(mesh.points).distance
        on = d < 1e-9
        # About one vertex per local edge length along the curve, all of them fixed.
        h = np.sqrt(3) * size.sample(c.points).mean()
        assert on.sum() >= 0.7 * c.length / h
        assert mesh.fixed[on].all()
        d0 = c.project(plain.points).distance
        assert (d0 < 1e-9).sum() < 0.2 * on.sum()
    q = np.asarray(geometry.radius_ratio(geometry.corners(mesh.points, mesh.triangles)))
    assert q.min() > 0 and q.mean() > 0.94
    # A vertex on every corner of the domain and every end of an interface, and no
    # crowding next to them (seeds are evenly spread between corners).
    for c in ex.curves:
        keys = c.points[c.corners()] if c.closed else c.points[[0, -1]]
        d = np.linalg.norm(mesh.points[None, :, :] - keys[:, None, :], axis=2)
        assert (d.min(axis=1) < 1e-9).all(), c.name
        h = np.sqrt(3) * size.sample(keys)
        assert (np.sort(d, axis=1)[:, 1] > 0.5 * h).all(), c.name


def test_options_reach_the_smoother():
    # No smoothing steps at all: the banded lattices as they are, a different mesh.
    raw = InitialMeshOptions(iterations=0, delaunay_iterations=0, on_curves=False)
    a = initial_mesh(_model(), [_square()], scaleref=50.0, options=raw)
    b = initial_mesh(_model(), [_square()], scaleref=50.0, options=OFF)
    assert a.points.shape != b.points.shape or not np.array_equal(a.points, b.points)
    assert (signed_areas_host(a.points, a.triangles) > 0).all()



# --------------------------------------------------------------------------- the fast paths


def _canon(tri):
    return np.unique(np.sort(np.asarray(tri), axis=1), axis=0)


def _box_points(rng, n_side=12, n_inner=300):
    """Points of the unit box: the corners, points on the sides, jittered interior points."""
    t = np.linspace(0.0, 1.0, n_side + 1)[1:-1]
    sides = np.concatenate([np.c_[t, 0 * t], np.c_[t, 0 * t + 1], np.c_[0 * t, t], np.c_[0 * t + 1, t]])
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    m = int(np.sqrt(n_inner))
    i, j = np.meshgrid(np.arange(m), np.arange(m))
    inner = np.c_[(i + 0.5 * (j % 2)).ravel(), j.ravel() * np.sqrt(3) / 2] / m * 0.85 + 0.06
    inner += 0.15 / m * rng.standard_normal(inner.shape)  # well spaced, not degenerate
    return np.concatenate([corners, sides, inner]), len(corners) + len(sides)


def test_flip_repair_gives_qhulls_triangles_after_small_moves():
    from meshopt_jax._delaunay import repair, triangulate

    rng = np.random.default_rng(5)
    p, nfixed = _box_points(rng)
    tri = triangulate(p)
    q = p.copy()
    q[nfixed:] += 0.006 * rng.standard_normal((len(p) - nfixed, 2))  # moves that turn no triangle over
    assert (signed_areas_host(q, tri) > 0).all()
    fixed = repair(q, tri)
    assert fixed is not None
    assert not np.array_equal(_canon(tri), _canon(triangulate(q)))  # the moves did change the Delaunay
    np.testing.assert_array_equal(_canon(fixed), _canon(triangulate(q)))
    assert (signed_areas_host(q, fixed) > 0).all()


def test_compiled_neighbours_and_edges_match_the_mesh_adjacency():
    from meshopt_jax._delaunay import triangulate
    from meshopt_jax._lawson import mesh_edges, neighbours
    from meshopt_jax._mesh import triangle_neighbours

    p, _ = _box_points(np.random.default_rng(9))
    tri = triangulate(p)
    nbr = neighbours(tri, len(p))
    # edge k (corner k -> k + 1) is the one opposite corner k + 2
    np.testing.assert_array_equal(nbr, triangle_neighbours(tri)[:, [2, 0, 1]])
    edges = {tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for t in tri for i in range(3)}
    got = mesh_edges(tri, nbr)
    assert len(got) == len(edges) and set(map(tuple, got.tolist())) == edges


def test_inserted_delaunay_is_qhulls_in_general_position():
    from meshopt_jax._delaunay import triangulate
    from meshopt_jax._lawson import insert_delaunay, lawson_flips, neighbours

    rng = np.random.default_rng(11)
    # a box's corners, points at random places on its sides and inside: no four cocircular
    t = rng.random((4, 30))
    sides = np.concatenate([np.c_[t[0], 0 * t[0]], np.c_[t[1], 0 * t[1] + 1], np.c_[0 * t[2], t[2]], np.c_[0 * t[3] + 1, t[3]]])
    p = np.concatenate([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], sides, rng.random((2000, 2))])
    got = insert_delaunay(p)
    assert (signed_areas_host(p, got) > 0).all()
    np.testing.assert_allclose(signed_areas_host(p, got).sum(), 1.0, rtol=1e-12)
    np.testing.assert_array_equal(_canon(got), _canon(triangulate(p)))
    # a hexagonal lattice has ties only between equal choices: still a Delaunay tiling
    lattice, _ = _box_points(rng, n_side=20, n_inner=900)
    tiled = insert_delaunay(lattice)
    assert len(tiled) == len(triangulate(lattice))
    np.testing.assert_allclose(signed_areas_host(lattice, tiled).sum(), 1.0, rtol=1e-12)
    x, z = np.ascontiguousarray(lattice[:, 0]), np.ascontiguousarray(lattice[:, 1])
    assert lawson_flips(x, z, tiled.copy(), neighbours(tiled, len(lattice)), 1e-12, 100) == 0  # no edge to flip


def test_flip_repair_refuses_a_turned_over_triangle():
    from meshopt_jax._delaunay import repair, triangulate

    rng = np.random.default_rng(6)
    p, nfixed = _box_points(rng)
    tri = triangulate(p)
    q = p.copy()
    q[nfixed:] += 0.05 * rng.standard_normal((len(p) - nfixed, 2))
    assert (signed_areas_host(q, tri) <= 0).any()
    assert repair(q, tri) is None


def test_removing_vertices_gives_qhulls_triangles_of_the_rest():
    from meshopt_jax._delaunay import remove_vertices, triangulate

    rng = np.random.default_rng(7)
    p, nfixed = _box_points(rng)
    gone = np.zeros(len(p), bool)
    gone[nfixed + rng.choice(len(p) - nfixed, 12, replace=False)] = True
    gone[nfixed : nfixed + 2] = True  # two more, likely neighbours of others
    out = remove_vertices(p, triangulate(p), gone)
    keep = np.flatnonzero(~gone)
    np.testing.assert_array_equal(_canon(out), _canon(keep[triangulate(p[keep])]))
    assert not np.isin(out, np.flatnonzero(gone)).any()


def _reference_step(p, hp, src, dst, box, fscale=1.2, deltat=0.2):
    """Persson & Strang's step, bar by bar in Python (force on src), box sides sliding."""
    L = np.array([np.linalg.norm(p[s] - p[d]) for s, d in zip(src, dst)])
    hb = np.array([0.5 * (hp[s] + hp[d]) for s, d in zip(src, dst)])
    L0 = hb * fscale * np.sqrt(np.sum(L**2) / np.sum(hb**2))
    d = np.zeros_like(p)
    for e, (s, t) in enumerate(zip(src, dst)):
        d[s] += deltat * max(L0[e] - L[e], 0.0) / L[e] * (p[s] - p[t])
    d[np.isclose(p[:, 0], box[0]) | np.isclose(p[:, 0], box[1]), 0] = 0.0
    d[np.isclose(p[:, 1], box[2]) | np.isclose(p[:, 1], box[3]), 1] = 0.0
    return np.clip(p + d, [box[0], box[2]], [box[1], box[3]])


def test_distmesh_steps_match_a_bar_by_bar_reference():
    from meshopt_jax._bar_steps import bar_step
    from meshopt_jax._delaunay import triangulate
    from meshopt_jax._initial import _edge_bars, _knn_bars
    from meshopt_jax._lawson import neighbours

    rng = np.random.default_rng(8)
    p, _ = _box_points(rng, n_side=5, n_inner=40)
    p = p * [300.0, 200.0] + [1000.0, 500.0]
    box = (1000.0, 1300.0, 500.0, 700.0)
    hp = 25.0 + 10.0 * rng.random(len(p))
    free = np.zeros(len(p), bool)
    t = triangulate(p)
    for indptr, idx in (_knn_bars(p, 6), _edge_bars(t, neighbours(t, len(p)), len(p))):
        src = np.repeat(np.arange(len(p)), np.diff(indptr))
        want = _reference_step(p, hp, src, idx, box)
        got, move, far = bar_step(p, hp, indptr, idx, free, box, 1e-9, p, 0.25)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert np.abs(want - p).max() > 1.0  # the step does move vertices
        u = np.linalg.norm(want - p, axis=1)
        assert far == np.count_nonzero(u > 0.25 * hp)
        np.testing.assert_allclose(move, np.max(u / hp), rtol=1e-9)
        # pinned vertices stay where they are, the others as before
        pinned = rng.random(len(p)) < 0.3
        held, _, _ = bar_step(p, hp, indptr, idx, pinned, box, 1e-9, p, 0.25)
        np.testing.assert_array_equal(held[pinned], p[pinned])
        np.testing.assert_allclose(held[~pinned], want[~pinned], rtol=0, atol=1e-9)
    # the edge bars are each triangle edge once from each end
    indptr, idx = _edge_bars(t, neighbours(t, len(p)), len(p))
    pairs = {(int(s), int(d)) for s, d in zip(np.repeat(np.arange(len(p)), np.diff(indptr)), idx)}
    edges = {(int(t[k, i]), int(t[k, (i + 1) % 3])) for k in range(len(t)) for i in range(3)}
    assert pairs == edges | {(d, s) for s, d in edges}


def test_the_mesh_does_not_depend_on_the_number_of_threads():
    import numba

    def scl(p):
        return 20.0 + 0.01 * p[:, 0]

    box = (0.0, 2000.0, 0.0, 1000.0)
    many = size_adapted_mesh(scl, box, seed=2)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = size_adapted_mesh(scl, box, seed=2)
    finally:
        numba.set_num_threads(before)
    for a, b in zip(many, one):
        np.testing.assert_array_equal(a, b)


def test_compiled_bilinear_gives_the_host_doubles():
    from meshopt_jax._bar_steps import bilinear
    from meshopt_jax._grid import bilinear_host

    rng = np.random.default_rng(3)
    values = rng.random((7, 11)) * 100
    pts = rng.random((500, 2)) * [14.0, 9.0] - [2.0, 1.5]  # inside and outside the grid
    np.testing.assert_array_equal(bilinear(values, (0.5, -0.25), (1.1, 1.2), pts), bilinear_host(values, (0.5, -0.25), (1.1, 1.2), pts))


def test_the_flip_repairs_give_the_mesh_that_qhull_everywhere_gives(monkeypatch):
    # The same run with every Delaunay from Qhull (the repairs refused): the same mesh.
    from meshopt_jax import _initial as initial

    ex = examples.load("model2")
    size = size_field(ex.model, scaleref=ex.scaleref / 2)  # a size with crowded side vertices
    used = []
    monkeypatch.setattr(initial, "INSERT_MIN_POINTS", 0)  # the insertion at this size too
    for name in ("repair", "remove_vertices", "insert_delaunay"):
        real = getattr(initial, name)
        monkeypatch.setattr(initial, name, lambda *a, _f=real, _n=name, **k: used.append(_n) or _f(*a, **k))
    # 50 + 15 steps: at the default 200 + 60 no side vertex is crowded by the last Delaunay
    steps = InitialMeshOptions(iterations=50, delaunay_iterations=15)
    fast = initial_mesh(ex.model, ex.curves, size=size, options=steps)
    assert {"repair", "remove_vertices", "insert_delaunay"} <= set(used)  # the fast paths ran
    monkeypatch.setattr(initial, "insert_delaunay", lambda *a, **k: None)
    monkeypatch.setattr(initial, "repair", lambda *a, **k: None)
    monkeypatch.setattr(initial, "remove_vertices", lambda *a, **k: None)
    slow = initial_mesh(ex.model, ex.curves, size=size, options=steps)
    np.testing.assert_allclose(fast.points, slow.points, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(fast.triangles, slow.triangles)
