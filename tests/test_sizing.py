import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from meshopt_jax._sizing import (
    EQUILATERAL_AREA_FACTOR,
    SizeField,
    VelocityModel,
    check_triangle_count,
    expected_triangles,
    limit_gradation,
    sample_scl,
    size_field,
)


def bilinear_grid(nz=5, nx=7, dx=10.0, dz=20.0, x0=100.0, z0=-50.0):
    # f = 3 + 0.2 x - 0.1 z + 0.001 x z is bilinear, so interpolation must be exact
    x = x0 + dx * np.arange(nx)
    z = z0 + dz * np.arange(nz)
    X, Z = np.meshgrid(x, z)
    f = lambda x, z: 3 + 0.2 * x - 0.1 * z + 0.001 * x * z
    return f(X, Z), (dx, dz), (x0, z0), f


def random_points_inside(rng, extent, n=50):
    xmin, xmax, zmin, zmax = extent
    return np.column_stack([rng.uniform(xmin, xmax, n), rng.uniform(zmin, zmax, n)])


# ------------------------------------------------------------------ VelocityModel


def test_model_extent_contains_and_readonly():
    vp = np.full((3, 5), 2000.0)
    m = VelocityModel(vp, (10.0, 5.0), (100.0, 20.0))
    assert m.extent == (100.0, 140.0, 20.0, 30.0)
    assert m.contains(np.array([[100.0, 20.0], [140.0, 30.0], [140.1, 25.0], [120.0, 19.9]])).tolist() == [
        True, True, False, False,
    ]
    with pytest.raises(ValueError):
        m.vp[0, 0] = 1.0
    vp[0, 0] = 1.0  # the model holds its own copy
    assert m.vp[0, 0] == 2000.0


def test_model_sample_bilinear_exact_and_clamped():
    vals, spacing, origin, f = bilinear_grid()
    m = VelocityModel(vals + 1000.0, spacing, origin)
    rng = np.random.default_rng(0)
    pts = random_points_inside(rng, m.extent)
    np.testing.assert_allclose(m.sample(pts), f(pts[:, 0], pts[:, 1]) + 1000.0, rtol=1e-13)
    # outside: the nearest grid value (clamped coordinates)
    xmin, xmax, zmin, zmax = m.extent
    out = np.array([[xmin - 500.0, zmin - 3.0], [xmax + 7.0, 0.5 * (zmin + zmax)]])
    expect = [f(xmin, zmin) + 1000.0, f(xmax, 0.5 * (zmin + zmax)) + 1000.0]
    np.testing.assert_allclose(m.sample(out), expect, rtol=1e-13)


@pytest.mark.parametrize(
    "vp, spacing, match",
    [
        (np.ones(4), (1.0, 1.0), r"vp must be a 2D array .* 1 dimensions"),
        (np.ones((1, 4)), (1.0, 1.0), r"at least 2 x 2"),
        (np.array([[1.0, np.nan], [1.0, np.nan]]), (1.0, 1.0), r"vp has 2 NaN/inf values .* first at \(iz, ix\) = \(0, 1\)"),
        (np.array([[1.0, 1.0], [np.inf, 1.0]]), (1.0, 1.0), r"first at \(iz, ix\) = \(1, 0\)"),
        (np.array([[1500.0, 0.0], [2000.0, 0.0]]), (1.0, 1.0), r"2 values are <= 0, first at \(iz, ix\) = \(0, 1\).*water_velocity"),
        (np.array([[1500.0, -3.0], [2000.0, 2000.0]]), (1.0, 1.0), r"1 values are <= 0.*vp = -3"),
        (np.ones((2, 2)), (0.0, 1.0), r"spacing \(dx, dz\) must be > 0"),
        (np.ones((2, 2)), (1.0,), r"spacing \(dx, dz\) must be two numbers"),
    ],
)
def test_model_validation(vp, spacing, match):
    with pytest.raises(ValueError, match=match):
        VelocityModel(vp, spacing)


def test_negative_velocity_has_no_water_hint():
    with pytest.raises(ValueError) as err:
        VelocityModel(np.array([[1500.0, -3.0], [2000.0, 2000.0]]), (1.0, 1.0))
    assert "water" not in str(err.value)


