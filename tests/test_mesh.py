import meshio
import numpy as np
import pytest

from meshopt_jax import _energies as energies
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
