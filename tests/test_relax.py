"""relax (issue 19): the last polish solve as a differentiable JAX function.

model2 at 3x its scaleref (185 triangles inside, ~5 s to mesh). The checks compare the
derivatives (implicit function theorem, ``_relax._implicit``) with central finite
differences of relax itself on the same topology. The inner solve is Newton from the
topology's minimiser to |dE/dy| ~ 1e-14, so a finite difference is limited by its step,
not by the solve: at the steps used here (1e-3 of a velocity bump
of 300 m/s, 1 mm of a horizon, 0.1 mm of scaleref) the measured relative errors are
about 1e-8 to 1e-6.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import meshopt_jax as mj
from meshopt_jax._relax import relax, relax_topology

# one worker builds the module's case once (the slow suite runs with --dist loadgroup)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("relax")]

FACTOR = 3.0  # times model2's scaleref: a coarse mesh, so that each test runs in seconds


@pytest.fixture(scope="module")
def case():
    jax.config.update("jax_enable_x64", True)
    ex = mj.examples.load("model2")
    s = FACTOR * ex.scaleref
    result = mj.mesh_model(ex.model, ex.curves, scaleref=s)
    topo = relax_topology(result, ex.model, ex.curves, scaleref=s)
    return ex, s, result, topo


def _run(case, model=None, curves=None, scaleref=None):
    ex, s, result, topo = case
    return relax(result, model or ex.model, list(curves or ex.curves), scaleref=s if scaleref is None else scaleref,
                 topology=topo)


def _fd(f, h):
    return (np.asarray(f(h)) - np.asarray(f(-h))) / (2 * h)


def _rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b)))


def _moved(curves, k, dz):
    """The curves with curve k's z moved by dz (k,) (a new Curve: validated)."""
    out = list(curves)
    p = np.array(curves[k].points)
    p[:, 1] += dz
    out[k] = mj.Curve(p, closed=curves[k].closed, name=curves[k].name)
    return out


def _curve_tangent(curves, k, dz):
    t = [jax.tree.map(jnp.zeros_like, c) for c in curves]
    t[k] = jax.tree.map(lambda p: jnp.asarray(np.c_[np.zeros(len(dz)), dz]), curves[k])
    return t


def test_relax_at_the_base_is_a_minimiser_of_the_pipelines_energy(case):
    ex, s, result, topo = case
    p, (gnorm, (steps, _), _) = relax(result, ex.model, ex.curves, scaleref=s, topology=topo, info=True)
    assert p.shape == result.points.shape
    assert float(gnorm) < 1e-10  # stationary to the rounding level
    assert int(steps) == 0  # the topology's rounds already converged: relax starts at the minimiser
    # The energy relax minimises, at the result's own vertices, against the last polish
    # solve's final f1 and f2 (an independent evaluation: the pipeline's triangle_sums with
    # custom VJPs and its own gap-limited size grid). Measured: f2 equal to 1e-15, f1 to
    # 1e-4 (without the gap limit the total energy was 6 % off). f3 is left out: relax
    # finds the crossing polygons again on the final mesh, the pipeline before that solve.
    record = [r for r in result.records if r.stage == "snap" and not r.reverted][-1]
    f1, f2 = (_energy_at(case, result.untrimmed.points, w) for w in ((1.0, 0.0), (0.0, 1.0)))
    assert abs(f2 - record.values[-1, 2]) < 1e-12
    assert abs(f1 - record.values[-1, 1]) < 1e-3 * record.values[-1, 1]
    assert _energy_at(case, topo.points) < _energy_at(case, result.untrimmed.points)  # relax's minimiser is lower


def _energy_at(case, points, only=None):
    """relax's energy at ``points`` (metres); ``only=(a, b)``: a f1 + b f2 alone."""
    from meshopt_jax._relax import _arrays, _problem, _static  # test-only access to the energy
    from meshopt_jax._relax_jax import points_energy

    ex, s, result, topo = case
    st = _static(topo, ex.model, mj.Options(), 1e-9, 0)
    _, args = _problem(_arrays(topo), ex.model.vp, tuple(jnp.asarray(c.points) for c in ex.curves), jnp.asarray(s),
                       jnp.asarray(topo.weights), st)
    if only is not None:
        args = (*args[:5], jnp.asarray([*only, 0.0, 0.0, args[5][4]]))
    return float(points_energy(jnp.asarray(points) / topo.scale, args))


def test_velocity_derivative_matches_finite_differences(case):
    ex, *_ = case
    nz, nx = ex.model.shape
    X, Z = np.meshgrid(np.arange(nx) * ex.model.spacing[0], np.arange(nz) * ex.model.spacing[1])
    bump = 300.0 * np.exp(-((X - 2000.0) ** 2 + (Z - 1100.0) ** 2) / (2 * 400.0**2))  # m/s
    dmodel = jax.tree.map(lambda v: jnp.asarray(bump), ex.model)  # a VelocityModel of tangents
    _, jv = jax.jvp(lambda m: _run(case, model=m), (ex.model,), (dmodel,))
    fd = _fd(lambda e: _run(case, model=mj.VelocityModel(ex.model.vp + e * bump, ex.model.spacing)), 1e-3)
    assert _rel(fd, jv) < 1e-4


