import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from meshopt_jax import _geometry as geometry

EQUI = jnp.array([[[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]]])
RIGHT = jnp.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]])


def test_equilateral_triangle_quantities():
    assert np.isclose(geometry.signed_area(EQUI)[0], np.sqrt(3) / 4)
    np.testing.assert_allclose(geometry.edge_lengths(EQUI)[0], 1.0)
    # di = 2 r = 1/sqrt(3), do = 2 R = 2/sqrt(3) for unit sides.
    np.testing.assert_allclose(geometry.inscribed_diameter(EQUI)[0], 1 / np.sqrt(3))
    np.testing.assert_allclose(geometry.circumscribed_diameter(EQUI)[0], 2 / np.sqrt(3))
    np.testing.assert_allclose(geometry.radius_ratio(EQUI)[0], 1.0)
    np.testing.assert_allclose(geometry.angles(EQUI)[0], np.pi / 3)


def test_right_triangle_by_hand():
    # 3-4-5 triangle: area 6, inradius (3 + 4 - 5) / 2 = 1, circumradius 5 / 2.
    assert np.isclose(geometry.signed_area(RIGHT)[0], 6.0)
    np.testing.assert_allclose(geometry.edge_lengths(RIGHT)[0], [3.0, 5.0, 4.0])
    np.testing.assert_allclose(geometry.inscribed_diameter(RIGHT)[0], 2.0)
    np.testing.assert_allclose(geometry.circumscribed_diameter(RIGHT)[0], 5.0)
    np.testing.assert_allclose(geometry.radius_ratio(RIGHT)[0], 2 * 2.0 / 5.0)
    np.testing.assert_allclose(geometry.angles(RIGHT)[0].sum(), np.pi)
    np.testing.assert_allclose(geometry.angles(RIGHT)[0, 0], np.pi / 2)


def test_inverted_triangle_keeps_its_sign():
    flipped = RIGHT[:, [0, 2, 1]]
    assert geometry.signed_area(flipped)[0] == -6.0
    assert geometry.inscribed_diameter(flipped)[0] < 0
    assert geometry.radius_ratio(flipped)[0] < 0
    assert geometry.circumscribed_diameter(flipped)[0] == np.inf


coord = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(coord, min_size=6, max_size=6))
def test_random_triangles_satisfy_classical_identities(xs):
    c = np.array(xs).reshape(1, 3, 2)
    s = float(geometry.signed_area(jnp.asarray(c))[0])
    h = np.asarray(geometry.edge_lengths(jnp.asarray(c))[0])
    if abs(s) < 1e-3 * max(h.max(), 1.0) ** 2:
        return  # near-degenerate: identities hold but are ill-conditioned
    if s < 0:
        c = c[:, [0, 2, 1]]
    c = jnp.asarray(c)
    di = float(geometry.inscribed_diameter(c)[0])
    do = float(geometry.circumscribed_diameter(c)[0])
    q = float(geometry.radius_ratio(c)[0])
    # Euler's inequality R >= 2r: q = 2 di / do in (0, 1].
    assert 0 < q <= 1 + 1e-12
    np.testing.assert_allclose(q, 2 * di / do, rtol=1e-9)
    # Heron's formula for the area.
    a, b, cc = h
    p = (a + b + cc) / 2
    np.testing.assert_allclose(abs(s), np.sqrt(max(p * (p - a) * (p - b) * (p - cc), 0)), rtol=1e-6)
    np.testing.assert_allclose(float(geometry.angles(c)[0].sum()), np.pi, rtol=1e-10)


def test_fused_kernel_matches_plain_autodiff(random_mesh):
    import jax

    mesh = random_mesh(300, seed=7)
    p, t = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles)
    rng = np.random.default_rng(1)
    a, b = jnp.asarray(rng.normal(size=mesh.n_triangles)), jnp.asarray(rng.normal(size=mesh.n_triangles))

    def fused(p):
        di, q = geometry.inscribed_diameter_and_ratio(p, t)
        return jnp.sum(a * di + b * q)

    def plain(p):
        c = geometry.corners(p, t)
        return jnp.sum(a * geometry.inscribed_diameter(c) + b * geometry.radius_ratio(c))

    np.testing.assert_allclose(fused(p), plain(p), rtol=1e-13)
    g1, g2 = jax.grad(fused)(p), jax.grad(plain)(p)
    assert np.abs(g1 - g2).max() / np.abs(g2).max() < 1e-12
