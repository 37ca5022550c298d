import meshio
import numpy as np
import pytest

from meshopt_jax import _energies as energies
from meshopt_jax._errors import MeshoptError
from meshopt_jax._mesh import Mesh, hilbert_index

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
CCW = np.array([[0, 1, 2], [0, 2, 3]])


def test_valid_mesh_is_read_only_and_typed():
    m = Mesh(SQUARE, CCW)
    assert m.points.dtype == np.float64 and m.triangles.dtype == np.int32
    with pytest.raises(ValueError):
        m.points[0, 0] = 5.0


@pytest.mark.parametrize(
    "points, triangles, message",
    [
        (SQUARE, [[0, 1, 4]], r"triangle 0 \[0, 1, 4\] has a vertex index outside \[0, 3\]"),
        (SQUARE, [[0, 1, -1]], r"vertex index outside"),
        (np.r_[SQUARE[:3], [[np.nan, 1.0]]], CCW, r"NaN or inf coordinates; first is vertex 3"),
        (np.r_[SQUARE[:3], [[0.0, np.inf]]], CCW, r"first is vertex 3"),
        (SQUARE, [[0, 1, 2], [1, 2, 0]], r"triangles \[0, 1\] repeat the vertices"),
        (SQUARE, [[0, 2, 1]], r"1 triangles are clockwise; first is triangle 0 \[0, 2, 1\]"),
        (np.r_[SQUARE, [[2.0, 0.0]]], [[0, 1, 4]], r"zero area; first is triangle 0"),
        (SQUARE, [[0, 1, 1]], r"triangle 0 \[0, 1, 1\] repeats a vertex"),
        (SQUARE, [[0.0, 1.0, 2.0]], r"integer indices"),
        (SQUARE[:, :1], CCW, r"points must have shape \(n, 2\)"),
    ],
)
def test_validation_errors_name_the_offender(points, triangles, message):
    with pytest.raises(ValueError, match=message):
        Mesh(points, triangles)


def test_orient_flips_clockwise_triangles():
    m = Mesh(SQUARE, [[0, 2, 1], [0, 2, 3]], orient=True)
    assert m.triangles[0].tolist() == [0, 1, 2]


def test_fixed_mask_shape_is_checked():
    with pytest.raises(ValueError, match=r"fixed must have shape \(4,\)"):
        Mesh(SQUARE, CCW, fixed=[True, False])


def test_boundary_of_a_square():
    m = Mesh(SQUARE, CCW)
    assert len(m.edges()) == 5
    assert len(m.boundary_edges()) == 4
    assert m.boundary_vertices().all()


def test_hilbert_index_is_a_bijection_on_a_grid():
    g = np.stack(np.meshgrid(np.arange(8), np.arange(8)), -1).reshape(-1, 2).astype(float)
    d = hilbert_index(g, order=3)
    assert sorted(d.tolist()) == list(range(64))
    # Consecutive cells along the curve are grid neighbours.
    path = g[np.argsort(d)]
    assert np.all(np.abs(np.diff(path, axis=0)).sum(axis=1) == 1)


def test_reorder_is_a_permutation_and_keeps_energies(random_mesh):
    mesh = random_mesh(400, seed=3)
    rng = np.random.default_rng(0)
    scl = rng.uniform(20, 60, mesh.n_triangles)
    new, pp, tp = mesh.reorder()
    assert sorted(pp.tolist()) == list(range(mesh.n_points))
    assert sorted(tp.tolist()) == list(range(mesh.n_triangles))
    np.testing.assert_array_equal(new.points, mesh.points[pp])
    # Each new triangle is the old one, renumbered and possibly rotated.
    old = np.sort(pp[new.triangles], axis=1)
    np.testing.assert_array_equal(old, np.sort(mesh.triangles[tp], axis=1))
    f_old = energies.size_energy(mesh.points, mesh.triangles, scl)
    f_new = energies.size_energy(new.points, new.triangles, scl[tp])
    np.testing.assert_allclose(f_new, f_old, rtol=1e-13)
    np.testing.assert_allclose(
        energies.shape_energy(new.points, new.triangles),
        energies.shape_energy(mesh.points, mesh.triangles),
        rtol=1e-13,
    )


