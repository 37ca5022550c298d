import numpy as np
import pytest

from meshopt_jax._curves import (
    Curve,
    as_curves,
    closest_on_polyline,
    domain_curve,
    intersections,
    junctions,
    key_points,
)
from meshopt_jax._errors import MeshoptError
from meshopt_jax._sizing import VelocityModel

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])


def zigzag(n=41, amp=3.0, dx=5.0):
    x = dx * np.arange(n)
    return np.column_stack([x, 100.0 + amp * (-1.0) ** np.arange(n)])


def turning(points):
    """Total absolute turning angle of an open polyline (a discrete curvature integral)."""
    d = np.diff(points, axis=0)
    ang = np.arctan2(d[:, 1], d[:, 0])
    return float(np.sum(np.abs(np.angle(np.exp(1j * np.diff(ang))))))


def test_length_segments_area():
    c = Curve(SQUARE, closed=True, name="box")
    assert c.length == 40.0
    seg = c.segments()
    assert seg.shape == (4, 2, 2)
    np.testing.assert_array_equal(seg[-1], [[0.0, 10.0], [0.0, 0.0]])
    assert c.signed_area == 100.0
    o = Curve(SQUARE)
    assert o.length == 30.0 and o.segments().shape == (3, 2, 2)
    with pytest.raises(ValueError):
        c.points[0, 0] = 5.0


@pytest.mark.parametrize(
    "points, closed, match",
    [
        (np.zeros((1, 2)), False, r"curve 'c': an open curve needs at least 2 points, got 1"),
        (SQUARE[:2], True, r"a closed curve needs at least 3 points, got 2"),
        (np.zeros((3, 3)), False, r"points must have shape \(k, 2\)"),
        (np.array([[0.0, 0.0], [np.nan, 1.0], [2.0, 2.0]]), False, r"1 points have NaN/inf coordinates, first is point 1"),
        (np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 0.0]]), False, r"points 1 and 2 are the same, \(1.0, 1.0\)"),
        (np.vstack([SQUARE, SQUARE[:1]]), True, r"must not repeat its first point"),
        (np.array([[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]]), True, r"crosses itself: segment 0 \(points 0-1\) meets segment 2"),
    ],
)
def test_validation(points, closed, match):
    with pytest.raises(ValueError, match=match):
        Curve(points, closed=closed, name="c")


def test_the_self_crossing_message_names_the_crossing_point():
    # a bow tie: segments 0 (0,0)-(2000,990) and 2 (2000,0)-(0,990) cross at (1000, 495)
    bow = np.array([[0.0, 0.0], [2000.0, 990.0], [2000.0, 0.0], [0.0, 990.0]])
    with pytest.raises(MeshoptError, match=r"at \(1000\.0, 495\.0\)"):
        Curve(bow, closed=True, name="domain")


def test_touching_closed_curve_is_rejected_but_open_figure_eight_is_allowed():
    # vertex 4 touches segment 0-1 at (5, 0)
    touch = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0, 10.0], [5.0, 0.0 + 0.0], [0.0, 10.0]])
    with pytest.raises(ValueError, match="crosses itself"):
        Curve(touch, closed=True)
    Curve(np.array([[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]]))  # open: not checked


def test_check_inside():
    model = VelocityModel(np.full((11, 21), 2000.0), (1.0, 1.0))  # x in [0, 20], z in [0, 10]
    Curve(SQUARE, closed=True).check_inside(model)
    c = Curve(np.array([[1.0, 1.0], [25.0, 5.0], [30.0, 5.0]]), name="horizon")
    with pytest.raises(ValueError, match=r"curve 'horizon': 2 points lie outside .* first is point 1 at \(x, z\) = \(25, 5\)"):
        c.check_inside(model)


