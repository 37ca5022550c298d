"""Tests of the gradient-error measurement (gradient_check.py): thesis g3 against the exact one."""

import math

import numpy as np
import pytest

from meshopt_jax._polygons import curve_polygons
from meshopt_jax._gradient_check import gradient_error, gradient_errors_along
from meshopt_jax._mesh import Mesh
from meshopt_jax._sizing import VelocityModel, size_field


class _C:
    def __init__(self, points, closed=False, name=None):
        self.points, self.closed, self.name = np.asarray(points, float), closed, name


def _lattice(k=6, length=600.0):
    """A k x k lattice of points split into right triangles (ccw), corners (0,0)-(L,L)."""
    g = np.linspace(0.0, length, k)
    X, Z = np.meshgrid(g, g)
    pts = np.c_[X.ravel(), Z.ravel()]
    tri = []
    for r in range(k - 1):
        for c in range(k - 1):
            a, b, d, e = r * k + c, r * k + c + 1, (r + 1) * k + c, (r + 1) * k + c + 1
            tri += [[a, b, e], [a, e, d]]
    return Mesh(pts, np.array(tri), orient=True)


def _size(length=600.0, scaleref=40.0):
    vp = np.full((13, 13), 1500.0)
    model = VelocityModel(vp, (length / 12, length / 12))
    return size_field(model, scaleref=scaleref)


def _random_curves(seed):
    rng = np.random.default_rng(seed)
    return [
        _C(rng.uniform([-100, -100], [1100, 900], (6, 2))),
        _C(rng.uniform([150, 150], [850, 650], (5, 2)), closed=True),
    ]


def test_curve_through_vertices_only_gives_zero_error():
    mesh = _lattice()
    h = 120.0
    # Vertex (h, h) -> a point inside triangle [(h,h),(2h,h),(2h,2h)] -> vertex (2h, 2h)
    # -> a point inside [(2h,2h),(3h,2h),(3h,3h)] -> vertex (3h, 3h): no edge is crossed.
    curve = _C([[h, h], [1.7 * h, 1.2 * h], [2 * h, 2 * h], [2.8 * h, 2.3 * h], [3 * h, 3 * h]])
    assert curve_polygons(mesh, [curve]).n_crossings == 0
    err = gradient_error(mesh, [curve])
    assert err["n_crossings"] == 0
    assert err["norm_exact"] > 0  # the polygons have area: there is a gradient ...
    assert err["angle_deg"] == 0.0 and err["relative_norm"] == 0.0  # ... and both modes agree
    assert err["n_moving_vertices"] == 0
    tot = gradient_error(mesh, [curve], _size(), (1, 15, 1), of="total")
    assert tot["angle_deg"] == 0.0 and tot["relative_norm"] == 0.0


def test_crossings_on_fixed_edges_only_give_zero_error():
    # A curve that crosses edges, every vertex of the crossed triangles fixed: the
    # crossing points cannot move, so the free part of the total gradient agrees.
    mesh = _lattice()
    curve = _C([[130.0, 70.0], [350.0, 170.0], [530.0, 90.0]])
    P = curve_polygons(mesh, [curve])
    assert P.n_crossings > 0
    mask = np.asarray(P.mask)
    used = np.asarray(P.i)[mask & (np.asarray(P.kind) != 1)]
    used_j = np.asarray(P.j)[mask & (np.asarray(P.kind) == 2)]
    tris = np.asarray(mesh.triangles)[np.asarray(P.triangle)[np.asarray(P.poly_mask)]]
    fixed = np.zeros(mesh.n_points, bool)
    fixed[np.concatenate([used, used_j, tris.ravel()])] = True
    assert (~fixed).sum() > 10
    free = gradient_error(mesh, [curve], _size(), (1, 15, 1), of="total", fixed=fixed)
    assert free["norm_exact"] > 0
    assert free["angle_deg"] == 0.0 and free["relative_norm"] == 0.0
    # Without the mask the same mesh shows the difference.
    allv = gradient_error(mesh, [curve], _size(), (1, 15, 1), of="total")
    assert allv["relative_norm"] > 1e-6 and allv["angle_deg"] > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_random_case_nonzero_and_consistent(random_mesh, seed):
    mesh = random_mesh(150, seed)
    err = gradient_error(mesh, _random_curves(seed))
    assert err["n_crossings"] > 0 and err["n_moving_vertices"] > 0
    assert err["angle_deg"] > 0.1
    assert err["relative_norm"] > 1e-2
    # law of cosines ties the three returned quantities together
    ne, nt, rel = err["norm_exact"], err["norm_thesis"], err["relative_norm"]
    cos = math.cos(math.radians(err["angle_deg"]))
    np.testing.assert_allclose((rel * ne) ** 2, ne**2 + nt**2 - 2 * ne * nt * cos, rtol=1e-8)