def test_meshio_round_trip(tmp_path, random_mesh):
    mesh = random_mesh(100)
    path = tmp_path / "m.vtu"
    meshio.write(path, mesh.to_meshio())
    back = Mesh.from_file(path)
    np.testing.assert_array_equal(back.points, mesh.points)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)


def test_mesh_is_a_pytree(random_mesh):
    import jax

    mesh = random_mesh(50)
    leaves = jax.tree_util.tree_leaves(mesh)
    assert len(leaves) == 2  # fixed is None
    moved = jax.tree_util.tree_map(lambda x: x, mesh)
    np.testing.assert_array_equal(moved.points, mesh.points)


def test_host_radius_ratio_matches_the_jax_one(random_mesh):
    from meshopt_jax import _geometry as geometry
    from meshopt_jax._mesh import radius_ratios_host

    mesh = random_mesh(200, seed=5)
    np.testing.assert_allclose(
        radius_ratios_host(mesh.points, mesh.triangles),
        geometry.radius_ratio(geometry.corners(mesh.points, mesh.triangles)),
        rtol=1e-12,
    )
    flipped = mesh.triangles[:, [0, 2, 1]]
    assert (radius_ratios_host(mesh.points, flipped) < 0).all()


def test_compiled_areas_and_ratios_give_the_numpy_doubles(monkeypatch):
    """Large arrays go to `_triangle_measures`: the same doubles as the NumPy expressions,
    inverted and degenerate triangles included (the JAX check above covers the formula)."""
    from meshopt_jax import _mesh
    from meshopt_jax._triangle_measures import radius_ratios, signed_areas

    rng = np.random.default_rng(3)
    p = rng.uniform(0.0, 1e3, (400, 2))
    p[7] = p[3]  # a zero-length edge
    tri = rng.integers(0, 400, (5000, 3)).astype(np.int32)
    tri[0] = [3, 7, 11]
    monkeypatch.setattr(_mesh, "_COMPILED_MIN", 10**9)  # NumPy at any size
    q_np, s_np = _mesh.radius_ratios_host(p, tri), _mesh.signed_areas_host(p, tri)
    assert (q_np < 0).any() and q_np[0] == 0.0
    np.testing.assert_array_equal(radius_ratios(p, tri), q_np)
    np.testing.assert_array_equal(signed_areas(p, tri), s_np)
    monkeypatch.setattr(_mesh, "_COMPILED_MIN", 1)  # compiled at any size, through the host functions
    np.testing.assert_array_equal(_mesh.radius_ratios_host(p, tri), q_np)
    np.testing.assert_array_equal(_mesh.signed_areas_host(p, tri), s_np)


def test_compiled_interior_edges_are_numpy_s_in_its_order(monkeypatch, random_mesh):
    """The counting sorts give `interior_edges`'s pairs in its order, on a mesh and on
    random triples, whose edges repeat two, three and more times (a pair per consecutive two)."""
    from meshopt_jax import _mesh
    from meshopt_jax._triangle_measures import interior_edges

    rng = np.random.default_rng(4)
    for tri in (np.asarray(random_mesh(300, seed=1).triangles), rng.integers(0, 40, (3000, 3)).astype(np.int32)):
        monkeypatch.setattr(_mesh, "_COMPILED_MIN", 10**9)  # NumPy
        expected = _mesh.interior_edges(tri)
        monkeypatch.setattr(_mesh, "_COMPILED_MIN", 1)  # compiled, through the host function
        through = _mesh.interior_edges(tri)
        assert len(expected[0]) > 0
        for got in (interior_edges(tri), through):
            for a, b in zip(got, expected):
                np.testing.assert_array_equal(a, b)