def test_resample_open_keeps_ends_and_spacing():
    c = Curve(np.array([[0.0, 0.0], [100.0, 0.0]]))
    r = c.resample(10.0)
    np.testing.assert_allclose(r.points[:, 0], np.arange(0.0, 101.0, 10.0))
    # an L shape: the corner is kept, each arm gets round(len / spacing) segments
    c = Curve(np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 20.0]]))
    r = c.resample(4.0)
    assert any(np.allclose(p, [30.0, 0.0]) for p in r.points)
    assert len(r.points) == 8 + 5 + 1
    np.testing.assert_allclose(r.points[[0, -1]], c.points[[0, -1]])
    np.testing.assert_allclose(r.length, c.length)
    # without corners the points are uniform in arc length and cut the corner
    u = c.resample(5.0, corner_angle=None)
    np.testing.assert_allclose(np.linalg.norm(np.diff(u.points, axis=0), axis=1), 5.0)


def test_resample_closed_keeps_box_corners():
    c = Curve(SQUARE, closed=True, name="box").resample(2.5)
    assert len(c.points) == 16 and c.closed and c.name == "box"
    for corner in SQUARE:
        assert np.min(np.linalg.norm(c.points - corner, axis=1)) < 1e-12
    assert c.signed_area == pytest.approx(100.0)
    with pytest.raises(ValueError, match="resample spacing must be a positive"):
        c.resample(0.0)


def test_moving_average_matches_matlab_smooth():
    # MATLAB: smooth([1 2 3 4 10], 5) = [1, 2, 4, 17/3, 10]
    y = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    c = Curve(np.column_stack([np.arange(5.0), y]))
    np.testing.assert_allclose(c.smooth_moving_average(5).points[:, 1], [1.0, 2.0, 4.0, 17 / 3, 10.0])
    # an even span is reduced by one, as in MATLAB: span 4 -> 3
    np.testing.assert_allclose(c.smooth_moving_average(4).points[:, 1], [1.0, 2.0, 3.0, 17 / 3, 10.0])


def test_smoothing_keeps_ends_reduces_zigzag_curvature_and_straight_lines():
    c = Curve(zigzag())
    for s in (c.smooth_moving_average(5), c.smooth_gaussian(8.0)):
        np.testing.assert_array_equal(s.points[[0, -1]], c.points[[0, -1]])
        assert turning(s.points) < 0.3 * turning(c.points)
        assert np.ptp(s.points[5:-5, 1]) < 0.3 * np.ptp(c.points[:, 1])
    line = Curve(np.column_stack([np.linspace(0, 50, 11) ** 1.3, 2.0 * np.linspace(0, 50, 11) ** 1.3 + 1.0]))
    for s in (line.smooth_moving_average(5), line.smooth_gaussian(10.0)):
        # points stay on the line z = 2 x + 1 (odd reflection at the ends keeps it unbiased)
        np.testing.assert_allclose(s.points[:, 1], 2.0 * s.points[:, 0] + 1.0, atol=1e-9)


def test_smoothing_section_only_changes_that_section():
    c = Curve(zigzag())  # segments are about 7.8 m long
    s = c.smooth_gaussian(8.0, section=(60.0, 160.0))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c.points, axis=0), axis=1))])
    inside = (arc >= 60.0) & (arc <= 160.0)
    np.testing.assert_array_equal(s.points[~inside], c.points[~inside])
    assert np.all(np.abs(s.points[inside, 1] - 100.0) < 0.5 * 3.0)
    with pytest.raises(ValueError, match="holds no vertex"):
        c.smooth_moving_average(5, section=(1e4, 2e4))
    with pytest.raises(ValueError, match="start < end"):
        c.smooth_moving_average(5, section=(50.0, 10.0))


def test_smoothing_closed_curve_is_periodic():
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    r = 100.0 + 5.0 * (-1.0) ** np.arange(60)
    c = Curve(np.column_stack([r * np.cos(t), r * np.sin(t)]), closed=True)
    for s in (c.smooth_moving_average(5), c.smooth_gaussian(15.0)):
        rad = np.linalg.norm(s.points, axis=1)
        assert np.ptp(rad) < 0.25 * np.ptp(r)  # every vertex smoothed, including across the seam
        assert s.closed


def test_smoothing_errors():
    c = Curve(zigzag())
    with pytest.raises(ValueError, match="span must be a positive integer"):
        c.smooth_moving_average(0)
    with pytest.raises(ValueError, match="smoothing length must be a positive"):
        c.smooth_gaussian(-1.0)


