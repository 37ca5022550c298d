"""Near-junctions (issue 20 item 1): open-curve ends near another curve are joined to it
before meshing; farther ends stay free; a join that would cross a curve is refused."""

import io

import jax
import numpy as np
import pytest
from matplotlib.path import Path

jax.config.update("jax_enable_x64", True)

import meshopt_jax as mj  # noqa: E402
from meshopt_jax._curves import key_points  # noqa: E402
from meshopt_jax._joins import join_curves  # noqa: E402
from meshopt_jax._progress import Display  # noqa: E402


class _Const:
    """A size field with scl = value everywhere (join_curves only samples it)."""

    def __init__(self, value):
        self.value = value

    def sample(self, points):
        return np.full(len(points), float(self.value))


BOX = mj.Curve([[0, -50], [100, -50], [100, 50], [0, 50]], closed=True, name="domain")


def _line(points, name="a"):
    return mj.Curve(np.asarray(points, float), name=name)


def test_short_end_is_extended_onto_the_domain():
    curves, joins = join_curves([BOX, _line([[20, 0], [60, 1], [94, 2]])], _Const(20.0), 0.5)
    assert len(joins) == 1
    j = joins[0]
    assert (j.curve, j.end, j.target, j.kind) == ("a", "end", "domain", "extended")
    end = curves[1].points[-1]
    assert end[0] == 100.0  # exactly on the side: a junction the key points find
    assert j.distance == pytest.approx(np.linalg.norm(end - [94, 2]))
    assert "a end extended to domain" in str(j)
    keys = key_points(curves)
    assert np.min(np.linalg.norm(keys - end, axis=1)) < 1e-12


def test_overshoot_is_trimmed_and_start_end_both_joined():
    curves, joins = join_curves([BOX, _line([[-4, 0], [50, 0], [104, 0]])], _Const(20.0), 0.5)
    assert [(j.end, j.kind) for j in joins] == [("start", "trimmed"), ("end", "trimmed")]
    assert np.allclose(curves[1].points[[0, -1]], [[0, 0], [100, 0]])
    assert [j.distance for j in joins] == pytest.approx([4.0, 4.0])


def test_far_end_stays_free_and_unchanged_curves_are_the_same_objects():
    a = _line([[20, 0], [60, 0], [85, 0]])  # 15 m short: 0.75 scl
    curves, joins = join_curves([BOX, a], _Const(20.0), 0.5)
    assert joins == () and curves[1] is a
    curves, joins = join_curves([BOX, _line([[20, 0], [95, 0]])], _Const(20.0), 0.0)
    assert joins == ()  # join_tolerance 0: off


def test_end_near_another_interface_joins_it():
    b = _line([[0, 10], [100, 10]], name="b")
    a = _line([[0, -20], [40, 0], [50, 6]])  # ends 4 m below b, heading towards it
    curves, joins = join_curves([BOX, b, a], _Const(20.0), 0.5)
    assert [(j.curve, j.target) for j in joins] == [("a", "b")]
    assert curves[2].points[-1][1] == pytest.approx(10.0)


@pytest.mark.parametrize("name", ["model1", "model2", "zigzag_smooth"])
def test_built_in_curves_need_no_join(name):
    ex = mj.examples.load(name)
    size = mj.size_field(ex.model, scaleref=ex.scaleref)
    curves, joins = join_curves(ex.curves, size, 0.5)
    assert joins == () and all(c is d for c, d in zip(curves, ex.curves))


def test_join_that_crosses_itself_is_refused():
    # the curve winds round: its end points at the side through its own earlier part
    hook = _line([[20, 6], [95, 6], [95, -6], [80, -6], [80, 3], [90.5, 3]])
    with pytest.raises(mj.MeshoptError, match="would make it cross itself"):
        join_curves([BOX, hook], _Const(20.0), 0.5)


def test_join_that_crosses_another_curve_is_refused():
    # a runs up along the side: its tangent misses it within reach, so it would join the
    # nearest point of the side, through b (whose own nearest point lies behind a's end)
    a = _line([[60, -30], [89, -9.5], [92, 0]])
    b = _line([[94.25, -3.045], [97, 1.74]], name="b")
    with pytest.raises(mj.MeshoptError, match="would make it cross curve 'b'"):
        join_curves([BOX, a, b], _Const(20.0), 0.5)


def test_options_hold_the_join_tolerance():
    assert mj.Options().curves.join_tolerance == 0.5
    assert mj.Options().replace(join_tolerance=0).curves.join_tolerance == 0.0
    with pytest.raises(mj.MeshoptError, match="join_tolerance"):
        mj.Options().replace(join_tolerance=-1)
    with pytest.raises(mj.MeshoptError, match="join_tolerance"):
        mj.Options().replace(join_tolerance="x")


def test_display_prints_one_joins_line():
    out = io.StringIO()
    display = Display(stream=out, verbosity=1, live=False)
    display.event("optimise", "joins", 0, 1, {"joins": 1, "text": "a end extended to domain by 4 m (0.2 scl)"})
    assert out.getvalue().splitlines() == ["joins                  a end extended to domain by 4 m (0.2 scl)"]


# ----------------------------------------------------------------------------- end to end


