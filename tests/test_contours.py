"""curves_from_velocity (issue 20 item 4): interfaces from the velocity grid, against
analytic models whose interfaces are known exactly."""

import numpy as np
import pytest

import meshopt_jax as mj
from meshopt_jax._contours import curves_from_velocity, jump_levels

H = 10.0  # grid spacing (m)
X, Z = np.meshgrid(np.arange(0.0, 2000.0 + H / 2, H), np.arange(0.0, 1000.0 + H / 2, H))  # (101, 201)


def interface(x):
    return 500.0 + 50.0 * np.sin(2 * np.pi * x / 1000.0)


def sinusoid_model():
    return mj.VelocityModel(np.where(Z < interface(X), 1500.0, 3000.0), (H, H))


def exact_curve():
    xe = np.linspace(0.0, 2000.0, 20001)
    return mj.Curve(np.c_[xe, interface(xe)], name="exact")


def test_layered_interface_recovered_within_a_grid_spacing():
    model = sinusoid_model()
    assert jump_levels(model) == (2250.0,)  # midway between the two velocities
    (curve,) = curves_from_velocity(model)
    assert curve.name == "vp=2250" and not curve.closed
    exact = exact_curve()
    assert exact.project(curve.points).distance.max() <= H  # everywhere on the exact curve
    assert curve.project(exact.points[::10]).distance.max() <= H  # and covering all of it
    np.testing.assert_array_equal(curve.points[[0, -1], 0], [0.0, 2000.0])  # exactly on the model's sides
    steps = np.linalg.norm(np.diff(curve.points, axis=0), axis=1)
    assert steps.max() <= 1.5 * H and steps.min() >= 0.5 * H  # resampled at the grid spacing


def test_smoothing_rounds_the_staircase_and_moves_it_less_than_half_a_cell():
    model = sinusoid_model()
    raw = curves_from_velocity(model, smoothing=0)[0]
    smooth = curves_from_velocity(model)[0]

    def turning(p):  # total turning in degrees
        a = np.arctan2(*np.diff(p, axis=0).T[::-1])
        return np.degrees(np.sum(np.abs(np.angle(np.exp(1j * np.diff(a))))))

    exact = exact_curve()
    assert turning(smooth.points) < 2.0 * turning(exact.points) < 0.2 * turning(raw.points)
    assert raw.project(smooth.points).distance.max() <= 0.5 * H
    rms = [np.sqrt(np.mean(exact.project(c.points).distance ** 2)) for c in (raw, smooth)]
    assert rms[1] < 0.8 * rms[0]


def test_explicit_level_on_a_linear_gradient_is_the_straight_iso_line():
    model = mj.VelocityModel(1500.0 + 0.3 * X + 0.4 * Z, (H, H))
    assert curves_from_velocity(model) == () and jump_levels(model) == ()  # no jump anywhere
    (line,) = curves_from_velocity(model, 2003.0)
    assert line.name == "vp=2003"
    np.testing.assert_allclose(0.3 * line.points[:, 0] + 0.4 * line.points[:, 1], 503.0, atol=1e-9)
    # from the bottom edge to the top edge: the whole iso-line
    np.testing.assert_allclose(line.points[[0, -1]][np.argsort(line.points[[0, -1], 1])],
                               [[503.0 / 0.3, 0.0], [(503.0 - 400.0) / 0.3, 1000.0]], atol=1e-9)
    names = [c.name for c in curves_from_velocity(model, [2400.0, 1800.0])]
    assert names == ["vp=1800", "vp=2400"]  # ascending levels


def test_a_level_only_a_smooth_gradient_crosses_is_not_an_interface():
    # 1500 above z = 300 jumping to 3000, then falling smoothly (2 %/cell at most) to 1600:
    # the level 2250 is crossed twice, but only the jump is an interface
    vp = np.where(Z < 305.0, 1500.0, 3000.0 - 2.0 * (Z - 300.0))
    model = mj.VelocityModel(vp, (H, H))
    (auto,) = curves_from_velocity(model)
    np.testing.assert_allclose(auto.points[:, 1], 305.0)
    both = curves_from_velocity(model, 2250.0)
    assert sorted(round(float(np.mean(c.points[:, 1]))) for c in both) == [305, 675]


def test_a_constant_model_gives_no_curves():
    assert curves_from_velocity(mj.VelocityModel(np.full((20, 30), 2000.0), (H, H))) == ()


def test_a_high_velocity_body_gives_a_closed_curve_on_its_circle():
    r = np.hypot(X - 1000.0, Z - 500.0)
    model = mj.VelocityModel(np.where(r < 200.0, 4000.0, 2000.0), (H, H))
    (body,) = curves_from_velocity(model)
    assert body.closed and body.name == "vp=3000"
    radius = np.hypot(body.points[:, 0] - 1000.0, body.points[:, 1] - 500.0)
    assert np.all(np.abs(radius - 200.0) <= H)
    assert abs(abs(body.signed_area) / (np.pi * 200.0**2) - 1.0) < 0.05