def test_from_array_fills_water():
    m = VelocityModel.from_array([[0.0, 1800.0], [2000.0, 0.0]], (1.0, 1.0), water_velocity=1500.0)
    np.testing.assert_array_equal(m.vp, [[1500.0, 1800.0], [2000.0, 1500.0]])


def test_from_file_npy_npz(tmp_path):
    vp = np.arange(1.0, 13.0).reshape(3, 4) * 100.0
    np.save(tmp_path / "v.npy", vp)
    m = VelocityModel.from_file(tmp_path / "v.npy", spacing=(5.0, 2.0))
    np.testing.assert_array_equal(m.vp, vp)
    assert m.spacing == (5.0, 2.0)
    np.savez(tmp_path / "v.npz", vp=vp, spacing=np.array([3.0, 4.0]), origin=np.array([10.0, 20.0]))
    m = VelocityModel.from_file(tmp_path / "v.npz")
    assert m.spacing == (3.0, 4.0) and m.origin == (10.0, 20.0)
    with pytest.raises(ValueError, match=r"give spacing=\(dx, dz\)"):
        VelocityModel.from_file(tmp_path / "v.npy")
    with pytest.raises(ValueError, match=r"unknown velocity file type '.txt'"):
        VelocityModel.from_file(tmp_path / "v.txt", spacing=(1.0, 1.0))
    np.savez(tmp_path / "w.npz", v=vp)
    with pytest.raises(ValueError, match=r"needs a key 'vp'"):
        VelocityModel.from_file(tmp_path / "w.npz", spacing=(1.0, 1.0))


def test_from_file_segy_roundtrip(tmp_path):
    segyio = pytest.importorskip("segyio", reason="segyio (the optional extra 'segy') is not installed")
    nz, nx = 6, 4
    vp = (1500.0 + 10.0 * np.arange(nz)[:, None] + np.arange(nx)[None, :]).astype(np.float32)
    path = str(tmp_path / "model.sgy")
    spec = segyio.spec()
    spec.format = 5  # IEEE float32
    spec.samples = list(range(nz))
    spec.tracecount = nx
    with segyio.create(path, spec) as f:
        for ix in range(nx):
            f.trace[ix] = np.ascontiguousarray(vp[:, ix])
    m = VelocityModel.from_file(path, spacing=(12.5, 6.25))
    np.testing.assert_array_equal(m.vp, vp.astype(np.float64))
    assert m.spacing == (12.5, 6.25)


# ------------------------------------------------------------------ sampling in JAX


def test_sample_scl_exact_on_bilinear_and_matches_host():
    vals, spacing, origin, f = bilinear_grid()
    field = SizeField(vals, spacing, origin)
    rng = np.random.default_rng(1)
    pts = random_points_inside(rng, field.extent)
    got = jax.jit(sample_scl)(*field.jax_arrays(), jnp.asarray(pts))
    assert got.dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(got), f(pts[:, 0], pts[:, 1]), rtol=1e-13)
    np.testing.assert_allclose(field.sample(pts), f(pts[:, 0], pts[:, 1]), rtol=1e-13)
    xmin, xmax, zmin, zmax = field.extent
    out = np.array([[xmin - 1e3, zmax + 1e3], [xmax + 1.0, zmin + 1.0]])
    np.testing.assert_allclose(np.asarray(sample_scl(*field.jax_arrays(), jnp.asarray(out))), field.sample(out))


def test_sample_scl_gradient_matches_finite_differences():
    rng = np.random.default_rng(2)
    vals = rng.uniform(10.0, 50.0, (6, 8))
    field = SizeField(vals, (10.0, 7.0), (0.0, 0.0))
    args = field.jax_arrays()
    pts = random_points_inside(rng, field.extent, 20)
    grad = jax.jit(jax.grad(lambda p: jnp.sum(sample_scl(*args, p))))(jnp.asarray(pts))
    eps = 1e-5
    for k in range(2):
        e = np.zeros(2)
        e[k] = eps
        fd = (field.sample(pts + e) - field.sample(pts - e)) / (2 * eps)
        np.testing.assert_allclose(np.asarray(grad[:, k]), fd, rtol=1e-6, atol=1e-9)
    # 'thesis' treats scl as a constant of the vertices (after eq. 5-5)
    g_thesis = jax.jit(jax.grad(lambda p: jnp.sum(sample_scl(*args, p, size_gradient="thesis"))))(jnp.asarray(pts))
    assert np.all(np.asarray(g_thesis) == 0.0)
    with pytest.raises(ValueError, match="size_gradient must be 'exact' or 'thesis'"):
        sample_scl(*args, jnp.asarray(pts), size_gradient="approx")


