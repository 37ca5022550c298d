import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from meshopt_jax import examples  # noqa: E402
from meshopt_jax._errors import MeshoptError  # noqa: E402
from meshopt_jax._plotting import plot_model  # noqa: E402
from meshopt_jax._sizing import expected_triangles, size_field  # noqa: E402


def box_polygon(box):
    xmin, xmax, zmin, zmax = box
    return np.array([[xmin, zmin], [xmax, zmin], [xmax, zmax], [xmin, zmax]])


def test_names_and_unknown():
    assert examples.names() == ["model1", "model2", "zigzag", "zigzag_smooth", "faulted"]
    with pytest.raises(MeshoptError, match=r"unknown example 'model3'; the built-in ones are model1, model2, zigzag"):
        examples.load("model3")


@pytest.mark.parametrize("name", examples.names())
def test_example_is_consistent(name):
    e = examples.load(name)
    assert e.name == name
    assert e.domain.closed and e.domain.signed_area > 0
    assert all(not c.closed for c in e.interfaces)
    assert e.curves == (e.domain, *e.interfaces)
    ny, nx = e.model.vp.shape
    assert nx <= 520 and ny <= 320
    assert max(e.model.spacing) <= e.scaleref / 3.5  # the grid resolves the size contrasts
    for c in e.curves:
        c.check_inside(e.model)
    # a few thousand triangles over the padded box at the recommended scaleref
    field = size_field(e.model, scaleref=e.scaleref, padding=e.padding)
    n = expected_triangles(field, box_polygon(e.box))
    assert 1500 <= n <= 6000, n


@pytest.mark.parametrize("name", ["model1", "model2"])
def test_water_above_topography_and_a_jump_below(name):
    e = examples.load(name)
    top = e.domain.points[e.domain.points[:, 1] < 1999.0]
    above = e.model.sample(top - [0.0, 30.0])
    below = e.model.sample(top + [0.0, 30.0])
    np.testing.assert_allclose(above, 1500.0)
    assert np.all(below > 2000.0)


def test_model2_interfaces_are_ordered_apart_and_jump():
    e = examples.load("model2")
    field = size_field(e.model, scaleref=e.scaleref)
    top = e.domain.points[e.domain.points[:, 1] < 1999.0]
    curves = [top] + [c.points for c in e.interfaces]
    assert len(e.interfaces) == 3
    for upper, lower in zip(curves[:-1], curves[1:]):
        np.testing.assert_allclose(upper[:, 0], lower[:, 0])
        gap = lower[:, 1] - upper[:, 1]
        scl_below = field.sample(lower + [0.0, 10.0])
        assert np.all(gap >= 2.0 * scl_below), (gap.min(), scl_below.max())
    for c in e.interfaces:
        # ends on the domain's sides, strictly inside otherwise, velocity jumps across
        assert c.points[0, 0] == 0.0 and c.points[-1, 0] == 4000.0
        jump = e.model.sample(c.points + [0.0, 12.0]) - e.model.sample(c.points - [0.0, 12.0])
        assert np.all(jump > 300.0)


def test_zigzag_is_rough_and_smoothed_one_is_not():
    def turning(p):
        d = np.diff(p, axis=0)
        a = np.arctan2(d[:, 1], d[:, 0])
        return np.sum(np.abs(np.angle(np.exp(1j * np.diff(a)))))

    rough = examples.load("zigzag").domain.points
    smooth = examples.load("zigzag_smooth").domain.points
    rough_top, smooth_top = rough[:-2], smooth[:-2]
    assert turning(smooth_top) < 0.1 * turning(rough_top)
    # the smoothed topography stays close to model 1's (well within the 12 m zigzag amplitude)
    m1 = examples.load("model1").domain.points[:-2]
    assert np.max(np.abs(np.interp(m1[:, 0], smooth_top[:, 0], smooth_top[:, 1]) - m1[:, 1])) < 2.0
    np.testing.assert_array_equal(smooth_top[[0, -1]], rough_top[[0, -1]])
    # the velocity model is model 1's (figure 5-14: the first model with a zigzag curve)
    np.testing.assert_array_equal(examples.load("zigzag").model.vp, examples.load("model1").model.vp)