def test_a_speck_is_dropped_unless_min_length_allows_it():
    vp = np.full(X.shape, 2000.0)
    vp[50, 100] = 2600.0  # one node: a contour 2 cells round
    model = mj.VelocityModel(vp, (H, H))
    assert curves_from_velocity(model) == ()
    (speck,) = curves_from_velocity(model, min_length=0.0, smoothing=0.0)
    assert speck.closed and speck.length < 4 * H


@pytest.mark.parametrize(("vb", "stops"), [(2500.0, "top"), (2900.0, "bottom")])
def test_pinch_out_one_of_the_thinning_layers_curves_stops_at_the_pinch(vb, stops):
    # layer B between A (2000, above z = 405) and C (3200) thins to nothing at x = 1200;
    # beyond it the A/C boundary belongs to the level nearer its mid velocity 2600: B's
    # bottom (2850) for vb = 2500, B's top (2450) for vb = 2900; the other curve stops
    base = np.where(X < 1200.0, 405.0 + 0.25 * (1200.0 - X), 405.0)
    vp = np.where(Z < 405.0, 2000.0, np.where(Z < base, vb, 3200.0))
    model = mj.VelocityModel(vp, (H, H))
    levels = jump_levels(model)
    assert levels == (0.5 * (2000.0 + vb), 0.5 * (vb + 3200.0))
    top, bottom = curves_from_velocity(model)
    assert (top.name, bottom.name) == tuple(f"vp={v:g}" for v in levels)
    short, long_ = (top, bottom) if stops == "top" else (bottom, top)
    # the short one ends at the pinch (the grid loses the layer where it is thinner than a
    # cell, within H / 0.25 of x = 1200), on the long one, which goes on to the right side
    assert short.points[0, 0] == 0.0 and 1200.0 - H / 0.25 <= short.points[-1, 0] <= 1200.0
    assert short.points[:, 0].max() <= 1200.0  # the two do not run side by side beyond it
    assert long_.project(short.points[-1:]).distance[0] <= H
    assert long_.points[-1, 0] == 2000.0
    assert np.all(np.abs(long_.points[long_.points[:, 0] > 1250.0, 1] - 405.0) <= 0.5 * H)


def test_spacing_from_scaleref():
    model = sinusoid_model()
    (curve,) = curves_from_velocity(model, scaleref=60.0)
    steps = np.linalg.norm(np.diff(curve.points, axis=0), axis=1)
    # half the scl on the slow side, 0.5 * 60 * 1500 / 1500 = 30 m
    np.testing.assert_allclose(np.median(steps), 30.0, rtol=0.05)
    (dense,) = curves_from_velocity(model, spacing=5.0, scaleref=60.0)
    np.testing.assert_allclose(np.median(np.linalg.norm(np.diff(dense.points, axis=0), axis=1)), 5.0, rtol=0.05)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"model": np.ones((3, 3))}, r"model must be a VelocityModel, got ndarray"),
        ({"levels": [2000.0, 3500.0]}, r"levels: 3500 m/s lies outside the model's velocities \(1500, 3000\)"),
        ({"levels": [float("nan")]}, r"levels must be a number > 0"),
        ({"levels": []}, r"levels is empty"),
        ({"jump": 0.0}, r"jump must be a number > 0"),
        ({"min_length": -1.0}, r"min_length must be a number >= 0"),
        ({"spacing": 0.0}, r"spacing must be a number > 0"),
        ({"scaleref": -5.0}, r"scaleref must be a number > 0"),
        ({"smoothing": float("inf")}, r"smoothing must be a number >= 0"),
        ({"jump": True}, r"jump must be a number > 0"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, message):
    args = {"model": sinusoid_model(), **kwargs}
    with pytest.raises(mj.MeshoptError, match=message):
        curves_from_velocity(**args)


@pytest.mark.slow
def test_the_curves_go_through_mesh_model_and_the_mesh_follows_them():
    import jax

    jax.config.update("jax_enable_x64", True)
    model = sinusoid_model()
    domain = mj.Curve([[0, 0], [2000, 0], [2000, 1000], [0, 1000]], closed=True, name="domain")
    curves = [domain, *curves_from_velocity(model, scaleref=80.0)]
    result = mj.mesh_model(model, curves, scaleref=80.0)
    assert result.status == "ok" and result.mesh.n_triangles > 100
    report = mj.quality_report(result.mesh, model, curves, scaleref=80.0)
    assert report["q"]["min"] > 0.5
    assert report["curves"]["vp=2250"]["max"] < 0.2
    # and the mesh edges follow the true interface: within a grid spacing (1/8 of the scl
    # on its slow side) plus the fit
    exact = mj.Curve(exact_curve().points[::50], name="exact")
    assert mj.curve_distances(result.mesh, exact, mj.size_field(model, scaleref=80.0))["max"] < 0.25