def test_jax_arrays_requires_x64():
    field = SizeField(np.ones((2, 2)), (1.0, 1.0))
    with jax.enable_x64(False):
        with pytest.raises(ValueError, match="jax_enable_x64"):
            field.jax_arrays()
    assert field.jax_arrays()[0].dtype == jnp.float64


# ------------------------------------------------------------------ size rules


def test_scaleref_rule_hand_computed():
    m = VelocityModel(np.array([[1500.0, 3000.0], [2250.0, 4500.0]]), (1.0, 1.0))
    f = size_field(m, scaleref=40.0)
    np.testing.assert_allclose(f.values, [[40.0, 80.0], [60.0, 120.0]])


def test_wavelength_rule_hand_computed():
    # vp 3000 m/s at 5 Hz: wavelength 600 m, 4 edges per wavelength -> edge 150 m,
    # inscribed diameter 150 / sqrt(3)
    m = VelocityModel(np.full((2, 2), 3000.0), (1.0, 1.0))
    f = size_field(m, frequency=5.0, per_wavelength=4.0)
    np.testing.assert_allclose(f.values, 150.0 / math.sqrt(3.0))
    same = size_field(m, scaleref=1500.0 / (math.sqrt(3.0) * 5.0 * 4.0))
    np.testing.assert_allclose(same.values, f.values)


def test_clamps_and_padding():
    vp = np.array([[1500.0, 3000.0, 6000.0]] * 2)
    m = VelocityModel(vp, (10.0, 5.0), (0.0, 0.0))
    f = size_field(m, scaleref=30.0, hmin=40.0, hmax=100.0, padding=12.0)
    # 12 m is 2 cells in x (10 m), 3 cells in z (5 m)
    assert f.values.shape == (2 + 6, 3 + 4)
    assert f.origin == (-20.0, -15.0)
    np.testing.assert_allclose(f.values[0], [40.0, 40.0, 40.0, 60.0, 100.0, 100.0, 100.0])
    np.testing.assert_allclose(f.values[-1], f.values[0])
    assert f.extent == (-20.0, 40.0, -15.0, 20.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({}, "exactly one size rule"),
        ({"scaleref": 10.0, "frequency": 5.0, "per_wavelength": 3.0}, "exactly one size rule"),
        ({"frequency": 5.0}, "needs both frequency and per_wavelength"),
        ({"scaleref": -1.0}, "scaleref must be a positive"),
        ({"frequency": 0.0, "per_wavelength": 3.0}, "frequency must be a positive"),
        ({"scaleref": 1.0, "hmin": 5.0, "hmax": 2.0}, r"hmin \(5.0\) is larger than hmax \(2.0\)"),
        ({"scaleref": 1.0, "padding": -1.0}, "padding must be a non-negative"),
        ({"scaleref": 1.0, "grade": 0.0}, "grade must be a positive"),
    ],
)
def test_size_field_errors(kwargs, match):
    m = VelocityModel(np.full((2, 2), 2000.0), (1.0, 1.0))
    with pytest.raises(ValueError, match=match):
        size_field(m, **kwargs)


def godunov_gradient_norm(h, dx, dz):
    p = np.pad(h, 1, mode="edge")
    dxm = (h - p[1:-1, :-2]) / dx
    dxp = (p[1:-1, 2:] - h) / dx
    dzm = (h - p[:-2, 1:-1]) / dz
    dzp = (p[2:, 1:-1] - h) / dz
    gx = np.maximum(np.maximum(dxm, 0.0), -np.minimum(dxp, 0.0))
    gz = np.maximum(np.maximum(dzm, 0.0), -np.minimum(dzp, 0.0))
    return np.sqrt(gx**2 + gz**2)