@pytest.mark.parametrize("name", examples.names())
def test_plot_model_writes_png(name, tmp_path):
    e = examples.load(name)
    fig, ax = plt.subplots()
    try:
        assert plot_model(e.model, e.curves, ax=ax) is ax
        path = tmp_path / f"{name}.png"
        fig.savefig(path, dpi=60)
    finally:
        plt.close(fig)
    assert path.stat().st_size > 5000
    assert len(ax.lines) == len(e.curves)
    np.testing.assert_allclose(ax.lines[0].get_xydata()[[0, -1]], e.domain.points[[0, 0]])  # drawn closed


def _layer_of(points):
    """The analytic layer (0 water, 1..5 below the sea floor and each horizon) at points (host)."""
    from meshopt_jax._examples import _f_horizons, _rough_topography

    x, z = points[:, 0], points[:, 1]
    return (z >= _rough_topography(x)).astype(int) + sum((z >= h).astype(int) for h in _f_horizons(x, z))


def test_faulted_horizons_lie_on_the_true_layer_boundaries():
    e = examples.load("faulted")
    assert [c.name for c in e.interfaces] == ["vp=2251", "vp=2600", "vp=3088", "vp=3639"]
    h = max(e.model.spacing)
    for c in e.interfaces:
        # 1.5 grid spacings either way along the normal: different layers of the analytic
        # model (not the grid), and a jump of vp over 5 %
        tangent = np.gradient(c.points, axis=0)
        normal = np.c_[-tangent[:, 1], tangent[:, 0]] / np.linalg.norm(tangent, axis=1)[:, None]
        a, b = c.points - 1.5 * h * normal, c.points + 1.5 * h * normal
        assert np.all(_layer_of(a) != _layer_of(b)), c.name
        va, vb = e.model.sample(a), e.model.sample(b)
        assert np.all(np.abs(va - vb) > 0.05 * np.minimum(va, vb)), c.name


def test_faulted_has_a_pinch_out_a_fault_and_a_rough_sea_floor():
    e = examples.load("faulted")
    field = size_field(e.model, scaleref=e.scaleref)
    ends_inside = [c for c in e.interfaces if not (c.points[0, 0] == 0.0 and c.points[-1, 0] == 4000.0)]
    # one horizon, layer 2's base, stops at the pinch-out (x = 900, where the layer is
    # thinner than a grid cell within 8 / 0.1 m of it), on the horizon above it: within
    # the join tolerance (0.5 scl), so mesh_model joins it
    (base2,) = ends_inside
    assert base2.name == "vp=2600" and base2.points[-1, 0] == 4000.0
    assert 900.0 <= base2.points[0, 0] <= 900.0 + 8.0 / 0.1
    top2 = e.interfaces[0]
    assert top2.project(base2.points[:1]).distance[0] < 0.5 * field.sample(base2.points[:1])[0]
    # the fault: every horizon steps down by the throw (90 m) across it, steeply
    for c in e.interfaces:
        steep = np.abs(np.diff(c.points[:, 1])) > np.abs(np.diff(c.points[:, 0]))  # over 45 degrees
        assert 2700.0 < c.points[1:][steep, 0].min() and c.points[1:][steep, 0].max() < 3400.0, c.name
    # every horizon at least 2 scl (its own) below the sea floor
    top = e.domain.points[e.domain.points[:, 1] < 1999.0]
    for c in e.interfaces:
        gap = c.points[:, 1] - np.interp(c.points[:, 0], top[:, 0], top[:, 1])
        assert np.all(gap >= 2 * field.sample(c.points)), c.name
    # a rough sea floor: it turns 3 times as much as model 1's smooth one
    def turning(p):
        a = np.arctan2(*np.diff(p, axis=0).T[::-1])
        return np.sum(np.abs(np.angle(np.exp(1j * np.diff(a)))))

    assert turning(top) > 3 * turning(examples.load("model1").domain.points[:-2])
