import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from meshopt_jax import _energies as energies, _reference as reference
from meshopt_jax._mesh import Mesh


def _scl(mesh, seed=0):
    return np.random.default_rng(seed).uniform(30.0, 80.0, mesh.n_triangles)


def _central_difference(f, x, i, h):
    e = np.zeros_like(x)
    e.flat[i] = h
    return (f(x + e) - f(x - e)) / (2 * h)


@pytest.mark.parametrize("seed", [0, 1])
def test_autodiff_matches_finite_differences(random_mesh, seed):
    mesh = random_mesh(300, seed=seed)
    scl = _scl(mesh, seed)
    tri = jnp.asarray(mesh.triangles)
    funcs = {
        "f1": jax.jit(lambda p: energies.size_energy(p, tri, scl)),
        "f2": jax.jit(lambda p: energies.shape_energy(p, tri)),
    }
    rng = np.random.default_rng(seed)
    idx = rng.choice(mesh.points.size, 25, replace=False)
    for name, f in funcs.items():
        g = np.asarray(jax.grad(f)(jnp.asarray(mesh.points)))
        f_np = lambda x: float(f(jnp.asarray(x)))
        fd = np.array([_central_difference(f_np, mesh.points, i, 1e-4) for i in idx])
        err = np.abs(g.flat[idx] - fd).max() / np.abs(g).max()
        assert err < 1e-6, (name, err)


@pytest.mark.parametrize("seed", [0, 5])
def test_autodiff_matches_thesis_hand_gradients(random_mesh, seed):
    mesh = random_mesh(300, seed=seed)
    scl = _scl(mesh, seed)
    p, tri = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    f1, g1 = jax.value_and_grad(energies.size_energy)(p, tri, scl)
    f2, g2 = jax.value_and_grad(energies.shape_energy)(p, tri)
    rf1, rg1 = reference.f1_g1(mesh.points, mesh.triangles, scl)
    rf2, rg2 = reference.f2_g2(mesh.points, mesh.triangles)
    np.testing.assert_allclose(f1, rf1, rtol=1e-12)
    np.testing.assert_allclose(f2, rf2, rtol=1e-12)
    assert np.abs(g1 - rg1).max() / np.abs(rg1).max() < 1e-10
    assert np.abs(g2 - rg2).max() / np.abs(rg2).max() < 1e-10
    f, g = jax.value_and_grad(energies.size_shape_energy)(p, tri, scl, 2.0, 15.0)
    rf, rg = reference.f12_g12(mesh.points, mesh.triangles, scl, 2.0, 15.0)
    np.testing.assert_allclose(f, rf, rtol=1e-12)
    assert np.abs(g - rg).max() / np.abs(rg).max() < 1e-10


def _equilateral_patch(side=10.0, n=6):
    """A strip of equilateral triangles (lattice of side ``side``)."""
    pts, tris = [], []
    for j in range(3):
        for i in range(n):
            pts.append([i * side + (j % 2) * side / 2, j * side * np.sqrt(3) / 2])
    for j in range(2):
        for i in range(n - 1):
            a, b = j * n + i, j * n + i + 1
            c, d = (j + 1) * n + i, (j + 1) * n + i + 1
            if j % 2 == 0:
                tris += [[a, b, c], [b, d, c]]
            else:
                tris += [[a, d, c], [a, b, d]]
    return Mesh(pts, tris, orient=True)


def test_equilateral_mesh_has_zero_shape_energy_and_exact_size():
    mesh = _equilateral_patch(side=10.0)
    p, tri = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    assert float(energies.shape_energy(p, tri)) < 1e-7
    di = 10.0 / np.sqrt(3)
    scl = np.full(mesh.n_triangles, di)
    assert float(energies.size_energy(p, tri, scl)) < 1e-7
    # Twice the target size: di/scl - 1 = 1 everywhere, so f1 = 1.
    np.testing.assert_allclose(energies.size_energy(p, tri, scl / 2), 1.0, rtol=1e-10)
    # The gradient at the minimum is finite (zero), not NaN.
    g = jax.grad(energies.shape_energy)(p, tri)
    assert np.isfinite(g).all()


