"""Our L-BFGS (`_compact_lbfgs`) against optimistix's: the compact inverse-Hessian product
against its two-loop recursion and the secant equation, and whole runs step for step."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from optimistix._solver import limited_memory_bfgs as optx_lbfgs

from meshopt_jax._compact_lbfgs import CompactLBFGS, _History, _inverse_hessian_mv, _push


def _pairs(rng, count, shape):
    """``count`` (s, y) pairs with positive curvature, y = A s + noise for a positive diagonal A."""
    out = []
    for _ in range(count):
        s = rng.normal(size=shape)
        out.append((s, s * rng.uniform(0.5, 2.0, shape) + 0.05 * rng.normal(size=shape)))
    return out


@pytest.mark.parametrize("count", [0, 1, 4, 6, 13])
def test_the_compact_product_is_optimistix_s_two_loop_recursion(count):
    """H v by eq. 2.6 of Byrd et al. against optimistix's Algorithm 4.1, with the history
    empty, partly filled, full and wrapped round its ring; and the secant equation
    H y = s of the newest pair, which any BFGS inverse satisfies."""
    m, shape = 6, (9, 2)
    rng = np.random.default_rng(count)
    pairs = _pairs(rng, count, shape)
    zeros = jnp.zeros((m + 1, 18))
    ours = _History(jnp.array(0), zeros, zeros, jnp.zeros((m, m)), jnp.zeros((m, m)))
    s_buf, y_buf = np.zeros((m, *shape)), np.zeros((m, *shape))
    for j, (s, y) in enumerate(pairs):
        ours = _push(ours, jnp.asarray(s), jnp.asarray(y), jnp.array(True))
        s_buf[j % m], y_buf[j % m] = s, y
    curvature = np.sum(s_buf * y_buf, axis=(1, 2))
    inner = np.divide(1.0, curvature, out=np.zeros(m), where=curvature > 0)  # optimistix's 1 / (s . y), 0 if empty
    theirs = optx_lbfgs._LBFGSInverseHessianUpdateState(
        index_start=jnp.array(count), history_length=m, y_diff_history=jnp.asarray(s_buf),
        grad_diff_history=jnp.asarray(y_buf), inner_history=jnp.asarray(inner))
    v = jnp.asarray(rng.normal(size=shape))
    expected = optx_lbfgs._lbfgs_inverse_hessian_operator_fn(v, theirs)
    scale = float(jnp.abs(expected).max())
    np.testing.assert_allclose(_inverse_hessian_mv(v, ours), expected, rtol=1e-12, atol=1e-12 * scale)
    if count:
        s, y = pairs[-1]
        np.testing.assert_allclose(_inverse_hessian_mv(jnp.asarray(y), ours), s, rtol=1e-11, atol=1e-12)


def test_a_pair_refused_leaves_the_history_as_it_was():
    m = 3
    zeros = jnp.zeros((m + 1, 4))
    h = _History(jnp.array(0), zeros, zeros, jnp.zeros((m, m)), jnp.zeros((m, m)))
    for s, y in _pairs(np.random.default_rng(0), 4, (4,)):
        h = _push(h, jnp.asarray(s), jnp.asarray(y), jnp.array(True))
    v = jnp.arange(4.0)
    refused = _push(h, jnp.ones(4), -jnp.ones(4), jnp.array(False))
    assert int(refused.count) == int(h.count)
    np.testing.assert_array_equal(_inverse_hessian_mv(v, refused), _inverse_hessian_mv(v, h))


def _rosenbrock(y, args):
    """A pytree of two leaves; steep and curved, so the search backtracks and some pairs
    meet negative curvature at first."""
    a, b = y["a"], y["b"]
    x = jnp.concatenate([a.reshape(-1), b])
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


def _bowl(y, args):
    """A quadratic of curvature c = 1.7 whose first step (along -g, length 1) passes
    Armijo's test at slope 0.1 but not at 0.2: it lowers f by (1 - c / 2) = 0.15 of the
    predicted decrease."""
    return 0.5 * 1.7 * (jnp.sum(y["a"] ** 2) + jnp.sum(y["b"] ** 2))


@pytest.mark.parametrize("history", [3, 10])
def test_runs_take_optimistix_s_steps(history):
    """The same iterates and accepted steps as optx.LBFGS over 10 and 60 steps, to
    rounding; run to the end, both stop on the Cauchy test at the minimum (the last few
    steps are where rounding tells: 141 steps against 145 at history 3)."""
    y0 = {"a": jnp.asarray(np.random.default_rng(1).uniform(-1.5, 1.5, (4, 2))), "b": jnp.asarray([-1.2, 1.0, 0.3])}
    bowl = {"a": jnp.asarray([[1.0, -2.0]]), "b": jnp.asarray([0.5])}
    _same_steps(_bowl, bowl, history, minimum=0.0)
    out = _same_steps(_rosenbrock, y0, history, minimum=1.0)
    assert out["ours"][1][2] < 60  # the search rejected some steps on the way


def _same_steps(f, y0, history, minimum):
    out = {}
    for name, solver in (("ours", CompactLBFGS(rtol=1e-10, atol=1e-10, history_length=history)),
                         ("optx", optx.LBFGS(rtol=1e-10, atol=1e-10, history_length=history))):
        trail = []
        for steps in (10, 60, 400):
            sol = optx.minimise(f, solver, y0, max_steps=steps, throw=False)
            trail.append((jax.tree_util.tree_map(np.asarray, sol.value), int(sol.stats["num_steps"]),
                          int(sol.state.num_accepted_steps)))
        out[name] = trail
    for (ya, na, acc_a), (yb, nb, acc_b) in zip(out["ours"][:2], out["optx"][:2]):
        assert (na, acc_a) == (nb, acc_b)
        for key in ya:
            np.testing.assert_allclose(ya[key], yb[key], rtol=1e-7, atol=1e-9)
    for name in out:
        final, steps, _ = out[name][-1]
        assert steps < 400
        np.testing.assert_allclose(np.concatenate([final["a"].reshape(-1), final["b"]]), minimum, atol=1e-6)
    assert abs(out["ours"][-1][1] - out["optx"][-1][1]) <= 0.1 * out["optx"][-1][1]
    return out
