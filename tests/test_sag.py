"""The chord sag along the curves (`_sag`): exact on a circle, and the slide that brings
a chain within the tolerance without lowering the mesh's q min or smallest di/scl."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import meshopt_jax as mj
from meshopt_jax._mesh import Mesh, radius_ratios_host, signed_areas_host
from meshopt_jax._quality import curve_distances
from meshopt_jax._sag import _di_over_scl, chain_sags, slide_to_fit


def _field(scl=1.0):
    return mj.SizeField(np.full((3, 3), scl), (100.0, 100.0), (-100.0, -100.0))


@pytest.mark.parametrize("start", [0, 1730])
def test_chain_sags_are_the_circle_s_sagitta(start):
    """A chord over 200 of 3600 points of a circle of radius R misses it by R (1 - cos(theta / 2))
    at the arc's middle point; the chain may start anywhere, so one chord runs through the
    curve's start (``start`` 1730: the chord from point 3530 to 130)."""
    R, n, step = 50.0, 3600, 200
    t = 2 * np.pi * np.arange(n) / n
    circle = mj.Curve(np.c_[R * np.cos(t), R * np.sin(t)], closed=True)
    chain = (start + step * np.arange(n // step + 1)) % n
    sags = chain_sags(circle.points, chain, circle, _field(2.0))
    theta = 2 * np.pi * step / n
    np.testing.assert_allclose(sags, R * (1 - np.cos(theta / 2)) / 2.0, rtol=1e-9)


def _strip(bump=0.12, spoil=None):
    """An equilateral lattice of unit edges whose row z = 0 is lifted onto the curve
    z = bump exp(-((x - 4.5) / 0.6)^2) (sampled every 0.05), the row its chain: the chord
    4 -> 5 misses the bump's top by about bump / 2 scl. ``spoil`` moves an interior vertex
    far below the curve, so that the mesh's q min is below the lattice's 1. Returns
    (points, triangles, chain, curve, inside)."""
    h = np.sqrt(3.0) / 2.0
    rows = [np.c_[np.arange(0.0, 11.0) + (0.5 if r % 2 else 0.0), np.full(11, r * h)] for r in range(-4, 5)]
    pts = np.vstack(rows)
    tri = Mesh(pts, Delaunay(pts).simplices, orient=True).triangles.astype(np.int64)
    # below the curve, without the lattice's slivers at its left and right ends
    inside = (pts[tri].mean(axis=1)[:, 1] < 0) & (radius_ratios_host(pts, tri) > 0.99)
    chain = np.flatnonzero(np.abs(pts[:, 1]) < 1e-9)
    chain = chain[np.argsort(pts[chain, 0])]
    z = lambda x: bump * np.exp(-(((x - 4.5) / 0.6) ** 2))
    pts[chain, 1] = z(pts[chain, 0])
    x = np.linspace(0.0, 10.0, 201)
    curve = mj.Curve(np.c_[x, z(x)], name="bump")
    if spoil is not None:
        pts[np.argmin(np.hypot(pts[:, 0] - 5.0, pts[:, 1] + 4 * h))] += spoil
    return pts, tri, chain, curve, inside


def test_a_bump_between_two_chain_vertices_is_followed_after_the_slide():
    pts, tri, chain, curve, inside = _strip(spoil=(0.0, 0.45))
    size = _field()
    movable = np.zeros(len(pts), bool)
    movable[chain[1:-1]] = True
    before = chain_sags(pts, chain, curve, size)
    assert before.max() > 0.055  # the chord 4 -> 5 under the bump

    new, moved = slide_to_fit(pts, tri, {curve.label(0): chain}, [curve], size, movable, inside, tolerance=0.05)
    after = chain_sags(new, chain, curve, size)
    assert after.max() <= 0.05
    # independent of the sag: the report's distance of the curve from any mesh edge
    assert curve_distances(Mesh(new, tri), curve, size)["max"] <= 0.05 + 1e-12
    assert curve_distances(Mesh(pts, tri), curve, size)["max"] > 0.055
    # the moved vertices stay on the curve; the others where they were
    assert moved.any() and np.all(curve.project(new[moved]).distance < 1e-12)
    np.testing.assert_array_equal(new[~moved], pts[~moved])
    # every triangle counter-clockwise, and q min and the smallest di/scl inside not lowered
    assert np.all(signed_areas_host(new, tri) > 0)
    q0, q1 = radius_ratios_host(pts, tri), radius_ratios_host(new, tri)
    d0, d1 = _di_over_scl(pts, tri, size), _di_over_scl(new, tri, size)
    assert q1[inside].min() >= q0[inside].min() and d1[inside].min() >= d0[inside].min()


def test_no_slide_that_would_lower_q_min_or_move_a_held_vertex():
    # a perfect lattice inside: q min is 1, which any move would lower; nothing moves
    pts, tri, chain, curve, inside = _strip()
    movable = np.zeros(len(pts), bool)
    movable[chain[1:-1]] = True
    new, moved = slide_to_fit(pts, tri, {curve.label(0): chain}, [curve], _field(), movable, inside, tolerance=0.05)
    assert not moved.any() and np.array_equal(new, pts)
    # the bump's chord ends held: nothing moves either
    pts, tri, chain, curve, inside = _strip(spoil=(0.0, 0.45))
    movable[chain[4:6]] = False
    new, moved = slide_to_fit(pts, tri, {curve.label(0): chain}, [curve], _field(), movable, inside, tolerance=0.05)
    assert not moved.any()


@pytest.mark.slow
def test_the_polish_slide_brings_faulted_s_sea_floor_within_the_tolerance(monkeypatch):
    """faulted at tolerance 0.05, one run (no refit): the rough sea floor's chain misses it
    by more than 0.05 scl after the polish rounds (0.060 measured); after the slide and its
    solve the domain is within it, and no triangle is inverted."""
    from meshopt_jax import _pipeline as pipeline, _stages as stages

    monkeypatch.setattr(pipeline, "REFITS", 0)
    ex = mj.examples.load("faulted")
    size = mj.size_field(ex.model, scaleref=ex.scaleref)
    opts = mj.Options().replace(curves=mj.CurveOptions(tolerance=0.05))

    def domain_miss():
        res = mj.mesh_model(ex.model, ex.curves, size=size, options=opts)
        assert np.all(signed_areas_host(res.mesh.points, res.mesh.triangles) > 0)
        return mj.quality_report(res.mesh, ex.model, ex.curves, size=size)["curves"][ex.domain.label(0)]["max"], res

    miss, res = domain_miss()
    assert miss <= 0.05
    monkeypatch.setattr(stages, "_fit_sags", lambda problem, state, k, w3p: (state, []))
    miss_without, res_without = domain_miss()
    assert miss_without > 0.05
    assert len(res.records) == len(res_without.records) + 1  # the slide's solve
