"""follow="smooth" (issue 20 item 2): curves smoothed at the element scale first, the
thesis's way (figure 5-15): features shorter than an element rounded, the rest kept."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

import meshopt_jax as mj  # noqa: E402
from meshopt_jax._smoothing import smooth_curve, smooth_curves  # noqa: E402


def _zigzag_box(amplitude=12.0, period=24.0):
    """A 2000 x 1000 m box whose top has teeth of ``amplitude`` every ``period`` m."""
    x = np.arange(0.0, 2000.0 + 1e-9, period / 2)
    top = np.c_[x, 100.0 + amplitude * (np.arange(len(x)) % 2)]
    return mj.Curve(np.vstack([top, [[2000.0, 1000.0], [0.0, 1000.0]]]), closed=True, name="domain")


def test_teeth_are_rounded_and_the_box_kept():
    box = _zigzag_box()
    out = smooth_curve(box, 35.0)
    # the box's bottom corners and the top's ends on the sides are still there, exactly
    for corner in ([2000.0, 1000.0], [0.0, 1000.0], box.points[0], box.points[-3]):
        assert np.min(np.linalg.norm(out.points - corner, axis=1)) < 1e-9
    # the sides and the bottom stay straight: every point off the top lies on them
    low = out.points[out.points[:, 1] > 120.0]
    on_side = (np.abs(low[:, 0]) < 1e-9) | (np.abs(low[:, 0] - 2000.0) < 1e-9) | (np.abs(low[:, 1] - 1000.0) < 1e-9)
    assert on_side.all()
    # the teeth (12 m from trough to tip) shrink to under 1 m around the mean line, 106 m
    inner = out.points[(out.points[:, 1] < 120.0) & (out.points[:, 0] > 200) & (out.points[:, 0] < 1800)]
    assert np.ptp(inner[:, 1]) < 1.0 and abs(np.mean(inner[:, 1]) - 106.0) < 0.5


def test_features_longer_than_the_element_are_kept():
    xs = np.linspace(0.0, 2000.0, 201)
    gentle = mj.Curve(np.c_[xs, 500.0 + 50.0 * np.sin(2 * np.pi * xs / 2000.0)], name="h")
    out = smooth_curve(gentle, 35.0)
    # a Gaussian of 35 m on a 2 km wavelength moves it by about 50 (2 pi 35 / 2000)^2 / 2 = 0.3 m
    assert np.max(gentle.project(out.points).distance) < 0.5
    assert np.array_equal(out.points[[0, -1]], gentle.points[[0, -1]])  # the ends stay


@pytest.mark.parametrize("name", ["model1", "model2", "zigzag_smooth"])
def test_built_in_smooth_curves_move_little(name):
    ex = mj.examples.load(name)
    size = mj.size_field(ex.model, scaleref=ex.scaleref)
    for c, s in zip(ex.curves, smooth_curves(list(ex.curves), size, 1.0)):
        scl = size.sample(s.points)
        assert np.max(c.project(s.points).distance / scl) < 0.1


@pytest.mark.slow
def test_smooth_trades_the_teeth_for_the_time_step():
    """The sharp zigzag: smooth follows the smoothed topography (status ok) at a larger
    smallest di/scl than refine, which follows the teeth themselves."""
    ex = mj.examples.load("zigzag")
    res = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=mj.Options().replace(follow="smooth"))
    smooth = mj.quality_report(res.mesh, ex.model, res.curves, scaleref=ex.scaleref)
    original = mj.quality_report(res.mesh, ex.model, ex.curves, scaleref=ex.scaleref)
    assert res.status == "ok" and smooth["curves"]["domain"]["max"] <= 0.1
    assert original["curves"]["domain"]["max"] > 0.3  # the teeth are not followed
    assert smooth["di_over_scl"]["min"] >= 0.5 and smooth["q"]["min"] >= 0.6
