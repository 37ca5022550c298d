import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from meshopt_jax import _energies as energies
from meshopt_jax._curves import Curve
from meshopt_jax._errors import MeshoptError
from meshopt_jax._mesh import Mesh
from meshopt_jax._quality import (
    TIME_STEP_CONSTANT,
    QualityReport,
    curve_distances,
    nearest_edge_distance,
    quality_report,
    triangle_quality,
)
from meshopt_jax._sizing import SizeField, VelocityModel

VP = 1500.0


def constant_model(vp=VP, extent=(-2000.0, 2000.0)):
    lo, hi = extent
    return VelocityModel(np.full((3, 3), vp), ((hi - lo) / 2, (hi - lo) / 2), (lo, lo))


def constant_size(scl, extent=(-2000.0, 2000.0)):
    lo, hi = extent
    return SizeField(np.full((3, 3), scl), ((hi - lo) / 2, (hi - lo) / 2), (lo, lo))


def hexagon(a=100.0):
    """Six equilateral triangles of edge a around the origin (ccw)."""
    ang = np.radians(np.arange(6) * 60.0)
    pts = np.vstack([[0.0, 0.0], np.column_stack([a * np.cos(ang), a * np.sin(ang)])])
    tri = [[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)]
    return Mesh(pts, tri)