def test_closest_on_polyline_by_hand():
    poly = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = np.array([[5.0, 3.0], [12.0, 5.0], [-2.0, -1.0]])
    c, d = closest_on_polyline(pts, poly)
    np.testing.assert_allclose(c, [[5, 0], [10, 5], [0, 0]])
    np.testing.assert_allclose(d, [3, 2, np.sqrt(5)])
    # The same through the curve, with the segment, its parameter and the arc position.
    proj = Curve(poly).project(pts)
    np.testing.assert_array_equal(proj.points, c)
    np.testing.assert_array_equal(proj.distance, d)
    assert proj.segment.tolist() == [0, 1, 0]
    np.testing.assert_allclose(proj.t, [0.5, 0.5, 0.0])
    np.testing.assert_allclose(proj.arc, [5.0, 15.0, 0.0])


def test_loop_points_label_and_projection_of_a_closed_curve():
    c = Curve(SQUARE, closed=True)
    loop = c.loop_points()
    assert loop.shape == (5, 2)
    np.testing.assert_array_equal(loop[-1], loop[0])
    np.testing.assert_array_equal(Curve(SQUARE).loop_points(), SQUARE)
    np.testing.assert_array_equal(c.arc_lengths(), [0.0, 10.0, 20.0, 30.0, 40.0])
    assert c.label(3) == "curve_3" and Curve(SQUARE, name="top").label(3) == "top"
    # The closing segment counts: (-1, 5) is 1 m from the left side, at arc length 35.
    proj = c.project(np.array([[-1.0, 5.0]]))
    np.testing.assert_allclose(proj.points, [[0.0, 5.0]])
    np.testing.assert_allclose(proj.distance, [1.0])
    assert proj.segment.tolist() == [3]
    np.testing.assert_allclose(proj.arc, [35.0])


def test_intersections_junctions_and_key_points():
    box = Curve(SQUARE, closed=True, name="box")
    horizon = Curve(np.array([[0.0, 4.0], [10.0, 6.0]]), name="h")
    fault = Curve(np.array([[5.0, 0.0], [5.0, 10.0]]), name="f")
    hit = intersections(horizon.loop_points(), fault.loop_points())
    np.testing.assert_allclose(hit, [[5.0, 5.0]])
    assert intersections(SQUARE[:2], SQUARE[:2] + [0.0, 1.0]).shape == (0, 2)  # parallel
    curves = [box, horizon, fault]
    # The horizon ends on the box's left and right sides and crosses the fault.
    np.testing.assert_allclose(np.sort(junctions(curves, 1), axis=0), [[0.0, 4.0], [5.0, 5.0], [10.0, 6.0]])
    assert junctions([horizon], 0).shape == (0, 2)
    keys = {tuple(np.round(k, 9)) for k in key_points(curves).tolist()}
    corners = {tuple(p) for p in SQUARE.tolist()}
    assert keys == corners | {(0.0, 4.0), (10.0, 6.0), (5.0, 0.0), (5.0, 10.0), (5.0, 5.0)}
    assert key_points([]).shape == (0, 2)


def test_domain_curve_is_the_first_closed_one():
    box = Curve(SQUARE, closed=True, name="box")
    inner = Curve(SQUARE / 2 + 2, closed=True, name="inner")
    horizon = Curve(np.array([[0.0, 4.0], [10.0, 6.0]]), name="h")
    assert domain_curve([horizon, box, inner]) is box
    assert domain_curve(box) is box
    assert as_curves(box) == (box,)
    with pytest.raises(MeshoptError, match="no closed domain curve among the 1 curves"):
        domain_curve([horizon])
    with pytest.raises(MeshoptError, match="curves must be Curve objects, got ndarray"):
        domain_curve([box, SQUARE])


def test_validation_errors_are_meshopt_errors():
    with pytest.raises(MeshoptError, match="at least 3 points"):
        Curve(SQUARE[:2], closed=True)
    with pytest.raises(MeshoptError, match="resample spacing"):
        Curve(SQUARE).resample(0.0)

