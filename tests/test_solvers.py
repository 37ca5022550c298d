"""The inner solve: progress from the recording callback, and the floor penalty."""

import jax.numpy as jnp
import numpy as np

from meshopt_jax._energy import floor_penalty
from meshopt_jax._solvers import SolverOptions, solve

FLOOR_Q = FLOOR_DI = 0.5  # the EnergyOptions defaults

SCALES = jnp.asarray(np.geomspace(1.0, 30.0, 20))


def parts(y, args):
    e = 0.5 * jnp.sum(args * (y - 1.0) ** 2)
    zero = jnp.zeros(())
    return e, e, zero, zero


def test_progress_is_reported_every_few_evaluations():
    seen = []
    out = solve(parts, np.zeros(20), SCALES, SolverOptions(), progress=lambda n, f: seen.append((n, f)), every=5)
    np.testing.assert_allclose(out.y, 1.0, atol=1e-4)
    assert [n for n, _ in seen] == list(range(5, out.evaluations + 1, 5))
    # The energy reported is the one recorded for that evaluation.
    assert all(f == out.values[n - 1][0] for n, f in seen)
    # No callback left behind for the next solve.
    again = solve(parts, np.zeros(20), SCALES, SolverOptions())
    assert again.evaluations == out.evaluations and len(seen) == out.evaluations // 5


def test_floor_penalty_is_zero_above_the_floors_and_quadratic_below():
    q = jnp.asarray([1.0, 0.9, FLOOR_Q, 0.3, 0.1])
    di = jnp.asarray([1.0, 1.2, 0.7, FLOOR_DI, 0.2])
    expect = (FLOOR_Q - 0.3) ** 2 + (FLOOR_Q - 0.1) ** 2 + (FLOOR_DI - 0.2) ** 2
    np.testing.assert_allclose(float(floor_penalty(q, di)), expect, rtol=1e-12)
    assert float(floor_penalty(jnp.asarray([0.8, 0.95]), jnp.asarray([0.9, 1.1]))) == 0.0


def test_restarts_continue_a_solve_that_stopped_on_small_changes():
    # Loose Cauchy tolerances stop L-BFGS on the ill-conditioned quadratic short of its minimum.
    opts = SolverOptions(atol=0.1, rtol=0.0, max_steps=200)
    once = solve(parts, np.zeros(20), SCALES, opts)
    assert once.result == "successful" and once.steps < 50
    more = solve(parts, np.zeros(20), SCALES, opts, restarts=3)
    assert more.steps > once.steps and more.evaluations > once.evaluations
    assert once.runs == 1 and more.runs > 1
    assert more.values[-1][0] < 0.5 * once.values[-1][0]
    # At the minimum a rerun stops within a couple of steps.
    done = solve(parts, np.ones(20), SCALES, opts, restarts=3)
    assert done.result == "successful" and done.steps <= 4
