"""The assembled P1 operator and its stable time step (meshopt_jax/_operator.py), checked
against dense generalised eigenproblems, closed forms on structured grids, invariances
and the element bound of the quality report."""

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.spatial
import scipy.sparse as sp

from meshopt_jax._errors import MeshoptError
from meshopt_jax._mesh import Mesh
from meshopt_jax._operator import DENSE_MAX, TimeStep, p1_operator, stable_time_step
from meshopt_jax._quality import quality_report
from meshopt_jax._sizing import VelocityModel
from test_quality import constant_model, constant_size, grid, hexagon

VP = 1500.0


def random_model(seed, lo=1500.0, hi=4500.0):
    """A random 6 x 6 vp grid over [-100, 1100] x [-100, 900] (bilinear, varies per triangle)."""
    rng = np.random.default_rng(seed)
    return VelocityModel(rng.uniform(lo, hi, (6, 6)), (240.0, 200.0), (-100.0, -100.0))


def dense_lambda(mesh, model):
    """All eigenvalues of K u = lambda M u, M = diag(m), densely (generalised problem)."""
    K, m = p1_operator(mesh, model)
    return scipy.linalg.eigh(K.toarray(), np.diag(m), eigvals_only=True)


def equilateral_patch(n, a=10.0):
    """A parallelogram of 2 n^2 equilateral triangles of edge a: p(i, j) = i (a, 0) + j (a/2, a sqrt(3)/2)."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    pts = np.c_[(i + 0.5 * j).ravel() * a, (j * math.sqrt(3) / 2).ravel() * a]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    p, q, r, s = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    return Mesh(pts, np.r_[np.c_[p, q, r], np.c_[q, s, r]], orient=True)


def test_k_is_symmetric_psd_with_zero_row_sums(random_mesh):
    mesh = random_mesh(200, seed=2)
    K, m = p1_operator(mesh, random_model(2))
    assert isinstance(K, sp.csr_matrix) and K.shape == (mesh.n_points,) * 2
    dense = K.toarray()
    scale = np.abs(dense).max()
    np.testing.assert_allclose(dense, dense.T, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(dense.sum(axis=1), 0.0, atol=1e-10 * scale)
    w = np.linalg.eigvalsh(dense)
    assert w[0] >= -1e-10 * w[-1]
    assert np.sum(w < 1e-10 * w[-1]) == 1  # connected mesh: the constants only
    # lumped mass: a third of each triangle to each corner, so the total is the area
    assert m.sum() == pytest.approx(float(np.sum(np.abs(mesh_areas(mesh)))), rel=1e-12)


def mesh_areas(mesh):
    c = mesh.points[mesh.triangles]
    d1, d2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    return 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


@pytest.mark.parametrize("n, seed", [(150, 0), (300, 1), (900, 4)])
def test_matches_the_dense_generalised_eigenproblem(random_mesh, n, seed):
    # n = 900 (> DENSE_MAX vertices) runs the Lanczos path, the others the dense one
    mesh = random_mesh(n, seed=seed)
    model = random_model(seed)
    ts = stable_time_step(mesh, model)
    lam = dense_lambda(mesh, model)[-1]
    assert ts.method == ("lanczos" if mesh.n_points > DENSE_MAX else "dense") and ts.converged
    assert ts.lambda_max == pytest.approx(lam, rel=1e-8)
    assert ts.dt == pytest.approx(2.0 / math.sqrt(lam), rel=1e-8)


def test_equilateral_patches_reach_the_element_bound_exactly():
    # Colour the lattice's vertices 0, 1, 2 by (i - j) mod 3 and take u = (0, 1, -1) on
    # the colours: on every triangle u is a top eigenvector of K_e (any u _|_ (1, 1, 1) is)
    # with M_e = A/3 I, so its Rayleigh quotient is lambda_e = 6 vp^2 / a^2 = max_e lambda_e,
    # the element bound's upper limit: lambda_max = 6 vp^2 / a^2 exactly, Neumann boundary.
    a = 10.0
    for n in (4, 30):  # 25 vertices (dense) and 961 (Lanczos)
        ts = stable_time_step(equilateral_patch(n, a), constant_model(VP), tol=1e-10)
        assert ts.lambda_max == pytest.approx(6.0 * VP**2 / a**2, rel=1e-9), n
        assert ts.dt == pytest.approx(2.0 * a / (math.sqrt(6.0) * VP), rel=1e-9)
        # the default tolerance on this, the most clustered top of a spectrum we know:
        # a Rayleigh quotient, so never above, and within 1e-4 (1.4e-5 at 9e4 vertices)
        rough = stable_time_step(equilateral_patch(n, a), constant_model(VP)).lambda_max
        assert 1.0 - 1e-4 < rough / (6.0 * VP**2 / a**2) <= 1.0 + 1e-12
    rep = quality_report(hexagon(100.0), constant_model(VP), size=constant_size(100.0))
    assert rep["time_step"]["dt_assembled"] == pytest.approx(rep["time_step"]["dt_element"], rel=1e-12)


def one_d(n, h):
    """1D P1 on n cells of size h, Neumann: stiffness (1/h) tridiag(-1, 2, -1), lumped mass."""
    k = (np.diag(np.r_[1.0, np.full(n - 1, 2.0), 1.0]) - np.eye(n + 1, k=1) - np.eye(n + 1, k=-1)) / h
    return k, h * np.r_[0.5, np.ones(n - 1), 0.5]


def test_right_triangle_grid_is_the_five_point_stencil():
    # Right isosceles triangles: the hypotenuse's opposite angle is 90 degrees (cot 0), so
    # the diagonals drop out and K is the tensor-product 5-point operator; interior
    # vertices carry 6 triangles, mass h^2. On the interior vertices (Dirichlet) the
    # spectrum is (vp/h)^2 (4 sin^2(p pi / 2n) + 4 sin^2(q pi / 2n)), p, q = 1..n-1.
    n, side, vp = 12, 1200.0, 2000.0
    h = side / n
    K, m = p1_operator(grid(n, side), constant_model(vp))
    k1, m1 = one_d(n, h)
    five = vp**2 * (np.kron(np.diag(m1), k1) + np.kron(k1, np.diag(m1)))  # vertex index z * (n+1) + x
    np.testing.assert_allclose(K.toarray(), five, rtol=0, atol=1e-9 * vp**2)
    inner = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)[1:-1, 1:-1].ravel()
    np.testing.assert_allclose(m[inner], h**2, rtol=1e-12)
    kd, md = K.toarray()[np.ix_(inner, inner)], m[inner]
    got = np.linalg.eigvalsh(kd / np.sqrt(np.outer(md, md)))
    p = np.arange(1, n)
    s2 = np.sin(p * np.pi / (2 * n)) ** 2
    want = np.sort((4 * (vp / h) ** 2 * (s2[:, None] + s2[None, :])).ravel())
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_right_triangle_grid_mode_sits_at_a_one_triangle_corner():
    # The two corners with one triangle carry the smallest mass (h^2 / 6, against h^2 /
    # 3 at the other corners), so the top mode is localised there, and its lambda lies
    # above the interior checkerboard's 8 (vp/h)^2, below the element bound 12 (vp/h)^2.
    n, side = 40, 1000.0
    mesh = grid(n, side)
    ts = stable_time_step(mesh, constant_model(VP))
    assert ts.vertex_triangles == 1
    assert ts.point in ((side, 0.0), (0.0, side))
    assert ts.vp == pytest.approx(VP)
    assert 8.0 < ts.lambda_max * (side / n / VP) ** 2 < 12.0
    assert ts.vertex in mesh.triangles[ts.triangle]


def test_uniform_vp_and_uniform_scaling(random_mesh):
    mesh = random_mesh(600, seed=5)
    base = stable_time_step(mesh, constant_model(VP))
    assert stable_time_step(mesh, constant_model(3.0 * VP)).dt == pytest.approx(base.dt / 3.0, rel=1e-7)
    s = 7.5
    big = Mesh(mesh.points * s, mesh.triangles)
    scaled = stable_time_step(big, constant_model(VP, extent=(-2000.0 * s, 2000.0 * s)))
    assert scaled.dt == pytest.approx(base.dt * s, rel=1e-7)
    assert scaled.vertex == base.vertex  # the same mode, only longer


def clean_delaunay(n, seed, jitter):
    """Like conftest's random mesh, but the boundary vertices stay on the rectangle, so
    the convex hull leaves no slivers (q min 0.32 at jitter 0.3, 0.49 at 0.2)."""
    rng = np.random.default_rng(seed)
    k = int(np.ceil(np.sqrt(n)))
    gx, gz = np.meshgrid(np.linspace(0, 1000, k), np.linspace(0, 800, k))
    pts = np.c_[gx.ravel(), gz.ravel()]
    inner = (pts[:, 0] > 0) & (pts[:, 0] < 1000) & (pts[:, 1] > 0) & (pts[:, 1] < 800)
    pts[inner] += rng.uniform(-jitter, jitter, (int(inner.sum()), 2)) * np.array([1000, 800]) / (k - 1)
    return Mesh(pts, scipy.spatial.Delaunay(pts).simplices, orient=True)


@pytest.mark.parametrize("seed", range(8))
def test_never_below_the_element_bound_and_within_a_factor(random_mesh, seed):
    # lambda_max <= max_e lambda_e (u^T K u = sum_e u_e^T K_e u_e <= max_e lambda_e u^T M u),
    # so dt >= dt_element always, slivers or not. On meshes without slivers dt is above
    # dt_element by at most 2.5 (measured 1.15 to 2.33 over seeds 0-5 and jitter 0.05-0.3,
    # q min >= 0.32; on model2 1.15-1.17 for ours, 1.23-1.68 for Gmsh's). The conftest
    # meshes have hull slivers (q min ~ 0) that the element bound takes for the limit:
    # there dt_assembled is 4.6 to 460 times dt_element, as the sliver's vertices carry
    # their neighbours' mass.
    jitter = (0.05, 0.1, 0.2, 0.3)[seed % 4]
    model = random_model(seed)
    for mesh, factor in ((clean_delaunay(500, seed, jitter), 2.5), (random_mesh(500, seed=seed, jitter=jitter), math.inf)):
        rep = quality_report(mesh, model, size=constant_size(40.0))
        ts = stable_time_step(mesh, model)
        ratio = ts.dt / rep["time_step"]["dt_element"]
        assert 1.0 - 1e-9 <= ratio <= factor, (ratio, rep["q"]["min"])
        assert rep["time_step"]["dt_assembled"] == pytest.approx(ts.dt, rel=1e-9)
        assert rep["time_step"]["assembled_over_element"] == pytest.approx(ratio, rel=1e-9)


def test_the_mode_is_where_a_small_element_is():
    # Shrink the triangles around one interior vertex: the top mode moves there.
    mesh = clean_delaunay(400, 7, 0.1)
    pts = np.array(mesh.points)
    centre = int(np.argmin(np.linalg.norm(pts - [500.0, 400.0], axis=1)))
    ring = np.unique(mesh.triangles[np.any(mesh.triangles == centre, axis=1)])
    pts[ring] = pts[centre] + 0.3 * (pts[ring] - pts[centre])
    ts = stable_time_step(Mesh(pts, mesh.triangles), constant_model(VP))
    assert ts.vertex in ring
    assert np.any(mesh.triangles[ts.triangle] == centre)
    assert ts.point == pytest.approx(tuple(pts[ts.vertex]))
    offsets, _ = mesh.vertex_triangles()  # CSR of the triangles at each vertex
    assert ts.vertex_triangles == offsets[ts.vertex + 1] - offsets[ts.vertex]
    assert TimeStep(**{**ts.as_dict(), "point": tuple(ts.as_dict()["point"])}) == ts


def test_unused_vertices_are_ignored():
    for n, extra in ((10, 1), (20, 25)):  # 121 vertices (dense), 441 (Lanczos)
        mesh = equilateral_patch(n)
        pts = np.vstack([np.full((extra, 2), 500.0), mesh.points])  # the unused ones first
        more = stable_time_step(Mesh(pts, mesh.triangles + extra), constant_model(VP), tol=1e-10)
        assert more.lambda_max == pytest.approx(6.0 * VP**2 / 10.0**2, rel=1e-9)


def test_bad_input():
    with pytest.raises(MeshoptError, match="tol"):
        stable_time_step(hexagon(), constant_model(), tol=0.0)
    with pytest.raises(MeshoptError, match="no triangles"):
        stable_time_step(Mesh(np.zeros((3, 2)), np.zeros((0, 3), int)), constant_model())


def test_lanczos_retries_then_reports_no_convergence(monkeypatch):
    # ARPACK failing: a retry with more vectors; failing again, the best Ritz pair it
    # handed back, flagged converged=False (a lower bound of lambda_max, so dt above the true one).
    from scipy.sparse.linalg import ArpackNoConvergence

    from meshopt_jax import _operator

    mesh = equilateral_patch(20)  # 441 vertices: the Lanczos path
    exact = 6.0 * VP**2 / 10.0**2
    real, calls = _operator.eigsh, []

    def flaky(a, **kw):
        calls.append(kw["ncv"])
        w, v = real(a, **kw)
        if len(calls) < fail_until:
            raise ArpackNoConvergence("no convergence", 0.9 * w, v)
        return w, v

    monkeypatch.setattr(_operator, "eigsh", flaky)
    fail_until = 2
    ts = stable_time_step(mesh, constant_model(VP))
    assert ts.converged and calls == [_operator.NCV, _operator.RETRY_NCV]
    assert ts.lambda_max == pytest.approx(exact, rel=1e-4)
    calls.clear()
    fail_until = 99
    ts = stable_time_step(mesh, constant_model(VP))
    assert not ts.converged and len(calls) == 2
    assert ts.lambda_max == pytest.approx(0.9 * exact, rel=1e-4)