def test_compiled_angle_deficits_give_the_numpy_doubles(monkeypatch, random_mesh):
    """`angle_deficits` from the compiled loops (NumPy's arctan2 between them): the same
    doubles as the NumPy expression, with and without regions, on a mesh and on random
    triples (zero-length edges, inverted triangles); on the mesh each inner vertex's value
    is its angle sum, 2 pi, over 60 degrees less its triangle count."""
    from meshopt_jax import _mesh
    from meshopt_jax._triangle_measures import angle_deficits

    rng = np.random.default_rng(7)
    mesh = random_mesh(400, seed=3)
    p = rng.uniform(0.0, 1e3, (300, 2))
    p[5] = p[9]
    cases = [(mesh.points, np.asarray(mesh.triangles), mesh.n_points),
             (p, rng.integers(0, 300, (4000, 3)), 300)]
    for pts, tri, n in cases:
        region = rng.integers(0, 3, len(tri))
        for reg, nr in ((None, 1), (region, 3)):
            monkeypatch.setattr(_mesh, "_COMPILED_MIN", 10**9)  # NumPy
            expected = _mesh.angle_deficits(pts, tri, n, reg, nr)
            monkeypatch.setattr(_mesh, "_COMPILED_MIN", 1)  # compiled, through the host function
            np.testing.assert_array_equal(_mesh.angle_deficits(pts, tri, n, reg, nr), expected)
            np.testing.assert_array_equal(angle_deficits(pts, tri, n, reg, nr), expected)
    inner = np.setdiff1d(np.arange(mesh.n_points), mesh.boundary_vertices().nonzero()[0])
    count = np.bincount(np.asarray(mesh.triangles).ravel(), minlength=mesh.n_points)
    np.testing.assert_allclose(angle_deficits(mesh.points, mesh.triangles, mesh.n_points)[inner],
                               6.0 - count[inner], atol=1e-9)


def test_compiled_repeated_triangle_check_against_a_set_of_vertex_triples(monkeypatch, random_mesh):
    """`any_repeated` says whether two triangles share their three vertices, in any order,
    as a set of sorted triples does; and a large Mesh refuses a repeat with the same
    message as NumPy's check."""
    from meshopt_jax import _mesh
    from meshopt_jax._triangle_measures import any_repeated

    rng = np.random.default_rng(6)
    mesh = random_mesh(300, seed=2)
    tri = np.asarray(mesh.triangles)
    assert not any_repeated(tri, mesh.n_points)
    for _ in range(20):
        t = rng.integers(0, 60, (rng.integers(2, 80), 3))
        t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])]
        brute = len({tuple(sorted(r)) for r in t.tolist()}) < len(t)
        assert any_repeated(t, 60) == brute
    twice = np.vstack([tri, tri[17][[2, 0, 1]]])
    assert any_repeated(twice, mesh.n_points)
    messages = []
    for threshold in (10**9, 1):  # NumPy, then compiled
        monkeypatch.setattr(_mesh, "_COMPILED_MIN", threshold)
        with pytest.raises(MeshoptError, match="repeat the vertices") as err:
            Mesh(mesh.points, twice)
        messages.append(str(err.value))
        Mesh(mesh.points, tri)
    assert messages[0] == messages[1] and f"[17, {len(tri)}]" in messages[0]


# --------------------------------------------------------------------------- connectivity
# Each cached table against a brute-force computation over all triangle pairs / vertices.


def _brute_pairs(tri):
    """{(t, k): (t2, k2)}: edge k of t (corner k to k + 1) is edge k2 of t2, by scanning."""
    out = {}
    for t, a in enumerate(tri.tolist()):
        for k in range(3):
            e = {a[k], a[(k + 1) % 3]}
            for t2, b in enumerate(tri.tolist()):
                for k2 in range(3):
                    if t2 != t and {b[k2], b[(k2 + 1) % 3]} == e:
                        out[(t, k)] = (t2, k2)
    return out