@pytest.mark.parametrize("shape", ["shift", "tilt", "point"])
def test_curve_derivative_matches_finite_differences(case, shape):
    ex, *_ = case
    k = 2  # interface2, the middle one
    x = ex.curves[k].points[:, 0]
    dz = {"shift": np.ones_like(x), "tilt": (x - 2000.0) / 2000.0, "point": (np.arange(len(x)) == 100).astype(float)}[shape]
    _, jc = jax.jvp(lambda cs: _run(case, curves=cs), (list(ex.curves),), (_curve_tangent(ex.curves, k, dz),))
    # 1 mm: relax is only piecewise smooth in the curves (a sliding vertex crossing its
    # segment's end); measured on the shift, 1 cm gave 7 % off at vertices sliding on the
    # moved horizon, 1 mm 1e-6, 0.1 mm 8e-9
    fd = _fd(lambda e: _run(case, curves=_moved(ex.curves, k, e * dz)), 1e-3)
    assert _rel(fd, jc) < 1e-4
    if shape == "shift":
        _check_shift(case, np.asarray(jc), k)


def _check_shift(case, jc, k):
    """A horizon moved down by d moves the vertices on it by d: each stays on the moved
    horizon (it may also slide along it, so dz = d + slope dx), and moves those far from it
    less. On this coarse mesh "far" (> 500 m) is only 3 to 5 elements away and f1, f2 are
    global means, so the whole mesh re-balances: the median vertex there moves 0.1 d,
    and a few sliding ones (on the other curves) up to 1.2 d along their curves."""
    ex, s, result, topo = case
    curve = ex.curves[k]
    proj = curve.project(np.asarray(_run(case)))  # at relax's own minimiser (the slopes of its segments)
    on = proj.distance < 1e-6 * s
    seg = curve.segments()[proj.segment]
    slope = (seg[:, 1, 1] - seg[:, 0, 1]) / (seg[:, 1, 0] - seg[:, 0, 0])
    far = proj.distance > 500.0
    assert on.sum() > 5 and far.sum() > 20
    np.testing.assert_allclose(jc[on, 1] - slope[on] * jc[on, 0], 1.0, atol=1e-6)  # on the moved horizon
    assert np.median(np.abs(jc[far]).max(axis=1)) < 0.15


def test_scaleref_derivative_matches_finite_differences(case):
    ex, s, *_ = case
    _, js = jax.jvp(lambda v: _run(case, scaleref=v), (s,), (1.0,))
    # 0.1 mm: a 1 cm step gave 3 % off once relax held the pipeline's lowered size (gaps and
    # curve features) as a cap; likely the kink of min(eq. 5-1's size, cap) at nodes where
    # the two nearly meet (not checked node by node)
    fd = _fd(lambda e: _run(case, scaleref=s + e), 1e-4)
    assert _rel(fd, js) < 1e-4


def test_vjp_grad_and_jit_agree_with_the_jvp(case):
    ex, s, result, topo = case
    u = np.random.default_rng(0).normal(size=result.points.shape)
    value, pull = jax.vjp(lambda v: _run(case, scaleref=v), s)
    _, js = jax.jvp(lambda v: _run(case, scaleref=v), (s,), (1.0,))
    (g,) = pull(jnp.asarray(u))
    assert abs(float(g) - float(np.sum(u * np.asarray(js)))) < 1e-8 * np.abs(u * np.asarray(js)).sum()
    grad = jax.grad(lambda v: jnp.sum(jnp.asarray(u) * _run(case, scaleref=v)))(s)
    assert abs(float(grad) - float(g)) < 1e-10 * abs(float(g)) + 1e-12
    jitted = jax.jit(lambda v: _run(case, scaleref=v))(s)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(value), atol=1e-9)


def test_block_preconditioner_changes_the_iterations_not_the_answer(case):
    """The block-Jacobi preconditioner (``_relax_jax.vertex_blocks``) against plain CG on
    one solve H x = b at the minimiser (b random): the same x, in far fewer iterations
    (here plain CG takes 181; bench_relax at rtol 1e-10: 62 against 320 at 331 triangles,
    285 against 1,776 at 9,361), and the same
    derivative of relax."""
    import dataclasses

    from meshopt_jax._relax import _arrays, _inverse, _preconditioned, _problem, _static
    from meshopt_jax._relax_jax import conjugate_gradient, relax_energy

    ex, s, result, topo = case
    t = _arrays(topo)
    rng = np.random.default_rng(1)
    b = (jnp.asarray(rng.normal(size=(len(topo.free), 2))), jnp.asarray(rng.normal(size=len(topo.slide_index))))
    out = {}
    for pc in (False, True):
        st = dataclasses.replace(_static(topo, ex.model, mj.Options(), 1e-9, 0), precondition=pc)
        y, args = _problem(t, ex.model.vp, tuple(jnp.asarray(c.points) for c in ex.curves), jnp.asarray(s),
                           jnp.asarray(topo.weights), st)
        grad = jax.grad(relax_energy)
        hvp = lambda v, y=y, args=args: jax.jvp(lambda u: grad(u, args), (y,), (v,))[1]
        x, k = conjugate_gradient(hvp, b, 1e-12, 20_000, _inverse(_preconditioned(y, args, t, st)))
        out[pc] = (np.concatenate([np.ravel(x[0]), x[1]]), int(k))
    assert _rel(out[True][0], out[False][0]) < 1e-8
    assert out[True][1] < 0.5 * out[False][1]
    jv = {pc: jax.jvp(lambda v, pc=pc: relax(result, ex.model, ex.curves, scaleref=v,
                                                    topology=dataclasses.replace(topo, precondition=pc)),
                      (s,), (1.0,))[1] for pc in (False, True)}
    assert _rel(jv[True], jv[False]) < 1e-8