@pytest.mark.parametrize("seed", [0, 3])
def test_invariant_to_scaling_translation_rotation(random_mesh, seed):
    mesh = random_mesh(150, seed)
    curves = _random_curves(seed)
    ref = gradient_error(mesh, curves)
    for factor, shift in ((7.25, (0.0, 0.0)), (1e-3, (0.0, 0.0)), (1.0, (5.0e4, -3.0e3))):
        m2 = Mesh(mesh.points * factor + np.array(shift), mesh.triangles)
        c2 = [_C(c.points * factor + np.array(shift), c.closed) for c in curves]
        e2 = gradient_error(m2, c2)
        np.testing.assert_allclose(e2["angle_deg"], ref["angle_deg"], rtol=1e-6)
        np.testing.assert_allclose(e2["relative_norm"], ref["relative_norm"], rtol=1e-6)
    rot = lambda p: np.c_[-p[:, 1], p[:, 0]]  # 90 degrees, exact, keeps orientation
    e3 = gradient_error(Mesh(rot(mesh.points), mesh.triangles), [_C(rot(c.points), c.closed) for c in curves])
    np.testing.assert_allclose(e3["angle_deg"], ref["angle_deg"], rtol=1e-8)
    np.testing.assert_allclose(e3["relative_norm"], ref["relative_norm"], rtol=1e-8)


def test_total_dilutes_the_difference(random_mesh):
    # The f1 + f2 part is the same in both modes, so the total's relative error is
    # |w3n (g3t - g3e)| / |g_total|; a larger w3 makes it approach the f3-only value.
    mesh = random_mesh(150, 0)
    curves = _random_curves(0)
    size = _size(1000.0, 40.0)
    f3 = gradient_error(mesh, curves)
    small = gradient_error(mesh, curves, size, (1, 15, 1e-3), of="total")
    big = gradient_error(mesh, curves, size, (1e-6, 1e-6, 1), of="total")
    assert small["relative_norm"] < 0.1 * f3["relative_norm"]
    np.testing.assert_allclose(big["relative_norm"], f3["relative_norm"], rtol=1e-3)
    np.testing.assert_allclose(big["angle_deg"], f3["angle_deg"], rtol=1e-3)
    with pytest.raises(ValueError, match="size"):
        gradient_error(mesh, curves, of="total")


def test_along_a_history(random_mesh):
    mesh = random_mesh(150, 0)
    curves = _random_curves(0)
    from meshopt_jax._records import SolveRecord

    def record(stage, evaluations, stored):
        return SolveRecord(stage=stage, round=0, values=np.ones((evaluations, 4)), steps=evaluations, runs=1, result="successful",
                           wall_s=0.0, compilations=0, flips=0, collapses=0, weights=(1.0, 1.0, 1.0), q_start=1.0,
                           q_guard=0.1, q_min=1.0, points=mesh.points if stored else None,
                           triangles=mesh.triangles if stored else None)

    hist = [record("stage1", 5, True), record("stage2", 7, False), record("snap", 3, True)]  # stage 2: no mesh, skipped
    out = gradient_errors_along(hist, curves)
    assert len(out) == 1 and out[0]["evaluations"] == 5 and out[0]["stage"] == "stage1"
    assert out[0]["angle_deg"] == gradient_error(mesh, curves)["angle_deg"]