def test_interior_edges_match_a_brute_force_scan(random_mesh):
    from meshopt_jax._mesh import interior_edges

    mesh = random_mesh(40, seed=7)
    pairs = _brute_pairs(mesh.triangles)
    t1, k1, t2, k2 = mesh.interior_edges()
    assert len(t1) == len(pairs) // 2 == len(mesh.edges()) - len(mesh.boundary_edges())
    got = {}
    for a, b, c, d in zip(t1.tolist(), k1.tolist(), t2.tolist(), k2.tolist()):
        assert a < c  # each edge once, lower triangle first
        got[(a, b)], got[(c, d)] = (c, d), (a, b)
    assert got == pairs
    for x, y in zip(interior_edges(np.asarray(mesh.triangles, dtype=np.int64)), (t1, k1, t2, k2)):
        np.testing.assert_array_equal(x, y)


def test_neighbours_match_a_brute_force_scan(random_mesh):
    from meshopt_jax._mesh import triangle_neighbours

    mesh = random_mesh(40, seed=8)
    tri = mesh.triangles.tolist()
    nbr = mesh.neighbours()
    assert nbr.shape == (mesh.n_triangles, 3)
    for t, a in enumerate(tri):
        for k in range(3):
            # edge k is opposite corner k
            e = {a[(k + 1) % 3], a[(k + 2) % 3]}
            across = [t2 for t2, b in enumerate(tri) if t2 != t and e <= set(b)]
            assert nbr[t, k] == (across[0] if across else -1)
    np.testing.assert_array_equal(triangle_neighbours(mesh.triangles), nbr)
    assert (nbr < 0).sum() == len(mesh.boundary_edges())


def test_vertex_triangles_match_a_brute_force_scan(random_mesh):
    from meshopt_jax._mesh import vertex_triangles

    mesh = random_mesh(40, seed=9)
    start, ids = mesh.vertex_triangles()
    assert start.shape == (mesh.n_points + 1,) and start[-1] == 3 * mesh.n_triangles
    for v in range(mesh.n_points):
        expected = [t for t, a in enumerate(mesh.triangles.tolist()) if v in a]
        assert ids[start[v] : start[v + 1]].tolist() == expected
    for x, y in zip(vertex_triangles(mesh.triangles, mesh.n_points), (start, ids)):
        np.testing.assert_array_equal(x, y)


def test_connectivity_is_cached_read_only_and_survives_with_points(random_mesh):
    mesh = random_mesh(60, seed=10)
    nbr, csr, edges = mesh.neighbours(), mesh.vertex_triangles(), mesh.interior_edges()
    assert mesh.neighbours() is nbr and mesh.vertex_triangles() is csr and mesh.interior_edges() is edges
    with pytest.raises(ValueError):
        nbr[0, 0] = 5
    moved = mesh.with_points(mesh.points * 2.0)
    assert moved.neighbours() is nbr and moved.vertex_triangles() is csr
    # a fresh Mesh on the same triangles computes equal tables of its own
    fresh = Mesh(mesh.points, mesh.triangles)
    assert fresh.neighbours() is not nbr
    np.testing.assert_array_equal(fresh.neighbours(), nbr)


def test_connectivity_of_an_empty_mesh():
    mesh = Mesh(SQUARE, np.zeros((0, 3), dtype=np.int64))
    assert all(len(x) == 0 for x in mesh.interior_edges())
    assert mesh.neighbours().shape == (0, 3)
    start, ids = mesh.vertex_triangles()
    assert start.tolist() == [0, 0, 0, 0, 0] and len(ids) == 0


def test_validation_raises_the_package_error():
    from meshopt_jax._errors import MeshoptError

    with pytest.raises(MeshoptError, match="clockwise"):
        Mesh(SQUARE, [[0, 2, 1]])
