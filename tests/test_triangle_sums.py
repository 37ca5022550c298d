"""triangle_sums against the same sums written as whole-array expressions under plain autodiff."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from meshopt_jax import _geometry as geometry
from meshopt_jax._triangle_sums import triangle_sums


def _terms(c, data, params):
    """A few non-linear per-triangle terms that use the data and the params."""
    di, q = geometry.di_q_from_corners(*c)
    cx = (c[0] + c[1] + c[2]) / 3.0
    w = data["w"]
    return jnp.stack([jnp.sum(w * jnp.square(di / data["scl"] - 1.0)), jnp.sum(jnp.sin(params * cx) * q), jnp.sum(w)])


def _whole(points, triangles, data, params):
    """The same sums without chunks or the custom VJP (plain autodiff of geometry's formulas)."""
    c = geometry.corners(points, triangles)
    di, q = geometry.inscribed_diameter(c), geometry.radius_ratio(c)
    cx = geometry.centroids(c)[:, 0]
    w = data["w"]
    return jnp.stack([jnp.sum(w * jnp.square(di / data["scl"] - 1.0)), jnp.sum(jnp.sin(params * cx) * q), jnp.sum(w)])


@pytest.mark.parametrize("chunk", [7, 64, 100, 1000])  # remainder only, several chunks + remainder, ...
def test_value_and_gradients_match_whole_array_autodiff(random_mesh, chunk):
    mesh = random_mesh(120, seed=3)
    m = mesh.n_triangles
    rng = np.random.default_rng(0)
    p, t = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    data = {"scl": jnp.asarray(rng.uniform(20.0, 60.0, m)), "w": jnp.asarray(rng.uniform(0.5, 1.5, m))}
    params = jnp.asarray(0.01)
    ct = jnp.asarray([0.7, -1.3, 0.4])

    def loss_chunked(p, data):
        return ct @ triangle_sums(_terms, p, t, data, params, chunk=chunk, data_grad=True)

    def loss_whole(p, data):
        return ct @ _whole(p, t, data, params)

    np.testing.assert_allclose(
        triangle_sums(_terms, p, t, data, params, chunk=chunk), _whole(p, t, data, params), rtol=1e-12
    )
    g_c = jax.jit(jax.grad(loss_chunked, argnums=(0, 1)))(p, data)
    g_w = jax.grad(loss_whole, argnums=(0, 1))(p, data)
    np.testing.assert_allclose(g_c[0], g_w[0], rtol=1e-9, atol=1e-12 * float(jnp.abs(g_w[0]).max()))
    for key in data:
        np.testing.assert_allclose(g_c[1][key], g_w[1][key], rtol=1e-9, atol=1e-14)


def test_data_gradient_is_zero_unless_asked(random_mesh):
    mesh = random_mesh(60, seed=1)
    p, t = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    data = {"scl": jnp.full(mesh.n_triangles, 30.0), "w": jnp.ones(mesh.n_triangles)}
    g = jax.grad(lambda d: triangle_sums(_terms, p, t, d, jnp.asarray(0.01), chunk=16)[0])(data)
    assert not np.any(np.asarray(g["scl"])) and not np.any(np.asarray(g["w"]))
    # ... while the point gradient is still there
    gp = jax.grad(lambda p: triangle_sums(_terms, p, t, data, jnp.asarray(0.01), chunk=16)[0])(p)
    assert np.abs(np.asarray(gp)).max() > 0


def test_vertex_gradient_sums_over_every_triangle_of_the_vertex(random_mesh):
    """Sum of areas: each vertex's gradient is the sum over its triangles of ds/dv (eq. 5-2)."""

    def area_terms(c, data, params):
        x0, x1, x2, z0, z1, z2 = c
        return jnp.sum(0.5 * ((x1 - x0) * (z2 - z0) - (x2 - x0) * (z1 - z0)))[None]

    mesh = random_mesh(80, seed=2)
    p, t = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    g = np.asarray(jax.grad(lambda p: triangle_sums(area_terms, p, t, chunk=10)[0])(p))
    # The total area only moves with the boundary: interior vertices have zero gradient.
    interior = ~mesh.boundary_vertices()
    assert interior.sum() > 20
    np.testing.assert_allclose(g[interior], 0.0, atol=1e-9)
    assert np.abs(g[~interior]).max() > 1e-3