def grid(n=10, side=1000.0):
    """Structured square [0, side]^2, n x n cells, each split by a diagonal."""
    x = np.linspace(0.0, side, n + 1)
    X, Z = np.meshgrid(x, x)
    pts = np.column_stack([X.ravel(), Z.ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return Mesh(pts, np.r_[np.c_[a, b, c], np.c_[a, c, d]], orient=True)


def test_equilateral_patch():
    a = 100.0
    di = a / math.sqrt(3.0)
    rep = quality_report(hexagon(a), constant_model(), size=constant_size(di))
    assert rep["counts"] == {"points": 7, "triangles": 6}
    for k in ("min", "p1", "max"):
        assert rep["angles"][k] == pytest.approx(60.0)
    assert rep["q"]["min"] == pytest.approx(1.0) and rep["q"]["mean"] == pytest.approx(1.0)
    assert rep["q"]["frac_below_0.5"] == 0.0
    for k in ("min", "p5", "p50", "p95"):
        assert rep["di_over_scl"][k] == pytest.approx(1.0)
    assert rep["f1"] == pytest.approx(0.0, abs=1e-12) and rep["f2"] == pytest.approx(0.0, abs=1e-12)
    ts = rep["time_step"]
    assert ts["C"] == TIME_STEP_CONSTANT == pytest.approx(1 / math.sqrt(3))
    assert ts["min_di_over_vp"] == pytest.approx(di / VP)
    assert ts["dt"] == pytest.approx(di / VP / math.sqrt(3))
    # exact lumped-mass element bound for equilateral triangles: sqrt(2) di / vp
    assert ts["dt_element"] == pytest.approx(math.sqrt(2) * di / VP)
    assert ts["dt"] <= ts["dt_element"]


def test_scaleref_gives_the_size_field():
    a = 100.0
    rep = quality_report(hexagon(a), constant_model(3000.0), scaleref=a / math.sqrt(3) / 2)
    assert rep["di_over_scl"]["p50"] == pytest.approx(1.0)
    with pytest.raises(MeshoptError, match="size=SizeField"):
        quality_report(hexagon(a), constant_model())
    with pytest.raises(MeshoptError, match="not both"):
        quality_report(hexagon(a), constant_model(), size=SizeField(np.full((2, 2), 1.0), (1.0, 1.0)), scaleref=1.0)


def test_needle():
    h = 0.05
    mesh = Mesh([[0.0, 0.0], [1.0, 0.0], [0.5, h]], [[0, 1, 2]])
    s = math.hypot(0.5, h)
    q = 4 * h**2 / ((1 + 2 * s) * s**2)
    di = 4 * (h / 2) / (1 + 2 * s)
    rep = quality_report(mesh, constant_model(2000.0), size=constant_size(0.1))
    assert rep["q"]["min"] == pytest.approx(q) and rep["q"]["mean"] == pytest.approx(q)
    assert rep["q"]["frac_below_0.5"] == 1.0
    assert rep["angles"]["min"] == pytest.approx(math.degrees(math.atan(2 * h)))
    assert rep["angles"]["max"] == pytest.approx(math.degrees(2 * math.atan(0.5 / h)))
    assert rep["di_over_scl"]["min"] == pytest.approx(di / 0.1)
    assert rep["f1"] == pytest.approx(abs(di / 0.1 - 1))
    assert rep["f2"] == pytest.approx(1 - q)
    assert rep["time_step"]["dt"] == pytest.approx(TIME_STEP_CONSTANT * di / 2000.0)
    assert rep["time_step"]["dt"] <= rep["time_step"]["dt_element"]


def test_f1_f2_agree_with_the_jax_energies(random_mesh):
    mesh = random_mesh(200, seed=3)
    size = constant_size(60.0)
    rep = quality_report(mesh, constant_model(), size=size)
    tq = triangle_quality(mesh)
    scl = jnp.asarray(size.sample(tq["centroids"]))
    assert rep["f1"] == pytest.approx(float(energies.size_energy(jnp.asarray(mesh.points), jnp.asarray(mesh.triangles), scl)))
    assert rep["f2"] == pytest.approx(float(energies.shape_energy(jnp.asarray(mesh.points), jnp.asarray(mesh.triangles))))


def test_report_is_json_and_prints_a_table():
    mesh = grid(4)
    curve = Curve([[0.0, 500.0], [1000.0, 500.0]], name="flat")
    rep = quality_report(mesh, constant_model(), [curve], size=constant_size(100.0))
    assert isinstance(rep, QualityReport) and isinstance(rep, dict)
    back = json.loads(json.dumps(rep))
    assert back["curves"]["flat"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert rep["f3"] is None or isinstance(rep["f3"], float)
    text = str(rep)
    lines = text.splitlines()
    assert any(line.startswith("q.min") for line in lines)
    assert any("curve[flat].frac_within_0.05" in line for line in lines)
    # the assembled operator's step and the vertex of its mode, beside the element bounds
    ts = rep["time_step"]
    row = next(line for line in lines if line.startswith("time_step.dt_assembled "))
    assert float(row.split()[-1]) == pytest.approx(ts["dt_assembled"], rel=1e-5)
    assert ts["dt_assembled"] >= ts["dt_element"] and back["time_step"]["mode_triangles"] == ts["mode_triangles"]
    assert (ts["mode_x"], ts["mode_z"]) == tuple(mesh.points[ts["mode_vertex"]])
    assert any(line.startswith("time_step.mode_vp ") for line in lines)
    assert len({len(line) for line in lines}) == 1  # aligned columns


def test_nearest_edge_distance_matches_brute_force(random_mesh):
    mesh = random_mesh(150, seed=1)
    # one long sliver edge next to short ones stresses the candidate search
    rng = np.random.default_rng(0)
    pts = rng.uniform([-100, -100], [1100, 900], (500, 2))
    got, which = nearest_edge_distance(mesh, pts, k=4)
    e = mesh.edges()
    a, b = mesh.points[e[:, 0]], mesh.points[e[:, 1]]
    ab = b - a
    t = np.clip(np.einsum("pek,ek->pe", pts[:, None] - a, ab) / np.sum(ab * ab, axis=1), 0, 1)
    brute = np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=2)
    np.testing.assert_allclose(got, brute.min(axis=1), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(brute[np.arange(len(pts)), which], got, atol=1e-9)


def _brute_edge_distance(mesh, pts):
    e = mesh.edges()
    a, b = mesh.points[e[:, 0]], mesh.points[e[:, 1]]
    ab = b - a
    t = np.clip(np.einsum("pek,ek->pe", pts[:, None] - a, ab) / np.sum(ab * ab, axis=1), 0, 1)
    return np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)


def test_edge_distance_of_located_points_matches_brute_force(random_mesh):
    from meshopt_jax._quality import _edge_distance

    mesh = random_mesh(150, seed=3)
    rng = np.random.default_rng(1)
    # most points on the mesh (their own triangle's edges), some off it (the KD-tree path),
    # and the vertices and edge midpoints themselves (distance 0; a midpoint of a boundary
    # edge may round to just off the mesh)
    e = mesh.edges()
    pts = np.vstack([
        rng.uniform([-100, -100], [1100, 900], (600, 2)),
        mesh.points[:20],
        0.5 * (mesh.points[e[:20, 0]] + mesh.points[e[:20, 1]]),
    ])
    dist, on = _edge_distance(mesh, pts)
    assert on.sum() > 300 and (~on).sum() > 50 and on[600:620].all()
    np.testing.assert_allclose(dist, _brute_edge_distance(mesh, pts), rtol=1e-12, atol=1e-9)


def test_curve_on_edges_has_distance_zero_and_full_fraction():
    mesh = grid(10)
    # runs past the mesh on both ends: the outside parts are dropped
    curve = Curve([[-100.0, 300.0], [1100.0, 300.0]], name="row")
    d = curve_distances(mesh, curve, constant_size(100.0))
    assert d["max"] == pytest.approx(0.0, abs=1e-9)
    assert d["mean"] == pytest.approx(0.0, abs=1e-9)
    assert d["frac_within_0.05"] == 1.0
    assert d["length"] == pytest.approx(1000.0, abs=5.0 + 1e-9)


def test_closed_curve_offset_by_a_known_distance():
    side, scl, off = 1000.0, 100.0, 4.0  # off = 0.04 scl outside the square mesh
    mesh = grid(5, side)
    lo, hi = -off, side + off
    curve = Curve([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], closed=True, name="ring")
    d = curve_distances(mesh, curve, constant_size(scl), spacing=0.1)
    L = 4 * (side + 2 * off)
    corner = off**2 / 2 * (math.sqrt(2) + math.asinh(1.0))  # int_0^off sqrt(x^2 + off^2) dx
    assert d["max"] == pytest.approx(off * math.sqrt(2) / scl, rel=1e-9)
    assert d["mean"] == pytest.approx((4 * side * off + 8 * corner) / L / scl, rel=1e-4)
    # beyond x = sqrt(0.05^2 - 0.04^2) scl = 3 m into each corner the distance exceeds 0.05 scl
    assert d["frac_within_0.05"] == pytest.approx(1 - 8 * (off - 3.0) / L, abs=5e-4)
    assert d["length"] == pytest.approx(L, rel=1e-9)


def test_curve_offset_inside_counts_crossed_edges_as_near():
    # nearest edge means any edge: an offset curve through triangles is at distance
    # zero where it crosses an edge and at most the offset elsewhere
    mesh = grid(10)
    curve = Curve([[0.0, 330.0], [1000.0, 330.0]])
    d = curve_distances(mesh, curve, constant_size(100.0))
    assert 0.0 < d["max"] <= 0.3 + 1e-9
    assert 0.0 < d["frac_within_0.05"] < 1.0


def test_curve_wholly_outside_an_open_curve_is_nan():
    d = curve_distances(grid(4), Curve([[2000.0, 0.0], [3000.0, 0.0]]), constant_size(100.0))
    assert math.isnan(d["max"]) and d["samples"] == 0


def test_boundary_check_counts_outside_and_single_triangle_vertices():
    """The grid's square: two of its 90-degree corners hold one triangle each (the
    diagonal's far ends), allowed under 100 degrees, counted under 80; a side vertex moved
    1 m out is outside. The hexagon less one triangle: its two open vertices, at
    120-degree corners, hold one triangle each."""
    from meshopt_jax._boundary_check import boundary_check

    square = Curve([[0, 0], [1000, 0], [1000, 1000], [0, 1000]], closed=True, name="domain")
    g = grid(4)
    b = boundary_check(g, square)
    assert (b["outside"], b["single"], b["single_at_corners"]) == (0, 0, 2)
    assert boundary_check(g, square, sharp=80.0)["single"] == 2
    p = g.points.copy()
    p[2] = [500.0, -1.0]  # the bottom side's middle vertex
    b = boundary_check(Mesh(p, g.triangles), square)
    assert b["outside"] == 1 and b["outside_max"] == pytest.approx(1.0) and b["outside_points"] == [[500.0, -1.0]]
    h = hexagon()
    ring = Curve(h.points[1:], closed=True, name="hexagon")
    assert boundary_check(h, ring)["single"] == 0
    cut = Mesh(h.points, h.triangles[1:])
    b = boundary_check(cut, ring)
    assert b["single"] == 2 and sorted(map(tuple, np.round(b["single_points"], 6))) == sorted(
        map(tuple, np.round(h.points[[1, 2]], 6)))