def test_invariances(random_mesh):
    mesh = random_mesh(200, seed=2)
    scl = _scl(mesh)
    tri = jnp.asarray(mesh.triangles)
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    moved = mesh.points @ rot.T + np.array([123.0, -456.0])
    f1 = lambda p: float(energies.size_energy(jnp.asarray(p), tri, scl))
    f2 = lambda p: float(energies.shape_energy(jnp.asarray(p), tri))
    np.testing.assert_allclose(f1(moved), f1(mesh.points), rtol=1e-12)
    np.testing.assert_allclose(f2(moved), f2(mesh.points), rtol=1e-12)
    np.testing.assert_allclose(f2(3.7 * mesh.points), f2(mesh.points), rtol=1e-12)
    # f1 is scale-covariant: scaling points and scl together leaves it unchanged.
    np.testing.assert_allclose(
        float(energies.size_energy(jnp.asarray(3.7 * mesh.points), tri, 3.7 * scl)),
        f1(mesh.points),
        rtol=1e-12,
    )


def test_inverted_or_collapsed_triangle_gives_inf_with_finite_gradient(random_mesh):
    mesh = random_mesh(100, seed=4)
    scl = _scl(mesh)
    tri = jnp.asarray(mesh.triangles)
    t = mesh.triangles[10]
    p = np.array(mesh.points)
    # Reflect one corner through the opposite edge: that triangle is inverted.
    a, b, c = p[t[0]], p[t[1]], p[t[2]]
    d = (c - a) / np.linalg.norm(c - a)
    foot = a + np.dot(b - a, d) * d
    p[t[1]] = 2 * foot - b
    for f in (
        lambda x: energies.size_energy(x, tri, scl),
        lambda x: energies.shape_energy(x, tri),
        lambda x: energies.size_shape_energy(x, tri, scl, 1.0, 15.0),
    ):
        v, g = jax.value_and_grad(f)(jnp.asarray(p))
        assert v == np.inf
        assert np.isfinite(g).all()
    # A collapsed triangle (corner on the opposite edge) too.
    p[t[1]] = foot
    assert energies.shape_energy(jnp.asarray(p), tri) == np.inf


def test_jit_gives_the_same_value(random_mesh):
    mesh = random_mesh(200)
    scl = _scl(mesh)
    f = jax.jit(energies.size_shape_energy)
    np.testing.assert_allclose(
        f(mesh.points, mesh.triangles, scl, 1.0, 15.0),
        energies.size_shape_energy(mesh.points, mesh.triangles, scl, 1.0, 15.0),
        rtol=1e-14,
    )


_shape_jit = jax.jit(energies.shape_energy)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-100, 100), min_size=6, max_size=6),
    st.floats(0.1, 10.0),
    st.floats(-np.pi, np.pi),
)
def test_random_triangle_shape_is_similarity_invariant(xs, scale, angle):
    c = np.array(xs).reshape(3, 2)
    d1, d2 = c[1] - c[0], c[2] - c[0]
    s = 0.5 * (d1[0] * d2[1] - d1[1] * d2[0])
    if abs(s) < 1.0:
        return
    tri = np.array([[0, 1, 2]] if s > 0 else [[0, 2, 1]])
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    f = lambda p: float(_shape_jit(jnp.asarray(p), jnp.asarray(tri)))
    np.testing.assert_allclose(f(scale * c @ rot.T + 5.0), f(c), rtol=1e-9, atol=1e-12)
    assert 0.0 <= f(c) <= 1.0


def test_scalar_scl_is_one_target_for_every_triangle(random_mesh):
    mesh = random_mesh(100, seed=5)
    p, t = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    full = jnp.full(mesh.n_triangles, 40.0)
    assert float(energies.size_energy(p, t, 40.0)) == pytest.approx(float(energies.size_energy(p, t, full)), rel=1e-14)
    g_scalar = jax.grad(lambda p: energies.size_shape_energy(p, t, 40.0, 1.0, 15.0))(p)
    g_full = jax.grad(lambda p: energies.size_shape_energy(p, t, full, 1.0, 15.0))(p)
    np.testing.assert_allclose(g_scalar, g_full, rtol=1e-12, atol=1e-18)