def _cut(curve, x0=None, x1=None):
    """The curve between x0 and x1 (interpolated ends)."""
    p, x = curve.points, curve.points[:, 0]
    keep = (x > (x0 if x0 is not None else -np.inf)) & (x < (x1 if x1 is not None else np.inf))
    ends = [[[v, np.interp(v, x, p[:, 1])]] for v in (x0, x1)]
    parts = ([ends[0]] if x0 is not None else []) + [p[keep]] + ([ends[1]] if x1 is not None else [])
    return mj.Curve(np.vstack(parts), name=curve.name)


def _single_triangle_corners_ok(mesh, domain, max_angle=100.0):
    """Boundary vertices with one triangle, each at a domain corner sharper than max_angle."""
    count = np.bincount(mesh.triangles.ravel(), minlength=mesh.n_points)
    single = np.flatnonzero(mesh.boundary_vertices() & (count == 1))
    pts = domain.points
    prev, nxt = np.roll(pts, 1, axis=0) - pts, np.roll(pts, -1, axis=0) - pts
    cos = np.sum(prev * nxt, axis=1) / (np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1))
    sharp = pts[np.degrees(np.arccos(np.clip(cos, -1, 1))) < max_angle]
    d = np.linalg.norm(mesh.points[single][:, None] - sharp[None], axis=2).min(axis=1) if len(single) else np.zeros(0)
    return bool(np.all(d < 1e-6 * 4000))


@pytest.fixture(scope="module")
def shortened_model2():
    ex = mj.examples.load("model2")
    scaleref = 2 * ex.scaleref
    size = mj.size_field(ex.model, scaleref=scaleref)
    i1, i2, i3 = ex.interfaces
    s1 = float(size.sample(i1.points[:1])[0])
    s3 = float(size.sample(i3.points[-1:])[0])
    curves = (ex.domain, _cut(i1, x0=0.3 * s1), i2, _cut(i3, x1=4000 - 3.0 * s3))
    events = []
    result = mj.mesh_model(ex.model, curves, scaleref=scaleref, options=mj.Options().replace(max_steps=60),
                           progress=lambda stage, i, n, info: events.append((stage, info)))
    return ex, curves, scaleref, size, result, events


def test_short_end_is_joined_and_far_end_stays_free(shortened_model2):
    ex, curves, scaleref, size, result, events = shortened_model2
    assert [(j.curve, j.end, j.target, j.kind) for j in result.joins] == [("interface1", "start", "domain", "extended")]
    assert result.joins[0].distance / result.joins[0].scl == pytest.approx(0.3, abs=0.03)
    assert [info["joins"] for stage, info in events if stage == "joins"] == [1]
    joined = {c.name: c for c in result.curves}
    start = joined["interface1"].points[0]
    assert ex.domain.project(start[None]).distance[0] < 1e-9
    # the junction is a mesh vertex, and the domain boundary stays on its curve there
    assert np.min(np.linalg.norm(result.points - start, axis=1)) < 1e-6
    report = mj.quality_report(result.mesh, ex.model, curves, scaleref=scaleref)
    assert report["curves"]["interface1"]["max"] <= 0.05
    near = ex.domain.resample(5.0).points
    near = near[np.linalg.norm(near - start, axis=1) < 2 * result.joins[0].scl]
    from meshopt_jax._quality import nearest_edge_distance

    assert np.max(nearest_edge_distance(result.mesh, near)[0] / size.sample(near)) <= 0.05
    # interface3's end, 3 scl short of the side, is a free end: unchanged, a mesh vertex
    free_end = curves[3].points[-1]
    assert np.array_equal(joined["interface3"].points[-1], free_end)
    assert np.min(np.linalg.norm(result.points - free_end, axis=1)) < 1e-6


def test_no_vertex_outside_the_domain(shortened_model2):
    ex, curves, scaleref, size, result, events = shortened_model2
    pts = result.points
    outside = ~Path(ex.domain.loop_points()).contains_points(pts) & (ex.domain.project(pts).distance > 1e-6)
    assert not outside.any(), pts[outside]
    assert _single_triangle_corners_ok(result.mesh, ex.domain)


def test_joining_changes_nothing_when_no_end_needs_it():
    ex = mj.examples.load("model2")
    options = mj.Options().replace(max_steps=30, polish_rounds=1, max_rounds=1)
    a = mj.mesh_model(ex.model, ex.curves, scaleref=2 * ex.scaleref, options=options)
    b = mj.mesh_model(ex.model, ex.curves, scaleref=2 * ex.scaleref, options=options.replace(join_tolerance=0))
    assert a.joins == () and b.joins == ()
    assert np.array_equal(a.points, b.points) and np.array_equal(a.triangles, b.triangles)


@pytest.mark.slow
def test_no_vertex_outside_the_domain_at_full_size():
    """model2 at its own size, seed 1: the case that once left a vertex 1.08 m (later 0.40 m)
    outside near a corner, where the domain chain skipped it (issue 20). An end-to-end
    regression check: the mechanism (`_regions.onto_domain`) has its own test in
    test_regions, since whether this mesh needs it depends on the solver's path."""
    ex = mj.examples.load("model2")
    result = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=mj.Options().replace(seed=1))
    pts = result.points
    outside = ~Path(ex.domain.loop_points()).contains_points(pts) & (ex.domain.project(pts).distance > 1e-6)
    assert not outside.any(), pts[outside]
    assert _single_triangle_corners_ok(result.mesh, ex.domain)
    assert result.status == "ok"