def test_gradation_bound_on_random_field():
    rng = np.random.default_rng(3)
    h0 = rng.uniform(5.0, 100.0, (60, 80))
    dx, dz, g = 2.0, 3.0, 0.3
    h = limit_gradation(h0, (dx, dz), g)
    assert np.all(h <= h0)
    assert godunov_gradient_norm(h, dx, dz).max() <= g * (1 + 1e-9)
    # neighbour differences along each axis bounded by grade times the spacing
    assert np.abs(np.diff(h, axis=1)).max() <= g * dx * (1 + 1e-9)
    assert np.abs(np.diff(h, axis=0)).max() <= g * dz * (1 + 1e-9)
    # before limiting the field broke the bound (so the test can fail)
    assert godunov_gradient_norm(h0, dx, dz).max() > 10 * g


def test_gradation_point_source_is_a_cone():
    # one small value in a large field: the exact answer is min(big, h0 + g r)
    n, d, g = 81, 5.0, 0.2
    h0 = np.full((n, n), 1000.0)
    h0[40, 40] = 10.0
    h = limit_gradation(h0, (d, d), g)
    x = d * (np.arange(n) - 40)
    r = np.hypot(*np.meshgrid(x, x))
    exact = np.minimum(1000.0, 10.0 + g * r)
    # first-order upwind scheme: error of a few grid cells times g, never below the cone
    assert np.all(h >= exact - 1e-9)
    assert np.max(h - exact) <= 2.0 * g * d * math.log(n)
    # along the axes it is exact
    np.testing.assert_allclose(h[40], exact[40], rtol=1e-12)


def test_gradation_leaves_smooth_field_alone():
    x = np.linspace(0, 100, 30)
    h0 = 20.0 + 0.05 * x[None, :] + 0 * x[:, None]
    h = limit_gradation(h0, (x[1] - x[0],) * 2, 0.1)
    np.testing.assert_array_equal(h, h0)


# ------------------------------------------------------------------ expected count


def test_expected_count_uniform_field():
    field = SizeField(np.full((11, 21), 4.0), (5.0, 3.0), (10.0, 0.0))
    area = 100.0 * 30.0
    np.testing.assert_allclose(expected_triangles(field), area / (EQUILATERAL_AREA_FACTOR * 16.0), rtol=1e-12)
    np.testing.assert_allclose(EQUILATERAL_AREA_FACTOR, 3 * math.sqrt(3) / 4)
    # a triangle partly outside the grid (nearest-value extension): area 0.5 * 200 * 80
    tri = np.array([[0.0, 0.0], [200.0, 0.0], [0.0, 80.0]])
    np.testing.assert_allclose(expected_triangles(field, tri), 8000.0 / (EQUILATERAL_AREA_FACTOR * 16.0), rtol=0.01)
    # a repeated first point is accepted
    closed = np.vstack([tri, tri[:1]])
    assert expected_triangles(field, closed) == expected_triangles(field, tri)


def test_expected_count_two_values_hand_computed():
    # scl 2 on the left half of a 10 m x 10 m square, 4 on the right (a step between two nodes)
    vals = np.where(np.arange(101) * 0.1 < 5.0, 2.0, 4.0)[None, :].repeat(2, axis=0)
    field = SizeField(vals, (0.1, 10.0))
    expect = 50.0 / (EQUILATERAL_AREA_FACTOR * 4.0) + 50.0 / (EQUILATERAL_AREA_FACTOR * 16.0)
    np.testing.assert_allclose(expected_triangles(field), expect, rtol=0.01)


def test_check_triangle_count():
    check_triangle_count(1e5)
    check_triangle_count(3e6, allow_large=True)
    check_triangle_count(3e6, limit=5e6)
    with pytest.raises(ValueError, match=r"about 3,000,000 triangles, more than the limit of 2,000,000.*allow_large=True"):
        check_triangle_count(3e6)
    with pytest.raises(ValueError, match="finite non-negative"):
        check_triangle_count(float("nan"))


def test_size_field_validation():
    with pytest.raises(ValueError, match=r"size field values must be > 0 m, 1 are not, first at \(iz, ix\) = \(1, 1\)"):
        SizeField(np.array([[1.0, 1.0], [1.0, 0.0]]), (1.0, 1.0))
