"""Tests of f3 in JAX (fit.py) and the thesis's g3 (reference.f3_g3_thesis)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from meshopt_jax._polygons import curve_polygons
from meshopt_jax._fit import fit_energy, normalised_weight, polygon_areas
from meshopt_jax._reference import f3_g3_thesis


class _C:
    def __init__(self, points, closed=False, name=None):
        self.points, self.closed, self.name = np.asarray(points, float), closed, name


def _setup(random_mesh, seed):
    mesh = random_mesh(150, seed)
    rng = np.random.default_rng(seed)
    curves = [
        _C(rng.uniform([-100, -100], [1100, 900], (6, 2))),
        _C(rng.uniform([150, 150], [850, 650], (5, 2)), closed=True),
    ]
    return mesh, curve_polygons(mesh, curves)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_gradient_matches_central_differences(random_mesh, seed):
    mesh, P = _setup(random_mesh, seed)
    f = jax.jit(lambda x: fit_energy(x, P))
    x0 = jnp.asarray(mesh.points)
    g = np.asarray(jax.grad(lambda x: fit_energy(x, P))(x0))
    h = 1e-3  # coordinates ~1e3 m; f3 is smooth for a fixed structure
    gfd = np.zeros(x0.shape)
    xn = np.array(mesh.points)
    for k in range(xn.shape[0]):
        for c in range(2):
            xp, xm = xn.copy(), xn.copy()
            xp[k, c] += h
            xm[k, c] -= h
            gfd[k, c] = (float(f(xp)) - float(f(xm))) / (2 * h)
    assert np.linalg.norm(g) > 0
    rel = np.linalg.norm(gfd - g) / np.linalg.norm(g)
    assert rel < 1e-6, rel


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_thesis_gradient_equals_reference_and_differs_from_exact(random_mesh, seed):
    mesh, P = _setup(random_mesh, seed)
    x0 = jnp.asarray(mesh.points)
    f_th, g_th = jax.value_and_grad(lambda x: fit_energy(x, P, gradient="thesis"))(x0)
    f_ex, g_ex = jax.value_and_grad(lambda x: fit_energy(x, P, gradient="exact"))(x0)
    f_ref, g_ref = f3_g3_thesis(mesh.points, P)
    scale = np.abs(g_ref).max()
    np.testing.assert_allclose(float(f_th), f_ref, rtol=1e-10)
    np.testing.assert_allclose(float(f_ex), f_ref, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(g_th), g_ref, rtol=0, atol=1e-10 * scale)
    diff = np.linalg.norm(np.asarray(g_ex) - g_ref) / np.linalg.norm(g_ref)
    assert diff > 1e-3, diff
    # the exact gradient moves vertices the thesis leaves out (those off every polygon)
    on_poly = np.zeros(len(mesh.points), bool)
    on_poly[P.i[P.mask & (P.kind == 0)]] = True
    assert np.all(np.asarray(g_th)[~on_poly] == 0)
    assert np.any(np.asarray(g_ex)[~on_poly] != 0)


def test_value_is_half_sum_of_squared_areas():
    mesh_pts = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    P = curve_polygons((mesh_pts, np.array([[0, 1, 2]])), _C([[-1, 1], [5, 1]]))
    pa = np.asarray(polygon_areas(jnp.asarray(mesh_pts), P))
    assert pa.shape == (P.n_polygons,)
    np.testing.assert_allclose(abs(pa[0]), 3.5, rtol=1e-14)
    assert np.all(pa[1:] == 0)
    np.testing.assert_allclose(float(fit_energy(jnp.asarray(mesh_pts), P)), 0.5 * 3.5**2, rtol=1e-14)


def test_compiles_once_per_bucket(random_mesh):
    mesh = random_mesh(600, 4)
    traces = []

    @jax.jit
    def vg(x, polys):
        traces.append(polys.n_segments)
        return jax.value_and_grad(fit_energy)(x, polys)

    shapes = set()
    rng = np.random.default_rng(0)
    for k in range(10):
        n = 2 + k  # changing crossing counts
        curve = _C(np.c_[np.linspace(-50, 1050, n), rng.uniform(100, 700, n)])
        P = curve_polygons(mesh, curve, min_bucket=64)
        shapes.add((P.n_segments, P.n_polygons))
        jax.block_until_ready(vg(jnp.asarray(mesh.points), P))
    assert len(traces) == len(shapes) < 10


def test_thesis_mode_rejects_unknown():
    P = curve_polygons((np.array([[0.0, 0], [4, 0], [0, 4]]), np.array([[0, 1, 2]])), _C([[-1, 1], [5, 1]]))
    with pytest.raises(ValueError, match="gradient"):
        fit_energy(jnp.zeros((3, 2)), P, gradient="approx")


def test_normalised_weight():
    assert normalised_weight(2.0, 1234.0) == pytest.approx(2e-3)
    assert normalised_weight(2.0, 0.05) == pytest.approx(200.0)
    assert normalised_weight(2.0, -1234.0, offset=1) == pytest.approx(2e-4)
    assert normalised_weight(2.0, 1234.0, offset=-1) == pytest.approx(2e-2)
    assert normalised_weight(2.0, 0.0) == 2.0
    assert normalised_weight(2.0, float("nan")) == 2.0
    assert normalised_weight(1.0, 1.0) == 1.0


def test_host_f3_equals_the_jax_f3(random_mesh):
    from meshopt_jax._polygons import curve_polygons
    from meshopt_jax._fit import fit_energy, fit_energy_host

    mesh = random_mesh(300, seed=11)
    x = np.linspace(-50.0, 1050.0, 40)
    curve = np.c_[x, 400.0 + 150.0 * np.sin(x / 170.0)]
    polys = curve_polygons(mesh, [curve])
    assert polys.n_used_polygons > 10
    np.testing.assert_allclose(fit_energy_host(mesh.points, polys), float(fit_energy(mesh.points, polys)), rtol=1e-12)
