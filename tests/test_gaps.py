"""Pinch-outs and close curves (issue 20 item 3): the gap between facing curves, the size
limit across it, and meshes that follow both curves of a narrow gap."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

import meshopt_jax as mj  # noqa: E402
from meshopt_jax._gaps import curve_gaps, limit_gaps  # noqa: E402

W, H = 4000.0, 2000.0
BOX = mj.Curve([[0, 0], [W, 0], [W, H], [0, H]], closed=True, name="domain")


def _line(x0, z0, x1, z1, name, n=41):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return mj.Curve((1 - t) * np.array([x0, z0]) + t * np.array([x1, z1]), name=name)


def _flat_size(value=100.0, d=10.0):
    return mj.SizeField(np.full((int(H / d) + 1, int(W / d) + 1), value), (d, d))


def test_parallel_curves_gap_is_their_distance():
    a, b = _line(0, 800, W, 800, "a"), _line(0, 870, W, 870, "b")
    p, _, g = curve_gaps([a, b], 20.0)
    assert len(p) > 300  # both curves, all along
    assert np.allclose(g, 70.0)


def test_junction_at_a_wide_angle_is_not_a_gap_but_a_narrow_wedge_is():
    # a horizon ending on the box side at 90 degrees: its points near the side face the
    # side along their tangent, not across, so no gap smaller than 800 m (to top/bottom)
    p, _, g = curve_gaps([BOX, _line(0, 800, W, 800, "h")], 20.0)
    assert g.min() == pytest.approx(800.0, abs=1.0)
    # a 40-degree junction is still a corner, a 20-degree one is a pinch-out
    for angle, narrow in ((40.0, False), (20.0, True)):
        t = np.tan(np.radians(angle))
        a, b = _line(0, 800, 2000, 800, "a"), _line(2000 - 500 / t, 300, 2000, 800, "b")
        p, _, g = curve_gaps([a, b], 10.0)
        near_tip = np.linalg.norm(p - [2000, 800], axis=1) < 200
        assert near_tip.any() == narrow
        if narrow:  # the gap grows as the distance from the tip times sin(angle)
            r = np.linalg.norm(p[near_tip] - [2000, 800], axis=1)
            assert np.all(g[near_tip] <= r * np.sin(np.radians(angle)) + 1e-9)


def test_limit_puts_across_layers_in_the_gap_and_grades_back():
    a, b = _line(0, 800, W, 800, "a"), _line(0, 860, W, 860, "b")  # 60 m gap, 100 m size
    size = _flat_size()
    out = limit_gaps(size, [a, b], across=1.0, grade=0.25, floor=0.25)
    mid = np.c_[np.linspace(200, 3800, 50), np.full(50, 830.0)]
    assert np.all(out.sample(mid) <= 60.0 / 1.5 + 1e-9)  # one layer of height 1.5 d fits
    assert np.all(out.sample(np.c_[mid[:, 0], np.full(50, 830.0 + 300)]) == 100.0)  # (100 - 40) / 0.25 = 240 m away
    dz = np.abs(np.diff(out.values, axis=0)) / 10.0
    assert dz.max() <= 0.25 + 1e-9  # graded
    two = limit_gaps(size, [a, b], across=2.0, grade=0.25, floor=0.1)
    assert np.all(two.sample(mid) <= 60.0 / 3.0 + 1e-9)
    floored = limit_gaps(size, [a, b], across=2.0, grade=0.25, floor=0.5)
    assert floored.values.min() == pytest.approx(50.0)


def test_wide_gaps_and_across_zero_leave_the_size_alone():
    size = _flat_size()
    a, b = _line(0, 800, W, 800, "a"), _line(0, 960, W, 960, "b")  # 160 m >= 1.5 * 100
    assert limit_gaps(size, [BOX, a, b], across=1.0, grade=0.25, floor=0.25) is size
    close = _line(0, 830, W, 830, "c")
    assert limit_gaps(size, [BOX, a, close], across=0.0, grade=0.25, floor=0.25) is size
    with pytest.raises(mj.MeshoptError, match="across"):
        mj.Options().replace(across=-1)


@pytest.mark.parametrize("name", ["model1", "model2", "zigzag_smooth"])
def test_built_in_models_have_no_narrow_gap(name):
    ex = mj.examples.load(name)
    size = mj.size_field(ex.model, scaleref=ex.scaleref)
    assert limit_gaps(size, list(ex.curves), across=1.0, grade=0.25, floor=0.25) is size


def _closing_layers(gap_end):
    """Two interfaces closing from 500 m to ``gap_end`` at the right side, 100 m elements."""
    d = 10.0
    x, z = np.arange(0, W + d, d), np.arange(0, H + d, d)
    X, Z = np.meshgrid(x, z)
    zb = 1300.0 + (800.0 + gap_end - 1300.0) * X / W
    vp = np.where(Z < 800, 1800.0, np.where(Z < zb, 2500.0, 3200.0))
    xs = np.linspace(0, W, 81)
    a = mj.Curve(np.c_[xs, np.full_like(xs, 800.0)], name="A")
    b = mj.Curve(np.c_[xs, 1300.0 + (800.0 + gap_end - 1300.0) * xs / W], name="B")
    return mj.VelocityModel(vp, (d, d)), [BOX, a, b]


@pytest.mark.slow
def test_a_layer_thinner_than_an_element_is_followed_on_both_sides():
    model, curves = _closing_layers(30.0)  # 0.3 elements at the right side
    res = mj.mesh_model(model, curves, scaleref=60.0)
    rep = mj.quality_report(res.mesh, model, res.curves, scaleref=60.0)
    fits = {k: v["max"] for k, v in rep["curves"].items()}
    assert res.status == "ok" and max(fits.values()) <= 0.1, fits
    assert rep["q"]["min"] >= 0.6
    # without the limit the curves can still be followed (the start's curve vertices), but
    # only by squeezing triangles into the gap: q min 0.27 on today's start (and the curves
    # 0.2 scl off on the former 50 + 15 step start)
    off = mj.mesh_model(model, curves, scaleref=60.0, options=mj.Options().replace(across=0))
    rep0 = mj.quality_report(off.mesh, model, off.curves, scaleref=60.0)
    assert rep0["q"]["min"] < 0.5 or max(v["max"] for v in rep0["curves"].values()) > 0.1


def test_feature_limits_follow_bends_and_key_point_pieces():
    """follow="refine" (issue 20 item 2): a straight or gently curved curve asks nothing; a
    zigzag's pieces between corners bound the edge (d <= piece / sqrt(3)); a bump narrower
    than an element asks for a size whose chord misses it by at most the tolerance."""
    from meshopt_jax._features import feature_limits

    size = _flat_size(100.0)
    xs = np.linspace(0, W, 401)
    smooth = mj.Curve(np.c_[xs, 800 + 100 * np.sin(2 * np.pi * xs / W)], name="s")  # R ~ 4000 m
    p, w = feature_limits([BOX, smooth], size, tolerance=0.1, floor=0.25)
    assert len(p) == 0
    xz = np.arange(0, W + 1, 40.0)
    zig = mj.Curve(np.c_[xz, 800 + 30 * (np.arange(len(xz)) % 2)], name="z")  # pieces of 50 m
    p, w = feature_limits([zig], size, tolerance=0.1, floor=0.25)
    assert len(p) > 0 and np.allclose(w, 50.0 / np.sqrt(3.0))
    bump_x = np.linspace(1900, 2100, 81)
    bump = np.c_[bump_x, 800 + 15 * np.exp(-(((bump_x - 2000) / 25) ** 2))]  # 15 m high, 50 m wide
    curve = mj.Curve(np.vstack([[0, 800], bump, [W, 800]]), name="b")
    p, w = feature_limits([curve], size, tolerance=0.1, floor=0.25)
    assert len(p) > 0 and np.all(np.abs(p[:, 0] - 2000) < 200) and w.min() >= 25.0 - 1e-9
    # the chord of an edge of the size asked for (arc length e around the bump's top)
    # misses it by at most the tolerance; an edge 1 / 0.8 longer (the next size up) would not
    x = np.linspace(1800, 2200, 40001)
    z = 800 + 15 * np.exp(-(((x - 2000) / 25) ** 2))
    arc = np.r_[0, np.cumsum(np.hypot(np.diff(x), np.diff(z)))]
    mid = arc[np.argmin(np.abs(x - 2000))]
    top = np.argmin(np.abs(p[:, 0] - 2000))

    def miss(e):
        win = np.abs(arc - mid) <= e / 2
        return np.max(z[win] - z[win][0])

    assert miss(np.sqrt(3.0) * w[top]) <= 0.1 * 100 + 0.5
    assert miss(np.sqrt(3.0) * w[top] / 0.8) > 0.1 * 100


@pytest.mark.slow
def test_sharp_zigzag_is_followed_with_refine():
    """The thesis's sharp zigzag (teeth under the element size): refine makes every tooth a
    vertex (status ok, the topography on the edges), where the velocity's size alone cuts
    them (0.75 scl off)."""
    ex = mj.examples.load("zigzag")
    res = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref)
    rep = mj.quality_report(res.mesh, ex.model, res.curves, scaleref=ex.scaleref)
    assert res.status == "ok" and rep["curves"]["domain"]["max"] <= 0.1
    assert rep["q"]["min"] >= 0.5
    # the curve as given: its last tooth moved 3.5 m on from the 39-degree side corner
    # (`_corners`), within the tolerance; with the tooth and the corner as vertices the
    # corner's one triangle has di <= 0.195 scl at q >= 0.5 (Gmsh: 0.206 at q 0.18)
    given = mj.quality_report(res.mesh, ex.model, ex.curves, scaleref=ex.scaleref)
    assert given["curves"]["domain"]["max"] <= 0.1
    assert given["di_over_scl"]["min"] > 0.2
    off = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=mj.Options().replace(follow="off"))
    assert off.status.startswith("curves off: domain")


def test_a_junction_is_not_a_zero_gap():
    """A horizon ending on the domain's side touches it: a junction, not a gap of 0 m
    (counted, it floored the size there). The side's sample at the junction point itself
    must not count, wherever the sampling puts one."""
    box = mj.Curve([[0, 0], [600, 0], [600, 400], [0, 400]], closed=True, name="domain")
    h = mj.Curve(np.c_[np.linspace(0, 600, 31), np.full(31, 260.0)], name="h")  # ends at (0, 260), (600, 260)
    for spacing in (40.0, 8.0, 35.0):  # 40 and 8 put a side sample (a midpoint) exactly at z = 260
        p, q, g = curve_gaps([box, h], spacing)
        assert g.min() > 100.0, (spacing, g.min())
